"""Cam-follower contact search by inversion (paper section 3.1).

For each cam angle the follower is rotated about its (fixed) pivot until its pad touches the
cam. The pad centre must lie on the cam profile offset outwards by the pad radius. In the cam
frame that offset curve is ``Q(psi) = (h + Rf) n(psi) + h'(psi) t(psi)``, where ``h = Rc + S``
and ``n``, ``t`` are the unit normal and tangent at normal angle ``psi`` (Eq. 7 offset by
``Rf``). Rotating the cam frame by the cam angle, the contact is the ``psi`` where ``Q`` crosses
the circle of radius ``Rr`` that the pad centre describes about the pivot: a one-dimensional
root, bracketed on a grid and refined by bisection, taking the crossing nearest the base-pose
pad centre. The contact point is the pad centre moved back along the common normal by ``Rf``.

Cam rotation convention: at cam angle ``theta`` the cam-frame normal ``psi = theta`` points
along ``+y``, so a flat follower facing ``-y`` would see exactly the table's lift ``S(theta)``;
the cam turns clockwise in the frame of :mod:`valveid.kinematics.follower`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from valveid.errors import GeometryError
from valveid.kinematics.cam import CamProfile
from valveid.kinematics.follower import FollowerGeometry

_SEARCH_HALF_WIDTH = np.radians(85.0)
_SEARCH_STEP = np.radians(0.25)
_BISECTIONS = 60


@dataclass(frozen=True)
class ContactSolution:
    """Follower pose and cam contact for each cam angle (SI units, arrays of one length).

    Attributes
    ----------
    cam_angle_rad : numpy.ndarray
        Cam angles solved for.
    follower_angle_rad : numpy.ndarray
        Follower rotation about the pivot from its base pose (positive lifts the valve).
    normal_angle_rad : numpy.ndarray
        Cam-frame normal angle ``psi`` of the contact point on the cam.
    pad_center_x_m, pad_center_y_m, contact_x_m, contact_y_m : numpy.ndarray
        Pad centre and contact point in the fixed frame.
    normal_x, normal_y : numpy.ndarray
        Unit common normal at the contact, pointing from the cam into the pad.
    """

    cam_angle_rad: np.ndarray
    follower_angle_rad: np.ndarray
    normal_angle_rad: np.ndarray
    pad_center_x_m: np.ndarray
    pad_center_y_m: np.ndarray
    contact_x_m: np.ndarray
    contact_y_m: np.ndarray
    normal_x: np.ndarray
    normal_y: np.ndarray


def _offset_point(
    cam: CamProfile, pad_radius: float, theta: np.ndarray, psi: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fixed-frame offset-curve point and its normal angle for cam angle ``theta``."""
    h = cam.support(psi) + pad_radius
    dh = cam.lift(psi, 1)
    sigma = psi + np.pi / 2.0 - theta
    c, s = np.cos(sigma), np.sin(sigma)
    return h * c - dh * s, h * s + dh * c, sigma


def solve_contact(
    cam: CamProfile, geometry: FollowerGeometry, cam_angle_rad: np.ndarray
) -> ContactSolution:
    """Find the follower pose and contact point at each cam angle.

    Parameters
    ----------
    cam : CamProfile
        The cam.
    geometry : FollowerGeometry
        Follower dimensions; the pivot is held fixed (the tappet moves about 0.1 mm, paper).
    cam_angle_rad : numpy.ndarray
        Cam angles to solve for.

    Returns
    -------
    ContactSolution

    Raises
    ------
    GeometryError
        If at some cam angle the pad cannot touch the cam.
    """
    theta = np.atleast_1d(np.asarray(cam_angle_rad, dtype=float))
    rf, rr = geometry.pad_radius_m, geometry.pad_arm_m
    px, py = geometry.pivot_x_m, geometry.pivot_y_m
    c0 = geometry.pad_center_base(cam.base_circle_radius_m)

    def residual(t: np.ndarray, psi: np.ndarray) -> np.ndarray:
        x, y, _ = _offset_point(cam, rf, t, psi)
        return (x - px) ** 2 + (y - py) ** 2 - rr**2

    offsets = np.arange(-_SEARCH_HALF_WIDTH, _SEARCH_HALF_WIDTH + 0.5 * _SEARCH_STEP, _SEARCH_STEP)
    psi_grid = theta[:, None] + offsets[None, :]
    f = residual(theta[:, None], psi_grid)
    change = np.signbit(f[:, :-1]) != np.signbit(f[:, 1:])
    mid = 0.5 * (psi_grid[:, :-1] + psi_grid[:, 1:])
    mx, my, _ = _offset_point(cam, rf, theta[:, None], mid)
    dist = np.where(change, np.hypot(mx - c0[0], my - c0[1]), np.inf)
    pick = np.argmin(dist, axis=1)
    rows = np.arange(theta.size)
    if not np.all(np.isfinite(dist[rows, pick])):
        bad = theta[~np.isfinite(dist[rows, pick])][0]
        raise GeometryError(
            f"the follower pad cannot reach the cam at cam angle {np.degrees(bad):.2f} deg: "
            "check pivot position, pad arm and pad radius"
        )
    lo, hi = psi_grid[rows, pick], psi_grid[rows, pick + 1]
    f_lo = f[rows, pick]
    for _ in range(_BISECTIONS):
        m = 0.5 * (lo + hi)
        f_m = residual(theta, m)
        same = np.signbit(f_m) == np.signbit(f_lo)
        lo = np.where(same, m, lo)
        f_lo = np.where(same, f_m, f_lo)
        hi = np.where(same, hi, m)
    psi = 0.5 * (lo + hi)
    cx, cy, sigma = _offset_point(cam, rf, theta, psi)
    nx, ny = np.cos(sigma), np.sin(sigma)
    phi = np.arctan2(cy - py, cx - px) - np.arctan2(c0[1] - py, c0[0] - px)
    phi = np.angle(np.exp(1j * phi))
    return ContactSolution(
        cam_angle_rad=theta,
        follower_angle_rad=phi,
        normal_angle_rad=psi,
        pad_center_x_m=cx,
        pad_center_y_m=cy,
        contact_x_m=cx - rf * nx,
        contact_y_m=cy - rf * ny,
        normal_x=nx,
        normal_y=ny,
    )
