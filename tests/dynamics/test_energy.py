"""Virtual work and energy: the equations of motion transmit forces through the kinematics.

Every check computes the deformation rates of the train's elements from the states and the
follower's geometry alone (``energy_tools``: the pad centre, valve end and mass centre turned
about the pivot, the cam contact from a brute-force nearest point on the cam profile), not from
the model's compressions, and multiplies them by the model's forces:

* at any state, the cam's input power (its normal force times the cam surface's normal
  velocity at the contact) equals the power the elements absorb plus the kinetic energy's rate
  (a model that pushes the follower with another lever than the one its kinematics moves it by,
  as the geometric rocker ratio did, breaks this at every state off the base circle);
* with the cam at rest and every damper off, the total energy is constant;
* over a settled revolution the cam's input work equals the work dissipated by the elements.
"""

from __future__ import annotations

import numpy as np
import pytest
from energy_tools import chamber_work, kinetic_energy, power_balance, switch_aware_nodes

from valveid.dynamics import model as m
from valveid.dynamics.simulate import SolverSettings
from valveid.dynamics.solvers import compiled

UNDAMPED = dict(c_cam=0.0, c_tappet=0.0, c_valve=0.0, c_seat=0.0, spring_zeta=0.0, beta=0.0)


@pytest.fixture(scope="module")
def fm(default_vt):
    return default_vt.forward_model


@pytest.fixture(scope="module")
def trains(default_vt, hydraulic_vt):
    """The default train with either lash adjuster, by variant."""
    return {"paper": default_vt, "hydraulic": hydraulic_vt}


def random_states(fm, rng, n: int, t_max: float) -> tuple[np.ndarray, np.ndarray]:
    """States near the kinematic motion, with contacts both closed and open (SI)."""
    t = rng.uniform(0.0, t_max, n)
    y = np.zeros((n, fm.n_state))
    nq = fm.n_state // 2
    theta = fm.theta_start + 2 * np.pi * t / t_max
    kin = fm.kinematics
    grid = np.append(kin.cam_angle_rad, kin.cam_angle_rad[0] + 2 * np.pi)
    phi_k = np.interp(
        np.mod(theta - grid[0], 2 * np.pi) + grid[0],
        grid,
        np.append(kin.contact.follower_angle_rad, kin.contact.follower_angle_rad[0]),
    )
    lift_k = np.interp(
        np.mod(theta - grid[0], 2 * np.pi) + grid[0],
        grid,
        np.append(kin.valve_lift_m, kin.valve_lift_m[0]),
    )
    y[:, 0] = lift_k + rng.normal(0.0, 5e-6, n)
    y[:, 1] = rng.normal(0.0, 2e-5, n)
    y[:, 2] = rng.normal(0.0, 2e-5, n)
    y[:, 3] = phi_k + rng.normal(0.0, 5e-4, n)
    y[:, 4:nq] = rng.normal(0.0, 1e-5, (n, nq - 4))
    y[:, nq:] = rng.normal(0.0, 0.5, (n, nq))
    y[:, nq + 3] = rng.normal(0.0, 30.0, n)
    if fm.hla_variant == "hydraulic":  # chamber pressure above supply, check-valve opening
        y[:, nq - 1] = rng.uniform(-2e5, 3e6, n)
        y[:, -1] = rng.uniform(0.0, 1.0, n)
    return t, y


