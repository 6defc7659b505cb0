"""The hydraulic lash adjuster on a rig (issue 15): known answers from closed forms.

The chamber is the model's (``hla_rig`` drives it with scipy's Radau); every expected value is
computed here from the dimensions: Poiseuille's annular leak with its eccentricity factor, the
paper's Ke = E Ae / He (Eq. 4) and Ct = 6 pi mu L Rp^3 / h^3 (Eq. 5), the oil-and-air mixture's
volume law, the check valve's characteristic, and the averaged flow balance of a periodic load.
"""

from __future__ import annotations

import math

import hla_rig as rig
import numpy as np
import pytest
from energy_tools import chamber_work
from scipy.optimize import brentq

from valveid.dynamics import hla

LOAD_N = 200.0  # the leak-down rig's load
TRAVEL_M = (0.1e-3, 0.6e-3)  # timed between these plunger travels (past the initial squeeze)
DASHPOT = 200.0  # the rig's damper, N s/m: a load step does not ring the plunger for the run


def leak_down_time(params) -> float:
    """Seconds between the two travels under the constant load (rig: no supply pressure)."""

    def at(s):
        def event(t, y):
            return y[0] - s

        event.terminal = s == TRAVEL_M[1]
        event.direction = 1
        return event

    sol = rig.run(
        params, lambda t, y, v: LOAD_N, 100.0, dashpot=DASHPOT, events=[at(s) for s in TRAVEL_M]
    )
    assert sol.status == 1, sol.message
    return float(sol.t_events[1][0] - sol.t_events[0][0])


def leak_down_closed_form(params) -> float:
    """Quasi-static leak-down with the plunger spring: the load less the spring is the chamber's
    force, the chamber loses Poiseuille's flow and the oil's compression, so the travel relaxes
    exponentially towards ``(F - F_sp) / Ks`` with ``tau = (Ae^2 + G c + V Ks / E) / (G Ks)``."""
    ae, g = rig.area(params), rig.poiseuille_conductance(params)
    ks, f_sp = params["tappet_spring_rate"], params["tappet_spring_preload"]
    s1, s2 = TRAVEL_M
    volume = ae * (params["hla_chamber_length"] - 0.5 * (s1 + s2))
    tau = (ae**2 + g * DASHPOT + volume * ks / params["hla_oil_bulk_modulus"]) / (g * ks)
    y_inf = (LOAD_N - f_sp) / ks
    return tau * math.log((y_inf - s1) / (y_inf - s2))


RIG = dict(hla_supply_pressure=0.0, hla_air_fraction=0.0)  # submerged in test oil, degassed


def test_leak_down_time_is_poiseuille():
    """The rig's leak-down test: 200 N on the plunger, the time from 0.1 to 0.6 mm of travel is
    the closed form's within 1e-5 (the plunger's inertia and the chamber's changing volume are
    far below; the leak law is the only thing that sets it)."""
    params = rig.hla_params(**RIG)
    assert leak_down_time(params) == pytest.approx(leak_down_closed_form(params), rel=1e-5)
    assert leak_down_time(params) > 0.1  # a real leak-down, not the initial squeeze


@pytest.mark.parametrize(
    ("change", "factor"),
    [
        ({"hla_oil_viscosity": 2.0}, 2.0),
        ({"hla_clearance": 1.5}, 1.5**-3),
        ({"hla_eccentricity": None}, (1.0 + 1.5 * 0.5**2) / 2.5),
    ],
    ids=["viscosity x2", "clearance x1.5", "eccentricity 0.5 -> 1"],
)
def test_leak_down_time_scales_as_viscosity_over_clearance_cubed(change, factor):
    """Leak-down time ~ mu / (h^3 (1 + 1.5 e^2)): doubling the viscosity doubles it, 1.5 times
    the clearance divides it by 3.375, a fully eccentric plunger (e = 1) leaks 2.5 / 1.375
    times faster than a half eccentric one; within 0.3 % (the rig's damper and the oil's
    compression, which do not scale so, add about 0.2 %)."""
    base = rig.hla_params(**RIG)
    name = next(iter(change))
    new = dict(base, **{name: 1.0 if change[name] is None else base[name] * change[name]})
    assert leak_down_time(new) / leak_down_time(base) == pytest.approx(factor, rel=3e-3)


