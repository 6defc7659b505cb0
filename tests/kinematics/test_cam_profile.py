"""Eq. 7 round trip: the cam built from a flat-follower lift gives that lift back.

A flat follower facing ``-y`` rests on the highest point of the cam, so its lift at cam angle
``theta`` is ``max_p (R(pi/2 - theta) p) . (0, 1) - Rc`` over the profile points ``p`` of Eq. 7
(cam frame), ``R`` the rotation documented in :mod:`valveid.kinematics.contact`. Computed by
brute force over 20000 profile points this must equal ``S(theta)``: it fails for a wrong sign of
``S'`` in Eq. 7, a wrong rotation sense, a spline that does not interpolate the table, or a
table shifted in angle.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from valveid.errors import GeometryError
from valveid.kinematics.cam import CamProfile
from valveid.kinematics.default_cam import default_lift_table

RC = 18e-3
N_DENSE = 20_000
LIFT_TOL_M = 1e-6


def harmonic_lift(theta: np.ndarray, lift: float, event: float, centre: float = 0.0) -> np.ndarray:
    """``S = h/2 (1 + cos(2 pi (theta - centre) / event))`` within the event, 0 outside."""
    u = np.angle(np.exp(1j * (np.asarray(theta) - centre)))
    inside = np.abs(u) < event / 2.0
    return np.where(inside, 0.5 * lift * (1.0 + np.cos(2.0 * np.pi * u / event)), 0.0)


def harmonic_cam(lift: float, event_deg: float, centre_deg: float = 0.0) -> CamProfile:
    angle = np.radians(np.arange(0.0, 360.0, 0.5))
    s = harmonic_lift(angle, lift, np.radians(event_deg), np.radians(centre_deg))
    return CamProfile(angle, s, RC, name="harmonic")


def flat_follower_lift(cam: CamProfile, theta: np.ndarray) -> np.ndarray:
    """Brute-force flat-follower lift from the Eq. 7 profile, no spline evaluation at theta."""
    psi = np.linspace(0.0, 2.0 * np.pi, N_DENSE, endpoint=False)
    x, y = cam.profile(psi)
    a = np.pi / 2.0 - np.asarray(theta)[:, None]
    y_fixed = np.sin(a) * x[None, :] + np.cos(a) * y[None, :]
    return y_fixed.max(axis=1) - cam.base_circle_radius_m


def test_default_cam_round_trip():
    """Built-in cam: brute-force lift = the analytic cam at 72 angles off the table's knots.

    The analytic values come from the cam's own generator on a 0.05 deg grid, so this also checks
    that the 0.5 deg periodic spline reproduces the cam between knots within 1 um.
    """
    fine_deg, fine_mm = default_lift_table(step_deg=0.05)
    angle_deg, lift_mm = default_lift_table()
    cam = CamProfile(np.radians(angle_deg), lift_mm * 1e-3, RC, name="built-in cam")
    test_deg = np.arange(72) * 5.0 - 178.35  # multiples of 0.05 deg, none on the 0.5 deg knots
    expected = np.interp(test_deg, fine_deg, fine_mm) * 1e-3
    on_fine_grid = np.isin(np.round(test_deg / 0.05), np.round(fine_deg / 0.05))
    assert np.all(on_fine_grid)
    got = flat_follower_lift(cam, np.radians(test_deg))
    np.testing.assert_allclose(got, expected, rtol=0, atol=LIFT_TOL_M)
    assert expected.max() > 5e-3  # the angles cover the lift event


@pytest.mark.parametrize("centre_deg", [0.0, 137.0])
def test_harmonic_cam_round_trip(centre_deg):
    """Harmonic cam (5 mm, 160 deg event, convex): brute-force lift = analytic ``S`` within 1 um.

    The event is centred at 0 and at 137 deg, so a cam rotated the wrong way (lift seen at
    ``-theta``) fails the off-centre case even though the lobe is symmetric.
    """
    lift, event = 5e-3, np.radians(160.0)
    cam = harmonic_cam(lift, 160.0, centre_deg)
    theta = np.radians(np.arange(90) * 4.0 + 1.3)
    expected = harmonic_lift(theta, lift, event, np.radians(centre_deg))
    np.testing.assert_allclose(flat_follower_lift(cam, theta), expected, rtol=0, atol=LIFT_TOL_M)
    assert expected.max() > 4.5e-3


def test_non_convex_table_is_refused_naming_the_angle():
    """A 6 mm lift over 40 deg centred at 123.5 deg has rho = Rc + S + S'' < 0 at the nose.

    GeometryError names the cam angle of the worst curvature, which for this lobe is the nose.
    """
    with pytest.raises(GeometryError, match="non-convex") as info:
        harmonic_cam(6e-3, 40.0, 123.5)
    reported = float(re.search(r"cam angle (-?\d+(?:\.\d+)?) deg", str(info.value)).group(1))
    assert reported == pytest.approx(123.5, abs=0.5)


def test_convex_limit_is_accepted():
    """The same kind of lobe, made convex (longer event), is accepted: the check is not blanket."""
    cam = harmonic_cam(6e-3, 150.0, 123.5)
    psi = np.linspace(0, 2 * np.pi, 3600, endpoint=False)
    assert np.min(cam.radius_of_curvature(psi)) > 0.0
