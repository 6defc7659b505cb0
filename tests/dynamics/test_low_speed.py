"""At low camshaft speed the dynamics reduce to statics and kinematics.

At rest on the base circle the contact forces are the static preloads and balance on the
follower about its pivot, vertically and horizontally; at very low speed the cam's normal force
over the valve force is the kinematic transmission ratio dLv/ds_n (virtual work), not the
geometric rocker ratio; over the lift event the valve follows the kinematic lift, off only by
the contacts' and the lash adjuster's compliance, which vanishes as they stiffen. The geometry
(the cam contact's common normal, the lever arms) is rebuilt here from the follower's
dimensions and the cam profile, not taken from the model.
"""

from __future__ import annotations

import numpy as np
import pytest
from energy_tools import nearest_normal

from valveid.dynamics import model as m
from valveid.dynamics.simulate import SolverSettings
from valveid.dynamics.solvers import compiled
from valveid.dynamics.solvers.compiled import NOT_SETTLED, OK
from valveid.parameters import REGISTRY

LOW_RPM = 100.0
FORCE_COLUMNS = {
    "cam": "force_cam_N",
    "tappet": "force_tappet_N",
    "valve": "force_valve_N",
    "seat": "force_seat_N",
}


@pytest.fixture(scope="module")
def low(default_vt):
    return default_vt.simulate(LOW_RPM, step_deg=0.5)


def base_geometry(vt):
    """The cam contact's normal and the lever arms about the pivot at the base pose (SI)."""
    g = vt.geometry
    c = g.pad_center_base(vt.cam.base_circle_radius_m)
    theta = np.array([vt.forward_model.theta_start])
    nx, ny, _ = nearest_normal(vt.cam, theta, np.array([c[0]]), np.array([c[1]]))
    normal_arm = (c[0] - g.pivot_x_m) * ny[0] - (c[1] - g.pivot_y_m) * nx[0]
    return nx[0], ny[0], normal_arm, g.valve_end_x_m - g.pivot_x_m


def test_rest_state_balances_the_follower_about_its_pivot(default_vt):
    """At rest on the base circle (the state y = 0) the model's forces balance: moments about
    the pivot (the tappet force passes through it), vertical and horizontal forces on the
    follower (the ball takes the normal force's horizontal part), and the valve; every
    acceleration is zero. Relative 1e-9; the lumped model that balanced vertical forces at
    horizontal arms about the mass centre is out by a third in the moments."""
    fm = default_vt.forward_model
    p = fm.vector(fm.resolve({}), 1000.0)
    f, dydt = compiled.along(np.zeros(1), np.zeros((1, fm.n_state)), p, fm.tab)
    f, dydt = f[0], dydt[0]
    nx, ny, normal_arm, valve_arm = base_geometry(default_vt)
    fc, ft, fv, fs = f[m.F_CAM], f[m.F_TAPPET], f[m.F_VALVE], f[m.F_SEAT]
    scale = fc
    assert abs(fc * normal_arm - fv * valve_arm) < 1e-9 * scale * valve_arm
    assert abs(fc * ny - ft - fv) < 1e-9 * scale
    assert abs(fc * nx + f[m.F_BALL_X]) < 1e-9 * scale
    assert abs(fv + fs - p[m.F0] - f[m.F_SPRING1]) < 1e-9 * p[m.F0]
    assert ft == pytest.approx(default_vt.parameters["tappet_preload"], rel=1e-12)
    nq = fm.n_state // 2
    assert np.max(np.abs(dydt[nq:] * p[m.MV])) < 1e-9 * scale
    assert min(fc, ft, fv, fs) > 0.0 and abs(nx) > 0.05  # the normal is tilted


def test_static_preloads_match_the_rebuilt_geometry(default_vt):
    """``static_preloads`` from an independent solve of the two balances with the rebuilt
    normal and arms."""
    p = default_vt.parameters
    nx, ny, normal_arm, valve_arm = base_geometry(default_vt)
    ft = p["tappet_preload"]
    fc, fv = np.linalg.solve([[ny, -1.0], [normal_arm, -valve_arm]], [ft, 0.0])
    pre = m.static_preloads(p, default_vt.forward_model.pose)
    assert pre["cam"] == pytest.approx(fc, rel=1e-9)
    assert pre["valve"] == pytest.approx(fv, rel=1e-9)
    assert pre["seat"] == pytest.approx(p["spring_preload"] - fv, rel=1e-9)
    assert pre["ball_x"] == pytest.approx(-fc * nx, rel=1e-9)


