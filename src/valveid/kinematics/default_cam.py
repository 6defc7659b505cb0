"""The built-in cam: a symmetric production-style OHC cam for a finger follower.

The paper's lift table is not public, so valveid ships its own, designed the way production
cams for hydraulic-lash-adjuster finger followers are (Norton, *Cam Design and Manufacturing
Handbook*, ch. 9 and 12):

* an opening and a closing ramp of ``RAMP_DEG`` cam degrees each, rising as ``1 - cos`` to
  ``RAMP_HEIGHT_MM`` with zero acceleration where the main event takes over, so the lash
  adjuster's slack is taken up at a low, controlled velocity;
* a main event of ``2 * MAIN_HALF_DEG`` cam degrees whose acceleration is a short half-sine
  pulse on each flank (the first ``FLANK_FRACTION`` of the rise) and a long, lower
  quarter-sine of deceleration towards the nose: the asymmetric acceleration of production
  cams, continuous everywhere, with zero velocity and zero jerk at the nose;
* the nose at cam angle 0 deg, the table from -180 deg to 179.5 deg every 0.5 deg.

The flat-follower radius of curvature stays positive (about 5.8 mm at the nose on the 18 mm
base circle), as Eq. 7 requires. With the default rocker geometry this gives about 8.0 mm of
valve lift over a 156 deg cam event including ramps, the event of a production passenger-car
cam. Numbers are in mm and cam degrees, as on a cam drawing.
"""

from __future__ import annotations

import numpy as np

PEAK_LIFT_MM = 6.0
RAMP_HEIGHT_MM = 0.15
RAMP_DEG = 18.0
MAIN_HALF_DEG = 60.0
FLANK_FRACTION = 0.25
STEP_DEG = 0.5


def _main_event(u: np.ndarray, slope: float, u1: float) -> np.ndarray:
    """Normalised rise ``P(u)``, ``u`` from 0 (ramp end) to 1 (nose).

    ``P(0) = 0``, ``P'(0) = slope``, ``P''(0) = 0``, ``P(1) = 1``, ``P'(1) = 0``,
    ``P'''(1) = 0``, with ``P'' = A1 sin(pi u / u1)`` on ``[0, u1]`` and
    ``P'' = -A2 sin(pi v / 2)``, ``v = (u - u1) / (1 - u1)``, on ``[u1, 1]``.
    """
    w = 1.0 - u1
    a1 = (1.0 - slope * u1 - 2.0 * w * slope / np.pi) / (u1**2 / np.pi + 4.0 * w * u1 / np.pi**2)
    p_u1 = slope * u1 + a1 * u1**2 / np.pi
    dp_u1 = slope + 2.0 * a1 * u1 / np.pi
    a2 = dp_u1 * np.pi / (2.0 * w)
    v = (u - u1) / w
    flank = slope * u + a1 * (u1 / np.pi) * (u - (u1 / np.pi) * np.sin(np.pi * u / u1))
    nose = (
        p_u1
        + dp_u1 * w * v
        - a2 * (2.0 * w**2 / np.pi) * (v - (2.0 / np.pi) * np.sin(np.pi * v / 2.0))
    )
    return np.where(u <= u1, flank, nose)


def default_lift_table(
    *,
    peak_lift_mm: float = PEAK_LIFT_MM,
    ramp_height_mm: float = RAMP_HEIGHT_MM,
    ramp_deg: float = RAMP_DEG,
    main_half_deg: float = MAIN_HALF_DEG,
    flank_fraction: float = FLANK_FRACTION,
    step_deg: float = STEP_DEG,
) -> tuple[np.ndarray, np.ndarray]:
    """Return the built-in cam as ``(cam_angle_deg, flat_follower_lift_mm)``.

    Parameters
    ----------
    peak_lift_mm, ramp_height_mm, ramp_deg, main_half_deg, flank_fraction, step_deg : float
        Shape of the symmetric cam; the defaults are the documented built-in cam.

    Returns
    -------
    tuple of numpy.ndarray
        Angles from -180 deg (inclusive) to +180 deg (exclusive) and the lift at each.
    """
    angle = np.arange(-180.0, 180.0, step_deg)
    a = np.abs(angle)
    lift = np.zeros_like(angle)
    ramp_slope_mm_per_deg = ramp_height_mm * np.pi / (2.0 * ramp_deg)
    main = a <= main_half_deg
    u = 1.0 - a[main] / main_half_deg
    slope_u = ramp_slope_mm_per_deg * main_half_deg / (peak_lift_mm - ramp_height_mm)
    rise = _main_event(u, slope_u, flank_fraction)
    lift[main] = ramp_height_mm + (peak_lift_mm - ramp_height_mm) * rise
    ramp = (a > main_half_deg) & (a < main_half_deg + ramp_deg)
    psi = main_half_deg + ramp_deg - a[ramp]
    lift[ramp] = ramp_height_mm * (1.0 - np.cos(np.pi * psi / (2.0 * ramp_deg)))
    return angle, lift