W = 2 * math.pi * 50.0  # the limits' drive, rad/s


def test_incompressible_leaking_limit_is_the_papers_damper():
    """Oil of bulk modulus 1e13 Pa, no air, concentric plunger, pushed in at
    v = v0 (1 - cos wt) >= 0 (the check valve stays shut): the chamber's force above its
    static value is Ct v with the paper's Eq. 5, Ct = 6 pi mu L Rp^3 / h^3, within 0.2 % of its
    peak (the Maxwell lag Ct / Ke is 2 us here)."""
    params = rig.hla_params(hla_air_fraction=0.0, hla_eccentricity=0.0)
    h = rig.block(params)
    h[hla.H_INV_EL] = 1e-13
    ct = (
        6.0
        * math.pi
        * params["hla_oil_viscosity"]
        * params["hla_leak_length"]
        * params["hla_plunger_radius"] ** 3
        / params["hla_clearance"] ** 3
    )
    v0 = 5e-4

    def motion(t):
        return v0 * (t - math.sin(W * t) / W), v0 * (1.0 - math.cos(W * t))

    t = np.linspace(0.005, 0.04, 200)
    force, _, flow, _ = rig.driven(params, motion, t, h=h)
    v = np.array([motion(x)[1] for x in t])
    static = params["hla_supply_pressure"] * rig.area(params)
    assert np.max(np.abs(force - static - ct * v)) < 2e-3 * np.max(ct * v)
    assert np.all(flow == 0.0)


@pytest.mark.parametrize("air", [0.0, 0.01, 0.05])
def test_sealed_chamber_follows_the_mixtures_volume_law(air):
    """No leak, check valve held shut, plunger moved sinusoidally: the chamber pressure is, at
    every instant, the one at which the oil and air it holds fill its volume (the mixture's
    volume law, solved here), within 1e-8 of the pressure swing: the effective bulk modulus
    is the consistent one for that mixture."""
    params = rig.hla_params(hla_air_fraction=air)
    h = rig.block(params)
    h[hla.H_COND] = 0.0
    h[hla.H_OPEN] = 1e12
    ae, he = rig.area(params), params["hla_chamber_length"]
    amp = 0.2e-6 if air == 0.0 else 5e-6  # pure oil would cavitate beyond ~1 um

    def motion(t):
        return amp * math.sin(W * t), amp * W * math.cos(W * t)

    t = np.linspace(0.0, 0.04, 101)
    _, pressure, _, _ = rig.driven(params, motion, t, h=h)
    y = amp * np.sin(W * t)
    expected = np.array(
        [
            brentq(
                lambda q, yy=yy: rig.mixture_volume(q, params, ae * he) - ae * (he - yy),
                -rig.P_ATM + 1.0,
                1e8,
                xtol=1e-6,
            )
            for yy in y
        ]
    )
    assert np.max(np.abs(pressure - expected)) < 1e-8 * np.ptp(expected)


def test_sealed_degassed_limit_is_the_papers_spring():
    """Sealed and without air, the chamber is the paper's Eq. 4 spring, Ke = E Ae / He: the
    force's least-squares slope against the plunger travel (0.2 um amplitude) is Ke within
    2e-3 (the model's gas nucleus, a millionth by volume, softens it by 1e-3 at the supply
    pressure); with 1 % air it is an eleventh of that (the aeration the paper's alpha
    absorbs)."""
    slopes = {}
    amp = 0.2e-6
    for air in (0.0, 0.01):
        params = rig.hla_params(hla_air_fraction=air)
        h = rig.block(params)
        h[hla.H_COND] = 0.0
        h[hla.H_OPEN] = 1e12
        t = np.linspace(0.0, 0.04, 201)
        force, _, _, _ = rig.driven(
            params, lambda t: (amp * math.sin(W * t), amp * W * math.cos(W * t)), t, h=h
        )
        slopes[air] = np.polyfit(amp * np.sin(W * t), force, 1)[0]
    ke = params["hla_oil_bulk_modulus"] * rig.area(params) / params["hla_chamber_length"]
    assert slopes[0.0] == pytest.approx(ke, rel=2e-3)
    assert 8.0 < ke / slopes[0.01] < 14.0


