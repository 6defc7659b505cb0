"""The contact search against an independent brute force over the Eq. 7 profile.

Nothing here reuses :func:`valveid.kinematics.contact.solve_contact`'s root finding: the cam is
sampled densely from :meth:`CamProfile.profile` (Eq. 7) and rotated into the fixed frame by the
convention documented in :mod:`valveid.kinematics.contact` (a cam-frame normal angle ``psi``
maps to the fixed-frame angle ``psi + pi/2 - theta``), and the pad is checked against every
sample. A wrong rotation sense, a wrong root (the far crossing of the arm circle), a pad that
cuts into the cam or floats above it, or a contact point off the cam all fail these tests.
"""

from __future__ import annotations

import numpy as np
import pytest

from valveid.kinematics.contact import solve_contact

N_DENSE = 20_000
STATE_TOL_M = 2e-6  # the state tolerance of the brief: 2 micrometres
# 36 cam angles over the revolution, off the lift table's 0.5 deg knots.
CAM_ANGLES_DEG = np.arange(36) * 10.0 - 175.3


def fixed_frame_profile(cam, theta: float, psi: np.ndarray) -> np.ndarray:
    """Eq. 7 profile points at normal angles ``psi``, rotated by ``pi/2 - theta``; (n, 2)."""
    x, y = cam.profile(psi)
    a = np.pi / 2.0 - theta
    c, s = np.cos(a), np.sin(a)
    return np.column_stack([c * x - s * y, s * x + c * y])


def dense_profile(cam, theta: float) -> np.ndarray:
    """The whole cam at cam angle ``theta``, ``N_DENSE`` points, fixed frame."""
    psi = np.linspace(0.0, 2.0 * np.pi, N_DENSE, endpoint=False)
    return fixed_frame_profile(cam, theta, psi)


def distance_to_polyline(pts: np.ndarray, q: np.ndarray) -> float:
    """Distance from ``q`` to the closed polyline through ``pts`` (chords of the dense profile).

    Between samples the chord is within ``spacing^2 / (8 rho)`` (< 1e-9 m here) of the cam,
    whereas the nearest *sample* can be half a spacing (~3 um on the base circle) away.
    """
    a, b = pts, np.roll(pts, -1, axis=0)
    ab = b - a
    u = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    foot = a + u[:, None] * ab
    return float(np.min(np.hypot(foot[:, 0] - q[0], foot[:, 1] - q[1])))


def nearest_on_cam(cam, theta: float, point: np.ndarray) -> tuple[np.ndarray, float]:
    """Profile point nearest ``point`` by exhaustive sampling, refined twice around the best.

    Returns the point and its distance. Each refinement samples 2001 normal angles over the
    two coarse intervals around the best sample, so the final spacing is ~1e-9 rad.
    """
    psi = np.linspace(0.0, 2.0 * np.pi, N_DENSE, endpoint=False)
    width = psi[1] - psi[0]
    for _ in range(3):
        pts = fixed_frame_profile(cam, theta, psi)
        d = np.hypot(pts[:, 0] - point[0], pts[:, 1] - point[1])
        best = int(np.argmin(d))
        centre = psi[best]
        psi = np.linspace(centre - width, centre + width, 2001)
        width = psi[1] - psi[0]
    return pts[best], float(d[best])


@pytest.fixture(scope="module")
def solved(default_vt):
    theta = np.radians(CAM_ANGLES_DEG)
    return theta, solve_contact(default_vt.cam, default_vt.geometry, theta)