def kinetic_energy_rate(vt, p, y: np.ndarray, dydt: np.ndarray) -> np.ndarray:
    """dT/dt (W) from the states and the model's accelerations, with the follower's mass
    centre's acceleration from the rigid-body kinematics about the pivot."""
    g = vt.geometry
    nq = y.shape[1] // 2
    phi, vp, vphi = y[:, 3], y[:, nq + 2], y[:, nq + 3]
    ap, aphi = dydt[:, nq + 2], dydt[:, nq + 3]
    gx, gy = g.rotate(np.array([g.mass_center_x_m, g.mass_center_y_m]), phi)
    rx, ry = gx - g.pivot_x_m, gy - g.pivot_y_m
    vgx, vgy = -vphi * ry, vp + vphi * rx
    agx = -aphi * ry - vphi**2 * rx
    agy = ap + aphi * rx - vphi**2 * ry
    ns = int(p[m.NSPRING])
    spring = sum(p[m.SPRING + j] * y[:, nq + 4 + j] * dydt[:, nq + 4 + j] for j in range(ns))
    return (
        p[m.MV] * y[:, nq] * dydt[:, nq]
        + p[m.MT] * y[:, nq + 1] * dydt[:, nq + 1]
        + p[m.MF] * (vgx * agx + vgy * agy)
        + p[m.IF] * vphi * aphi
        + spring
    )


def balance_residual(vt, fm, p_model, p_true, t, y) -> np.ndarray:
    """Input power - absorbed power - dT/dt, over the input power's scale, at each state;
    ``p_model`` integrates, ``p_true`` is the train the energy is written for."""
    dydt = compiled.along(t, y, p_model, fm.tab, m.hydraulic_block(p_model))[1]
    pw = power_balance(vt, fm, p_model, t, y)
    absorbed = sum(v for k, v in pw.items() if k != "cam_input")
    resid = pw["cam_input"] - absorbed - kinetic_energy_rate(vt, p_true, y, dydt)
    return resid / np.max(np.abs(pw["cam_input"]))


@pytest.mark.parametrize("hla", ["paper", "hydraulic"])
@pytest.mark.parametrize("cam_rpm", [1000.0, 3000.0])
def test_power_balance_holds_at_every_state(trains, cam_rpm, hla):
    """At 2000 random states around the kinematic motion (contacts closed and open, the seat
    too) the cam's input power equals the absorbed power plus dT/dt within 1e-7 of the input
    power's scale: the equations of motion are Lagrange's for the follower's kinematics.

    Tolerance: the model finds the cam contact by one Newton step from the kinematic one, whose
    error grows with the square of the state's distance from the kinematic motion; the
    brute-force contact here is exact, so the residual is largest where these random states
    squeeze the cam contact hardest. The controls below miss the tolerance by far. With the
    hydraulic lash adjuster (random chamber pressures and check-valve openings too) the
    balance is the same: its pressure state enters the mechanics only through its force."""
    vt = trains[hla]
    fm = vt.forward_model
    p = fm.vector(fm.resolve({}), cam_rpm)
    t, y = random_states(fm, np.random.default_rng(11), 2000, 2 * np.pi / p[m.OMEGA])
    f = compiled.along(t, y, p, fm.tab, m.hydraulic_block(p))[0]
    assert (f[:, m.F_CAM] == 0).sum() > 100 and (f[:, m.F_CAM] > 0).sum() > 100
    assert (f[:, m.F_SEAT] == 0).sum() > 100 and (f[:, m.F_SEAT] > 0).sum() > 100
    assert np.max(np.abs(balance_residual(vt, fm, p, p, t, y))) < 1e-7


@pytest.mark.parametrize(
    ("index", "factor", "name"),
    [
        (m.IP, 1.01, "rotary inertia"),
        (m.RGX, 1.01, "mass-centre position"),
        (m.PX, 1.0 + 1e-4, "pivot position"),
    ],
)
def test_power_balance_detects_an_inconsistent_equation(default_vt, fm, index, factor, name):
    """Control of the test's power: the equations integrated with one quantity slightly off
    from the train the energy is written for (a stand-in for a wrong lever or inertia) break
    the balance by far more than its tolerance."""
    p = fm.vector(fm.resolve({}), 3000.0)
    bad = p.copy()
    bad[index] *= factor
    if index != m.IP:
        m.set_reciprocals(bad)
    t, y = random_states(fm, np.random.default_rng(12), 500, 2 * np.pi / p[m.OMEGA])
    assert np.max(np.abs(balance_residual(default_vt, fm, bad, p, t, y))) > 1e-6, name


