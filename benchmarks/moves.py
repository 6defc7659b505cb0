"""MCMC moves compared on a stand-in for valveid's posterior: steps and solves to convergence.

Run from the repository root::

    python benchmarks/moves.py [--quick] [--out benchmarks/results/moves.json]

The stand-in is the Gaussian of the least-squares fit of the bundled ``model_synthetic_B`` (the
records and 5 free parameters of ``identify.py``), its covariance from the standard errors and
correlations, truncated to the fit's box. It has the shape that makes the real posterior slow
to sample (alpha and beta tight and correlated, the dampings spread across the box and cut by
its bounds) at a microsecond per evaluation, so each kind of moves can be run to convergence
with several seeds and walker counts, through valveid's own sampler and convergence rule.
Walker-evaluations to convergence times the forward solves per evaluation is the cost on the
real problem. Prints a table and writes JSON atomically. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

import valveid
from valveid import datasets
from valveid.identification.least_squares import minimize
from valveid.identification.mcmc import run_mcmc
from valveid.identification.moves import MOVES
from valveid.identification.problem import Problem
from valveid.io.atomic import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
SPEEDS = ("1600", "2400", "3000")
FREE = ["alpha", "beta", "c_cam", "c_tappet", "c_valve"]


class TruncatedGaussian:
    """The least-squares Gaussian in the fit's box, batched like a Problem."""

    def __init__(
        self, names: list[str], mean: np.ndarray, cov: np.ndarray, bounds: np.ndarray
    ) -> None:
        self.names = names
        self.mean = mean
        self.precision = np.linalg.inv(cov)
        self.bounds = bounds

    def log_posterior(self, theta: np.ndarray) -> np.ndarray:
        d = theta - self.mean
        lp = -0.5 * np.einsum("ni,ij,nj->n", d, self.precision, d)
        inside = np.all((theta >= self.bounds[:, 0]) & (theta <= self.bounds[:, 1]), axis=1)
        return np.where(inside, lp, -np.inf)


def _stand_in() -> tuple[TruncatedGaussian, np.ndarray]:
    folder = datasets.path("model_synthetic_B")
    records = [valveid.read_record(folder / f"rec_{s}.csv") for s in SPEEDS]
    problem = Problem(records, valveid.Valvetrain.default(), free=FREE)
    result = minimize(problem, starts=8, rng=1, profile=False)
    mean = np.array([result.values[n] for n in FREE])
    se = np.array([result.stderr[n] for n in FREE])
    known = np.isfinite(se)  # none at a bound of the box: spread over the box there
    se = np.where(known, se, problem.width)
    corr = np.asarray(result.correlation, dtype=float)
    corr = np.where(np.outer(known, known) & np.isfinite(corr), corr, np.eye(len(FREE)))
    cov = corr * np.outer(se, se)
    return TruncatedGaussian(FREE, mean, cov, problem.bounds), se


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one seed, one walker count")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/moves.json")
    args = parser.parse_args()
    target, se = _stand_in()
    walker_counts = (12,) if args.quick else (12, 32)  # of each of 4 ensembles
    seeds = range(1) if args.quick else range(4)
    work = Path(tempfile.mkdtemp(prefix="valveid-moves-"))
    runs = []
    for walkers in walker_counts:
        for moves in MOVES:
            for seed in seeds:
                start = time.perf_counter()
                res = run_mcmc(
                    target,
                    target.mean,
                    3.0 * se,
                    path=work / f"{moves}{seed}.h5",
                    walkers=walkers,
                    max_steps=30000,
                    check_every=50,
                    moves=moves,
                    rng=seed,
                    overwrite=True,
                )
                runs.append(
                    {
                        "walkers": walkers,
                        "moves": moves,
                        "seed": seed,
                        "converged": res.converged,
                        "steps": res.steps,
                        "walker_evaluations": res.steps * walkers * res.ensembles,
                        "max_tau": float(np.max(res.tau)),
                        "acceptance": res.acceptance_fraction,
                        "wall_s": time.perf_counter() - start,
                    }
                )
    rows = []
    print(
        f"{'walkers':>7} {'moves':>8} {'converged':>9} {'median steps':>12} "
        f"{'median walker-evals':>19} {'median max tau':>14} {'acceptance':>10}"
    )
    for walkers in walker_counts:
        for moves in MOVES:
            sel = [r for r in runs if r["walkers"] == walkers and r["moves"] == moves]
            row = {
                "walkers": walkers,
                "moves": moves,
                "converged": f"{sum(r['converged'] for r in sel)}/{len(sel)}",
                "median_steps": float(np.median([r["steps"] for r in sel])),
                "median_walker_evaluations": float(
                    np.median([r["walker_evaluations"] for r in sel])
                ),
                "median_max_tau": float(np.median([r["max_tau"] for r in sel])),
                "mean_acceptance": float(np.mean([r["acceptance"] for r in sel])),
            }
            rows.append(row)
            print(
                f"{walkers:7d} {moves:>8} {row['converged']:>9} {row['median_steps']:12.0f} "
                f"{row['median_walker_evaluations']:19.0f} {row['median_max_tau']:14.1f} "
                f"{row['mean_acceptance']:10.2f}"
            )
    out = {
        "benchmark": "MCMC moves on the least-squares Gaussian of model_synthetic_B",
        "command": "python benchmarks/moves.py" + (" --quick" if args.quick else ""),
        "free": FREE,
        "summary": rows,
        "runs": runs,
        "valveid": valveid.__version__,
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
