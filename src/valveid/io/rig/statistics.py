"""Channels resampled per cycle, their ensemble mean, and what the cycle-to-cycle spread is made of.

:func:`resample_cycles` puts a channel on the cam-angle grid of each cycle (linear
interpolation at the grid angles' times). :func:`cycle_statistics` gives the ensemble mean
(the record), the cycle-to-cycle standard deviation at each angle, and, where the mean has an
event to lean on, a :class:`CycleModel` that separates the spread into its sources. Each
cycle ``c`` is modelled as the mean ``m`` moved by a cycle offset, gain and phase,
``y_c(a) = o_c + (1 + g_c) m(a + p_c) + e_c(a)``, to first order
``y_c - m = o_c + g_c m + p_c m' + e_c`` (least squares per cycle). The variance of what is
left, ``e``, is split by least squares over every cycle and angle into white sensor noise
(``sigma_s^2 q``, with ``q = (1 - f)^2 + f^2`` the variance that linear interpolation at
fraction ``f`` between two samples keeps) and an angle noise within the cycle
(``sigma_a^2 m'^2``: edge timing, torsion). :func:`sensor_noise` estimates the white noise
independently from the raw samples' second differences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from valveid.io.rig.angle import AngleBase

__all__ = ["CycleModel", "CycleStats", "cycle_statistics", "resample_cycles", "sensor_noise"]

MODEL_MIN_CYCLES = 4
"""Fewest cycles for the offset / gain / phase model."""
MODEL_MIN_EVENT = 20.0
"""The mean's range must exceed this many residual standard deviations for the model."""


@dataclass(frozen=True, eq=False)
class CycleModel:
    """A channel's cycle-to-cycle spread separated into its sources.

    Attributes
    ----------
    offset : numpy.ndarray
        Per-cycle offset from the mean, in the channel's unit.
    gain : numpy.ndarray
        Per-cycle gain deviation (relative, 0.01 = 1 %).
    phase_deg : numpy.ndarray
        Per-cycle angle shift, cam degrees (``y_c(a) ~ m(a + phase)``).
    angle_noise_deg : float
        Standard deviation of an angle error that changes within the cycle, cam degrees.
    sensor_noise : float
        White noise of the raw samples, from the cycles' residual (the interpolation's
        averaging taken out), in the channel's unit.
    residual_std : float
        Root-mean-square residual of the resampled values after offset, gain and phase.
    """

    offset: np.ndarray
    gain: np.ndarray
    phase_deg: np.ndarray
    angle_noise_deg: float
    sensor_noise: float
    residual_std: float


@dataclass(frozen=True, eq=False)
class CycleStats:
    """Ensemble statistics of one channel over the cycles of a step.

    Attributes
    ----------
    mean : numpy.ndarray
        Ensemble mean at each grid angle (the record).
    std : numpy.ndarray
        Cycle-to-cycle standard deviation at each grid angle (``ddof=1``).
    n_cycles : int
    model : CycleModel or None
        The spread's sources, where the data allow (:data:`MODEL_MIN_CYCLES`,
        :data:`MODEL_MIN_EVENT`); None otherwise.
    """

    mean: np.ndarray
    std: np.ndarray
    n_cycles: int
    model: CycleModel | None = None

    @property
    def spread(self) -> float:
        """Median over angle of ``std``: the typical cycle-to-cycle spread of one cycle's values.

        It holds every source at once: sensor noise (lowered by interpolation), per-cycle
        offset, gain and phase, and angle noise (raised on the flanks).
        """
        return float(np.median(self.std))

    @property
    def mean_stderr(self) -> float:
        """Median over angle of the ensemble mean's standard error, ``std / sqrt(n_cycles)``."""
        return self.spread / math.sqrt(self.n_cycles)


