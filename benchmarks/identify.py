"""Identification benchmark: what a posterior costs, compiled path against the plain path.

Run from the repository root::

    python benchmarks/identify.py [--quick] [--dataset model_synthetic_B] [--nuisance]
                                  [--out benchmarks/results/identify.json]

On the bundled records (:mod:`valveid.datasets`) at 1600, 2400 and 3000 camshaft rpm
(``model_synthetic_B`` by default; ``--dataset rig_synthetic_A --nuisance`` is the demo's
problem, with a shared phase and offsets) with 5 free parameters (alpha, beta, c_cam, c_tappet,
c_valve), in one run:

1. forward solves per second inside the likelihood (batches of 32 parameter sets, as emcee's
   walkers are evaluated): for least squares (static-equilibrium starts, the fit tolerances)
   and for MCMC (``Problem.for_sampling``: start states predicted around the estimate, the
   simulator's tolerances);
2. wall time of the multistart least-squares fit (``valveid fit``'s path);
3. wall time of MCMC to convergence (``valveid sample``'s path: 4 independent ensembles of
   ``2k + 2`` walkers, the stopping rule of :mod:`valveid.identification.diagnostics`, or the
   step limit);
4. the same likelihood through scipy's LSODA on the pure-Python right-hand side (the plain
   lmfit + emcee + scipy path a user would write) and through the Radau reference, per
   parameter set, and the time-to-posterior those paths would need for the same number of
   likelihood evaluations (a ratio measured in this run).

Prints a table and writes JSON atomically. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from common import ROOT, write_results

import valveid
from valveid import datasets
from valveid.identification.least_squares import minimize
from valveid.identification.problem import Problem
from valveid.pipeline import sample

SPEEDS = ("1600", "2400", "3000")
FREE = ["alpha", "beta", "c_cam", "c_tappet", "c_valve"]


NUISANCE = {"phase": True, "offset": True, "shared": True}


def _problem(dataset: str, nuisance: bool) -> Problem:
    folder = datasets.path(dataset)
    records = [valveid.read_record(folder / f"rec_{s}.csv") for s in SPEEDS]
    return Problem(
        records, valveid.Valvetrain.default(), free=FREE, nuisance=NUISANCE if nuisance else False
    )


def _plain_likelihood_s(problem: Problem, theta: np.ndarray, solver: str) -> float:
    """Wall time of one likelihood evaluation by per-record simulate calls."""
    vt = problem.valvetrain
    values = dict(zip(FREE, theta, strict=True))
    start = time.perf_counter()
    for rec in problem.records:
        vt.simulate(rec.cam_rpm, params=values, solver=solver, angles_deg=rec.cam_angle_deg)
    return time.perf_counter() - start


def _likelihood_s(problem: Problem, batch: np.ndarray, repeats: int) -> float:
    """Median wall time of one batched log-likelihood call (after a warm-up call)."""
    problem.log_likelihood(batch)  # compile / load the cache
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        problem.log_likelihood(batch)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small budgets (smoke test)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/identify.json")
    parser.add_argument(
        "--max-steps",
        type=int,
        default=20000,
        help="MCMC step limit (default 20000; the run stops earlier once converged)",
    )
    parser.add_argument(
        "--walkers",
        type=int,
        default=None,
        help="MCMC walkers of each ensemble (default 2k + 2)",
    )
    parser.add_argument("--ensembles", type=int, default=4, help="MCMC ensembles (default 4)")
    parser.add_argument("--dataset", default="model_synthetic_B", help="bundled dataset")
    parser.add_argument(
        "--nuisance", action="store_true", help="a shared phase and offsets (the demo's problem)"
    )
    parser.add_argument("--moves", default="de", help="MCMC moves: de (default) or stretch")
    args = parser.parse_args()
    problem = _problem(args.dataset, args.nuisance)
    rng = np.random.default_rng(0)
    lo, hi = problem.bounds[:, 0], problem.bounds[:, 1]
    batch = problem.default_theta() + 0.05 * (hi - lo) * rng.uniform(-1, 1, (32, problem.k))
    repeats = 2 if args.quick else 5
    like_s = _likelihood_s(problem, batch, repeats)

    start = time.perf_counter()
    result = minimize(problem, starts=2 if args.quick else 8, rng=1, profile=False)
    fit_s = time.perf_counter() - start
    theta = np.array([result.values[n] for n in problem.names])
    sampling = problem.for_sampling(theta, [result.stderr.get(n, np.nan) for n in problem.names])
    near = np.clip(theta + 0.02 * (hi - lo) * rng.uniform(-1, 1, (32, problem.k)), lo, hi)
    like_sampling_s = _likelihood_s(sampling, near, repeats)
    work = Path(tempfile.mkdtemp(prefix="valveid-bench-"))
    result.to_json(work / "fit.json")
    start = time.perf_counter()
    sampled = sample(
        work / "fit.json",
        work / "post.h5",
        walkers=args.walkers,
        ensembles=args.ensembles,
        max_steps=200 if args.quick else args.max_steps,
        check_every=100 if args.quick else None,
        moves=args.moves,
        rng=1,
    )
    sample_s = time.perf_counter() - start
    n_eval = sampled.n_evaluations

    python_s = _plain_likelihood_s(problem, theta[: len(FREE)], "python")
    reference_s = _plain_likelihood_s(problem, theta[: len(FREE)], "reference")
    compiled_per_set = like_s / 32
    rows = {
        "likelihood_batch32_s": like_s,
        "forward_solves_per_s": 32 * len(problem.records) / like_s,
        "sampling_likelihood_batch32_s": like_sampling_s,
        "sampling_forward_solves_per_s": 32 * len(problem.records) / like_sampling_s,
        "fit_wall_s": fit_s,
        "fit_evaluations": result.n_evaluations,
        "sample_wall_s": sample_s,
        "sample_steps": sampled.steps,
        "sample_converged": sampled.converged,
        "sample_message": sampled.message,
        "sample_evaluations": n_eval,
        "sample_walkers": sampled.walkers,
        "sample_ensembles": sampled.ensembles,
        "sample_moves": sampled.moves,
        "acceptance_fraction": sampled.acceptance_fraction,
        "tau": [float(t) for t in sampled.tau],
        "ess_bulk": [float(v) for v in sampled.ess_bulk],
        "ess_tail": [float(v) for v in sampled.ess_tail],
        "rhat": [float(v) for v in sampled.rhat],
        "sample_evaluations_per_s": n_eval / sample_s,
        "likelihood_per_set_compiled_s": compiled_per_set,
        "likelihood_per_set_python_lsoda_s": python_s,
        "likelihood_per_set_reference_s": reference_s,
        "time_to_posterior_compiled_s": fit_s + sample_s,
        "time_to_posterior_python_lsoda_est_s": (result.n_evaluations + n_eval) * python_s,
        "time_to_posterior_reference_est_s": (result.n_evaluations + n_eval) * reference_s,
    }
    rows["ratio_python_lsoda_vs_compiled"] = (
        rows["time_to_posterior_python_lsoda_est_s"] / rows["time_to_posterior_compiled_s"]
    )
    rows["ratio_reference_vs_compiled"] = (
        rows["time_to_posterior_reference_est_s"] / rows["time_to_posterior_compiled_s"]
    )
    targets = {"fit_wall_s": 60.0, "sample_wall_s": 180.0}  # sample: to convergence
    for key, value in rows.items():
        mark = ""
        if key in targets:
            met = value <= targets[key] and (key != "sample_wall_s" or rows["sample_converged"])
            mark = "PASS" if met else "FAIL (not converged)" if value <= targets[key] else "FAIL"
            mark = f"  (target <= {targets[key]:.0f} s: {mark})"
        if isinstance(value, list):
            text = ", ".join(f"{v:.4g}" for v in value)
        else:
            text = f"{value:.4g}" if isinstance(value, float) else str(value)
        print(f"{key:42s} {text}{mark}")
    write_results(
        args.out,
        {
            "results": rows,
            "targets_s": targets,
            "quick": args.quick,
            "records": [f"src/valveid/datasets/{args.dataset}/rec_{s}.csv" for s in SPEEDS],
            "free": list(problem.names),
        },
    )


if __name__ == "__main__":
    main()