def free_vibration(fm, overrides):
    """0.02 s with the cam at rest (omega = 0) from a small displacement about the base-circle
    equilibrium; contacts stay closed."""
    p = fm.vector(fm.resolve(overrides), cam_rpm=100.0)
    p[m.OMEGA] = 0.0
    y0 = np.zeros(fm.n_state)
    y0[0], y0[2], y0[3], y0[4] = -4e-7, 2e-7, 2e-6, 1.2e-6
    t = np.arange(0.0, 0.02, 20e-6)
    out = np.empty((t.size, fm.n_state))
    settings = SolverSettings(rtol=1e-12, atol_m=1e-16)
    status, _, _, _ = compiled.solve_periodic(
        y0,
        p,
        fm.tab,
        0.02,
        t,
        settings.rtol,
        fm.atol(settings),
        1e-5,
        10_000_000,
        1,
        np.inf,
        fm.settle_weights(),
        out,
        fm.all_columns,
        *fm._event_arrays(()),
        m.hydraulic_block(p),
    )
    assert status == compiled.OK
    return t, out, p


def potential_energy(vt, fm, p, y: np.ndarray, params=None) -> np.ndarray:
    """Elastic energy (J) relative to the equilibrium, each element's force law integrated
    over its own deformation computed from the geometry."""
    from energy_tools import nearest_normal

    g = vt.geometry
    yv, yt, yp, phi = y[:, 0], y[:, 1], y[:, 2], y[:, 3]
    pad = g.pad_center_base(vt.cam.base_circle_radius_m)
    cx, cy = g.rotate(pad, phi)
    cy = cy + yp
    theta = np.full(y.shape[0], fm.theta_start)
    nx, ny, _ = nearest_normal(vt.cam, theta, cx, cy)
    # on the base circle the cam is a circle of radius Rc: the pad centre's distance is exact
    dist = np.hypot(cx, cy) - vt.cam.base_circle_radius_m
    _, ey = g.rotate(np.array([g.valve_end_x_m, g.valve_end_y_m]), phi)
    compression = {
        "cam": (p[m.FC0], p[m.KC], g.pad_radius_m - dist),
        "tappet": (p[m.FT0], p[m.KT], yp - yt),
        "valve": (p[m.FV0], p[m.KV], yp + ey - g.valve_end_y_m - yv),
        "seat": (p[m.FS0], p[m.KS], -yv),
    }
    for name, (f0, k, d) in compression.items():
        assert np.all(f0 + k * d > f0 / 3.0), f"{name} contact nearly opened"
    u = sum(f0 * d + 0.5 * k * d**2 for f0, k, d in compression.values())
    if fm.hla_variant == "paper":
        u = u + (p[m.FH] + p[m.FSP]) * yt + 0.5 * (p[m.KH] + p[m.KSP]) * yt**2
    else:  # the sealed chamber (its plunger starts at rest at the supply pressure)
        u = u + p[m.FSP] * yt + 0.5 * p[m.KSP] * yt**2 + chamber_work(params, yt)
    nodes = [yv] + [y[:, 4 + j] for j in range(int(p[m.NSPRING]))] + [0.0 * yv]
    ns = int(p[m.NSPRING])
    u = (
        u
        + p[m.F0] * yv
        + sum(0.5 * p[m.SPRING + ns + j] * (nodes[j] - nodes[j + 1]) ** 2 for j in range(ns + 1))
    )
    return u


#: The hydraulic lash adjuster sealed: its leak 1e-6 of the default's (the viscosity's and
#: clearance's bounds) and its check valve kept shut by the largest opening pressure.
SEALED = dict(hla_clearance=1e-6, hla_oil_viscosity=1.0, hla_check_open_pressure=2e5)


