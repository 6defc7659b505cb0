"""The compiled Dormand-Prince solver against the Radau reference (issue 4).

Both integrate the same right-hand side (:mod:`valveid.dynamics.model`) revolution by revolution
to the periodic state; the reference is scipy's implicit Radau at rtol 1e-10, atol 1e-12 m and
0.1 deg steps, the yardstick. The compiled solver runs at its default settings, the ones every
user and the estimator get. Acceptance (issue 4), on the same output angles (0.25 deg):

* valve lift: max abs difference < 0.1 um;
* each contact force (cam, valve, tappet, seat): max abs difference < 0.5 % of its peak;
* seating angle within 0.1 deg; jump, bounce and separation intervals: the same number, and
  their start and end angles within 0.1 deg.

At 4000 rpm the train jumps and the valve bounces, so that speed is where the comparison really
covers separation (checked). The compiled solver locates every contact closing and opening
within a step (:mod:`valveid.dynamics.solvers.compiled`); before it did, the seat force after an
impact was 0.1 to 0.2 % of its peak off at 3000 rpm and 4 to 13 % at 4000 rpm (depending on
rounding alone), and at 4000 rpm the solver never settled.
:func:`test_switch_location_keeps_impacts_accurate` holds the impact accuracy to a bound that
only the switch location meets. The tight-tolerance control shows that the integrator and its
dense output converge to the reference.
"""

from __future__ import annotations

import numpy as np
import pytest

from valveid.dynamics.simulate import SolverSettings

STEP_DEG = 0.25
LIFT_TOL_MM = 1e-4  # 0.1 um
FORCE_TOL = 5e-3  # of the force's peak
ANGLE_TOL_DEG = 0.1
FORCES = {
    "cam": "force_cam_N",
    "valve": "force_valve_N",
    "tappet": "force_tappet_N",
    "seat": "force_seat_N",
}
TIGHT = SolverSettings(rtol=1e-10, atol_m=1e-13, max_step_deg=0.1)


def _case(speed: float, what: str):
    return pytest.param(speed, what, id=f"{speed:.0f}rpm-{what}")


@pytest.fixture(scope="module")
def run(default_vt, hydraulic_vt):
    """``run(speed, solver, tight=False, hla="paper")``: one simulation per case, shared by the
    tests."""
    memo = {}
    trains = {"paper": default_vt, "hydraulic": hydraulic_vt}

    def get(speed: float, solver: str, tight: bool = False, hla: str = "paper"):
        key = (speed, solver, tight, hla)
        if key not in memo:
            memo[key] = trains[hla].simulate(
                speed, step_deg=STEP_DEG, solver=solver, settings=TIGHT if tight else None
            )
        return memo[key]

    return get


def assert_events_agree(a, b) -> None:
    """Seating angle within 0.1 deg; every interval list of the same length, ends within 0.1 deg."""
    ea, eb = a.events, b.events
    assert (ea.seating_angle_deg is None) == (eb.seating_angle_deg is None)
    if ea.seating_angle_deg is not None:
        assert ea.seating_angle_deg == pytest.approx(eb.seating_angle_deg, abs=ANGLE_TOL_DEG)
    lists = {"jump": (ea.jump, eb.jump), "bounces": (ea.bounces, eb.bounces)}
    lists.update({f"separation {k}": (ea.separation[k], eb.separation[k]) for k in ea.separation})
    for name, (ia, ib) in lists.items():
        assert len(ia) == len(ib), f"{name}: {len(ia)} vs {len(ib)} intervals"
        for x, y in zip(ia, ib, strict=True):
            assert x.start_deg == pytest.approx(y.start_deg, abs=ANGLE_TOL_DEG), name
            assert x.end_deg == pytest.approx(y.end_deg, abs=ANGLE_TOL_DEG), name


