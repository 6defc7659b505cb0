"""The default follower geometry reproduces the paper's rocker ratio; impossible ones are refused.

Paper (Kim, Jeon, Park 1990, section 3.1): rocker ratio 1.47 on the base circle, 1.15 to 1.97
over the cycle. The kinematic dimensions (Table 3) are lost, so the default geometry is a
choice that must reproduce these numbers; these tests are what holds it to them.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from valveid.config import default_config
from valveid.errors import GeometryError
from valveid.kinematics.contact import solve_contact
from valveid.kinematics.follower import FollowerGeometry
from valveid.valvetrain import Valvetrain

# The built-in cam's event (ramps included) spans -78..78 deg; the pad touches the cam a few
# degrees of normal angle away from the cam angle (the pressure angle), so the contact is on
# the base circle for |cam angle| >= 90 deg. (Rows with zero table lift at the cam angle just
# outside the ramps are not on the base circle: the contact is already on the ramp.)
BASE_CIRCLE_DEG = 90.0


@pytest.fixture(scope="module")
def kin(default_vt):
    return default_vt.kinematics(step_deg=0.5)


@pytest.fixture(scope="module")
def base(kin):
    mask = kin["cam_angle_deg"].abs() >= BASE_CIRCLE_DEG
    assert np.all(np.abs(kin.loc[mask, "cam_lift_mm"]) < 1e-12)
    return mask


def test_rocker_ratio_matches_the_paper(kin, base):
    """1.47 +- 0.01 on the base circle; min 1.15 +- 0.03 and max 1.97 +- 0.03 over the cycle."""
    assert base.sum() > 300  # most of the revolution is base circle
    np.testing.assert_allclose(kin.loc[base, "rocker_ratio"], 1.47, atol=0.01)
    assert kin["rocker_ratio"].min() == pytest.approx(1.15, abs=0.03)
    assert kin["rocker_ratio"].max() == pytest.approx(1.97, abs=0.03)


def test_base_circle_pose_and_peak_valve_lift(kin, base):
    """On the base circle the follower sits in its base pose: no valve lift, no rotation.

    The peak kinematic valve lift (built-in 6 mm cam times a ratio of about 1.5) is 7 to 11 mm,
    the lift of a production passenger-car valve. Lift and follower angle are never negative
    beyond the lift spline's ringing where the ramp starts (the table's spline dips 7 nm below
    zero there, so the bound is 10 nm and its angle equivalent at the valve lever).
    """
    np.testing.assert_allclose(kin.loc[base, "kinematic_valve_lift_mm"], 0.0, atol=1e-9)
    np.testing.assert_allclose(kin.loc[base, "follower_angle_deg"], 0.0, atol=1e-9)
    assert 7.0 < kin["kinematic_valve_lift_mm"].max() < 11.0
    assert kin["kinematic_valve_lift_mm"].min() > -1e-5
    assert kin["follower_angle_deg"].min() > -np.degrees(1e-8 / 0.02)


def _with_geometry(**changes_mm) -> Valvetrain:
    cfg = default_config()
    sections = copy.deepcopy(cfg.sections)
    for key, value in changes_mm.items():
        sections["geometry"][key] = value * 1e-3
    return Valvetrain(dataclasses.replace(cfg, sections=sections))


def test_pad_arm_too_short_is_refused():
    """A pad arm that cannot reach the base circle (pivot 49.5 mm away, arm 3 mm) is refused."""
    vt = _with_geometry(pad_arm_mm=3.0)
    with pytest.raises(GeometryError, match="cannot reach"):
        vt.kinematics()


def test_cam_that_outgrows_the_pad_arm_is_refused_naming_the_angle(default_vt):
    """The base pose exists but at the nose the pad centre cannot stay on the arm circle.

    Pivot 30 mm above the cam centre with a 15.3 mm arm: the arm circle reaches 45.3 mm, just
    beyond the base circle offset by the pad (45.26 mm), but not the nose (51.26 mm).
    """
    g = dataclasses.replace(default_vt.geometry, pivot_x_m=0.0, pivot_y_m=30e-3, pad_arm_m=15.3e-3)
    g.pad_center_base(default_vt.cam.base_circle_radius_m)  # the base pose itself is fine
    with pytest.raises(GeometryError, match=r"cam angle 0\.00 deg"):
        solve_contact(default_vt.cam, g, np.radians([-180.0, 0.0]))


def test_follower_geometry_rejects_unreachable_base_pose_directly():
    g = FollowerGeometry(
        pivot_x_m=0.0,
        pivot_y_m=0.2,
        pad_radius_m=0.01,
        pad_arm_m=0.02,
        valve_end_x_m=0.05,
        valve_end_y_m=0.2,
        valve_end_radius_m=0.01,
        mass_center_x_m=0.02,
        mass_center_y_m=0.2,
    )
    with pytest.raises(GeometryError, match="cannot reach"):
        g.pad_center_base(0.018)
