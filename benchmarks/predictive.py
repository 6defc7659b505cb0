"""Posterior-predictive records: cost per posterior draw, batched against one solve per draw.

Run from the repository root::

    python benchmarks/predictive.py [--quick] [--draws 36] [--pairs 5] [--out FILE.json]

On the committed demo posterior (``reports/demo/posterior.h5``: three records of
the bundled ``rig_synthetic_A`` at 1600, 2400 and 3000 camshaft rpm, 8 free parameters), the
replicated records that ``valveid export --arviz`` stores as the posterior predictive are made
for the last steps of every walker in two ways, alternately in one run:

* *per draw*: what ``valveid export`` did before, one :meth:`Problem.predict` call per record
  and per draw (each solves every speed for one parameter set), noise added draw by draw;
  both ways add noise of the fit's sigmas, so that they can be compared value for value;
* *batched*: :func:`valveid.identification.predict.replicate_records`, one
  :meth:`Problem.predict_batch` (one parallel solve per speed for all draws).

Both give the same arrays (checked). Each pair of timings gives a ratio; the table shows the
median cost per draw of each way and the median of the paired ratios, which does not depend
on how fast the shared machine happens to be. Prints a table and writes JSON atomically.
Nothing is asserted except that the two ways agree.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from common import ROOT, add_out_option, write_results

from valveid.identification.posterior import Posterior
from valveid.identification.predict import replicate_records

POSTERIOR = ROOT / "reports" / "demo" / "posterior.h5"


def per_draw(
    problem, theta: np.ndarray, sigma: np.ndarray, seed: int
) -> list[dict[str, np.ndarray]]:
    """The former ``valveid export`` loop: one forward solve per record and per draw, the
    errors drawn in :func:`replicate_records`' order (record, row, channel)."""
    rng = np.random.default_rng(seed)
    index = {(g.record, g.channel): j for j, g in enumerate(problem.noise_groups)}
    out = []
    for i, rec in enumerate(problem.records):
        channels = {c: np.empty((len(theta), v.size)) for c, v in rec.channels.items()}
        for row, t in enumerate(theta):
            model = problem.predict(t, i)
            for c, values in model.items():
                scale = np.array([sigma[row, index[(i, c)]]])
                channels[c][row] = values + problem.noise.sample_errors(scale, values.size, rng)[0]
        out.append(channels)
    return out


def batched(
    problem, theta: np.ndarray, sigma: np.ndarray, seed: int
) -> list[dict[str, np.ndarray]]:
    """What ``valveid export`` does now."""
    return replicate_records(problem, theta, sigma=sigma, rng=seed)


def _timed(fn, *args) -> tuple[float, list[dict[str, np.ndarray]]]:
    start = time.perf_counter()
    result = fn(*args)
    return time.perf_counter() - start, result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer draws and pairs (smoke test)")
    parser.add_argument("--draws", type=int, default=36, help="draws per timing (default 36)")
    parser.add_argument("--pairs", type=int, default=5, help="timing pairs (default 5)")
    add_out_option(parser, "predictive")
    args = parser.parse_args(argv)
    draws, pairs = (18, 2) if args.quick else (args.draws, args.pairs)

    post = Posterior.load(POSTERIOR)
    problem = post.problem()
    k = len(post.names)
    theta = post.samples.reshape(-1, post.chains, k)[-(draws // post.chains or 1) :]
    theta = theta.reshape(-1, k)[:draws]
    # the fit's sigma of every record channel, the same for both ways and every draw
    sigma = np.tile(problem.noise.sigma, (len(theta), 1))
    replicate_records(problem, theta[:2], sigma=sigma[:2], rng=0)  # compile / load the cache

    rows = []
    for pair in range(pairs):
        old_s, old = _timed(per_draw, problem, theta, sigma, pair)
        new_s, new = _timed(batched, problem, theta, sigma, pair)
        for a, b in zip(old, new, strict=True):
            for c in a:
                assert np.array_equal(b[c], a[c]), "the two ways must give the same records"
        rows.append({"per_draw_s": old_s, "batched_s": new_s, "ratio": old_s / new_s})
        print(f"pair {pair + 1}/{pairs}: per draw {old_s:.2f} s, batched {new_s:.2f} s")

    n = len(theta)
    per_draw_ms = 1e3 * np.median([r["per_draw_s"] for r in rows]) / n
    batched_ms = 1e3 * np.median([r["batched_s"] for r in rows]) / n
    ratio = float(np.median([r["ratio"] for r in rows]))
    print()
    print(f"{'way':10s} {'ms per draw':>12s}")
    print(f"{'per draw':10s} {per_draw_ms:12.1f}")
    print(f"{'batched':10s} {batched_ms:12.1f}")
    print(f"median paired ratio per draw / batched: {ratio:.1f} ({n} draws, {pairs} pairs)")

    write_results(
        args.out,
        {
            "posterior": str(POSTERIOR.relative_to(ROOT)),
            "records": len(problem.records),
            "speeds_cam_rpm": problem.speeds,
            "free": list(post.names),
            "draws": n,
            "pairs": rows,
            "per_draw_ms_per_draw": per_draw_ms,
            "batched_ms_per_draw": batched_ms,
            "ratio_per_draw_vs_batched": ratio,
            "quick": args.quick,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
