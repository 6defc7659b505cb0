"""Contact stiffness from Hertz theory, linearised over a force range (paper section 2.1).

The paper computes each contact's Hertz load-deflection curve over "the proper range of
contact forces" and fits a straight line by least squares (Roark and Young 1976). valveid does
the same: it samples the force uniformly over ``[f_min, f_max]``, computes the approach
``delta(F)`` and returns the slope of the least-squares line ``F = k delta + b``, which is the
incremental stiffness the lumped model uses about its preloaded state.

* Internal contact of two spheres (tappet ball in the follower socket): point contact with
  ``1/R = 1/R_ball - 1/R_socket``, ``delta = (9 F^2 / (16 R E*^2))^(1/3)``.
* Two cylinders with parallel axes (cam on follower pad) and a cylinder on a plane (follower
  end on the valve tip): line contact of length ``b``, Johnson (Contact Mechanics, 1985, eq.
  5.36), approach of each body measured from its axis
  ``delta = F/(pi b) sum_i (1 - nu_i^2)/E_i (2 ln(4 R_i / a) - 1)``, half width
  ``a = sqrt(4 F R / (pi b E*))``. A flat body has no axis: its approach is measured at a depth
  ``R_i`` equal to the reference depth given for it (the valve tip: its stem radius).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_SAMPLES = 200


@dataclass(frozen=True)
class Material:
    """Elastic constants of a contact body."""

    youngs_modulus_pa: float
    poisson_ratio: float

    @property
    def compliance(self) -> float:
        """``(1 - nu^2) / E``, 1/Pa."""
        return (1.0 - self.poisson_ratio**2) / self.youngs_modulus_pa


def _linear_fit_slope(force: np.ndarray, delta: np.ndarray) -> float:
    slope, _ = np.polyfit(delta, force, 1)
    return float(slope)


def sphere_in_socket_approach(
    force: np.ndarray, ball_radius: float, socket_radius: float, m1: Material, m2: Material
) -> np.ndarray:
    """Approach (m) of a ball of radius ``ball_radius`` in a spherical socket."""
    r = 1.0 / (1.0 / ball_radius - 1.0 / socket_radius)
    e_star = 1.0 / (m1.compliance + m2.compliance)
    return (9.0 * force**2 / (16.0 * r * e_star**2)) ** (1.0 / 3.0)


def line_contact_approach(
    force: np.ndarray,
    radii: tuple[float, float],
    length: float,
    m1: Material,
    m2: Material,
    *,
    flat_second: bool = False,
) -> np.ndarray:
    """Approach (m) of two cylinders (or a cylinder on a flat) over contact length ``length``.

    Parameters
    ----------
    radii : tuple of float
        Radii of the two bodies; with ``flat_second`` the second is the flat's reference depth.
    """
    r1, r2 = radii
    r_eff = r1 if flat_second else 1.0 / (1.0 / r1 + 1.0 / r2)
    e_star = 1.0 / (m1.compliance + m2.compliance)
    a = np.sqrt(4.0 * force * r_eff / (np.pi * length * e_star))
    body = m1.compliance * (2.0 * np.log(4.0 * r1 / a) - 1.0)
    body = body + m2.compliance * (2.0 * np.log(4.0 * r2 / a) - 1.0)
    return force / (np.pi * length) * body


def fitted_stiffness(approach, f_min: float, f_max: float, **kwargs) -> float:
    """Least-squares stiffness (N/m) of an approach function over ``[f_min, f_max]`` newtons.

    Parameters
    ----------
    approach : callable
        ``approach(force, **kwargs)`` returning the approach in metres.
    f_min, f_max : float
        Force range of the fit.
    """
    force = np.linspace(f_min, f_max, _SAMPLES)
    return _linear_fit_slope(force, approach(force, **kwargs))