def test_quasi_static_force_ratio_is_the_transmission_ratio(default_vt):
    """At 20 camshaft rpm (inertia negligible) the cam's normal force over the valve force
    equals dLv/ds_n, valve lift per unit of the cam's normal approach at the contact, from the
    kinematics alone, within 1 % wherever the lift exceeds 1 mm. ds_n/dtheta is the cam
    surface's velocity along the contact normal, from the contact point and the rotation; dLv
    is a central difference of the kinematic lift. The geometric rocker ratio is off by more
    than 10 % there, so a model transmitting through it fails."""
    kin = default_vt.kinematics_table(0.25)
    c = kin.contact
    theta = c.cam_angle_rad
    # clockwise rotation: the surface point K moves with omega (K_y, -K_x) per unit speed
    approach = c.contact_y_m * c.normal_x - c.contact_x_m * c.normal_y
    step = theta[1] - theta[0]
    dlift = (np.roll(kin.valve_lift_m, -1) - np.roll(kin.valve_lift_m, 1)) / (2 * step)
    lifted = kin.valve_lift_m > 1e-3
    ratio = dlift[lifted] / approach[lifted]
    res = default_vt.simulate(20.0, angles_deg=np.degrees(theta))
    assert res.success, res.message
    f = res.frame
    forces = (f["force_cam_N"] / f["force_valve_N"]).to_numpy()[lifted]
    assert np.max(np.abs(forces / ratio - 1.0)) < 0.01
    assert np.max(np.abs(kin.rocker_ratio[lifted] / ratio - 1.0)) > 0.1
    np.testing.assert_allclose(kin.transmission_ratio[lifted], ratio, rtol=0.01)


def test_base_circle_forces_are_the_preloads(default_vt, low):
    """At -180 deg (the built-in cam's base-circle middle), and over the whole base circle
    (|angle| >= 100 deg, after the lift event too), default solver settings: every contact
    force is its static preload within 0.1 N and the valve spring carries its installed
    force."""
    assert low.success
    f = low.frame
    middle = f.loc[np.isclose(f["cam_angle_deg"], -180.0)]
    base = f[f["cam_angle_deg"].abs() >= 100.0]
    assert len(middle) == 1 and len(base) > 300
    np.testing.assert_allclose(base["kinematic_valve_lift_mm"], 0.0, atol=1e-9)
    pre = m.static_preloads(low.params, default_vt.forward_model.pose)
    for rows in (middle, base):
        for contact, column in FORCE_COLUMNS.items():
            np.testing.assert_allclose(
                rows[column], pre[contact], rtol=0, atol=0.1, err_msg=contact
            )
        np.testing.assert_allclose(
            rows["force_spring_N"], low.params["spring_preload"], rtol=0, atol=0.1
        )


def test_whole_base_circle_at_rest_with_tight_tolerances(default_vt):
    """With tolerances 100 times tighter, the forces over the whole base circle (|angle| >= 100
    deg) are the preloads within 0.01 N: the small ripple of the default run is integration
    error, not a physical vibration; the model is at rest there, and the follower balances
    about its pivot and vertically (0.01 N), the valve too."""
    tight = SolverSettings(rtol=1e-10, atol_m=1e-13, max_step_deg=0.1)
    res = default_vt.simulate(LOW_RPM, step_deg=1.0, settings=tight)
    assert res.success
    base = res.frame[res.frame["cam_angle_deg"].abs() >= 100.0]
    pre = m.static_preloads(res.params, default_vt.forward_model.pose)
    for contact, column in FORCE_COLUMNS.items():
        np.testing.assert_allclose(base[column], pre[contact], rtol=0, atol=0.01, err_msg=contact)
    np.testing.assert_allclose(base["valve_lift_mm"], 0.0, atol=1e-5)
    nx, ny, normal_arm, valve_arm = base_geometry(default_vt)
    fc, ft, fv = base["force_cam_N"], base["force_tappet_N"], base["force_valve_N"]
    np.testing.assert_allclose(fc * ny, ft + fv, rtol=0, atol=0.01)
    np.testing.assert_allclose(fc * normal_arm, fv * valve_arm, rtol=0, atol=0.01 * 0.02)
    np.testing.assert_allclose(fv + base["force_seat_N"], base["force_spring_N"], rtol=0, atol=0.01)


def _follow_error(result) -> float:
    f = result.frame
    return float(
        (f["valve_lift_mm"] - f["kinematic_valve_lift_mm"]).abs().max()
        / f["kinematic_valve_lift_mm"].max()
    )


def test_valve_follows_kinematic_lift_at_low_speed(low):
    """max |valve lift - kinematic valve lift| < 3 % of the peak lift at 100 camshaft rpm."""
    assert low.frame["kinematic_valve_lift_mm"].max() > 7.0
    assert _follow_error(low) < 0.03


def test_stiffer_train_follows_kinematic_lift_closer(default_vt, low):
    """k_cam, k_tappet, k_valve and tappet_ke x100 (within the registry bounds): < 0.3 %.

    The error at nominal stiffness is compliance, so a hundredfold stiffer train must follow
    about a hundred times closer; a model whose valve lift does not converge to the kinematic
    lift in the rigid limit fails. The stiff train needs small explicit steps, so the step
    limit is raised and two revolutions are run (the start is already the equilibrium).
    """
    names = ("k_cam", "k_tappet", "k_valve", "tappet_ke")
    stiff = {n: 100.0 * low.params[n] for n in names}
    for n, value in stiff.items():
        assert REGISTRY[n].lower <= value <= REGISTRY[n].upper, n
    settings = SolverSettings(max_steps=2_000_000, max_revs=2)
    res = default_vt.simulate(LOW_RPM, params=stiff, step_deg=0.5, settings=settings)
    assert res.status in (OK, NOT_SETTLED), res.message
    assert _follow_error(res) < 0.003
    assert _follow_error(res) < 0.1 * _follow_error(low)
