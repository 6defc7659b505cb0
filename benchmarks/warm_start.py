"""What the sampler's start states save: revolutions and wall time on posterior draws.

    python benchmarks/warm_start.py [POSTERIOR.h5] [--draws 352] [--rounds 3] [--out FILE.json]

Takes a published chain (default: the demo, ``reports/demo/posterior.h5``), rebuilds its fitted
problem and evaluates the log posterior of ``--draws`` of its posterior draws (in batches of
half the chain's walkers, as emcee evaluates them) with three kinds of start state for the
periodic solves:

* ``cold``: the static equilibrium (how least squares solves);
* ``constant``: the periodic state at the least-squares estimate for every set
  (``Problem.for_sampling(theta)``);
* ``model``: the separable quadratic of :mod:`valveid.identification.warm_start` built from the
  estimate and its standard errors (``Problem.for_sampling(theta, stderr)``, what
  ``valveid sample`` starts with);
* ``refit``: that model refitted to the walkers of the chain's first kept step
  (``Problem.adapt``, what ``valveid sample`` does at every convergence check); the draws
  are taken from the later steps.

Prints, per kind, the revolutions per solve at each speed, the wall time (median over
``--rounds``, the kinds interleaved in each round), its ratio to ``constant``, and the largest
difference of the log posterior from the cold starts. Writes JSON atomically.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from common import ROOT, add_out_option, write_results

sys.path.insert(0, str(ROOT / "src"))

from valveid.dynamics.simulate import ForwardModel  # noqa: E402
from valveid.identification.posterior import Posterior  # noqa: E402
from valveid.identification.problem import SAMPLE_SETTINGS  # noqa: E402
from valveid.pipeline.steps import sampling_start  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "posterior", nargs="?", type=Path, default=ROOT / "reports" / "demo" / "posterior.h5"
    )
    parser.add_argument("--draws", type=int, default=352, help="posterior draws (default 352)")
    parser.add_argument("--rounds", type=int, default=3, help="timing rounds (default 3)")
    add_out_option(parser, "warm_start")
    args = parser.parse_args(argv)

    post = Posterior.load(args.posterior)
    fit = post.fit_result()
    fitted = post.problem()
    start = time.perf_counter()
    model, centres, _ = sampling_start(fit, fitted, post.ensembles)
    build_s = time.perf_counter() - start
    refit, _, _ = sampling_start(fit, fitted, post.ensembles)
    start = time.perf_counter()
    refit.adapt(post.samples[: post.chains])
    refit_s = time.perf_counter() - start
    problems = {
        "cold": fitted._replace(settings=SAMPLE_SETTINGS),
        "constant": fitted.for_sampling(centres[0]),
        "model": model,
        "refit": refit,
    }
    rng = np.random.default_rng(0)
    later = post.samples[post.chains :]
    draws = later[rng.choice(len(later), args.draws, replace=False)]
    batch = post.chains // 2
    revolutions: dict[str, list[np.ndarray]] = {name: [] for name in problems}
    original = ForwardModel.solve_vectors
    counting = None

    def counted(self, *a, **kw):
        out = original(self, *a, **kw)
        if counting is not None:
            revolutions[counting].append(out[2].copy())
        return out

    ForwardModel.solve_vectors = counted
    walls: dict[str, list[float]] = {name: [] for name in problems}
    logp: dict[str, np.ndarray] = {}
    speeds = fitted.speeds
    try:
        for r in range(args.rounds):
            for name, problem in problems.items():
                counting = name if r == 0 else None
                start = time.perf_counter()
                values = [
                    problem.log_posterior(draws[i : i + batch]) for i in range(0, len(draws), batch)
                ]
                walls[name].append(time.perf_counter() - start)
                logp[name] = np.concatenate(values)
    finally:
        ForwardModel.solve_vectors = original

    rows = []
    base = float(np.median(walls["constant"]))
    for name in problems:
        per_speed = [
            np.concatenate(revolutions[name][i :: len(speeds)]) for i in range(len(speeds))
        ]
        wall = float(np.median(walls[name]))
        rows.append(
            {
                "start": name,
                "revolutions_per_solve": {
                    f"{s:.0f}": float(np.mean(v)) for s, v in zip(speeds, per_speed, strict=True)
                },
                "wall_s": wall,
                "wall_s_rounds": walls[name],
                "vs_constant": wall / base,
                "max_abs_dlogp_vs_cold": float(np.max(np.abs(logp[name] - logp["cold"]))),
            }
        )
    head = "".join(f"{f'revs@{s:.0f}':>11s}" for s in speeds)
    print(f"{args.draws} posterior draws of {args.posterior}, batches of {batch}")
    print(f"{'start':10s}{head}{'wall s':>9s}{'/ const':>9s}{'|dlogp|':>10s}")
    for row in rows:
        revs = "".join(f"{v:11.2f}" for v in row["revolutions_per_solve"].values())
        print(
            f"{row['start']:10s}{revs}{row['wall_s']:9.2f}{row['vs_constant']:9.2f}"
            f"{row['max_abs_dlogp_vs_cold']:10.2g}"
        )
    print(f"building the model (the estimate and its nodes at every speed): {build_s:.2f} s")
    print(f"refitting it to the {post.chains} walkers of one step: {refit_s:.2f} s")
    write_results(
        args.out,
        {
            "posterior": str(args.posterior.relative_to(ROOT))
            if args.posterior.is_relative_to(ROOT)
            else str(args.posterior),
            "draws": args.draws,
            "batch": batch,
            "rounds": args.rounds,
            "build_s": build_s,
            "refit_s": refit_s,
            "rows": rows,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