@pytest.mark.parametrize("hla", ["paper", "hydraulic"])
def test_undamped_free_vibration_conserves_energy(trains, hla):
    """With the cam at rest and every damper off, kinetic plus elastic energy (written here
    from the geometry and the force laws) stays within 1e-6 of its value over 0.02 s, hundreds
    of periods of every mode; the integrator's drift at rtol 1e-12 is below that. The sealed
    hydraulic chamber's stored energy comes from the oil-and-air mixture's volume law, not
    from the model's bulk modulus."""
    vt = trains[hla]
    fm = vt.forward_model
    overrides = dict(UNDAMPED, **(SEALED if hla == "hydraulic" else {}))
    t, y, p = free_vibration(fm, overrides)
    params = fm.resolve(overrides)
    energy = kinetic_energy(vt, p, y) + potential_energy(vt, fm, p, y, params)
    assert energy[0] > 1e-6
    assert np.ptp(y[:, 1]) > 1e-8 and np.ptp(y[:, 3]) > 1e-6  # the tappet and rotation move
    assert np.max(np.abs(energy - energy[0])) / energy[0] < 1e-6


def test_damping_dissipates_energy(default_vt, fm):
    """Negative control: with the default dampers on, the energy falls by more than 1 % and
    never rises beyond noise."""
    t, y, p = free_vibration(fm, {})
    energy = kinetic_energy(default_vt, p, y) + potential_energy(default_vt, fm, p, y)
    assert energy[-1] < 0.99 * energy[0]
    assert np.all(np.diff(energy) < 1e-3 * energy[0])


@pytest.mark.parametrize(
    ("hla", "cam_rpm"),
    [("paper", 1000.0), ("paper", 3000.0), ("paper", 4000.0)]
    + [("hydraulic", 1000.0), ("hydraulic", 3000.0)],
)
def test_cam_input_work_equals_dissipation_over_a_settled_revolution(trains, hla, cam_rpm):
    """Over one settled revolution (1000 and 3000 rpm, and 4000 rpm, beyond the no-follow
    speed, where the follower jumps and the valve bounces) the cam's input work equals the
    work absorbed by every element plus the kinetic energy's change within 1e-4 of the input
    work. Gauss-Legendre quadrature between the solver's located contact switches, at
    rtol 1e-10; the elements that dissipate most absorb positive work (checked). With the
    hydraulic lash adjuster too, whose absorbed work is its leak's and check valve's."""
    default_vt = trains[hla]
    fm = default_vt.forward_model
    settings = SolverSettings(rtol=1e-10, atol_m=1e-13)
    p = fm.vector(fm.resolve({}), cam_rpm)
    period, max_step, w = fm._limits(cam_rpm, settings)
    options = fm._compiled_options(max_step, w, settings)
    hyd = m.hydraulic_block(p)

    def settled(t):
        out = np.empty((t.size, fm.n_state))
        evlog, evn = fm._event_arrays(())
        status, _, _, _ = compiled.solve_periodic(
            np.zeros(fm.n_state),
            p,
            fm.tab,
            period,
            t,
            *options,
            out,
            fm.all_columns,
            evlog,
            evn,
            hyd,
        )
        assert status == compiled.OK
        return out, evlog, evn

    _, evlog, evn = settled(np.zeros(1))
    switches = np.concatenate([evlog[c, : evn[c], :2].ravel() for c in range(m.N_CONTACTS)])
    nodes, weights = switch_aware_nodes(switches, period, pieces=1000)
    t = np.concatenate([[0.0], nodes, [period]])
    y, _, _ = settled(t)
    powers = power_balance(default_vt, fm, p, t[1:-1], y[1:-1])
    work = {name: float(np.sum(pw * weights)) for name, pw in powers.items()}
    kinetic = kinetic_energy(default_vt, p, y[[0, -1]])
    dissipated = sum(v for k, v in work.items() if k != "cam_input")
    assert work["cam_input"] > 0.0
    for name in ("seat", "lash_adjuster", "valve_spring"):
        assert work[name] > 0.0, name
    residual = work["cam_input"] - dissipated - (kinetic[1] - kinetic[0])
    assert abs(residual) < 1e-4 * work["cam_input"]
