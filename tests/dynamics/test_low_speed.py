"""At low camshaft speed the dynamics reduce to statics and kinematics.

At 100 camshaft rpm inertia is negligible: on the base circle the contact forces are the static
preloads and balance on the follower; over the lift event the valve follows the kinematic lift,
off only by the contacts' and the lash adjuster's compliance, which vanishes as they stiffen.
"""

from __future__ import annotations

import numpy as np
import pytest

from valveid.dynamics import model as m
from valveid.dynamics.simulate import SolverSettings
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


def test_static_preloads_solve_the_follower_balance(default_vt):
    """Preloads from an independent solve: given the lash adjuster's push Ft, vertical balance
    Fc = Ft + Fv and moments about the mass centre ac Fc = at Ft + av Fv fix Fc and Fv; the seat
    carries the spring preload less Fv."""
    p = default_vt.parameters
    at, ac, av = default_vt.forward_model.arms
    ft = p["tappet_preload"]
    fc, fv = np.linalg.solve([[1.0, -1.0], [ac, -av]], [ft, at * ft])
    pre = m.static_preloads(p, (at, ac, av))
    assert pre["tappet"] == pytest.approx(ft, rel=1e-12)
    assert pre["cam"] == pytest.approx(fc, rel=1e-9)
    assert pre["valve"] == pytest.approx(fv, rel=1e-9)
    assert pre["seat"] == pytest.approx(p["spring_preload"] - fv, rel=1e-9)
    assert min(pre.values()) > 0.0


def test_base_circle_forces_are_the_preloads(default_vt, low):
    """At -180 deg (the built-in cam's base-circle middle), and over the whole base circle
    (|angle| >= 100 deg, after the lift event too), default solver settings: every contact
    force is its static preload within 0.1 N, the valve spring carries its installed force,
    and the follower is in vertical balance (Fc = Ft + Fv within 0.1 N)."""
    assert low.success
    f = low.frame
    middle = f.loc[np.isclose(f["cam_angle_deg"], -180.0)]
    base = f[f["cam_angle_deg"].abs() >= 100.0]
    assert len(middle) == 1 and len(base) > 300
    np.testing.assert_allclose(base["kinematic_valve_lift_mm"], 0.0, atol=1e-9)
    pre = m.static_preloads(low.params, default_vt.forward_model.arms)
    for rows in (middle, base):
        for contact, column in FORCE_COLUMNS.items():
            np.testing.assert_allclose(
                rows[column], pre[contact], rtol=0, atol=0.1, err_msg=contact
            )
        np.testing.assert_allclose(
            rows["force_spring_N"], low.params["spring_preload"], rtol=0, atol=0.1
        )
        np.testing.assert_allclose(
            rows["force_cam_N"], rows["force_tappet_N"] + rows["force_valve_N"], rtol=0, atol=0.1
        )


def test_whole_base_circle_at_rest_with_tight_tolerances(default_vt):
    """With tolerances 100 times tighter, the forces over the whole base circle (|angle| >= 100
    deg) are the preloads within 0.01 N: the small ripple of the default run (~0.02 N, 0.2 nm)
    is integration error, not a physical vibration; the model is at rest there. The
    follower is in balance: Fc = Ft + Fv (0.01 N) and ac Fc = at Ft + av Fv about its mass
    centre (0.01 N at a 20 mm lever); the valve too: Fv + Fseat = spring force (0.01 N)."""
    tight = SolverSettings(rtol=1e-10, atol_m=1e-13, max_step_deg=0.1)
    res = default_vt.simulate(LOW_RPM, step_deg=1.0, settings=tight)
    assert res.success
    base = res.frame[res.frame["cam_angle_deg"].abs() >= 100.0]
    pre = m.static_preloads(res.params, default_vt.forward_model.arms)
    for contact, column in FORCE_COLUMNS.items():
        np.testing.assert_allclose(base[column], pre[contact], rtol=0, atol=0.01, err_msg=contact)
    np.testing.assert_allclose(base["valve_lift_mm"], 0.0, atol=1e-5)
    at, ac, av = default_vt.forward_model.arms
    fc, ft, fv = base["force_cam_N"], base["force_tappet_N"], base["force_valve_N"]
    np.testing.assert_allclose(fc, ft + fv, rtol=0, atol=0.01)
    np.testing.assert_allclose(ac * fc, at * ft + av * fv, rtol=0, atol=0.01 * 0.02)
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

    The error at nominal stiffness is compliance (about 0.11 mm), so a hundredfold stiffer train
    must follow about a hundred times closer; a model whose valve lift does not converge to the
    kinematic lift in the rigid limit fails. The stiff train needs small explicit steps, so the
    step limit is raised and two revolutions are run (the start is already the equilibrium).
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
