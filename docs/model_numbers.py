"""Regenerate the numbers quoted in docs/model.md from the code as it stands.

Run from the repository root::

    python docs/model_numbers.py            # rewrite the generated blocks of docs/model.md
    python docs/model_numbers.py --check    # exit 1 if any block is out of date, naming it

Each block sits between ``<!-- numbers:NAME -->`` and ``<!-- /numbers:NAME -->`` in the
document and is produced by the function ``block_NAME`` below from ``Valvetrain.default()``
(the ``hla_*`` blocks from it with the hydraulic lash adjuster, ``hla = "hydraulic"``). The
solver-agreement blocks run scipy's Radau reference and take a minute or two; the rest a few
seconds. Three blocks render the JSON that the studies in ``benchmarks/`` write
(``hla_bridge.py``, ``hla_identifiability.py``, ``forward.py``): rerun those first when the
model changes.

The blocks in :data:`ROUNDING` hold differences between two solvers at the level of their
tolerances, and the compiled solver's fast-math rounds by the CPU's instruction set: on another
machine their last digits move. ``--check`` takes such a block as current when its text is the
same apart from numbers that agree within :data:`ROUNDING_REL` of the larger or
:data:`ROUNDING_UNITS` units of the last digit printed.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

import valveid
from valveid.config import default_config
from valveid.dynamics import model as m
from valveid.dynamics.derive import PAPER_TABLE2
from valveid.dynamics.simulate import SolverSettings
from valveid.dynamics.solvers import compiled
from valveid.parameters import HLA_PARAMETERS, REGISTRY

DOC = Path(__file__).with_name("model.md")
RESULTS = Path(__file__).parents[1] / "benchmarks" / "results"
SPEEDS = (500.0, 1000.0, 2000.0, 3000.0)
AGREEMENT_SPEEDS = (500.0, 1000.0, 2000.0, 3000.0, 4000.0)
HLA_SPEEDS = (800.0, 1600.0, 2400.0, 3000.0)  # the bundled datasets' camshaft speeds
HLA_AGREEMENT_SPEEDS = (800.0, 2000.0, 3000.0)
PUMP_UP_RPM = 3300.0
#: A lash adjuster whose check valve stays shut through most revolutions and whose chamber
#: leaks little (tests/dynamics/test_hla_valvetrain.py), for the settling table.
SLOW_HLA = {"hla_clearance": 4e-6, "hla_air_fraction": 0.05, "hla_check_open_pressure": 1e5}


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


def block_agreement(vt, speeds=AGREEMENT_SPEEDS) -> str:
    """Compiled solver at its defaults against the Radau reference, 0.25 deg output."""
    rows = []
    for speed in speeds:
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


def _number(value: float, unit: str) -> str:
    """A registry value in readable units."""
    scale = {"m": (1e3, "mm"), "m^2": (1e6, "mm^2"), "s": (1e3, "ms"), "Pa s": (1e3, "mPa s")}
    factor, shown = scale.get(unit, (1.0, unit))
    if unit == "m" and value < 1e-4:
        factor, shown = 1e6, "um"
    if unit == "Pa":
        factor, shown = (1e-9, "GPa") if value >= 1e8 else (1e-5, "bar")
    return f"{value * factor:.4g} {'' if shown == '1' else shown}".rstrip()


def block_hla_parameters(vt) -> str:
    """The hydraulic lash adjuster's registry parameters: default, bounds, source."""
    values = vt.parameters
    rows = []
    for name in HLA_PARAMETERS["hydraulic"]:
        spec = REGISTRY[name]
        lo, hi = spec.fit_bounds
        rows.append(
            [
                name,
                _number(values[name], spec.unit),
                spec.unit,
                f"{spec.lower:g} to {spec.upper:g}",
                "" if (lo, hi) == (spec.lower, spec.upper) else f"{lo:g} to {hi:g}",
                spec.source,
            ]
        )
    return _table(["name", "default", "unit", "bounds", "identification box", "source"], rows)


def _revolution_integral(frame, values, cam_rpm: float) -> float:
    t = np.append(frame["time_s"].to_numpy(), 60.0 / cam_rpm)
    return float(np.trapezoid(np.append(values, values[0]), t))


def block_hla_behaviour(vt) -> str:
    """The hydraulic lash adjuster's settled revolution at the bundled speeds."""
    hydraulic = vt.with_hla("hydraulic")
    rows = []
    for speed in (*HLA_SPEEDS, PUMP_UP_RPM):
        settings = SolverSettings(max_revs=64) if speed == PUMP_UP_RPM else None
        res = hydraulic.simulate(speed, step_deg=0.05, settings=settings)
        f = res.frame
        leak = _revolution_integral(f, f["hla_leak_flow_mm3_s"].to_numpy(), speed)
        rows.append(
            [
                f"{speed:.0f}",
                f"{f['tappet_disp_mm'].min() * 1e3:.1f} to {f['tappet_disp_mm'].max() * 1e3:.1f}",
                f"{f['hla_pressure_bar'].min():.2f} to {f['hla_pressure_bar'].max():.1f}",
                f"{leak:.3f}",
                f"{leak * 1e-3 / (math.pi * vt.parameters['hla_plunger_radius'] ** 2):.1f}",
                f"{f['hla_check_opening'].max():.2f}",
                f"{f['valve_lift_mm'].min() * 1e3:.1f}",
                f"{res.revolutions}" + ("" if res.success else ", not settled"),
            ]
        )
    return _table(
        [
            "camshaft rpm",
            "plunger travel (um)",
            "chamber pressure (bar)",
            "leak per revolution (mm^3)",
            "as plunger travel (um)",
            "largest check-valve opening",
            "least valve lift, base circle (um)",
            "revolutions",
        ],
        rows,
    )


