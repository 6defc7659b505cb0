"""The contact law of :func:`valveid.dynamics.model.rhs_into`: push only, damp the
compression's true rate.

Each follower contact is a preloaded Kelvin-Voigt spring-damper acting on its compression
``delta`` (docs/model.md). Two properties are checked on states built here, not simulated:

* it never pulls, and it carries nothing while its elastic part ``F_pre + k delta`` is <= 0;
* its damper acts on ``d delta / dt``. Along a rigid-body motion of the train that follows the
  kinematics exactly, every compression is identically zero, so every contact force must stay
  at its preload, at any speed. The lever arms change with cam angle, so a damper that uses
  ``a theta_f'`` instead of ``d(a theta_f)/dt`` feels a phantom velocity ``omega a' theta_f``
  (about 260 N at the cam nose at 3000 rpm); this test catches that.
"""

from __future__ import annotations

import numpy as np
import pytest

from valveid.dynamics import model as m
from valveid.dynamics.solvers import compiled


def rigid_motion(fm, cam_rpm: float, n: int = 2000):
    """States of the rigid train (every contact at its static compression) over a revolution.

    From the table's cam input ``e`` and arms: ``theta_f = e / (a_c - a_t)``, ``Yf = -a_t
    theta_f`` (tappet contact unchanged), ``Yv = Yf + a_v theta_f`` (valve contact unchanged),
    ``Yt = 0`` and the spring masses at rest; velocities by differentiating these closed forms
    with the table's slopes (chain rule through the cam angle).
    """
    p = fm.vector(fm.resolve({}), cam_rpm)
    w = p[m.OMEGA]
    t = np.linspace(0.0, 2 * np.pi / w, n, endpoint=False)
    f = compiled.along(t, np.zeros((n, fm.n_state)), p, fm.tab)[0]
    e, at, ac, av = f[:, m.CAM_E], f[:, m.ARM_T], f[:, m.ARM_C], f[:, m.ARM_V]
    # slopes of the arms from the table's spline columns, same Hermite interpolation
    d = {}
    for name, col in (("at", m.T_AT), ("ac", m.T_AC), ("av", m.T_AV)):
        theta = p[m.THETA0] + w * t
        d[name] = np.interp(
            np.mod(theta - fm.grid0, 2 * np.pi),
            np.arange(fm.tab.shape[0]) * fm.dgrid,
            fm.tab[:, col + 1],
            period=2 * np.pi,
        )
    de = f[:, m.CAM_DE]
    th = e / (ac - at)
    dth = (de - th * (d["ac"] - d["at"])) / (ac - at)  # d theta_f / d theta
    yf = -at * th
    dyf = -(d["at"] * th + at * dth)
    yv = yf + av * th
    dyv = dyf + d["av"] * th + av * dth
    y = np.zeros((n, fm.n_state))
    nq = fm.n_state // 2
    y[:, 0], y[:, 2], y[:, 3] = yv, yf, th
    y[:, nq], y[:, nq + 2], y[:, nq + 3] = w * dyv, w * dyf, w * dth
    return t, y, p


@pytest.mark.parametrize("cam_rpm", [1000.0, 3000.0])
def test_rigid_motion_stretches_no_damper(default_vt, cam_rpm):
    """Along the exact rigid motion every contact force equals its preload within 2 N.

    2 N allows for the table's linear interpolation of the arm slopes here against the model's
    Hermite values (compressions stay below 1e-12 m); the phantom damping is 100 times that.
    """
    fm = default_vt.forward_model
    t, y, p = rigid_motion(fm, cam_rpm)
    f = compiled.along(t, y, p, fm.tab)[0]
    # the elastic parts are at the preloads: the motion really is rigid
    yv, yf, th = y[:, 0], y[:, 2], y[:, 3]
    np.testing.assert_allclose(f[:, m.CAM_E] - yf - f[:, m.ARM_C] * th, 0.0, atol=1e-12)
    np.testing.assert_allclose(yf + f[:, m.ARM_V] * th - yv, 0.0, atol=1e-12)
    assert np.ptp(th) > 0.2  # the follower turns through the lift
    for col, pre in ((m.F_CAM, m.FC0), (m.F_TAPPET, m.FT0), (m.F_VALVE, m.FV0)):
        np.testing.assert_allclose(f[:, col], p[pre], rtol=0, atol=2.0, err_msg=str(col))


def test_contacts_push_only(default_vt):
    """Random states far from equilibrium: no contact force is ever negative, and a contact
    whose elastic part is <= 0 carries nothing whatever its damper's velocity."""
    fm = default_vt.forward_model
    rng = np.random.default_rng(7)
    p = fm.vector(fm.resolve({}), 3000.0)
    n = 5000
    y = np.zeros((n, fm.n_state))
    nq = fm.n_state // 2
    y[:, :nq] = rng.normal(0.0, 1e-5, (n, nq))
    y[:, 3] = rng.normal(0.0, 1e-3, n)
    y[:, nq:] = rng.normal(0.0, 2.0, (n, nq))
    t = rng.uniform(0.0, 0.02, n)
    f = compiled.along(t, y, p, fm.tab)[0]
    for col in (m.F_CAM, m.F_TAPPET, m.F_VALVE, m.F_SEAT):
        assert np.all(f[:, col] >= 0.0)
    elastic_cam = p[m.FC0] + p[m.KC] * (f[:, m.CAM_E] - y[:, 2] - f[:, m.ARM_C] * y[:, 3])
    elastic_seat = p[m.FS0] - p[m.KS] * y[:, 0]
    assert (elastic_cam <= 0).sum() > 100 and (elastic_seat <= 0).sum() > 100
    assert np.all(f[elastic_cam <= 0, m.F_CAM] == 0.0)
    assert np.all(f[elastic_seat <= 0, m.F_SEAT] == 0.0)
    assert np.all(f[elastic_cam > 0, m.F_CAM] >= 0.0)
