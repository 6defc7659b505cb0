"""The default valve train over camshaft speed: the numbers a designer reads off a sweep.

Run from the repository root::

    python benchmarks/default_sweep.py [--out benchmarks/results/default_sweep.json]

It uses only the public API (``Valvetrain.default()``, ``simulate``, ``sweep``), so the same
script measures an older checkout too (``PYTHONPATH=OLD/src python benchmarks/default_sweep.py
--out ...``), which is how the before/after tables of model changes are made. Printed: the
no-follow (jump) speed, the lowest speed with a valve bounce, and at 1000, 2000 and 3000
camshaft rpm the smallest cam force over the lift event, the smallest tappet-ball and valve
forces, the peak plunger travel and the seating velocity.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import numpy as np

import valveid

SPEEDS = (1000.0, 2000.0, 3000.0)
SWEEP = np.arange(500.0, 4001.0, 125.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/default_sweep.json"))
    args = ap.parse_args()
    vt = valveid.Valvetrain.default()
    sweep = vt.sweep(SWEEP)
    table = sweep.table
    bouncing = table.loc[table["bounce_count"] > 0, "cam_rpm"]
    rows = {}
    for speed in SPEEDS:
        res = vt.simulate(speed, step_deg=0.05)
        f = res.frame
        lift = res.lift_event_mask()
        rows[f"{speed:.0f}"] = {
            "min_force_cam_lift_event_N": float(f["force_cam_N"][lift].min()),
            "min_force_tappet_N": float(f["force_tappet_N"].min()),
            "max_force_tappet_N": float(f["force_tappet_N"].max()),
            "min_force_valve_N": float(f["force_valve_N"].min()),
            "peak_plunger_travel_mm": float(f["tappet_disp_mm"].abs().max()),
            "seating_velocity_m_s": res.events.seating_velocity_m_s,
            "bounce_count": res.events.bounce_count,
        }
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=Path(valveid.__file__).parent,
            capture_output=True,
            text=True,
        ).stdout.strip()
    except OSError:
        commit = ""
    result = {
        "valveid": str(Path(valveid.__file__).parent),
        "commit": commit,
        "no_follow_cam_rpm": sweep.no_follow_cam_rpm,
        "last_follow_cam_rpm": sweep.last_follow_cam_rpm,
        "first_bounce_cam_rpm": float(bouncing.min()) if len(bouncing) else None,
        "sweep_cam_rpm": [float(SWEEP[0]), float(SWEEP[-1]), float(SWEEP[1] - SWEEP[0])],
        "speeds": rows,
        "parameters": {k: v for k, v in vt.parameters.items()},
    }
    print(f"no-follow speed     {sweep.no_follow_cam_rpm} camshaft rpm")
    print(
        f"first bounce        {result['first_bounce_cam_rpm']} camshaft rpm "
        f"(sweep {SWEEP[0]:.0f}:{SWEEP[-1]:.0f}:{SWEEP[1] - SWEEP[0]:.0f})"
    )
    cols = list(next(iter(rows.values())))
    print("camshaft rpm  " + "  ".join(cols))
    for speed, row in rows.items():
        print(
            f"{speed:>12}  "
            + "  ".join(f"{row[c]:.4g}" if row[c] is not None else "-" for c in cols)
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(args.out)


if __name__ == "__main__":
    main()