def test_sealed_chamber_conserves_energy():
    """A plunger on the sealed, 1 % aerated chamber, pressed by a spring and released 10 um
    off its equilibrium, oscillates with its kinetic energy plus the chamber's stored work
    (from the volume law, not the model's bulk modulus) plus the springs' energy constant
    within 1e-7 of the oscillation's energy, over 20 ms (dozens of periods of a strongly
    nonlinear oscillator: the aerated chamber stiffens several times over the swing)."""
    params = rig.hla_params(hla_air_fraction=0.01)
    h = rig.block(params)
    h[hla.H_COND] = 0.0
    h[hla.H_OPEN] = 1e12
    ae = rig.area(params)
    f0 = params["hla_supply_pressure"] * ae + params["tappet_spring_preload"]
    k_load, mass, y0 = 1e6, 0.0284, 10e-6
    f_sp, k_sp = params["tappet_spring_preload"], params["tappet_spring_rate"]
    t = np.linspace(0.0, 0.02, 4001)
    sol = rig.run(
        params,
        lambda t, y, v: f0 - k_load * y,
        0.02,
        h=h,
        mass=mass,
        y0=(y0, 0, 0, 0),
        t_eval=t,
        rtol=1e-12,
    )
    y, v = sol.y[0], sol.y[1]
    energy = (
        0.5 * mass * v**2
        + chamber_work(params, y, y0)
        + f_sp * y
        + 0.5 * k_sp * y**2
        - f0 * y
        + 0.5 * k_load * y**2
    )
    swing = np.ptp(0.5 * mass * v**2)
    assert np.ptp(y) > 5e-6 and swing > 0.0
    assert np.max(np.abs(energy - energy[0])) < 1e-7 * swing


def test_check_valve_opens_at_its_opening_pressure_and_refills_at_its_characteristic():
    """The plunger drawn out at 10 mm/s from rest: no oil passes the check valve (exactly) while
    the supply exceeds the chamber by less than the opening pressure, and the steady refill
    runs at the pressure difference where the ball's lift and the orifice pass the plunger's
    displacement less the clearance's inflow (solved here) within 1e-6."""
    params = rig.hla_params()
    ae, g = rig.area(params), rig.poiseuille_conductance(params)
    ps = params["hla_supply_pressure"]
    v0, ramp = 0.01, 1e-3

    def motion(t):
        e = math.exp(-t / ramp)
        return -v0 * (t - ramp * (1.0 - e)), -v0 * (1.0 - e)

    t = np.linspace(0.0, 0.02, 2001)
    _, pressure, flow, _ = rig.driven(params, motion, t)
    below = ps - pressure < params["hla_check_open_pressure"]
    first_open = np.argmax(~below)
    assert first_open > 5 and np.all(flow[:first_open] == 0.0)

    def valve(d):  # flow through the valve at a pressure difference d (supply over chamber)
        x = min(max((d - params["hla_check_open_pressure"]) / params["hla_check_full_open"], 0), 1)
        lift = x * x * (3.0 - 2.0 * x)
        orifice = d / (d * d + hla.P_LAMINAR**2) ** 0.25
        return (
            params["hla_check_flow_area"]
            * math.sqrt(2.0 / params["hla_oil_density"])
            * lift
            * orifice
        )

    d = brentq(lambda d: valve(d) - (ae * v0 - g * d), params["hla_check_open_pressure"], ps + 1e5)
    assert ps - pressure[-1] == pytest.approx(d, rel=1e-6)
    assert flow[-1] == pytest.approx(ae * v0 - g * d, rel=1e-6)