@pytest.mark.parametrize(
    "k", range(CAM_ANGLES_DEG.size), ids=[f"{a:.1f}deg" for a in CAM_ANGLES_DEG]
)
def test_pad_touches_cam_without_cutting_into_it(default_vt, solved, k):
    """Over all 20000 profile samples the nearest is one pad radius from the pad centre.

    min distance = Rf within 2 um: the pad touches (not floating, not cut in); no sample is
    inside the pad by more than 2 um. The solved contact point is on the cam (within 2 um of the
    densely sampled profile) and exactly on the pad circle, and it is the nearest profile point.
    """
    theta, sol = solved
    rf = default_vt.geometry.pad_radius_m
    centre = np.array([sol.pad_center_x_m[k], sol.pad_center_y_m[k]])
    contact = np.array([sol.contact_x_m[k], sol.contact_y_m[k]])
    pts = dense_profile(default_vt.cam, theta[k])

    dist_to_centre = np.hypot(pts[:, 0] - centre[0], pts[:, 1] - centre[1])
    assert abs(dist_to_centre.min() - rf) < STATE_TOL_M
    assert np.all(dist_to_centre > rf - STATE_TOL_M), "profile points inside the pad"

    assert distance_to_polyline(pts, contact) < STATE_TOL_M, "contact point is not on the cam"
    assert abs(np.hypot(*(contact - centre)) - rf) < 1e-9, "contact point is not on the pad"

    # the refined brute force: the true nearest profile point is the solved contact point
    nearest, d = nearest_on_cam(default_vt.cam, theta[k], centre)
    assert abs(d - rf) < 1e-8
    assert np.hypot(*(nearest - contact)) < 1e-7


def test_pad_centre_on_its_arm_circle_and_follower_angle_consistent(default_vt, solved):
    """|C - P| = pad arm (1e-9 m), and C is the base-pose pad centre turned by the follower angle.

    The base pose is rebuilt here from its definition (on the arm circle, ``Rc + Rf`` from the
    cam centre, the upper intersection), not taken from the library.
    """
    _, sol = solved
    g, rc = default_vt.geometry, default_vt.cam.base_circle_radius_m
    p = np.array([g.pivot_x_m, g.pivot_y_m])
    arm = np.hypot(sol.pad_center_x_m - p[0], sol.pad_center_y_m - p[1])
    np.testing.assert_allclose(arm, g.pad_arm_m, rtol=0, atol=1e-9)

    # base pose: intersect |C| = rc + rf with |C - P| = rr by sampling the arm circle densely
    ang = np.linspace(0, 2 * np.pi, 2_000_001)
    circle = p[:, None] + g.pad_arm_m * np.vstack([np.cos(ang), np.sin(ang)])
    mismatch = np.abs(np.hypot(*circle) - (rc + g.pad_radius_m))
    candidates = circle[:, mismatch < 1e-7]
    c0 = candidates[:, np.argmax(candidates[1])]
    phi = sol.follower_angle_rad
    rel = c0 - p
    turned_x = p[0] + np.cos(phi) * rel[0] - np.sin(phi) * rel[1]
    turned_y = p[1] + np.sin(phi) * rel[0] + np.cos(phi) * rel[1]
    np.testing.assert_allclose(turned_x, sol.pad_center_x_m, rtol=0, atol=2e-7)
    np.testing.assert_allclose(turned_y, sol.pad_center_y_m, rtol=0, atol=2e-7)


