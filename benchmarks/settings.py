"""Solver settings of identification: how smooth the objective is, and what it costs.

Run from the repository root::

    python benchmarks/settings.py [--quick] [--out benchmarks/results/settings.json]

On the bundled ``model_synthetic_B`` (1600, 2400 and 3000 camshaft rpm; free alpha, beta,
c_cam, c_tappet, c_valve, at the records' truth), for the tolerances of
:data:`valveid.identification.problem.FIT_SETTINGS` (least squares),
:data:`~valveid.identification.problem.SAMPLE_SETTINGS` (MCMC, the simulator's tolerances)
and a looser rtol of 1e-7:

* *roughness*: chi-square at 41 values of c_cam spread over 2 % of its box around the truth,
  the RMS deviation from a quadratic fitted through them. An adaptive step sequence makes
  the objective jump by this much between nearby parameter sets; an optimiser's finite
  differences see it, a posterior (one standard deviation is 1 in chi-square) hardly does;
* *cost*: wall time of the batched chi-square of those 41 sets, per set, and the ratio to
  the MCMC settings measured in the same run;
* *steps per revolution*: accepted steps of one settled solve at 3000 camshaft rpm divided by
  its revolutions.

What the sampler's start states save is measured by ``benchmarks/warm_start.py``.

Prints a table and writes JSON atomically. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from common import add_out_option, write_results

import valveid
from valveid import datasets
from valveid.dynamics.simulate import SolverSettings
from valveid.identification.problem import FIT_SETTINGS, SAMPLE_SETTINGS, Problem

SPEEDS = ("1600", "2400", "3000")
FREE = ["alpha", "beta", "c_cam", "c_tappet", "c_valve"]
SETTINGS = {
    "fit (rtol 1e-9)": FIT_SETTINGS,
    "sample (rtol 1e-8)": SAMPLE_SETTINGS,
    "rtol 1e-7": SolverSettings(rtol=1e-7, max_steps=SAMPLE_SETTINGS.max_steps),
}


def _problem(settings: SolverSettings) -> tuple[Problem, np.ndarray]:
    folder = datasets.path("model_synthetic_B")
    records = [valveid.read_record(folder / f"rec_{s}.csv") for s in SPEEDS]
    truth = np.array([float(records[0].metadata[f"truth_{n}"]) for n in FREE])
    noise = {c: float(records[0].metadata["noise_mm"]) for c in records[0].channels}
    problem = Problem(
        records, valveid.Valvetrain.default(), free=FREE, noise=noise, settings=settings
    )
    return problem, truth


def _line(problem: Problem, truth: np.ndarray, n: int) -> np.ndarray:
    j = FREE.index("c_cam")
    thetas = np.tile(truth, (n, 1))
    thetas[:, j] += 0.01 * problem.width[j] * np.linspace(-1.0, 1.0, n)
    return thetas


def _measure(name: str, settings: SolverSettings, repeats: int) -> dict:
    problem, truth = _problem(settings)
    thetas = _line(problem, truth, 41)
    problem.chi_square(thetas[:2])  # compile / load the cache
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        chi2 = problem.chi_square(thetas)
        times.append(time.perf_counter() - start)
    x = np.linspace(-1.0, 1.0, len(chi2))
    roughness = float(np.sqrt(np.mean((chi2 - np.polyval(np.polyfit(x, chi2, 2), x)) ** 2)))
    vt = problem.valvetrain
    values = dict(zip(FREE, truth.tolist(), strict=True))
    res = vt.simulate(3000.0, params=values, settings=settings)
    return {
        "settings": name,
        "rtol": settings.rtol,
        "atol_m": settings.atol_m,
        "roughness_chi2": roughness,
        "ms_per_set": 1e3 * float(np.median(times)) / len(thetas),
        "steps_per_revolution_3000": res.nsteps / res.revolutions,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one timing each (smoke test)")
    add_out_option(parser, "settings")
    args = parser.parse_args(argv)
    rows = [_measure(name, s, 1 if args.quick else 5) for name, s in SETTINGS.items()]
    base = next(r for r in rows if r["settings"].startswith("sample"))
    for row in rows:
        row["cost_vs_sample"] = row["ms_per_set"] / base["ms_per_set"]
        row["steps_vs_sample"] = (
            row["steps_per_revolution_3000"] / base["steps_per_revolution_3000"]
        )

    print(f"{'settings':20s} {'roughness':>10s} {'ms/set':>8s} {'cost':>6s} {'steps/rev':>10s}")
    for r in rows:
        print(
            f"{r['settings']:20s} {r['roughness_chi2']:10.3g} {r['ms_per_set']:8.2f} "
            f"{r['cost_vs_sample']:6.2f} {r['steps_per_revolution_3000']:10.0f}"
        )
    write_results(
        args.out,
        {
            "results": rows,
            "quick": args.quick,
            "records": [f"src/valveid/datasets/model_synthetic_B/rec_{s}.csv" for s in SPEEDS],
            "free": FREE,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