def push_in_after_refill(params, t_end: float = 0.016):
    """Drawn out at 10 mm/s for 10 ms (refilling), then pushed in at 50 mm/s: time, pressure,
    valve flow, valve opening, and the time the push began."""
    v0, v1, ramp, t1 = 0.01, 0.05, 1e-3, 0.010
    ts = np.linspace(0.0, t_end, 16001)

    def velocity(t):
        v = -v0 * (1.0 - math.exp(-t / ramp))
        return v if t < t1 else v + (v0 + v1) * (1.0 - math.exp(-(t - t1) / 2e-4))

    vs = np.array([velocity(x) for x in ts])
    ys = np.concatenate([[0.0], np.cumsum(0.5 * (vs[1:] + vs[:-1]) * np.diff(ts))])
    _, pressure, flow, opening = rig.driven(
        params, lambda t: (np.interp(t, ts, ys), velocity(t)), ts
    )
    return ts, pressure, flow, opening, t1


def test_check_valve_passes_oil_into_the_chamber_only_below_the_supply_pressure():
    """Refilling, then pushed in while the valve closes: oil flows into the chamber only while
    it is below the supply pressure and out only while above. The chamber's reduction (its
    relaxation through the open valve lags by RELAX_TIME_S) may pass oil the wrong way for a
    few tens of microseconds where the flow reverses: that volume is below 1e-3 of the oil
    that flows each way (which the test sees, both ways)."""
    t, pressure, flow, _, _ = push_in_after_refill(rig.hla_params())
    ps = rig.hla_params()["hla_supply_pressure"]

    def volume(mask):
        return np.trapezoid(np.where(mask, np.abs(flow), 0.0), t)

    into, out = volume(flow > 0.0), volume(flow < 0.0)
    assert into > 1e-10 and out > 1e-11
    assert volume((flow > 0.0) & (pressure > ps)) < 1e-3 * into
    assert volume((flow < 0.0) & (pressure < ps)) < 1e-3 * out


@pytest.mark.parametrize("delay", [0.5e-4, 2e-4])
def test_check_valve_closes_with_its_stated_delay(delay):
    """Once the pushed-in chamber's pressure difference falls below the opening pressure, the
    valve's opening decays as exp(-t / delay): three closing delays later it is e^-3 (5 %) of
    its value then, within 1 %."""
    params = rig.hla_params(hla_check_delay=delay)
    t, pressure, _, opening, t1 = push_in_after_refill(params)
    ps = params["hla_supply_pressure"]
    start = np.flatnonzero((t >= t1) & (ps - pressure < params["hla_check_open_pressure"]))[0]
    later = np.interp(t[start] + 3.0 * delay, t, opening)
    assert opening[start] > 0.01
    assert later / opening[start] == pytest.approx(math.exp(-3.0), rel=1e-2)


def test_closing_delay_lets_oil_back_out_at_lift_off():
    """Lost motion at lift-off: the oil pushed back out through the closing check valve grows
    with its closing delay (0.05 -> 0.1 -> 0.2 -> 0.4 ms, each step at least doubling it) and
    vanishes with it (below 1 um of plunger travel at 0.05 ms)."""
    back = []
    for delay in (0.5e-4, 1e-4, 2e-4, 4e-4):
        params = rig.hla_params(hla_check_delay=delay)
        t, _, flow, _, t1 = push_in_after_refill(params)
        out = np.where(t >= t1, np.minimum(flow, 0.0), 0.0)
        back.append(-np.trapezoid(out, t) / rig.area(params))
    assert back[0] < 1e-6
    assert all(b / a > 2.0 for a, b in zip(back[:-1], back[1:], strict=True))


