"""The bridge from the hydraulic lash adjuster to the paper's blend: the alpha and beta the
paper's model needs to reproduce the hydraulic model's tappet record.

Run from the repository root::

    python benchmarks/hla_bridge.py [--quick] [--out benchmarks/results/hla_bridge.json]

For each air content and plunger clearance, the hydraulic model (``hla = "hydraulic"``, every
other value the default train's) makes the tappet record of one settled revolution at each
speed (SYNTHETIC, noise-free, every 0.5 cam degrees). The paper's model is then fitted to it by
the identification's least squares (:func:`valveid.identification.least_squares.minimize`: alpha
and beta free, a tappet-probe offset as nuisance, as a rig fit would have, 1 um tappet noise,
3 starts), with the paper's two limits taken from the same oil and clearance: Ke = E Ae / He
of the air-free oil (Eq. 4) and Ct = Ae^2 / G with G the clearance's Poiseuille conductance
(Eq. 5 with its eccentricity factor). So alpha is the part of the air-free chamber's stiffness
that the aerated, leaking chamber shows, and beta the part of the all-leak damper. The RMS of
the remaining tappet residual says how well the blend can mimic the series (Maxwell) element
at all. docs/model.md shows the table (``python docs/model_numbers.py --only hla_bridge``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np
from common import add_out_option
from study_json import write_study

import valveid
from valveid.dynamics import hla
from valveid.identification.least_squares import minimize
from valveid.identification.problem import Problem
from valveid.io.records import make_record

AIR = (0.0, 0.01, 0.02, 0.05)
CLEARANCE_M = (5e-6, 8e-6, 12e-6)
SPEEDS = (800.0, 2400.0)
STEP_DEG = 0.5
TAPPET_NOISE_MM = 0.001


def paper_limits(params: dict[str, float]) -> dict[str, float]:
    """Ke (Eq. 4, air-free oil) and Ct (Eq. 5, Poiseuille with eccentricity) of this oil and
    clearance, as the paper variant's ``tappet_ke`` and ``tappet_ct``."""
    area = hla.plunger_area(params)
    return {
        "tappet_ke": params["hla_oil_bulk_modulus"] * area / params["hla_chamber_length"],
        "tappet_ct": area**2 / hla.leak_conductance(params),
    }


def bridge_row(paper, hydraulic, air: float, clearance: float, rpm: float) -> dict:
    """alpha and beta fitted to the hydraulic model's tappet record for one case."""
    changes = {"hla_air_fraction": air, "hla_clearance": clearance}
    params = {**hydraulic.parameters, **changes}
    angles = np.arange(-180.0, 180.0, STEP_DEG)
    truth = hydraulic.simulate(rpm, params=changes, angles_deg=angles)
    tappet = truth.frame["tappet_disp_mm"].to_numpy()
    record = make_record(
        angles,
        rpm,
        {"tappet_disp_mm": tappet},
        {"source": "SYNTHETIC: valveid hydraulic lash adjuster", **changes},
    )
    limits = paper_limits(params)
    problem = Problem(
        [record],
        paper,
        free=["alpha", "beta"],
        fixed=limits,
        noise={"tappet_disp_mm": TAPPET_NOISE_MM},
        nuisance={"phase": False, "offset": True},
        bounds={"alpha": (0.0, 1.0)},
    )
    result = minimize(problem, starts=3, rng=1)
    offset = next(v for n, v in result.values.items() if n.startswith("offset_"))
    rms_um = result.record_rms[0]["tappet_disp_mm"] * 1e3
    return {
        "air_fraction": air,
        "clearance_m": clearance,
        "cam_rpm": rpm,
        "alpha": result.values["alpha"],
        "beta": result.values["beta"],
        "alpha_stderr": result.stderr["alpha"],
        "beta_stderr": result.stderr["beta"],
        "tappet_offset_um": offset * 1e3,
        "residual_rms_um": rms_um,
        "tappet_peak_to_peak_um": float(np.ptp(tappet) * 1e3),
        "tappet_ke_N_per_m": limits["tappet_ke"],
        "tappet_ct_N_s_per_m": limits["tappet_ct"],
        "settled": bool(truth.success),
        "fit_success": bool(result.success),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two cases only (smoke test)")
    add_out_option(ap, "hla_bridge")
    args = ap.parse_args(argv)
    start = time.perf_counter()
    paper = valveid.Valvetrain.default()
    hydraulic = paper.with_hla("hydraulic")
    cases = [(a, h, s) for a in AIR for h in CLEARANCE_M for s in SPEEDS]
    if args.quick:
        cases = cases[:2]
    rows = []
    print("air %  clearance um  cam rpm   alpha    beta  offset um  rms um  tappet p-p um")
    for air, clearance, rpm in cases:
        row = bridge_row(paper, hydraulic, air, clearance, rpm)
        rows.append(row)
        print(
            f"{air * 100:5.1f}  {clearance * 1e6:12.0f}  {rpm:7.0f}  {row['alpha']:6.3f}  "
            f"{row['beta']:6.4f}  {row['tappet_offset_um']:9.2f}  {row['residual_rms_um']:6.2f}"
            f"  {row['tappet_peak_to_peak_um']:13.1f}"
        )
    write_study(
        args.out,
        "alpha, beta of the paper's blend fitted to the hydraulic model's tappet record",
        {"step_deg": STEP_DEG, "tappet_noise_mm": TAPPET_NOISE_MM, "rows": rows},
        start,
    )
    return 0 if all(math.isfinite(r["alpha"]) for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