def resample_cycles(
    base: AngleBase,
    time_s: np.ndarray,
    values: np.ndarray,
    start_angle_deg: np.ndarray,
    grid_offset_deg: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Resample a channel onto ``start + grid_offset`` for each cycle (numpy.interp).

    Each grid angle is turned into its time on the angle base (the inverse of
    :meth:`AngleBase.angle_at`), and the channel is interpolated linearly there.

    Parameters
    ----------
    base : AngleBase
    time_s, values : numpy.ndarray
        The channel's samples.
    start_angle_deg : numpy.ndarray
        Unwrapped start angle of each cycle.
    grid_offset_deg : numpy.ndarray
        Grid within a cycle, e.g. ``arange(0, 360, 0.5)``.

    Returns
    -------
    values : numpy.ndarray
        Shape ``(cycles, grid)``; NaN where the angle base or the samples do not cover it.
    variance_factor : numpy.ndarray
        The same shape: ``(1 - f)^2 + f^2`` for interpolation at fraction ``f`` between two
        samples, the share of white noise variance each value keeps.
    """
    grid = np.asarray(start_angle_deg, dtype=float)[:, None] + grid_offset_deg[None, :]
    when = base.time_at(grid.ravel())
    out = np.interp(when, time_s, values, left=np.nan, right=np.nan)
    out[~np.isfinite(when)] = np.nan
    i = np.clip(np.searchsorted(time_s, when) - 1, 0, time_s.size - 2)
    frac = np.clip((when - time_s[i]) / (time_s[i + 1] - time_s[i]), 0.0, 1.0)
    factor = (1.0 - frac) ** 2 + frac**2
    return out.reshape(grid.shape), factor.reshape(grid.shape)


def cycle_statistics(
    matrix: np.ndarray, grid_step_deg: float, variance_factor: np.ndarray | None = None
) -> CycleStats:
    """Ensemble mean, cycle-to-cycle standard deviation per angle, and the spread's sources.

    Parameters
    ----------
    matrix : numpy.ndarray
        Shape ``(cycles, grid)``, at least two cycles, finite; the grid spans one revolution.
    grid_step_deg : float
        Grid step, degrees (for the phase's slope).
    variance_factor : numpy.ndarray, optional
        From :func:`resample_cycles`; None: every value keeps the whole noise variance.
    """
    n, size = matrix.shape
    if n < 2:
        raise ValueError(f"cycle_statistics needs at least 2 cycles, got {n}")
    mean = matrix.mean(axis=0)
    std = matrix.std(axis=0, ddof=1)
    factor = np.ones_like(matrix) if variance_factor is None else variance_factor
    model = _cycle_model(matrix, mean, grid_step_deg, factor) if n >= MODEL_MIN_CYCLES else None
    return CycleStats(mean, std, n, model)


def _cycle_model(
    matrix: np.ndarray, mean: np.ndarray, step: float, factor: np.ndarray
) -> CycleModel | None:
    n, size = matrix.shape
    slope = (np.roll(mean, -1) - np.roll(mean, 1)) / (2.0 * step)
    design = np.column_stack([np.ones(size), mean, slope])
    deviation = (matrix - mean).T
    coef = np.linalg.pinv(design) @ deviation
    residual = (deviation - design @ coef).T
    unbias = n / (n - 1) * size / (size - design.shape[1])
    square = residual**2 * unbias
    residual_std = math.sqrt(float(np.mean(square)))
    if not np.ptp(mean) > MODEL_MIN_EVENT * residual_std:
        return None
    sources = np.column_stack([factor.ravel(), np.broadcast_to(slope**2, square.shape).ravel()])
    variances = _non_negative_lstsq(sources, square.ravel())
    return CycleModel(
        offset=coef[0],
        gain=coef[1],
        phase_deg=coef[2],
        angle_noise_deg=math.sqrt(variances[1]),
        sensor_noise=math.sqrt(variances[0]),
        residual_std=residual_std,
    )


def _non_negative_lstsq(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least squares for two non-negative unknowns (two variances): exact, by cases."""
    gram, rhs = a.T @ a, a.T @ b
    x = np.linalg.solve(gram, rhs)
    if np.all(x >= 0.0):
        return x
    alone = np.maximum(rhs / np.diag(gram), 0.0)  # each unknown with the other at zero
    first = np.array([alone[0], 0.0])
    second = np.array([0.0, alone[1]])
    cost = [float(np.sum((a @ c - b) ** 2)) for c in (first, second)]
    return first if cost[0] <= cost[1] else second


def sensor_noise(values: np.ndarray) -> float:
    """Noise of raw samples from their second differences (robust, MAD-based).

    For a signal that is smooth on the scale of a few samples, the second difference
    ``v[i-1] - 2 v[i] + v[i+1]`` is white noise times ``sqrt(6)``.
    """
    v = np.asarray(values, dtype=float)
    if v.size < 3:
        return math.nan
    d = v[:-2] - 2.0 * v[1:-1] + v[2:]
    mad = float(np.median(np.abs(d - np.median(d))))
    return 1.4826 * mad / math.sqrt(6.0)