def cycle_means(sol, period: float, n: int):
    """Per-cycle means of the plunger travel and chamber pressure (above supply)."""
    t = sol.t[:-1]
    k = (t // period).astype(int)
    return (
        np.array([sol.y[0][:-1][k == c].mean() for c in range(n)]),
        np.array([sol.y[2][:-1][k == c].mean() for c in range(n)]),
    )


K_LOAD, DIP, PERIOD = 1e6, 4.0, 0.02  # the follower-like spring and its load cycle


def periodic_load(params, cycles: int, samples: int):
    """The plunger under a spring of K_LOAD whose force dips DIP below the static one on
    average, +-6 N at 1 / PERIOD: the rig's solution sampled ``samples`` times a cycle."""
    f0 = params["hla_supply_pressure"] * rig.area(params) + params["tappet_spring_preload"]
    t = np.linspace(0.0, cycles * PERIOD, cycles * samples + 1)
    return rig.run(
        params,
        lambda t, y, v: f0 - DIP + 6.0 * math.sin(2 * math.pi * t / PERIOD) - K_LOAD * y,
        t[-1],
        dashpot=DASHPOT,
        t_eval=t,
    )


def test_pump_up_through_the_clearance_settles_where_the_mean_pressure_is_the_supplys():
    """Pump-up, averaged: the plunger under a follower-like spring (1 MN/m) whose force dips
    4 N below the static one on average (50 Hz, +-6 N), check valve held shut by its opening
    pressure. A periodic state returns its oil, so the clearance must pass no net flow: the
    mean chamber pressure is the supply pressure, and the mean force balance then puts the
    plunger 4 N / (1 MN/m + Ks) out. The plunger pumps up towards it over many cycles, each
    shrinking the distance by exp(-T / tau) with tau = (Ae^2 + k V / E + G c) / (G k) (the
    chamber's compliance V / E from the mixture's volume law, averaged over a cycle): the
    settled mean travel (extrapolated from the last cycles) within 1e-3 of the prediction, the
    contraction per cycle within 1 % in 1 - q."""
    params = rig.hla_params(hla_check_open_pressure=2e5)
    ae, g = rig.area(params), rig.poiseuille_conductance(params)
    ps, ks = params["hla_supply_pressure"], params["tappet_spring_rate"]
    period, cycles = PERIOD, 80
    sol = periodic_load(params, cycles, 200)
    assert np.all(sol.y[3] == 0.0)  # the check valve never opened
    travel, _ = cycle_means(sol, period, cycles)
    x = -travel
    q = (x[-1] - x[-2]) / (x[-2] - x[-3])
    settled = x[-1] + (x[-1] - x[-2]) * q / (1.0 - q)
    k = K_LOAD + ks
    assert settled == pytest.approx(DIP / k, rel=1e-3)
    assert x[1] < 0.5 * settled  # it drifts there over many cycles, not at once
    # the chamber's compliance V / E, averaged over the last cycle (E from the volume law)
    last = sol.t >= (cycles - 1) * period
    volume = ae * (params["hla_chamber_length"] - sol.y[0][last])
    p = ps + sol.y[2][last]
    shrink = rig.mixture_volume(p - 1.0, params, 1.0) - rig.mixture_volume(p + 1.0, params, 1.0)
    compliance = np.mean(volume * shrink / (2.0 * rig.mixture_volume(p, params, 1.0)))
    tau = (ae**2 + compliance * k + g * DASHPOT) / (g * k)
    fitted = np.exp(np.polyfit(np.arange(30, 60), np.log(np.abs(x[30:60] - settled)), 1)[0])
    assert 1.0 - fitted == pytest.approx(1.0 - math.exp(-period / tau), rel=1e-2)


def test_pump_up_by_the_check_valve_balances_refill_against_leak():
    """With the check valve free to open (0.1 bar), the same load pumps the plunger up within a
    cycle or two to where the refill each cycle (the valve's flow, integrated) leaks back out
    through the clearance: the settled mean chamber pressure exceeds the supply by the refill
    volume over G T within 1e-3 (G from Poiseuille here), and the mean force balance puts the
    plunger where that pressure says within 1e-3."""
    params = rig.hla_params()
    ae, g = rig.area(params), rig.poiseuille_conductance(params)
    ks = params["tappet_spring_rate"]
    period, cycles = PERIOD, 12
    sol = periodic_load(params, cycles, 2000)
    t = sol.t
    last = t >= (cycles - 1) * period
    h = rig.block(params)
    flows = np.array([hla.chamber(h, 0, *sol.y[:, j])[5] for j in np.flatnonzero(last)])
    refill = np.trapezoid(flows, t[last])
    assert refill > 0.0
    travel, pressure = cycle_means(sol, period, cycles)
    assert pressure[-1] == pytest.approx(refill / (g * period), rel=1e-3)
    expected = (DIP + pressure[-1] * ae) / (K_LOAD + ks)
    assert -travel[-1] == pytest.approx(expected, rel=1e-3)
