"""Whole cam revolutions of an angle base, their speeds and their within-revolution speed.

:func:`split_cycles` cuts an :class:`~valveid.io.rig.angle.AngleBase` into revolutions
``[grid_start_deg + 360 k, grid_start_deg + 360 (k + 1)]`` and gives each its mean camshaft
speed (60 s over its duration).

The **within-revolution speed variation** comes from a smoothed speed estimate, not from
differences of pulse times (which edge-timing noise inflates). Per revolution, with
``u = (angle - start) / 360``:

- encoder of at least :data:`MIN_SPEED_SAMPLES` pulses a revolution: the pulse times are
  fitted by least squares with
  ``t(u) = c0 + c1 u + c2 u^2 + sum_k a_k cos(2 pi k u) + b_k sin(2 pi k u)``, cam orders
  ``k = 1 .. SPEED_ORDERS``, each order kept only where it stands above the fit's noise
  (:data:`SIGNIFICANCE`); the speed relative to the revolution's mean is
  ``c1 / t_p'(u)`` with ``t_p`` the fit without the trend ``c2``;
- trigger with a speed channel of at least :data:`MIN_SPEED_SAMPLES` samples a revolution:
  the samples are fitted the same way (``s(u) = d0 + d1 u + Fourier terms``) and the
  relative speed is the Fourier part over the mean;
- a trigger alone, a slower speed channel or a coarser encoder cannot see it: NaN.

Per revolution the table holds the largest ``|relative speed - 1|`` and the angle error that
the smoothed speed implies for an angle linear in time between the angle source's pulses
(the angle's deviation from uniform rotation, less its linear interpolation between pulses):
a few thousandths of a degree for a 360-pulse encoder, the full ripple error for a trigger.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from valveid.io.rig.angle import AngleBase

__all__ = [
    "FINE_POINTS",
    "MIN_SPEED_SAMPLES",
    "SPEED_ORDERS",
    "CycleTable",
    "interpolation_error_deg",
    "relative_speed",
    "split_cycles",
    "step_speed",
]

SPEED_ORDERS = 8
"""Highest cam order of the smoothed within-revolution speed."""
SIGNIFICANCE = 4.0
"""A cam order enters the smoothed speed when its amplitude exceeds this many standard errors
(the fit's residual says how large they are): noise on the pulse times stays out."""
MIN_SPEED_SAMPLES = 4 * SPEED_ORDERS + 4
"""Fewest pulses (encoder) or samples (speed channel) per revolution for the smoothed speed
to reach cam order :data:`SPEED_ORDERS`; with fewer it is not measured at all."""
FINE_POINTS = 1441
"""Angles per revolution (both ends included) at which the smoothed speed is evaluated."""


@dataclass(frozen=True, eq=False)
class CycleTable:
    """Whole cam revolutions found in one or more angle bases.

    Attributes
    ----------
    start_angle_deg : numpy.ndarray
        Unwrapped cam angle where each cycle starts (``grid_start_deg + 360 k``).
    start_s, end_s : numpy.ndarray
        Start and end time of each cycle, s.
    cam_rpm : numpy.ndarray
        Mean camshaft speed of each cycle, rev/min.
    speed_variation : numpy.ndarray
        Largest relative deviation of the smoothed speed within the cycle from its mean;
        NaN where the angle source cannot measure it.
    interpolation_error_deg : numpy.ndarray
        Angle error that speed variation implies for the angle source's interpolation
        between its pulses, cam degrees; NaN where it is not measured.
    piece : numpy.ndarray
        Which angle base (continuous span of the angle channels) each cycle is in.
    speed_fourier : numpy.ndarray
        Shape ``(cycles, 2 SPEED_ORDERS)``: the smoothed speed's Fourier coefficients (cosines
        of orders 1 to ``SPEED_ORDERS``, then sines), relative to the revolution's mean, of
        the time per angle (``speed_form = "slowness"``: an encoder) or of the speed itself
        (``"speed"``: a speed channel); NaN where not measured. :func:`relative_speed`
        evaluates them.
    pulse_deg, pulse_phase_deg : numpy.ndarray
        Spacing of the pulses the angle is interpolated between, and where one falls from
        the cycle's start, cam degrees (for :func:`interpolation_error_deg`).
    """

    start_angle_deg: np.ndarray
    start_s: np.ndarray
    end_s: np.ndarray
    cam_rpm: np.ndarray
    speed_variation: np.ndarray
    interpolation_error_deg: np.ndarray
    piece: np.ndarray
    speed_fourier: np.ndarray
    pulse_deg: np.ndarray
    pulse_phase_deg: np.ndarray
    speed_form: str = "slowness"

    def __len__(self) -> int:
        return int(self.cam_rpm.size)

    def take(self, which: np.ndarray) -> CycleTable:
        """The cycles ``which`` (indices or a boolean mask), in that order."""
        return CycleTable(*(getattr(self, f)[which] for f in _FIELDS), self.speed_form)

    @staticmethod
    def concatenate(tables: list[CycleTable]) -> CycleTable:
        """Tables joined in the order given."""
        if not tables:
            empty = np.empty(0)
            coef = np.empty((0, 2 * SPEED_ORDERS))
            return CycleTable(*(empty,) * 6, np.empty(0, dtype=int), coef, empty, empty)
        forms = {t.speed_form for t in tables}
        if len(forms) > 1:
            raise ValueError(f"cycle tables of different speed forms: {sorted(forms)}")
        joined = (np.concatenate([getattr(t, f) for t in tables]) for f in _FIELDS)
        return CycleTable(*joined, forms.pop())


_FIELDS = (
    "start_angle_deg",
    "start_s",
    "end_s",
    "cam_rpm",
    "speed_variation",
    "interpolation_error_deg",
    "piece",
    "speed_fourier",
    "pulse_deg",
    "pulse_phase_deg",
)
_FINE_U = np.linspace(0.0, 1.0, FINE_POINTS)


def relative_speed(coef: np.ndarray, form: str) -> np.ndarray:
    """Speed over its revolution mean at ``FINE_POINTS`` angles of a revolution.

    Parameters
    ----------
    coef : numpy.ndarray
        ``2 SPEED_ORDERS`` Fourier coefficients (:attr:`CycleTable.speed_fourier`).
    form : {"slowness", "speed"}
        Whether they describe the time per angle or the speed.
    """
    series = _fourier(_FINE_U, SPEED_ORDERS) @ coef
    return 1.0 / (1.0 + series) if form == "slowness" else 1.0 + series


def split_cycles(
    base: AngleBase,
    grid_start_deg: float,
    *,
    piece: int = 0,
    speed_time_s: np.ndarray | None = None,
    speed: np.ndarray | None = None,
) -> CycleTable:
    """Whole cam revolutions ``[grid_start_deg + 360 k, grid_start_deg + 360 (k + 1)]``.

    Parameters
    ----------
    base : AngleBase
    grid_start_deg : float
        Where cycles start (any whole-revolution shift of it gives the same cycles).
    piece : int
        Stored in :attr:`CycleTable.piece`.
    speed_time_s, speed : numpy.ndarray, optional
        A speed channel (any unit proportional to the speed), for a trigger's
        within-revolution speed.

    Returns
    -------
    CycleTable
        Possibly empty, when the knots span less than one revolution.
    """
    first, last = base.knot_angle_deg[0], base.knot_angle_deg[-1]
    k0 = math.ceil((first - grid_start_deg) / 360.0 - 1e-9)
    start0 = grid_start_deg + 360.0 * k0
    n = max(0, math.floor((last - start0) / 360.0 + 1e-9))
    starts = start0 + 360.0 * np.arange(n)
    t0, t1 = base.time_at(starts), base.time_at(starts + 360.0)
    rpm = 60.0 / (t1 - t0)
    coef = np.full((n, 2 * SPEED_ORDERS), np.nan)
    form = "speed" if base.source == "trigger" else "slowness"
    if n and base.source == "encoder":
        coef = _encoder_speed(base, starts)
    elif n and speed is not None:
        coef = _channel_speed(base, starts, t0, t1, speed_time_s, speed)
    pulse_deg = np.full(n, base.deg_per_pulse)
    if base.source == "trigger" and speed is not None and n:
        # the angle follows the speed channel: its samples are the pulses that count
        pulse_deg = 360.0 * float(np.median(np.diff(speed_time_s))) / (t1 - t0)
    phase = base.knot_angle_deg[0] - starts
    variation, error = np.full(n, np.nan), np.full(n, np.nan)
    for j in range(n):
        if np.all(np.isfinite(coef[j])):
            rel = relative_speed(coef[j], form)
            variation[j] = np.max(np.abs(rel - 1.0))
            error[j] = interpolation_error_deg(rel, pulse_deg[j], phase[j])
    return CycleTable(
        starts,
        t0,
        t1,
        rpm,
        variation,
        error,
        np.full(n, piece, dtype=int),
        coef,
        pulse_deg,
        phase,
        form,
    )


def step_speed(cycles: CycleTable, which: np.ndarray) -> tuple[float, float]:
    """Speed variation and implied angle error of the mean revolution of cycles ``which``.

    The smoothed speed's coefficients are averaged over the cycles first, which keeps what
    is locked to the cam angle (ripple at cam orders) and averages the edge-timing noise
    away.

    Returns
    -------
    variation : float
        Largest ``|relative speed - 1|`` of the mean revolution; NaN where not measured.
    error_deg : float
        :func:`interpolation_error_deg` of it, at the cycles' median pulse spacing.
    """
    coef = np.mean(cycles.speed_fourier[which], axis=0)
    if not np.all(np.isfinite(coef)):
        return math.nan, math.nan
    mean = relative_speed(coef, cycles.speed_form)
    pulse = float(np.median(cycles.pulse_deg[which]))
    phase = float(cycles.pulse_phase_deg[which][0])
    return float(np.max(np.abs(mean - 1.0))), interpolation_error_deg(mean, pulse, phase)


def _fourier(u: np.ndarray, orders: int) -> np.ndarray:
    k = np.arange(1, orders + 1)
    phase = 2.0 * np.pi * np.multiply.outer(u, k)
    return np.concatenate([np.cos(phase), np.sin(phase)], axis=-1)


def _fit(design: np.ndarray, data: np.ndarray, orders: int) -> np.ndarray:
    """Least squares with the last ``2 orders`` columns Fourier terms; orders not above noise
    (amplitude below :data:`SIGNIFICANCE` standard errors) are set to zero.

    ``data`` has one column per cycle; so has the result.
    """
    coef = np.linalg.solve(design.T @ design, design.T @ data)  # well conditioned, small
    residual = data - design @ coef
    n, p = design.shape
    sigma = np.sqrt(np.sum(residual**2, axis=0) / max(n - p, 1) * 2.0 / n)
    a, b = coef[p - 2 * orders : p - orders], coef[p - orders :]
    quiet = np.hypot(a, b) < SIGNIFICANCE * sigma
    coef[p - 2 * orders : p - orders][quiet] = 0.0
    coef[p - orders :][quiet] = 0.0
    return coef


def _encoder_speed(base: AngleBase, starts: np.ndarray) -> np.ndarray:
    """Fourier coefficients of every cycle's relative time per angle, from the pulse times."""
    step = base.deg_per_pulse
    per_rev = round(360.0 / step)
    orders = SPEED_ORDERS
    if per_rev < MIN_SPEED_SAMPLES:
        return np.full((starts.size, 2 * SPEED_ORDERS), np.nan)
    first = np.ceil((starts - base.knot_angle_deg[0]) / step - 1e-9).astype(int)
    count = min(per_rev + 1, base.knot_time_s.size - int(first.max()))
    index = first[:, None] + np.arange(count)[None, :]
    u = (base.knot_angle_deg[index[0]] - starts[0]) / 360.0  # the same in every cycle
    times = base.knot_time_s[index] - base.knot_time_s[index[:, :1]]
    design = np.column_stack([np.ones_like(u), u, u**2, _fourier(u, orders)])
    coef = _fit(design, times.T, orders)  # (3 + 2 K, cycles)
    k = np.arange(1, orders + 1)[:, None]
    a, b = coef[3 : 3 + orders], coef[3 + orders :]
    c1 = coef[1][None, :]
    # time per angle over its mean: 1 + sum (2 pi k b / c1) cos - (2 pi k a / c1) sin
    return np.concatenate([2 * np.pi * k * b / c1, -2 * np.pi * k * a / c1]).T


def _channel_speed(
    base: AngleBase,
    starts: np.ndarray,
    t0: np.ndarray,
    t1: np.ndarray,
    time_s: np.ndarray,
    speed: np.ndarray,
) -> np.ndarray:
    """Fourier coefficients of every cycle's relative speed, from a fit of a speed channel."""
    out = np.full((starts.size, 2 * SPEED_ORDERS), np.nan)
    lo, hi = np.searchsorted(time_s, t0), np.searchsorted(time_s, t1, side="right")
    for j in range(starts.size):
        if hi[j] - lo[j] < MIN_SPEED_SAMPLES:
            continue
        t = time_s[lo[j] : hi[j]]
        u = (base.angle_at(t) - starts[j]) / 360.0
        design = np.column_stack([np.ones_like(u), u, _fourier(u, SPEED_ORDERS)])
        coef = _fit(design, speed[lo[j] : hi[j]][:, None], SPEED_ORDERS)[:, 0]
        out[j] = coef[2:] / (coef[0] + 0.5 * coef[1])
    return out


def interpolation_error_deg(relative: np.ndarray, pulse_deg: float, phase_deg: float) -> float:
    """Angle error of linear interpolation between pulses, for a within-revolution speed.

    Parameters
    ----------
    relative : numpy.ndarray
        Speed over its revolution mean on ``FINE_POINTS`` evenly spaced points of the
        revolution (NaN: not known).
    pulse_deg : float
        Cam degrees between the pulses the angle is measured at.
    phase_deg : float
        Where a pulse falls, degrees from the revolution's start (any pulse).

    Returns
    -------
    float
        Largest ``|deviation - its linear interpolation between pulses|``, where the
        deviation is the angle's departure from uniform rotation,
        ``360 * integral(1 - mean_speed / speed) du``; NaN when ``relative`` is not known.
    """
    if not np.all(np.isfinite(relative)):
        return math.nan
    u = np.linspace(0.0, 1.0, relative.size)
    du = u[1] - u[0]
    slowness = 1.0 / relative  # time per angle over its mean: integrates to one
    slowness /= np.sum(0.5 * (slowness[1:] + slowness[:-1])) * du
    deviation = 360.0 * np.r_[0.0, np.cumsum(1.0 - 0.5 * (slowness[1:] + slowness[:-1])) * du]
    # periodic: extend one revolution each side so the pulses around every point are there
    uu = np.r_[u[:-1] - 1.0, u[:-1], u + 1.0]
    dd = np.r_[deviation[:-1], deviation[:-1], deviation]
    pulses = (phase_deg % pulse_deg) / 360.0 + np.arange(-1.0, 2.0 + 1e-12, pulse_deg / 360.0)
    at_pulses = np.interp(pulses, uu, dd)
    return float(np.max(np.abs(deviation - np.interp(u, pulses, at_pulses))))
