"""What valve and tappet records identify of the hydraulic lash adjuster's physical parameters.

Run from the repository root::

    python benchmarks/hla_identifiability.py [--quick] [--out FILE.json]

Records: SYNTHETIC, noise-free valve-lift and tappet records of the hydraulic model
(``hla = "hydraulic"``, its default values the truth) at the sample angles and camshaft speeds
of the bundled ``rig_synthetic_A`` (800, 1600, 2400 and 3000 rpm), weighted with that dataset's
noise (3 um valve, 1 um tappet). Noise-free records at the truth make the least-squares
optimum the truth itself, so the Fisher information there and the profiles are the expected
ones of a rig with that noise (an asymptotic identifiability analysis). For each speed alone
and for all four together the air fraction, the plunger clearance and the check valve's
opening pressure are freed (then also with the three contact dampings, which a rig fit frees
too), and the identification's least squares reports (:func:`valveid.identification.
least_squares.minimize` with ``profile=True``): standard errors from the Fisher information,
correlations, its verdict (:mod:`valveid.identification.identifiability`) and the adaptive
profile likelihood's 95 % interval (:mod:`valveid.identification.profiles`), which shows
whether the Fisher information's quadratic picture holds; then a profile on a grid over the
whole identification box (each point a least-squares re-fit of the others with the parameter
held), where a second minimum or a flat side would show. The default
output is ``benchmarks/results/hla_identifiability.json``; docs/model.md shows the table
(``python docs/model_numbers.py --only hla_identifiability``).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from common import add_out_option
from study_json import write_study

import valveid
from valveid import datasets
from valveid.identification.least_squares import minimize
from valveid.identification.problem import Problem
from valveid.io.records import make_record, read_record

DATA = "rig_synthetic_A"
NOISE = {"valve_lift_mm": 0.003, "tappet_disp_mm": 0.001}
HYDRAULIC_FREE = ("hla_air_fraction", "hla_clearance", "hla_check_open_pressure")
DAMPINGS = ("c_cam", "c_tappet", "c_valve")
PROFILE_POINTS = 9


def synthetic_records(hydraulic) -> list:
    """The hydraulic model's noise-free records at the dataset's angles and speeds."""
    records = []
    for path in datasets.records(DATA):
        rig = read_record(path)
        frame = hydraulic.simulate(rig.cam_rpm, angles_deg=rig.cam_angle_deg).frame
        records.append(
            make_record(
                rig.cam_angle_deg,
                rig.cam_rpm,
                {c: frame[c].to_numpy() for c in NOISE},
                {"source": f"SYNTHETIC: valveid hydraulic model at the angles of {path}"},
            )
        )
    return records


def box_profile(records, hydraulic, free, name: str, result) -> dict:
    """The profile over the whole box on :data:`PROFILE_POINTS` values: delta chi-square of a
    least-squares re-fit of the other parameters with ``name`` held at each."""
    others = [n for n in free if n != name]
    lo, hi = result.bounds[name]
    grid = np.linspace(lo, hi, PROFILE_POINTS)
    delta = []
    for value in grid:
        held = Problem(records, hydraulic, free=others, fixed={name: value}, noise=NOISE)
        refit = minimize(held, starts=1, rng=1, start=[result.values[n] for n in others])
        delta.append(refit.chi_square - result.chi_square)
    return {"grid": grid.tolist(), "delta_chi_square": delta}


def study(records, hydraulic, free, label: str) -> dict:
    """Fisher information, the adaptive and the box-wide profiles, and verdicts."""
    start = time.perf_counter()
    problem = Problem(records, hydraulic, free=list(free), noise=NOISE)
    result = minimize(problem, starts=1, rng=1, profile=True)
    rows = {}
    for j, name in enumerate(result.names):
        info = result.identifiability[name]
        value, se = result.values[name], result.stderr[name]
        profile = info["profile"]
        reaches = profile["reaches"]["95"]
        interval = [
            None if side in reaches else end
            for side, end in zip(("lower", "upper"), profile["interval"]["95"], strict=True)
        ]
        box = box_profile(records, hydraulic, free, name, result)
        far = [
            d
            for g, d in zip(box["grid"], box["delta_chi_square"], strict=True)
            if se is not None and abs(g - value) > 3.0 * se
        ]
        rows[name] = {
            "truth": hydraulic.parameters[name],
            "value": value,
            "stderr": se,
            "relative_stderr": se / abs(value) if se is not None and value else float("inf"),
            "box": list(result.bounds[name]),
            "verdict": info["verdict"],
            "reasons": info["reasons"],
            "relative_sensitivity": info["relative_sensitivity"],
            "box_profile": box,
            "box_profile_least_delta_beyond_3_se": min(far) if far else None,
            "local_profile": profile,
            "local_profile_95": interval,
            "correlation": {
                other: result.correlation[j][k]
                for k, other in enumerate(result.names)
                if other != name
            },
        }
    return {
        "label": label,
        "speeds_cam_rpm": sorted({r.cam_rpm for r in records}),
        "free": list(free),
        "rows": rows,
        "condition_number": result.condition_number,
        "fisher_eigenvalues": result.fisher_eigenvalues,
        "chi_square_at_truth": result.chi_square,
        "wall_s": time.perf_counter() - start,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the joint study only (smoke test)")
    add_out_option(ap, "hla_identifiability")
    args = ap.parse_args(argv)
    start = time.perf_counter()
    hydraulic = valveid.Valvetrain.default().with_hla("hydraulic")
    records = synthetic_records(hydraulic)
    cases = [(records, HYDRAULIC_FREE, "all speeds")]
    if not args.quick:
        cases += [([r], HYDRAULIC_FREE, f"{r.cam_rpm:.0f} rpm") for r in records]
        cases += [(records, HYDRAULIC_FREE + DAMPINGS, "all speeds, dampings free too")]
    studies = []
    for recs, free, label in cases:
        studies.append(study(recs, hydraulic, free, label))
        print(f"\n{label}  (condition number {studies[-1]['condition_number']:.3g})")
        for name, row in studies[-1]["rows"].items():
            span = ", ".join("-" if x is None else f"{x:.4g}" for x in row["local_profile_95"])
            far = row["box_profile_least_delta_beyond_3_se"]
            print(
                f"  {name:26s} truth {row['truth']:10.4g}  se {row['relative_stderr']:8.2%}  "
                f"profile 95 % [{span}]  box: least delta chi2 beyond 3 se "
                f"{'-' if far is None else f'{far:.3g}'}  {row['verdict']}"
            )
    write_study(
        args.out,
        "identifiability of the hydraulic lash adjuster from valve and tappet records",
        {
            "records": f"noise-free hydraulic model at the angles and speeds of {DATA}",
            "noise": NOISE,
            "profile_points": PROFILE_POINTS,
            "studies": studies,
        },
        start,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
