"""Geometry of the finger follower (oscillating follower with a circular pad).

Frame: the cam centre is the origin; ``y`` points from the cam towards the follower, which is
the direction in which the cam lifts the follower and opens the valve (the real engine is this
picture upside down; gravity is neglected, so the mirror is exact). ``x`` runs from the
follower's pivot (the ball of the hydraulic lash adjuster) towards the valve. All lengths in
metres. Points on the follower are given at its *base pose*, the pose it has while the cam's
base circle is under the pad; the follower then rotates by ``phi`` about the pivot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from valveid.errors import GeometryError


@dataclass(frozen=True)
class FollowerGeometry:
    """Kinematic dimensions of the finger follower (paper nomenclature in brackets).

    Parameters
    ----------
    pivot_x_m, pivot_y_m : float
        Pivot (tappet ball centre) position relative to the cam centre [Rab is its distance].
    pad_radius_m : float
        Radius of the follower's circular pad [Rf].
    pad_arm_m : float
        Distance from the pivot to the pad's centre of curvature [Rr].
    valve_end_x_m, valve_end_y_m : float
        Centre of curvature of the follower's valve end at the base pose.
    valve_end_radius_m : float
        Radius of that cylindrical valve end (contact on the flat valve tip).
    mass_center_x_m, mass_center_y_m : float
        Follower mass centre at the base pose.
    """

    pivot_x_m: float
    pivot_y_m: float
    pad_radius_m: float
    pad_arm_m: float
    valve_end_x_m: float
    valve_end_y_m: float
    valve_end_radius_m: float
    mass_center_x_m: float
    mass_center_y_m: float

    @property
    def pivot(self) -> np.ndarray:
        """Pivot position, metres."""
        return np.array([self.pivot_x_m, self.pivot_y_m])

    def pad_center_base(self, base_circle_radius_m: float) -> np.ndarray:
        """Pad centre at the base pose: on the arm circle, ``Rc + Rf`` from the cam centre."""
        p = self.pivot
        r1 = base_circle_radius_m + self.pad_radius_m
        r2 = self.pad_arm_m
        d = float(np.hypot(*p))
        if not abs(r1 - r2) < d < r1 + r2:
            raise GeometryError(
                f"pad arm {r2 * 1e3:.4g} mm from a pivot {d * 1e3:.4g} mm from the cam centre "
                f"cannot reach the base circle offset by the pad radius ({r1 * 1e3:.4g} mm)"
            )
        a = (r1**2 - r2**2 + d**2) / (2.0 * d)
        h = np.sqrt(r1**2 - a**2)
        mid = p * a / d
        perp = np.array([-p[1], p[0]]) / d
        candidates = (mid + h * perp, mid - h * perp)
        return max(candidates, key=lambda c: c[1])

    def rotate(self, point: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions of a base-pose follower point after rotations ``phi`` about the pivot."""
        rel = np.asarray(point) - self.pivot
        c, s = np.cos(phi), np.sin(phi)
        return (
            self.pivot_x_m + c * rel[0] - s * rel[1],
            self.pivot_y_m + s * rel[0] + c * rel[1],
        )