NOISE_FLOOR_M = 1e-9  # a plain revolution's change below this is the integrator's noise


def _plain_contraction(fm, params, cam_rpm: float) -> str:
    """The revolution map's contraction per revolution: the median ratio of successive state
    changes over the plain revolutions from the static state after the first, while the
    changes stay above the integrator's noise (``NOISE_FLOOR_M``)."""
    states = fm.plain_revolutions(fm.vector(fm.resolve(params), cam_rpm), cam_rpm, 12)
    c = np.max(np.abs(np.diff(states, axis=0)) * fm.settle_weights(), axis=1)
    above = np.flatnonzero(c > NOISE_FLOOR_M)
    above = above[above == np.arange(above.size)]  # the leading run above the noise
    ratios = c[above[2:]] / c[above[1:-1]] if above.size > 2 else []
    return f"{np.median(ratios):.2f}" if len(ratios) else "-"


def block_hla_settling(vt) -> str:
    """Revolutions to the periodic state with either lash adjuster, and the hydraulic one's
    contraction per plain revolution."""
    hydraulic = vt.with_hla("hydraulic")
    cases = [("paper", vt, {}, s) for s in HLA_SPEEDS]
    cases += [("hydraulic", hydraulic, {}, s) for s in (*HLA_SPEEDS, PUMP_UP_RPM)]
    cases += [("hydraulic, slow (below)", hydraulic, SLOW_HLA, s) for s in (500.0, 800.0)]
    rows = []
    for name, train, params, speed in cases:
        cells = [name, f"{speed:.0f}"]
        for max_revs in (8, 64):
            r = train.simulate(
                speed, params=params, step_deg=1.0, settings=SolverSettings(max_revs=max_revs)
            )
            cells.append(f"{r.revolutions}" + ("" if r.success else ", not settled"))
        fm = train.forward_model
        cells.append(_plain_contraction(fm, params, speed))
        rows.append(cells)
    return _table(
        [
            "lash adjuster",
            "camshaft rpm",
            "revolutions (max_revs 8)",
            "revolutions (max_revs 64)",
            "contraction per plain revolution",
        ],
        rows,
    )


def block_hla_agreement(vt) -> str:
    """The agreement table with the hydraulic lash adjuster."""
    return block_agreement(vt.with_hla("hydraulic"), HLA_AGREEMENT_SPEEDS)


def _results(name: str) -> dict:
    path = RESULTS / name
    if not path.is_file():
        raise SystemExit(f"{path} is missing: run the study in benchmarks/ first")
    return json.loads(path.read_text())


def block_hla_bridge(vt) -> str:
    """alpha and beta of the paper's blend fitted to the hydraulic model's tappet record
    (benchmarks/hla_bridge.py)."""
    data = _results("hla_bridge.json")
    speeds = sorted({r["cam_rpm"] for r in data["rows"]})
    cases = sorted({(r["air_fraction"], r["clearance_m"]) for r in data["rows"]})
    rows = []
    for air, clearance in cases:
        cells = [f"{air * 100:g}", f"{clearance * 1e6:g}"]
        for speed in speeds:
            r = next(
                x
                for x in data["rows"]
                if (x["air_fraction"], x["clearance_m"], x["cam_rpm"]) == (air, clearance, speed)
            )
            cells += [
                f"{r['alpha']:.3f}",
                f"{r['beta']:.4f}",
                f"{r['residual_rms_um']:.2f} / {r['tappet_peak_to_peak_um']:.0f}",
            ]
        rows.append(cells)
    header = ["air (%)", "clearance (um)"]
    for speed in speeds:
        header += [f"alpha, {speed:.0f} rpm", "beta", "tappet rms / p-p (um)"]
    ke = data["rows"][0]["tappet_ke_N_per_m"]
    ct = {r["clearance_m"]: r["tappet_ct_N_s_per_m"] for r in data["rows"]}
    head = (
        f"`{data['command']}` ({data['date'][:10]}, SYNTHETIC records). Ke = {ke:.4g} N/m "
        "(Eq. 4, air-free oil); Ct from Eq. 5 with each clearance: "
        + ", ".join(f"{c * 1e6:g} um {v:.3g} N s/m" for c, v in sorted(ct.items()))
        + ".\n\n"
    )
    return head + _table(header, rows)


