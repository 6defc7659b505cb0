"""The contact law of :func:`valveid.dynamics.model.rhs_into`: push only, and damp the
compression's true rate.

Each follower contact is a preloaded Kelvin-Voigt spring-damper acting on its compression
(docs/model.md). The properties are checked on states built here, not simulated:

* it never pulls, and it carries nothing while the surfaces are apart (the cam's compression
  computed here as the pad radius less the pad centre's distance from the cam profile, by brute
  force);
* its damper acts on the compression's rate. Along the exact kinematic motion of the train
  (the follower turning with the contact search's angle about a fixed pivot, the valve at the
  kinematic lift) every compression is identically zero, so every follower contact keeps its
  preload at any speed: a rigid motion stretches no damper. Near that motion, with the bodies
  moving, the damper's force is its coefficient times the compression rate found here by
  central differences of the geometric compression (a damper of the wrong strength, which the
  energy balance cannot see, fails this).
"""

from __future__ import annotations

import numpy as np
import pytest
from energy_tools import nearest_point
from scipy.interpolate import CubicSpline

from valveid.dynamics import model as m
from valveid.dynamics.simulate import SolverSettings
from valveid.dynamics.solvers import compiled


def kinematic_motion(vt, fm, cam_rpm: float, n: int = 2000):
    """States of the rigid train over a revolution: the follower at the contact search's angle
    (its rate from a periodic spline of a fine table), pivot and plunger at rest, the valve on
    the kinematic lift, the spring masses at rest."""
    kin = vt.kinematics_table(0.05)
    theta = kin.cam_angle_rad
    knots = np.append(theta, theta[0] + 2 * np.pi)
    phi = CubicSpline(
        knots,
        np.append(kin.contact.follower_angle_rad, kin.contact.follower_angle_rad[0]),
        bc_type="periodic",
    )
    lift = CubicSpline(knots, np.append(kin.valve_lift_m, kin.valve_lift_m[0]), bc_type="periodic")
    p = fm.vector(fm.resolve({}), cam_rpm)
    w = p[m.OMEGA]
    t = np.linspace(0.0, 2 * np.pi / w, n, endpoint=False)
    th = fm.theta_start + w * t
    wrapped = theta[0] + np.mod(th - theta[0], 2 * np.pi)
    y = np.zeros((n, fm.n_state))
    nq = fm.n_state // 2
    y[:, 0], y[:, 3] = lift(wrapped), phi(wrapped)
    y[:, nq], y[:, nq + 3] = w * lift(wrapped, 1), w * phi(wrapped, 1)
    return t, y, p


