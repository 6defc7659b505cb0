"""Regenerate the numbers quoted in docs/model.md from the code as it stands.

Run from the repository root::

    python docs/model_numbers.py            # rewrite the generated blocks of docs/model.md
    python docs/model_numbers.py --check    # exit 1 if any block is out of date

Each block sits between ``<!-- numbers:NAME -->`` and ``<!-- /numbers:NAME -->`` in the
document and is produced by the function ``block_NAME`` below from ``Valvetrain.default()``.
The solver-agreement block runs scipy's Radau reference at five speeds and takes a minute or
two; the rest a few seconds.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np

import valveid
from valveid.config import default_config
from valveid.dynamics import model as m
from valveid.dynamics.derive import PAPER_TABLE2
from valveid.dynamics.solvers import compiled

DOC = Path(__file__).with_name("model.md")
SPEEDS = (500.0, 1000.0, 2000.0, 3000.0)
AGREEMENT_SPEEDS = (500.0, 1000.0, 2000.0, 3000.0, 4000.0)


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def block_ratios(vt) -> str:
    """Rocker ratios and the transmission ratio at the characteristic angles."""
    kin = vt.kinematics_table(0.5)
    c = kin.contact
    deg = np.degrees(c.cam_angle_rad)
    base = int(
        np.argmin(
            np.abs(np.angle(np.exp(1j * (c.cam_angle_rad - vt.cam.base_circle_middle_rad()))))
        )
    )
    picks = [
        ("base circle", base),
        ("largest geometric ratio", int(np.argmax(kin.rocker_ratio))),
        ("nose", int(np.argmin(np.abs(deg)))),
        ("smallest geometric ratio", int(np.argmin(kin.rocker_ratio))),
        ("largest transmission ratio", int(np.argmax(kin.transmission_ratio))),
        ("smallest transmission ratio", int(np.argmin(kin.transmission_ratio))),
    ]
    pressure = np.degrees(np.arctan2(c.normal_x, c.normal_y))
    rows = [
        [
            name,
            f"{deg[i]:.1f}",
            f"{np.degrees(c.follower_angle_rad[i]):.2f}",
            f"{pressure[i]:.1f}",
            f"{kin.rocker_ratio[i]:.3f}",
            f"{kin.rocker_ratio_paper[i]:.3f}",
            f"{kin.transmission_ratio[i]:.3f}",
        ]
        for name, i in picks
    ]
    lifted = kin.valve_lift_m > 1e-6
    rows.append(
        [
            "range over the lift",
            "",
            "",
            f"{pressure[lifted].min():.1f} to {pressure[lifted].max():.1f}",
            f"{kin.rocker_ratio.min():.3f} to {kin.rocker_ratio.max():.3f}",
            f"{kin.rocker_ratio_paper.min():.3f} to {kin.rocker_ratio_paper.max():.3f}",
            f"{kin.transmission_ratio.min():.3f} to {kin.transmission_ratio.max():.3f}",
        ]
    )
    return _table(
        [
            "where",
            "cam angle (deg)",
            "phi (deg)",
            "pressure angle (deg)",
            "rocker_ratio",
            "rocker_ratio_paper",
            "transmission_ratio",
        ],
        rows,
    )


def block_preloads(vt) -> str:
    """Static preloads of the default train, and those of the paper's lumped form."""
    fm = vt.forward_model
    pose = fm.pose
    pre = m.static_preloads(vt.parameters, pose)
    g = vt.geometry
    kin = fm.kinematics
    i = int(np.argmin(np.abs(np.angle(np.exp(1j * (kin.cam_angle_rad - fm.theta_start))))))
    at = g.pivot_x_m - g.mass_center_x_m
    ac = kin.contact.contact_x_m[i] - g.mass_center_x_m
    av = g.valve_end_x_m - g.mass_center_x_m
    ft = vt.parameters["tappet_preload"]
    fv_lumped = ft * (ac - at) / (av - ac)
    lumped = {
        "tappet": ft,
        "valve": fv_lumped,
        "cam": ft + fv_lumped,
        "seat": vt.parameters["spring_preload"] - fv_lumped,
        "ball_x": 0.0,
    }
    rows = [
        [name, f"{pre[key]:.2f}", f"{lumped[key]:.2f}"]
        for name, key in (
            ("tappet ball, F_t0", "tappet"),
            ("cam (normal), F_c0", "cam"),
            ("valve tip, F_v0", "valve"),
            ("seat, F_seat0", "seat"),
            ("ball, horizontal", "ball_x"),
        )
    ]
    head = (
        f"Base pose: normal arm d_c = {pose.normal_arm_m * 1e3:.3f} mm, valve arm "
        f"l_v = {pose.valve_arm_m * 1e3:.3f} mm, normal (n_x, n_y) = ({pose.normal_x:.4f}, "
        f"{pose.normal_y:.4f}), transmission ratio l_v / d_c = "
        f"{pose.valve_arm_m / pose.normal_arm_m:.4f}.\n\n"
    )
    return head + _table(["force (N)", "valveid", "paper's lumped form"], rows)