def block_hla_identifiability(vt) -> str:
    """Fisher standard errors, local profiles and verdicts (benchmarks/hla_identifiability.py)."""
    data = _results("hla_identifiability.json")
    rows = []
    for study in data["studies"]:
        for name, r in study["rows"].items():
            lo, hi = r["local_profile_95"]
            far = r["box_profile_least_delta_beyond_3_se"]
            rows.append(
                [
                    study["label"],
                    name,
                    f"{r['truth']:.4g}",
                    f"{r['relative_stderr']:.2%}",
                    f"{'-' if lo is None else f'{lo:.4g}'} to {'-' if hi is None else f'{hi:.4g}'}",
                    "-" if far is None else f"{far:.3g}",
                    max(r["correlation"].items(), key=lambda kv: abs(kv[1]))[0]
                    + f" {max(r['correlation'].values(), key=abs):+.2f}",
                    r["verdict"],
                ]
            )
    head = f"`{data['command']}` ({data['date'][:10]}, SYNTHETIC records: {data['records']}).\n\n"
    return head + _table(
        [
            "records",
            "parameter",
            "truth",
            "Fisher standard error",
            "profile 95 % (local)",
            "least delta chi2 over the box beyond 3 se",
            "strongest correlation",
            "verdict",
        ],
        rows,
    )


def block_hla_speed(vt) -> str:
    """ms per revolution with either lash adjuster (benchmarks/forward.py)."""
    data = _results("forward.json")
    rows = [
        [
            f"{r['cam_rpm']:.0f}",
            f"{r['paper']['ms_per_rev']:.3f}",
            f"{r['hydraulic']['ms_per_rev']:.3f}",
            f"{r['ratio_per_rev']['median']:.2f}",
            f"{r['ratio_per_rev']['p10']:.2f} to {r['ratio_per_rev']['p90']:.2f}",
            f"{r['ratio_per_rev_of_minima']:.2f}",
            f"{r['paper']['revolutions']} / {r['hydraulic']['revolutions']}",
            f"{r['paper']['steps_per_rev']:.0f} / {r['hydraulic']['steps_per_rev']:.0f}",
        ]
        for r in data["hydraulic_lash_adjuster"]
    ]
    drift = data["compiled"]["drift"]["max_over_min"]
    head = (
        f"`{data['command']}` ({data['date'][:10]}, {data['machine']['cpu_count']} CPUs; the "
        f"machine's speed drifted {drift:.2f}-fold over the run).\n\n"
    )
    return head + _table(
        [
            "camshaft rpm",
            "paper (ms/rev)",
            "hydraulic (ms/rev)",
            "ratio per revolution (median)",
            "p10 to p90",
            "ratio of the fastest solves",
            "revolutions",
            "steps per revolution",
        ],
        rows,
    )


BLOCKS = {name[len("block_") :]: fn for name, fn in globals().items() if name.startswith("block_")}
#: Blocks whose last digits depend on the CPU (see the module docstring).
ROUNDING = ("agreement", "hla_agreement", "hla_settling")
ROUNDING_REL = 0.25
ROUNDING_UNITS = 2
_NUMBER = re.compile(r"-?\d+(?:\.\d+)?")


def _pattern(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- numbers:{name} -->\n).*?(\n<!-- /numbers:{name} -->)", re.S)


def _close(a: str, b: str) -> bool:
    """Whether two printed numbers agree within the rounding tolerance."""
    unit = 10.0 ** -max(len(x.partition(".")[2]) for x in (a, b))
    x, y = float(a), float(b)
    return abs(x - y) <= max(ROUNDING_REL * max(abs(x), abs(y)), ROUNDING_UNITS * unit)


def same_block(name: str, old: str, new: str) -> bool:
    """Whether a block's text ``old`` is current against ``new`` (equal, or for a block in
    :data:`ROUNDING` equal apart from numbers that agree within its tolerance)."""
    if old == new:
        return True
    if name not in ROUNDING or _NUMBER.split(old) != _NUMBER.split(new):
        return False
    pairs = zip(_NUMBER.findall(old), _NUMBER.findall(new), strict=True)
    return all(_close(a, b) for a, b in pairs)


def stale_blocks(old: str, new: str) -> list[str]:
    """The names of the blocks that differ between two versions of the document."""
    out = []
    for name in BLOCKS:
        a, b = _pattern(name).search(old), _pattern(name).search(new)
        if a is None or b is None or not same_block(name, a.group(0), b.group(0)):
            out.append(name)
    return out


def render(text: str, vt, only: set[str] | None = None) -> str:
    """``text`` with every generated block remade."""
    for name, fn in BLOCKS.items():
        if only and name not in only:
            continue
        pattern = _pattern(name)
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
        stale = stale_blocks(old, new)
        if stale:
            print(
                f"docs/model.md is out of date in {', '.join(stale)}: run python "
                "docs/model_numbers.py",
                file=sys.stderr,
            )
            return 1
        return 0
    tmp = DOC.with_suffix(".md.tmp")
    tmp.write_text(new)
    tmp.replace(DOC)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