def assert_agree(a, b, what: str) -> None:
    fa, fb = a.frame, b.frame
    np.testing.assert_array_equal(fa["cam_angle_deg"], fb["cam_angle_deg"])
    if what == "lift":
        diff = (fa["valve_lift_mm"] - fb["valve_lift_mm"]).abs().max()
        assert diff < LIFT_TOL_MM, f"valve lift differs by {diff * 1e3:.4f} um"
    elif what == "events":
        assert_events_agree(a, b)
    elif what == "plunger":
        diff = (fa["tappet_disp_mm"] - fb["tappet_disp_mm"]).abs().max()
        assert diff < LIFT_TOL_MM, f"plunger travel differs by {diff * 1e3:.4f} um"
    else:
        col = {**FORCES, "chamber pressure": "hla_pressure_bar"}[what]
        diff = (fa[col] - fb[col]).abs().max()
        peak = fb[col].abs().max()
        assert diff < FORCE_TOL * peak, f"{what} force differs by {diff / peak:.3%} of its peak"


SPEEDS = (500.0, 2000.0, 3000.0, 4000.0)
CASES = [_case(s, w) for s in SPEEDS for w in ("lift", *FORCES, "events")]


@pytest.mark.parametrize(("speed", "what"), CASES)
def test_compiled_matches_reference(run, speed, what):
    assert_agree(run(speed, "compiled"), run(speed, "reference"), what)


HYDRAULIC_SPEEDS = (800.0, 2000.0, 3000.0)
HYDRAULIC_CASES = [
    _case(s, w)
    for s in HYDRAULIC_SPEEDS
    for w in ("lift", "plunger", *FORCES, "chamber pressure", "events")
]


@pytest.mark.parametrize(("speed", "what"), HYDRAULIC_CASES)
def test_compiled_matches_reference_with_the_hydraulic_lash_adjuster(run, speed, what):
    """The same criteria with ``hla = "hydraulic"`` (issue 15), plus the plunger's travel within
    the valve lift's 0.1 um and the chamber pressure within 0.5 % of its peak, at speeds where
    its check valve refills every revolution (at 3000 rpm around the seat impact too)."""
    a, b = run(speed, "compiled", hla="hydraulic"), run(speed, "reference", hla="hydraulic")
    assert a.success and b.success
    assert b.frame["hla_check_flow_mm3_s"].max() > 0.0
    assert_agree(a, b, what)


def test_both_settle_and_4000_rpm_covers_separation(run):
    """Both solvers settle at every speed; at 4000 rpm the follower jumps and the valve
    bounces, so the comparison there really covers separation."""
    for speed in SPEEDS:
        assert run(speed, "reference").success, speed
        assert run(speed, "compiled").success, (speed, run(speed, "compiled").message)
    for res in (run(4000.0, "reference"), run(4000.0, "compiled")):
        assert res.events.jump, res.solver
        assert res.events.bounces, res.solver


@pytest.mark.parametrize("speed", [2000.0, 3000.0])
def test_switch_location_keeps_impacts_accurate(run, speed):
    """At the seat impact and its bounces the seat force stays within 0.05 % of its peak
    (measured 0.004 % and 0.006 %); stepping over the damper's jump instead, as the solver did
    before it located contact switches, gave 0.17 % and 0.13 to 0.21 %."""
    a, b = run(speed, "compiled"), run(speed, "reference")
    diff = (a.frame["force_seat_N"] - b.frame["force_seat_N"]).abs().max()
    assert diff < 5e-4 * b.frame["force_seat_N"].abs().max()


def test_tight_compiled_converges_to_reference(run):
    """Control: at rtol 1e-10, atol 1e-13 m, 0.1 deg the compiled solver is at least 3 times
    closer to the reference than at its defaults at 4000 rpm, where the impacts amplify every
    difference, and meets every criterion there."""
    tight, default, ref = (
        run(4000.0, "compiled", tight=True),
        run(4000.0, "compiled"),
        run(4000.0, "reference"),
    )
    assert tight.success, tight.message

    def lift_error(res):
        return (res.frame["valve_lift_mm"] - ref.frame["valve_lift_mm"]).abs().max()

    assert lift_error(tight) < lift_error(default) / 3
    for what in ("lift", *FORCES, "events"):
        assert_agree(tight, ref, what)