def block_behaviour(vt) -> str:
    """The default train's settled revolution at a few speeds."""
    rows = []
    for speed in SPEEDS:
        res = vt.simulate(speed, step_deg=0.05)
        f, e = res.frame, res.events
        lift = res.lift_event_mask()
        rows.append(
            [
                f"{speed:.0f}",
                f"{e.valve_open.start_deg:.1f}",
                f"{e.seating_angle_deg:.2f}",
                f"{e.seating_velocity_m_s:.4f}",
                f"{f['valve_lift_mm'].max():.3f}",
                f"{f['tappet_disp_mm'].abs().max() * 1e3:.1f}",
                f"{f['force_cam_N'].max():.0f}",
                f"{f['force_tappet_N'].max():.0f}",
                f"{f['force_valve_N'].max():.0f}",
                f"{f['force_cam_N'][lift].min():.0f}",
                f"{res.revolutions}",
            ]
        )
    return _table(
        [
            "camshaft rpm",
            "lift-off (deg)",
            "seating (deg)",
            "seating velocity (m/s)",
            "peak valve lift (mm)",
            "peak plunger travel (um)",
            "peak cam force (N)",
            "peak tappet force (N)",
            "peak valve force (N)",
            "least cam force, lift event (N)",
            "revolutions to settle",
        ],
        rows,
    )


def block_sweep(vt) -> str:
    """No-follow speed and the margin towards it."""
    speeds = np.arange(2500.0, 4001.0, 250.0)
    sweep = vt.sweep(speeds)
    t = sweep.table
    rows = [
        [
            f"{r.cam_rpm:g}",
            f"{r.min_force_cam_lift_N:.1f}",
            f"{r.cam_gap_lift_um:.2f}",
            "yes" if r.jump else "no",
            f"{r.jump_deg:.1f}",
            f"{int(r.bounce_count)}",
            f"{r.max_bounce_lift_um:.1f}",
            f"{r.separation_tappet_deg:.1f}",
            f"{r.revolutions}",
        ]
        for r in t.itertuples()
    ]
    head = (
        f"`Valvetrain.default().sweep(numpy.arange(2500, 4001, 250))`: no_follow_cam_rpm = "
        f"{sweep.no_follow_cam_rpm:.1f} (engine {2 * sweep.no_follow_cam_rpm:.0f} rpm), last "
        f"following speed {sweep.last_follow_cam_rpm:.1f}, bisection to "
        f"{sweep.resolution_rpm:g} rpm.\n\n"
    )
    return head + _table(
        [
            "camshaft rpm",
            "least cam force, lift event (N)",
            "largest cam gap, lift event (um)",
            "jump",
            "jump (deg)",
            "bounces",
            "highest bounce (um)",
            "tappet-ball separation (deg)",
            "revolutions",
        ],
        rows,
    )


