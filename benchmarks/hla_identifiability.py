"""What valve and tappet records identify of the hydraulic lash adjuster's physical parameters.

Run from the repository root::

    python benchmarks/hla_identifiability.py [--quick] [--out FILE.json]

Records: SYNTHETIC, noise-free valve-lift and tappet records of the hydraulic model
(``hla = "hydraulic"``, its default values the truth) at the sample angles and camshaft speeds
of ``datasets/rig_synthetic_A`` (800, 1600, 2400 and 3000 rpm), weighted with that dataset's
noise (3 um valve, 1 um tappet). Noise-free records at the truth make the least-squares
optimum the truth itself, so the Fisher information there and the profiles are the expected
ones of a rig with that noise (an asymptotic identifiability analysis). For each speed alone
and for all four together the air fraction, the plunger clearance and the check valve's
opening pressure are freed (then also with the three contact dampings, which a rig fit frees
too), and the identification's least squares reports (:func:`valveid.identification.
least_squares.fit` with ``profile=True``): standard errors from the Fisher information,
correlations, and its verdict (:mod:`valveid.identification.identifiability`) with the profile
likelihood over the whole identification box (a second minimum or a flat side would show
there); then the profile again on +-3 standard errors, where its 95 % interval (delta
chi-square 3.84) shows whether the Fisher information's quadratic picture holds. The default
output is ``benchmarks/results/hla_identifiability.json``; docs/model.md shows the table
(``python docs/model_numbers.py --only hla_identifiability``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from study_json import write_study

import valveid
from valveid.identification.identifiability import CHI2_95_1DOF
from valveid.identification.least_squares import fit
from valveid.identification.problem import Problem
from valveid.io.records import make_record, read_record

DATA = Path("datasets/rig_synthetic_A")
NOISE = {"valve_lift_mm": 0.003, "tappet_disp_mm": 0.001}
HYDRAULIC_FREE = ("hla_air_fraction", "hla_clearance", "hla_check_open_pressure")
DAMPINGS = ("c_cam", "c_tappet", "c_valve")
PROFILE_POINTS = 9


def synthetic_records(hydraulic) -> list:
    """The hydraulic model's noise-free records at the dataset's angles and speeds."""
    records = []
    for path in sorted(DATA.glob("rec_*.csv")):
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


def interval(profile: dict, value: float) -> tuple[float | None, float | None]:
    """Where the profile's delta chi-square crosses 3.84 on each side of the estimate
    (linear between grid points); None where it stays below up to the grid's end."""
    grid = np.asarray(profile["grid"])
    delta = np.asarray(profile["delta_chi_square"])
    out: list[float | None] = []
    for outwards in (np.flatnonzero(grid < value)[::-1], np.flatnonzero(grid > value)):
        crossing, inner_g, inner_d = None, value, 0.0
        for i in outwards:
            if delta[i] >= CHI2_95_1DOF:
                frac = (CHI2_95_1DOF - inner_d) / (delta[i] - inner_d)
                crossing = float(inner_g + frac * (grid[i] - inner_g))
                break
            inner_g, inner_d = grid[i], delta[i]
        out.append(crossing)
    return out[0], out[1]


def study(records, hydraulic, free, label: str) -> dict:
    """Fisher information, the box-wide and the local profiles, and verdicts."""
    start = time.perf_counter()
    problem = Problem(records, hydraulic, free=list(free), noise=NOISE)
    result = fit(problem, starts=1, seed=1, profile=True, profile_points=PROFILE_POINTS)
    box = {n: tuple(b) for n, b in result.bounds.items()}
    local_bounds = {
        n: (
            max(box[n][0], result.values[n] - 3.0 * result.stderr[n]),
            min(box[n][1], result.values[n] + 3.0 * result.stderr[n]),
        )
        for n in result.names
    }
    local = fit(
        Problem(records, hydraulic, free=list(free), noise=NOISE, bounds=local_bounds),
        starts=1,
        seed=1,
        profile=True,
        profile_points=7,
    )
    rows = {}
    for j, name in enumerate(result.names):
        info = result.identifiability[name]
        value, se = result.values[name], result.stderr[name]
        profile = info["profile"]
        far = [
            d
            for g, d in zip(profile["grid"], profile["delta_chi_square"], strict=True)
            if abs(g - value) > 3.0 * se
        ]
        local_profile = local.identifiability[name]["profile"]
        rows[name] = {
            "truth": hydraulic.parameters[name],
            "value": value,
            "stderr": se,
            "relative_stderr": se / abs(value) if value else float("inf"),
            "box": list(box[name]),
            "verdict": info["verdict"],
            "reasons": info["reasons"],
            "relative_sensitivity": info["relative_sensitivity"],
            "box_profile": profile,
            "box_profile_least_delta_beyond_3_se": min(far) if far else None,
            "local_profile": local_profile,
            "local_profile_95": list(interval(local_profile, value)),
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
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/hla_identifiability.json"))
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