@pytest.mark.parametrize("cam_rpm", [1000.0, 3000.0])
def test_rigid_motion_stretches_no_damper(default_vt, cam_rpm):
    """Along the kinematic motion the cam, tappet and valve forces equal their preloads within
    0.01 N (the preloads are 25 to 100 N, the dampers' coefficients up to 200 N s/m), while the
    follower turns through the lift; the same states with the follower's rotation rate dropped
    put 10 N and more on the cam and valve dampers, so the test sees the rates."""
    fm = default_vt.forward_model
    t, y, p = kinematic_motion(default_vt, fm, cam_rpm)
    f = compiled.along(t, y, p, fm.tab)[0]
    assert np.ptp(y[:, 3]) > 0.2
    for col, pre in ((m.F_CAM, m.FC0), (m.F_TAPPET, m.FT0), (m.F_VALVE, m.FV0)):
        np.testing.assert_allclose(f[:, col], p[pre], rtol=0, atol=0.01, err_msg=str(col))
    still = y.copy()
    still[:, fm.n_state // 2 + 3] = 0.0
    g = compiled.along(t, still, p, fm.tab)[0]
    for col, pre in ((m.F_CAM, m.FC0), (m.F_VALVE, m.FV0)):
        assert np.max(np.abs(g[:, col] - p[pre])) > 10.0, col


def test_contacts_push_only(default_vt):
    """Random states far from equilibrium: no contact force is ever negative, and a contact
    whose surfaces are apart (compression from the geometry below minus its preload
    compression) carries nothing whatever its damper's velocity."""
    fm = default_vt.forward_model
    g = default_vt.geometry
    rng = np.random.default_rng(7)
    p = fm.vector(fm.resolve({}), 3000.0)
    n = 5000
    nq = fm.n_state // 2
    y = np.zeros((n, fm.n_state))
    y[:, :nq] = rng.normal(0.0, 1e-5, (n, nq))
    y[:, 3] = rng.normal(0.0, 1e-3, n)
    y[:, nq:] = rng.normal(0.0, 2.0, (n, nq))
    t = np.zeros(n)  # on the base circle
    f = compiled.along(t, y, p, fm.tab)[0]
    for col in (m.F_CAM, m.F_TAPPET, m.F_VALVE, m.F_SEAT):
        assert np.all(f[:, col] >= 0.0)
    pad = g.pad_center_base(default_vt.cam.base_circle_radius_m)
    cx, cy = g.rotate(pad, y[:, 3])
    _, _, _, dist = nearest_point(default_vt.cam, np.full(n, fm.theta_start), cx, cy + y[:, 2])
    apart_cam = g.pad_radius_m - dist + p[m.FC0] / p[m.KC] <= 0.0
    apart_seat = p[m.FS0] / p[m.KS] - y[:, 0] <= 0.0
    assert apart_cam.sum() > 100 and apart_seat.sum() > 100
    assert np.all(f[apart_cam, m.F_CAM] == 0.0)
    assert np.all(f[apart_seat, m.F_SEAT] == 0.0)


@pytest.mark.parametrize("hla", ["paper", "hydraulic"])
def test_elastic_force_rates_are_the_elastic_forces_time_derivatives(default_vt, hydraulic_vt, hla):
    """Along a settled revolution at 3000 rpm (dense output every 0.01 deg over the lift),
    each contact's elastic-force rate that the model reports (``DEL_*``, on which the event
    log's deepest gaps and the reference solver's turning points rest) is the time derivative
    of its elastic force (``EL_*``) by central differences, within 2 % of the rate's largest
    value (the dense output's positions and velocities agree to about 0.3 % of it), with
    either lash adjuster (the hydraulic one once overwrote the cam's rate with its check
    valve's: an error of the rate's own size)."""
    vt = default_vt if hla == "paper" else hydraulic_vt
    fm = vt.forward_model
    p = fm.vector(fm.resolve({}), 3000.0)
    angles = np.radians(np.arange(-90.0, 90.0, 0.01))
    states, status, _ = fm.solve_vectors(
        3000.0, p[None, :], angle_rad=angles, settings=SolverSettings()
    )
    assert status[0] == compiled.OK
    t, _ = fm.output_times(angles, 3000.0)
    forces = compiled.along(t, states[0], p, fm.tab, m.hydraulic_block(p))[0]
    dt = t[1] - t[0]
    for c in range(m.N_CONTACTS):
        el, rate = forces[:, m.EL_CAM + c], forces[:, m.DEL_CAM + c]
        central = (el[2:] - el[:-2]) / (2.0 * dt)
        assert np.max(np.abs(central - rate[1:-1])) < 2e-2 * np.max(np.abs(rate)), c


def _compressions(vt, fm, t: np.ndarray, y: np.ndarray) -> dict[str, np.ndarray]:
    """Each follower contact's compression (up to a constant), from the geometry and the
    states alone: the cam's from the brute-force nearest point of the profile to the pad
    centre, the valve's from the follower's valve end, the tappet's from the pivot travel."""
    g = vt.geometry
    pad = g.pad_center_base(vt.cam.base_circle_radius_m)
    cx, cy = g.rotate(pad, y[:, 3])
    theta = fm.theta_start + 2 * np.pi * t * CAM_RPM / 60.0
    dist = nearest_point(vt.cam, theta, cx, cy + y[:, 2])[3]
    _, ey = g.rotate(np.array([g.valve_end_x_m, g.valve_end_y_m]), y[:, 3])
    return {
        "cam": -dist,
        "tappet": y[:, 2] - y[:, 1],
        "valve": y[:, 2] + ey - g.valve_end_y_m - y[:, 0],
    }


CAM_RPM = 3000.0


def test_dampers_act_with_their_coefficient_on_the_geometric_compression_rate(default_vt):
    """Near the kinematic motion, with the bodies moving at random velocities: the damper part
    of each follower contact's force (the force less its elastic part, where the contact
    carries force) is the contact's coefficient (c_cam, c_tappet, c_valve) times its
    compression rate, the rate found here by central differences of the geometric compression
    along the state's motion and the cam's rotation, within 1e-4 of the largest damper
    force."""
    fm = default_vt.forward_model
    t, y, p = kinematic_motion(default_vt, fm, CAM_RPM, n=400)
    rng = np.random.default_rng(21)
    nq = fm.n_state // 2
    y[:, :nq] += rng.normal(0.0, 2e-7, (len(t), nq))  # within the preloads' compressions
    y[:, 3] += rng.normal(0.0, 5e-6, len(t))
    y[:, nq:] += rng.normal(0.0, 0.1, (len(t), nq))
    f = compiled.along(t, y, p, fm.tab)[0]
    h = 1e-6
    step = np.zeros_like(y)
    step[:, :nq] = h * y[:, nq:]
    ahead = _compressions(default_vt, fm, t + h, y + step)
    behind = _compressions(default_vt, fm, t - h, y - step)
    columns = {
        "cam": (m.F_CAM, m.EL_CAM, m.ON_CAM, m.CC),
        "tappet": (m.F_TAPPET, m.EL_TAPPET, m.ON_TAPPET, m.CT),
        "valve": (m.F_VALVE, m.EL_VALVE, m.ON_VALVE, m.CV),
    }
    for name, (force, elastic, on, coefficient) in columns.items():
        rate = (ahead[name] - behind[name]) / (2 * h)
        expected = p[coefficient] * rate
        carried = f[:, on] > 0.0
        assert carried.mean() > 0.8, name
        damper = f[carried, force] - f[carried, elastic]
        scale = np.max(np.abs(expected))
        assert scale > 1.0, name  # newtons: the dampers are in play
        np.testing.assert_allclose(damper, expected[carried], rtol=0, atol=1e-4 * scale)