def block_contacts(vt) -> str:
    """Table 2's stated contact values against those derived from the default dimensions."""
    config = default_config()
    config.sections["contacts"]["values"] = "derived"
    derived = valveid.Valvetrain(config).parameters
    rows = [
        [name, f"{value:.5g}", f"{derived[name]:.5g}", f"{derived[name] / value - 1:+.2%}"]
        for name, value in PAPER_TABLE2.items()
    ]
    return _table(["parameter", "Table 2 (default)", '"derived"', "difference"], rows)


def block_agreement(vt) -> str:
    """Compiled solver at its defaults against the Radau reference, 0.25 deg output."""
    rows = []
    for speed in AGREEMENT_SPEEDS:
        a = vt.simulate(speed, step_deg=0.25)
        b = vt.simulate(speed, step_deg=0.25, solver="reference")
        fa, fb = a.frame, b.frame
        lift = (fa["valve_lift_mm"] - fb["valve_lift_mm"]).abs().max() * 1e3
        plunger = (fa["tappet_disp_mm"] - fb["tappet_disp_mm"]).abs().max() * 1e3
        forces = {
            k: (fa[c] - fb[c]).abs().max() / fb[c].abs().max()
            for k, c in (
                ("cam", "force_cam_N"),
                ("tappet", "force_tappet_N"),
                ("valve", "force_valve_N"),
                ("seat", "force_seat_N"),
            )
        }
        worst = max(forces, key=forces.get)
        ends = []
        for name in ("cam", "tappet", "valve"):
            for x, y in zip(a.events.separation[name], b.events.separation[name], strict=False):
                ends += [abs(x.start_deg - y.start_deg), abs(x.end_deg - y.end_deg)]
        n_events = sum(len(v) for v in a.events.separation.values()) + a.events.bounce_count
        same = n_events == sum(len(v) for v in b.events.separation.values()) + b.events.bounce_count
        rows.append(
            [
                f"{speed:.0f}",
                f"{lift:.4f}",
                f"{plunger:.4f}",
                f"{forces[worst]:.3%} ({worst})",
                f"{abs(a.events.seating_angle_deg - b.events.seating_angle_deg):.4f}",
                f"{n_events}{'' if same else ' (differ)'}",
                f"{max(ends):.4f}" if ends else "-",
            ]
        )
    return _table(
        [
            "camshaft rpm",
            "valve lift (um)",
            "plunger (um)",
            "largest force difference",
            "seating angle (deg)",
            "separations and bounces",
            "their ends (deg)",
        ],
        rows,
    )


def block_settling(vt) -> str:
    """Revolutions to the periodic state from the static equilibrium."""
    speeds = (500.0, 1000.0, 2000.0, 2500.0, 3000.0, 3500.0, 4000.0, 4500.0)
    cells = []
    for s in speeds:
        r = vt.simulate(s, step_deg=1.0)
        cells.append(f"{r.revolutions}" + ("" if r.status == compiled.OK else ", not settled"))
    return _table(["camshaft rpm", *[f"{s:.0f}" for s in speeds]], [["revolutions", *cells]])


BLOCKS = {name[len("block_") :]: fn for name, fn in globals().items() if name.startswith("block_")}


def render(text: str, vt, only: set[str] | None = None) -> str:
    """``text`` with every generated block remade."""
    for name, fn in BLOCKS.items():
        if only and name not in only:
            continue
        pattern = re.compile(rf"(<!-- numbers:{name} -->\n).*?(\n<!-- /numbers:{name} -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"docs/model.md has no block '{name}'")
        body = fn(vt)
        text = pattern.sub(lambda mt, body=body: mt.group(1) + body + mt.group(2), text)
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if a block is out of date")
    ap.add_argument("--only", nargs="*", choices=sorted(BLOCKS), help="blocks to remake")
    args = ap.parse_args()
    vt = valveid.Valvetrain.default()
    old = DOC.read_text()
    new = render(old, vt, set(args.only) if args.only else None)
    if args.check:
        if new != old:
            print("docs/model.md is out of date: run python docs/model_numbers.py", file=sys.stderr)
            return 1
        return 0
    tmp = DOC.with_suffix(".md.tmp")
    tmp.write_text(new)
    tmp.replace(DOC)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