def test_rocker_ratio_and_valve_lift_recomputed_from_geometry(default_vt):
    """Rocker ratios and lever arms from an independent rebuild.

    The valve end is turned about the pivot by the follower angle with a rotation written here;
    the contact point is the brute-force nearest profile point to the pad centre (not the
    library's contact point). The lever form ``(x_valve_end - x_pivot) / (x_contact - x_pivot)``
    and the paper's ``|E - P| / (x_contact - x_pivot)`` agree to 1e-6 relative, the kinematic
    valve lift is the valve end's vertical travel (1e-12 m), and the normal force's lever arm is
    the pivot's distance from the line through the pad centre and the contact point (1e-6 m). A
    lever arm measured from the wrong point or a rotation in the wrong sense breaks this by
    percent.
    """
    g = default_vt.geometry
    kin = default_vt.kinematics_table(step_deg=5.0)
    c = kin.contact
    phi = c.follower_angle_rad
    rel = np.array([g.valve_end_x_m - g.pivot_x_m, g.valve_end_y_m - g.pivot_y_m])
    ex = g.pivot_x_m + np.cos(phi) * rel[0] - np.sin(phi) * rel[1]
    ey = g.pivot_y_m + np.sin(phi) * rel[0] + np.cos(phi) * rel[1]
    contact = np.array(
        [
            nearest_on_cam(default_vt.cam, t, np.array([x, y]))[0]
            for t, x, y in zip(c.cam_angle_rad, c.pad_center_x_m, c.pad_center_y_m, strict=True)
        ]
    )
    ratio = (ex - g.pivot_x_m) / (contact[:, 0] - g.pivot_x_m)
    paper = np.hypot(ex - g.pivot_x_m, ey - g.pivot_y_m) / (contact[:, 0] - g.pivot_x_m)
    np.testing.assert_allclose(kin.rocker_ratio, ratio, rtol=1e-6)
    np.testing.assert_allclose(kin.rocker_ratio_paper, paper, rtol=1e-6)
    np.testing.assert_allclose(kin.valve_lift_m, ey - g.valve_end_y_m, rtol=0, atol=1e-12)
    # the pivot's distance from the normal line through pad centre and contact point
    d = np.column_stack([c.pad_center_x_m, c.pad_center_y_m]) - contact
    d /= np.hypot(d[:, 0], d[:, 1])[:, None]
    arm = (c.pad_center_x_m - g.pivot_x_m) * d[:, 1] - (c.pad_center_y_m - g.pivot_y_m) * d[:, 0]
    np.testing.assert_allclose(kin.normal_arm_m, arm, rtol=0, atol=1e-6)
    # the lift event is really covered: the follower turns and the ratios vary
    assert np.ptp(kin.rocker_ratio) > 0.5
    assert np.max(np.abs(kin.rocker_ratio_paper / kin.rocker_ratio - 1)) > 0.02


def test_transmission_ratio_is_virtual_work(default_vt):
    """dLv/dtheta = i_n v_n along the whole cycle, 0.1 % where the cam pushes (|v_n| above a
    tenth of its peak): v_n is the cam surface's velocity along the common normal at the
    contact point (the rigid rotation's velocity there, per unit cam speed), dLv/dtheta a
    central difference of the kinematic lift over 0.05 deg. ``i_n`` runs 1.30 to 1.40 where
    the geometric ratio runs 1.15 to 1.97."""
    kin = default_vt.kinematics_table(step_deg=0.05)
    c = kin.contact
    step = c.cam_angle_rad[1] - c.cam_angle_rad[0]
    dlift = (np.roll(kin.valve_lift_m, -1) - np.roll(kin.valve_lift_m, 1)) / (2 * step)
    approach = c.contact_y_m * c.normal_x - c.contact_x_m * c.normal_y  # clockwise rotation
    np.testing.assert_allclose(approach, kin.cam_normal_velocity_m_per_rad, rtol=0, atol=1e-9)
    pushing = np.abs(approach) > 0.1 * np.max(np.abs(approach))
    np.testing.assert_allclose(
        dlift[pushing], kin.transmission_ratio[pushing] * approach[pushing], rtol=1e-3
    )
    assert 1.25 < kin.transmission_ratio.min() < 1.35 < 1.38 < kin.transmission_ratio.max() < 1.45
    assert kin.rocker_ratio.max() / kin.rocker_ratio.min() > 1.6


def test_valve_lift_rate_is_the_valve_end_lever_times_follower_rate(default_vt):
    """d(valve lift)/d(phi) = x_valve_end(phi) - x_pivot (rigid rotation about the pivot).

    A central difference over the table (0.25 deg) matches the horizontal lever of the valve end
    to 1e-4 relative wherever the follower turns; it fails if the valve lift were taken from a
    point that does not turn with the follower about the pivot.
    """
    kin = default_vt.forward_model.kinematics
    g = default_vt.geometry
    phi = kin.contact.follower_angle_rad
    lift = kin.valve_lift_m
    dphi = np.roll(phi, -1) - np.roll(phi, 1)
    dlift = np.roll(lift, -1) - np.roll(lift, 1)
    moving = np.abs(dphi) > 1e-4
    assert moving.sum() > 100
    rel_x, rel_y = g.valve_end_x_m - g.pivot_x_m, g.valve_end_y_m - g.pivot_y_m
    ex = rel_x * np.cos(phi) - rel_y * np.sin(phi)
    np.testing.assert_allclose(dlift[moving] / dphi[moving], ex[moving], rtol=1e-4)
