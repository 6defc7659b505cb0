"""Simulation-based calibration of the estimator on the real valve train (Talts et al. 2018).

Run from the repository root (long: each replicate is a least-squares fit and an MCMC run to
convergence; run it with ``nice``)::

    python benchmarks/calibration.py [--replicates 100] [--workers 2] [--out FILE.json] [--resume]

Data from the fitted model: the default valve train (``Valvetrain.default()``), one record at
3000 camshaft rpm (valve lift and tappet displacement every 2 cam degrees), free alpha and
beta (uniform priors on [0.55, 0.75] and [0.35, 0.55]), the other parameters at their
defaults (a replicate costs minutes of a shared 2-core machine; the weakly identified
dampings and the nuisance terms are calibrated on the surrogate train of the tests). Each
replicate draws the truth from these priors and a noise sigma per channel log-uniformly on
[1, 4] um, makes the record, and runs ``minimize`` (2 starts) and the MCMC of ``valveid
sample`` (4 ensembles, its stopping rule, checked every 50 steps) with both sigmas estimated
(:func:`valveid.pipeline.calibration.replicate`).

Prints per parameter and pooled: the rank-uniformity p-value (10 bins of the rank among 99
posterior draws) and the hits of the 50 and 90 % central intervals against the binomial band a
calibrated method stays within with probability 0.99, with the band's power against 85 % and
95 % true coverage; writes every replicate and the table as JSON atomically. Nothing is
asserted (``tests/identification/test_calibration.py`` holds the tests). The JSON is rewritten
after every replicate; ``--resume`` keeps the replicates an earlier run of the same design wrote
there (each replicate's seed is its index) and runs the others.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterator

import numpy as np
from common import ROOT, add_out_option, write_results

FREE = ["alpha", "beta"]
BOX = {"alpha": (0.55, 0.75), "beta": (0.35, 0.55)}
SPEED = 3000.0
STEP_DEG = 2.0
SIGMA_RANGE = (0.001, 0.004)
SEED = 20261215


def _template():
    sys.path.insert(0, str(ROOT / "src"))
    from valveid import Valvetrain
    from valveid.identification.problem import Problem
    from valveid.io.records import make_record

    angles = np.arange(-180.0, 180.0, STEP_DEG)
    zeros = {c: np.zeros(angles.size) for c in ("valve_lift_mm", "tappet_disp_mm")}
    record = make_record(angles, SPEED, zeros)
    return Problem([record], Valvetrain.default(), free=FREE, bounds=BOX)


def _one(index: int) -> dict:
    from valveid.pipeline.calibration import replicate

    t0 = time.perf_counter()
    rep = replicate(
        _template(),
        np.random.default_rng([SEED, index]),
        sigma_range=SIGMA_RANGE,
        starts=2,
        sample_options={"check_every": 50},
    )
    return {"replicate": rep, "index": index, "wall_s": time.perf_counter() - t0}


def _replicates(todo: list[int], workers: int) -> Iterator[dict]:
    """The replicates ``todo`` in order: in this process with one worker (numba's threads on
    every core), else on a process pool (one numba thread per worker, so that the workers do
    not oversubscribe the cores)."""
    if workers == 1:
        yield from map(_one, todo)
        return
    from valveid.scaleout.executor import make_executor

    with make_executor("process", workers=workers) as pool:
        yield from pool.map(_one, todo)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replicates", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--resume", action="store_true", help="keep the replicates in --out")
    add_out_option(parser, "calibration")
    args = parser.parse_args()
    t0 = time.perf_counter()
    from valveid.pipeline.calibration import Replicate, format_table, table

    done = _done(args.out) if args.resume else {}
    reps = [Replicate.from_dict(d) for d in done.values()]
    indices, walls = list(done), [d["wall_s"] for d in done.values()]
    rows = table(reps) if reps else {}
    todo = [i for i in range(args.replicates) if i not in done]
    for out in _replicates(todo, args.workers):
        rep = out["replicate"]
        reps.append(rep)
        indices.append(out["index"])
        walls.append(out["wall_s"])
        print(
            f"replicate {out['index']:3d}: converged {rep.converged}, {rep.steps} steps, "
            f"ranks {rep.rank.tolist()}, {out['wall_s']:.0f} s",
            flush=True,
        )
        rows = table(reps)
        _write(args, reps, indices, rows, walls, time.perf_counter() - t0)  # partial
    print()
    print(format_table(rows))
    converged = sum(r.converged for r in reps)
    wall = time.perf_counter() - t0
    print(f"{converged} of {len(reps)} chains converged; {wall:.0f} s, {args.workers} workers")


def _design() -> dict:
    from valveid.identification.diagnostics import BURN_FRACTION

    return {
        "free": FREE,
        "box": BOX,
        "speed_cam_rpm": SPEED,
        "step_deg": STEP_DEG,
        "sigma_range_mm": SIGMA_RANGE,
        "seed": SEED,
        "burn_fraction": BURN_FRACTION,
    }


def _done(path) -> dict[int, dict]:
    """Index -> replicate (with its ``wall_s``) of an earlier run of this design in ``path``."""
    try:
        earlier = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    design = {k: earlier.get("design", {}).get(k) for k in _design()}
    if json.loads(json.dumps(_design())) != design or any(
        "index" not in r for r in earlier.get("replicates", [])
    ):
        sys.exit(f"{path}: another design or a run without replicate indices; no --resume")
    return {int(r["index"]): r for r in earlier["replicates"]}


def _write(args, reps, indices, rows, walls, wall) -> None:
    write_results(
        args.out,
        {
            "design": {**_design(), "replicates_planned": args.replicates},
            "workers": args.workers,
            "replicates_done": len(reps),
            "converged": int(sum(r.converged for r in reps)),
            "table": rows,
            "wall_s": wall,
            "replicates": [
                {**r.to_dict(), "index": i, "wall_s": w}
                for r, i, w in zip(reps, indices, walls, strict=True)
            ],
        },
    )


if __name__ == "__main__":
    main()
