"""The hydraulic lash adjuster in the valve train (issue 15): the paper's spring limit, leak-down
growing with event time, pump-up over many revolutions and its averaged flow balance, and the
periodic solve on its slow modes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from energy_tools import mixture_volume

from valveid.dynamics.simulate import SolverSettings
from valveid.dynamics.solvers import compiled


def revolution_integral(frame, column: str, cam_rpm: float, weight=None) -> float:
    """Integral of a column over the (periodic) revolution, trapezoids closed over its end."""
    t = np.append(frame["time_s"].to_numpy(), 60.0 / cam_rpm)
    x = frame[column].to_numpy() * (1.0 if weight is None else weight)
    return float(np.trapezoid(np.append(x, x[0]), t))


def poiseuille(params) -> float:
    h, e = params["hla_clearance"], params["hla_eccentricity"]
    return (
        math.pi
        * 2.0
        * params["hla_plunger_radius"]
        * h**3
        * (1.0 + 1.5 * e**2)
        / (12.0 * params["hla_oil_viscosity"] * params["hla_leak_length"])
    )


def test_sealed_degassed_lash_adjuster_is_the_papers_spring_in_the_valve_train(
    default_vt, hydraulic_vt
):
    """At 800 rpm, without air, with the leak 1e-6 of the default's and the check valve shut by
    its largest opening pressure, the hydraulic lash adjuster's plunger follows the paper's
    with alpha = 1, beta = 0 and Ke = E Ae / He (its Eq. 4) within 0.5 % of its peak travel
    (the chamber's volume changes by the travel over He, 0.2 %), and the valve within 0.05 um;
    the check valve stayed shut."""
    params = hydraulic_vt.parameters
    ke = (
        params["hla_oil_bulk_modulus"]
        * math.pi
        * params["hla_plunger_radius"] ** 2
        / params["hla_chamber_length"]
    )
    sealed = dict(
        hla_air_fraction=0.0, hla_clearance=1e-6, hla_oil_viscosity=1.0, hla_check_open_pressure=2e5
    )
    a = hydraulic_vt.simulate(800.0, params=sealed, step_deg=0.25)
    b = default_vt.simulate(800.0, params=dict(alpha=1.0, beta=0.0, tappet_ke=ke), step_deg=0.25)
    assert a.success and b.success
    assert a.frame["hla_check_opening"].max() == 0.0
    fa, fb = a.frame, b.frame
    peak = fb["tappet_disp_mm"].abs().max()
    assert (fa["tappet_disp_mm"] - fb["tappet_disp_mm"]).abs().max() < 5e-3 * peak
    assert (fa["valve_lift_mm"] - fb["valve_lift_mm"]).abs().max() < 5e-5


def test_leak_down_grows_with_event_time(hydraulic_vt):
    """The volume the chamber leaks each revolution (Poiseuille's flow over the revolution's
    pressure, computed here) doubles from 1000 to 500 rpm within 5 % (the event lasts twice as
    long under nearly the same loads), and the plunger sinks further during the event."""
    params = hydraulic_vt.parameters
    leak, sink = {}, {}
    for rpm in (500.0, 1000.0):
        res = hydraulic_vt.simulate(rpm, step_deg=0.05)
        assert res.success
        pressure = res.frame["hla_pressure_bar"] * 1e5 - params["hla_supply_pressure"]
        frame = res.frame.assign(leak=pressure * poiseuille(params))
        leak[rpm] = revolution_integral(frame, "leak", rpm)
        sink[rpm] = res.frame["tappet_disp_mm"].max()
    assert leak[500.0] / leak[1000.0] == pytest.approx(2.0, rel=0.05)
    assert sink[500.0] > 1.2 * sink[1000.0]


PUMP_UP_RPM = 3300.0


@pytest.fixture(scope="module")
def pump_up(hydraulic_vt):
    """Plain revolutions from the static state at the pump-up speed: the plunger's travel at
    each revolution's end, and the last state."""
    fm = hydraulic_vt.forward_model
    states = fm.plain_revolutions(fm.vector(fm.resolve(None), PUMP_UP_RPM), PUMP_UP_RPM, 150)
    return states[1:, 1], states[-1], fm.settle_weights()


def test_pump_up_drifts_over_many_revolutions_and_the_periodic_solve_settles_on_it(
    hydraulic_vt, pump_up
):
    """At 3300 rpm the follower leaves the tappet ball near the nose, the chamber refills and
    the plunger pumps up revolution after revolution: over the first 15 revolutions it extends
    by more than 0.3 mm, each revolution further than the last, and after 150 it rests near its
    stop (1 mm) holding the valve off its seat. The periodic solve (the extrapolation bounded
    by its trust region; without it the extrapolated drift threw the plunger 13 mm out and the
    solve failed) settles within 40 revolutions on the state the 150 revolutions reached,
    within 1e-6 m (weighted; the pumped-up plain revolutions themselves keep changing the state
    by a few 1e-7 m each, so this is as close as they define it), the plunger's travel within
    0.1 um."""
    travel, y_plain, w = pump_up
    assert travel[15] < -0.3e-3
    assert np.all(np.diff(travel[:15]) < 0.0)
    assert -1.0e-3 < travel[-1] < -0.8e-3
    fm = hydraulic_vt.forward_model
    p = fm.vector(fm.resolve(None), PUMP_UP_RPM)
    _, status, revs, y_end = fm.solve_vectors(
        PUMP_UP_RPM,
        p[None, :],
        angle_rad=np.zeros(1),
        settings=SolverSettings(max_revs=64),
        return_end=True,
    )
    assert status[0] == compiled.OK and revs[0] <= 40
    assert np.max(np.abs(y_end[0] - y_plain) * w) < 1e-6
    assert abs(y_end[0][1] - y_plain[1]) < 1e-7
    res = hydraulic_vt.simulate(PUMP_UP_RPM, settings=SolverSettings(max_revs=64), step_deg=1.0)
    assert res.frame["valve_lift_mm"].min() > 0.1


def test_pumped_up_state_balances_refill_and_leak(hydraulic_vt):
    """In the settled pumped-up state the oil the check valve lets in each revolution leaks
    back out through the clearance: their mass-weighted integrals over the revolution (the
    leak from Poiseuille's law and the chamber pressure, the mixture's density from its volume
    law, both computed here) agree within 2.5e-3: the settled revolution repeats its start
    within the settle tolerance, 1e-8 m of plunger travel, which is 1.2e-3 of the oil leaked
    per revolution. By volume they differ by 1 %: the refill enters at low pressure, where the
    aerated oil is lighter."""
    params = hydraulic_vt.parameters
    res = hydraulic_vt.simulate(PUMP_UP_RPM, settings=SolverSettings(max_revs=64), step_deg=0.02)
    assert res.success
    f = res.frame
    pressure = f["hla_pressure_bar"].to_numpy() * 1e5
    density = 1.0 / mixture_volume(pressure, params, 1.0)
    frame = f.assign(leak=(pressure - params["hla_supply_pressure"]) * poiseuille(params) * 1e9)
    refill = revolution_integral(frame, "hla_check_flow_mm3_s", PUMP_UP_RPM, density)
    leak = revolution_integral(frame, "leak", PUMP_UP_RPM, density)
    assert refill > 0.0
    assert refill == pytest.approx(leak, rel=2.5e-3)
    by_volume = revolution_integral(frame, "hla_check_flow_mm3_s", PUMP_UP_RPM) / (
        revolution_integral(frame, "leak", PUMP_UP_RPM)
    )
    assert by_volume > 1.005


#: A lash adjuster whose check valve stays shut through most revolutions (its opening pressure
#: the identification box's largest) and whose chamber leaks little (the smallest clearance),
#: with much air: its chamber's slow bleed through the clearance is not reset by a refill each
#: revolution.
SLOW = dict(hla_clearance=4e-6, hla_air_fraction=0.05, hla_check_open_pressure=1e5)


def test_slow_mode_settles_to_the_periodic_state(hydraulic_vt):
    """At 500 rpm the SLOW lash adjuster's revolution map contracts by about 0.95 per
    revolution near its periodic state. The periodic solve still ends within twice the settle
    tolerance of the fully converged state (300 plain revolutions), in fewer revolutions than
    plain revolutions take to change the state by less than that tolerance."""
    fm = hydraulic_vt.forward_model
    rpm = 500.0
    p = fm.vector(fm.resolve(SLOW), rpm)
    w = fm.settle_weights()
    states = fm.plain_revolutions(p, rpm, 300)
    changes = np.max(np.abs(np.diff(states, axis=0)) * w, axis=1)
    y = states[-1]
    settings = SolverSettings()
    ratios = changes[2:8] / changes[1:7]
    assert np.all(ratios > 0.9), ratios
    plain = int(np.argmax(changes <= settings.settle_tol_m)) + 1
    _, status, revs, y_end = fm.solve_vectors(
        rpm, p[None, :], angle_rad=np.zeros(1), settings=settings, return_end=True
    )
    assert status[0] == compiled.OK
    assert revs[0] < plain
    assert np.max(np.abs(y_end[0] - y) * w) < 2 * settings.settle_tol_m


def test_the_sweep_stops_following_before_the_pump_up(hydraulic_vt):
    """At 3300 and 3400 camshaft rpm the hydraulic lash adjuster has pumped up and holds the
    valve off its seat: the lift event never ends, so no jump is logged in it, and the
    revolution does not settle. Those speeds do not follow the cam (a sweep that looked at the
    jump alone called the train following up to 3400); the sweep bisects below them to the
    speed where the follower first jumps, and each end of its bracket says so when simulated
    on its own."""
    result = hydraulic_vt.sweep([3000.0, 3300.0, 3400.0])
    rows = result.table.set_index("cam_rpm")
    for speed in (3300.0, 3400.0):
        assert not rows.loc[speed, "follows"], speed
        assert not rows.loc[speed, "success"] or math.isnan(rows.loc[speed, "seating_velocity_m_s"])
    lo, hi = result.last_follow_cam_rpm, result.no_follow_cam_rpm
    assert lo is not None and hi is not None and 3000.0 <= lo < hi < 3300.0 and hi - lo <= 10.0
    following, lost = (hydraulic_vt.simulate(s).events for s in (lo, hi))
    assert not following.jump and following.seating_angle_deg is not None
    assert lost.jump or lost.seating_angle_deg is None
