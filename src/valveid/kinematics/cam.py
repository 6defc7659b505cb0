"""Cam shape from a flat-follower lift table (paper Eq. 7).

The lift table gives the lift ``S(theta)`` of a flat-faced follower over one camshaft
revolution. A periodic cubic spline through it gives ``S'`` and ``S''``. In the cam's own frame
the profile point whose outward normal points at angle ``psi`` is (Eq. 7)::

    X = (Rc + S) cos(psi) - S' sin(psi)
    Y = (Rc + S) sin(psi) + S' cos(psi)

so ``h(psi) = Rc + S(psi)`` is the support function of the cam, and the profile's radius of
curvature is ``rho = Rc + S + S''``. A flat-follower lift is only realisable by a convex cam,
``rho > 0`` everywhere; :class:`CamProfile` refuses a table that breaks this.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from valveid.errors import GeometryError

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class CamProfile:
    """A cam defined by its flat-follower lift over one revolution.

    Parameters
    ----------
    angle_rad : numpy.ndarray
        Strictly increasing cam angles covering less than one revolution (the point at
        ``angle_rad[0] + 2 pi`` is implied by periodicity).
    lift_m : numpy.ndarray
        Flat-follower lift ``S`` at each angle, metres, zero on the base circle.
    base_circle_radius_m : float
        Base-circle radius ``Rc``, metres.
    name : str
        Where the table came from, for reports.
    """

    angle_rad: np.ndarray
    lift_m: np.ndarray
    base_circle_radius_m: float
    name: str = "cam"
    _spline: CubicSpline = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        angle = np.asarray(self.angle_rad, dtype=float)
        lift = np.asarray(self.lift_m, dtype=float)
        knots = np.append(angle, angle[0] + TWO_PI)
        values = np.append(lift, lift[0])
        object.__setattr__(self, "angle_rad", angle)
        object.__setattr__(self, "lift_m", lift)
        object.__setattr__(self, "_spline", CubicSpline(knots, values, bc_type="periodic"))
        rho = self.radius_of_curvature(self._dense_angles())
        if np.min(rho) <= 0.0:
            worst = self._dense_angles()[np.argmin(rho)]
            raise GeometryError(
                f"cam '{self.name}': the lift table gives a non-convex cam (radius of curvature "
                f"{np.min(rho) * 1e3:.3f} mm at cam angle {np.degrees(worst):.2f} deg); a flat "
                "follower cannot follow it: reduce the lift acceleration or enlarge the base circle"
            )

    def _dense_angles(self, per_degree: int = 4) -> np.ndarray:
        return self.angle_rad[0] + np.linspace(0.0, TWO_PI, 360 * per_degree, endpoint=False)

    def _wrap(self, angle: np.ndarray | float) -> np.ndarray:
        a0 = self.angle_rad[0]
        return a0 + np.mod(np.asarray(angle, dtype=float) - a0, TWO_PI)

    def lift(self, angle: np.ndarray | float, derivative: int = 0) -> np.ndarray:
        """Flat-follower lift ``S`` (m) or its derivative in m/rad^k at cam angle (rad)."""
        return self._spline(self._wrap(angle), derivative)

    def support(self, psi: np.ndarray | float) -> np.ndarray:
        """Support function ``h(psi) = Rc + S(psi)`` in metres."""
        return self.base_circle_radius_m + self.lift(psi)

    def radius_of_curvature(self, psi: np.ndarray | float) -> np.ndarray:
        """Profile radius of curvature ``Rc + S + S''`` (m) at normal angle ``psi``."""
        return self.base_circle_radius_m + self.lift(psi) + self.lift(psi, 2)

    def profile(self, psi: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Cam profile points of Eq. 7 in the cam frame, metres."""
        psi = np.asarray(psi, dtype=float)
        h = self.support(psi)
        dh = self.lift(psi, 1)
        c, s = np.cos(psi), np.sin(psi)
        return h * c - dh * s, h * s + dh * c

    @property
    def peak_lift_m(self) -> float:
        """Largest flat-follower lift of the table, metres."""
        return float(np.max(self.lift_m))

    @property
    def nose_angle_rad(self) -> float:
        """Cam angle of peak lift."""
        return float(self.angle_rad[np.argmax(self.lift_m)])

    def base_circle_middle_rad(self) -> float:
        """The cam angle farthest (in angle) from any lifted point: where a simulation starts."""
        lifted = self.angle_rad[self.lift_m > 1e-9]
        if lifted.size == 0:
            return float(self.angle_rad[0])
        grid = self._dense_angles()
        gap = np.abs(np.angle(np.exp(1j * (grid[:, None] - lifted[None, :]))))
        return float(grid[np.argmax(gap.min(axis=1))])
