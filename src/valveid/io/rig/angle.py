"""Time to cam angle: encoder or trigger pulses -> cycles -> speed steps -> cycle statistics.

The steps, each a pure function of arrays:

1. :func:`rising_edges` / :func:`counter_edges`: pulse times from a sampled pulse train (the
   level crossing, interpolated between samples) or from a pulse-count channel (each step up;
   an edge is put midway between the two samples, several evenly when the count jumps).
2. :func:`encoder_angle` / :func:`trigger_angle`: an :class:`AngleBase`, the unwrapped cam
   angle at each pulse. An encoder's A edges are counted from the edge nearest the first index
   pulse (which is at ``angle_at_index_deg``), and every index interval must hold exactly
   ``pulses_per_rev`` edges; angles in between are interpolated linearly in time between
   edges. A trigger gives one knot per revolution, so the angle is linear in time within it.
3. :func:`split_cycles`: whole cam revolutions from ``grid_start_deg``; per cycle the cam speed
   (360 deg over its duration) and, for an encoder, the within-revolution speed variation:
   the largest relative deviation of the speed over windows of about 10 degrees from the
   cycle's mean speed.
4. :func:`speed_steps`: consecutive cycles whose speed is within ``tolerance`` of the running
   median form a step (an isolated outlier between two in-band cycles stays in the step);
   cycles more than ``tolerance`` from the step's median are dropped.
5. :func:`resample_cycles` and :func:`cycle_statistics`: each channel on a uniform grid per
   cycle (:func:`numpy.interp` at the grid angles' times), then the ensemble mean and the
   cycle-to-cycle standard deviation at each angle, and their median as the noise level.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from valveid.errors import InputFileError

__all__ = [
    "AngleBase",
    "CycleStats",
    "CycleTable",
    "SpeedStep",
    "counter_edges",
    "cycle_statistics",
    "encoder_angle",
    "resample_cycles",
    "rising_edges",
    "sensor_noise",
    "speed_steps",
    "split_cycles",
    "trigger_angle",
]

logger = logging.getLogger(__name__)

_MEMORY = "<memory>"
SPEED_WINDOW_DEG = 10.0
"""Cam degrees over which the within-revolution speed is measured (rounded to whole pulses)."""


@dataclass(frozen=True, eq=False)
class AngleBase:
    """Unwrapped cam angle as a function of time, from pulse knots.

    Attributes
    ----------
    source : str
        ``"encoder"`` or ``"trigger"``.
    knot_time_s : numpy.ndarray
        Pulse times, s, increasing.
    knot_angle_deg : numpy.ndarray
        Unwrapped cam angle at each knot, degrees, increasing (the first index pulse is at
        ``angle_at_index_deg``).
    index_time_s : numpy.ndarray
        The index (or trigger) pulse times used.
    deg_per_pulse : float
        Cam degrees between knots.
    """

    source: str
    knot_time_s: np.ndarray
    knot_angle_deg: np.ndarray
    index_time_s: np.ndarray
    deg_per_pulse: float

    def angle_at(self, time_s: np.ndarray) -> np.ndarray:
        """Cam angle at ``time_s`` (linear between knots); NaN outside the knots."""
        return np.interp(time_s, self.knot_time_s, self.knot_angle_deg, left=np.nan, right=np.nan)

    def time_at(self, angle_deg: np.ndarray) -> np.ndarray:
        """Time at unwrapped cam angle ``angle_deg``; NaN outside the knots."""
        return np.interp(
            angle_deg, self.knot_angle_deg, self.knot_time_s, left=np.nan, right=np.nan
        )


@dataclass(frozen=True, eq=False)
class CycleTable:
    """Whole cam revolutions found in the angle base.

    Attributes
    ----------
    start_angle_deg : numpy.ndarray
        Unwrapped cam angle where each cycle starts (``grid_start_deg + 360 k``).
    start_s, end_s : numpy.ndarray
        Start and end time of each cycle, s.
    cam_rpm : numpy.ndarray
        Mean camshaft speed of each cycle, rev/min.
    speed_variation : numpy.ndarray
        Largest relative deviation of the speed within the cycle (over windows of about
        :data:`SPEED_WINDOW_DEG`) from its mean; NaN for a trigger.
    """

    start_angle_deg: np.ndarray
    start_s: np.ndarray
    end_s: np.ndarray
    cam_rpm: np.ndarray
    speed_variation: np.ndarray

    def __len__(self) -> int:
        return int(self.cam_rpm.size)


@dataclass(frozen=True, eq=False)
class SpeedStep:
    """Cycles at one nominal speed.

    Attributes
    ----------
    cycles : numpy.ndarray
        Indices (into the CycleTable) of every cycle grouped into the step.
    kept : numpy.ndarray
        Those within the tolerance of ``nominal_rpm``.
    dropped : numpy.ndarray
        Those beyond it.
    nominal_rpm : float
        Median speed of the step's cycles, rev/min.
    """

    cycles: np.ndarray
    kept: np.ndarray
    dropped: np.ndarray
    nominal_rpm: float


@dataclass(frozen=True, eq=False)
class CycleStats:
    """Ensemble statistics of one channel over the cycles of a step.

    Attributes
    ----------
    mean : numpy.ndarray
        Ensemble mean at each grid angle.
    std : numpy.ndarray
        Cycle-to-cycle standard deviation at each grid angle (``ddof=1``).
    noise : float
        Median of ``std``: the noise level of one cycle's resampled values.
    n_cycles : int
    """

    mean: np.ndarray
    std: np.ndarray
    noise: float
    n_cycles: int

    @property
    def noise_of_mean(self) -> float:
        """Noise of the ensemble mean: ``noise / sqrt(n_cycles)``."""
        return self.noise / math.sqrt(self.n_cycles)


def rising_edges(
    time_s: np.ndarray,
    values: np.ndarray,
    *,
    threshold: float | None = None,
    path: str = _MEMORY,
    channel: str = "pulse",
) -> np.ndarray:
    """Times where a sampled pulse train rises through ``threshold``, interpolated.

    Parameters
    ----------
    time_s, values : numpy.ndarray
        The samples.
    threshold : float, optional
        Level of the edge; None: midway between the smallest and largest value.
    path, channel : str
        Named in errors.

    Returns
    -------
    numpy.ndarray
        Edge times, s. For an ideal 0/1 signal each edge lands midway between the last low
        and the first high sample, so the time error is at most half a sample period.

    Raises
    ------
    InputFileError
        If the channel never rises through the threshold (constant, or no pulse at all).
    """
    t = np.asarray(time_s, dtype=float)
    v = np.asarray(values, dtype=float)
    low, high = float(np.min(v)), float(np.max(v))
    level = 0.5 * (low + high) if threshold is None else float(threshold)
    below = v < level
    rise = np.flatnonzero(below[:-1] & ~below[1:])
    if rise.size == 0:
        why = "is constant" if low == high else f"never rises through {level:g}"
        msg = (
            f"channel {channel!r} {why} (values {low:g} to {high:g}); expected pulses: "
            "check the channel name, or set a threshold in the channel map"
        )
        raise InputFileError(path, msg)
    v0, v1 = v[rise], v[rise + 1]
    frac = (level - v0) / (v1 - v0)
    return t[rise] + frac * (t[rise + 1] - t[rise])


def counter_edges(
    time_s: np.ndarray, counts: np.ndarray, *, path: str = _MEMORY, channel: str = "counter"
) -> np.ndarray:
    """Edge times from a cumulative pulse-count channel.

    Each increase of the count puts its edges evenly inside the interval between the two
    samples (one edge: midway). A decreasing count is an error (reset or wrap-around counters
    are not supported: export the count unwrapped).

    Raises
    ------
    InputFileError
        If the count decreases, is not whole numbers, or never increases.
    """
    t = np.asarray(time_s, dtype=float)
    c = np.asarray(counts, dtype=float)
    rounded = np.round(c)
    if np.any(np.abs(c - rounded) > 1e-6):
        raise InputFileError(
            path,
            f"channel {channel!r}: counts are not whole numbers; "
            "expected a pulse count (or set signal = 'digital')",
        )
    step = np.diff(rounded).astype(np.int64)
    bad = np.flatnonzero(step < 0)
    if bad.size:
        msg = (
            f"channel {channel!r}: the count decreases at t = {t[bad[0] + 1]:.6g} s; "
            "expected a cumulative (never reset) pulse count"
        )
        raise InputFileError(path, msg)
    where = np.flatnonzero(step > 0)
    if where.size == 0:
        raise InputFileError(path, f"channel {channel!r}: the count never changes; expected pulses")
    n = step[where]
    rep = np.repeat(where, n)
    order = np.arange(rep.size) - np.repeat(np.cumsum(n) - n, n)  # 0..n-1 within each jump
    frac = (order + 0.5) / np.repeat(n, n)
    return t[rep] + frac * (t[rep + 1] - t[rep])


def encoder_angle(
    edge_time_s: np.ndarray,
    index_time_s: np.ndarray,
    *,
    pulses_per_rev: int,
    encoder_on: str = "camshaft",
    angle_at_index_deg: float = 0.0,
    path: str = _MEMORY,
    channel: str = "encoder",
    index_channel: str = "index",
) -> AngleBase:
    """Cam angle from encoder A edges and index pulses.

    The A edge nearest each index pulse is at ``angle_at_index_deg`` (plus whole index
    intervals); every interval between index pulses must hold exactly ``pulses_per_rev``
    edges. Only edges from the first to the last index pulse are used (their count is
    checked). On a crankshaft encoder an index interval is 180 cam degrees, and the first
    index pulse in the file is taken as the one at ``angle_at_index_deg``.

    Raises
    ------
    InputFileError
        Fewer than two index pulses, an index interval with a wrong number of edges (missing
        or extra pulses), or an index pulse with no encoder edge near it.
    """
    edges = np.asarray(edge_time_s, dtype=float)
    index = np.asarray(index_time_s, dtype=float)
    if edges.size < 2:
        msg = f"channel {channel!r}: {edges.size} encoder pulse(s); expected pulses_per_rev per rev"
        raise InputFileError(path, msg)
    if index.size < 2:
        found = "no index pulse" if index.size == 0 else "only one index pulse"
        msg = (
            f"index channel {index_channel!r}: {found}; expected one per revolution "
            "(at least two to count the encoder pulses between them)"
        )
        raise InputFileError(path, msg)
    nearest = np.clip(np.searchsorted(edges, index), 1, edges.size - 1)
    left_closer = (index - edges[nearest - 1]) < (edges[nearest] - index)
    k = np.where(left_closer, nearest - 1, nearest)
    gap = np.abs(edges[k] - index)
    period = np.median(np.diff(edges))
    far = np.flatnonzero(gap > 2.0 * period)
    if far.size:
        msg = (
            f"index pulse at t = {index[far[0]]:.6g} s has no {channel!r} edge within two "
            "pulse periods; expected the encoder to run through the whole record"
        )
        raise InputFileError(path, msg)
    counts = np.diff(k)
    bad = np.flatnonzero(counts != pulses_per_rev)
    if bad.size:
        j = bad[0]
        msg = (
            f"channel {channel!r}: {counts[j]} pulses between the index pulses at "
            f"t = {index[j]:.6g} s and {index[j + 1]:.6g} s ({index_channel!r}); expected "
            f"pulses_per_rev = {pulses_per_rev} (missed or extra pulses, or a wrong "
            "pulses_per_rev / threshold)"
        )
        raise InputFileError(path, msg)
    per_index = 360.0 if encoder_on == "camshaft" else 180.0
    dtheta = per_index / pulses_per_rev
    times = edges[k[0] : k[-1] + 1]
    angles = angle_at_index_deg + dtheta * np.arange(times.size)
    logger.debug(
        "encoder: %d index pulses, %d edges, %.6g cam deg/pulse", index.size, times.size, dtheta
    )
    return AngleBase("encoder", times, angles, index, dtheta)


def trigger_angle(
    trigger_time_s: np.ndarray,
    *,
    encoder_on: str = "camshaft",
    angle_at_index_deg: float = 0.0,
    path: str = _MEMORY,
    channel: str = "trigger",
) -> AngleBase:
    """Cam angle from a once-per-revolution trigger, linear in time between triggers.

    Raises
    ------
    InputFileError
        With fewer than two trigger pulses.
    """
    times = np.asarray(trigger_time_s, dtype=float)
    if times.size < 2:
        found = "no trigger pulse" if times.size == 0 else "only one trigger pulse"
        raise InputFileError(
            path, f"trigger channel {channel!r}: {found}; expected one per revolution"
        )
    per_index = 360.0 if encoder_on == "camshaft" else 180.0
    angles = angle_at_index_deg + per_index * np.arange(times.size)
    return AngleBase("trigger", times, angles, times, per_index)


def split_cycles(base: AngleBase, grid_start_deg: float) -> CycleTable:
    """Whole cam revolutions ``[grid_start_deg + 360 k, grid_start_deg + 360 (k + 1)]``.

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
    variation = np.full(n, np.nan)
    if base.source == "encoder" and n:
        window = max(1, round(SPEED_WINDOW_DEG / base.deg_per_pulse))
        for j in range(n):
            inside = np.flatnonzero(
                (base.knot_angle_deg >= starts[j] - 1e-9)
                & (base.knot_angle_deg <= starts[j] + 360.0 + 1e-9)
            )
            ts = base.knot_time_s[inside[::window]]
            if ts.size >= 3:
                speed = window * base.deg_per_pulse / np.diff(ts)  # deg/s
                mean = 360.0 / (t1[j] - t0[j])
                variation[j] = float(np.max(np.abs(speed / mean - 1.0)))
    return CycleTable(starts, t0, t1, rpm, variation)


def speed_steps(cam_rpm: np.ndarray, tolerance: float) -> list[SpeedStep]:
    """Group consecutive cycles into speed steps and drop those off their step's median.

    A cycle joins the current step when its speed is within ``tolerance`` (relative) of the
    median of the step so far, or when it is not but the next cycle is (an isolated outlier,
    dropped afterwards). Otherwise it starts a new step. In a ramp each cycle usually starts
    its own step; :func:`valveid.io.rig.importer.import_rig_file` skips steps with too few
    cycles.

    Parameters
    ----------
    cam_rpm : numpy.ndarray
        Speed of each cycle, in order.
    tolerance : float
        Relative speed band, e.g. 0.02.

    Returns
    -------
    list of SpeedStep
        In time order; every cycle is in exactly one step.
    """
    speeds = np.asarray(cam_rpm, dtype=float)
    if speeds.size == 0:
        return []

    def within(value: float, ref: float) -> bool:
        return abs(value - ref) <= tolerance * ref

    groups: list[list[int]] = [[0]]
    for r in range(1, speeds.size):
        current = groups[-1]
        ref = float(np.median(speeds[current]))
        if within(speeds[r], ref):
            current.append(r)
        elif len(current) >= 2 and r + 1 < speeds.size and within(speeds[r + 1], ref):
            current.append(r)  # an isolated outlier: kept in the step, dropped below
        else:
            groups.append([r])
    steps = []
    for group in groups:
        cycles = np.asarray(group)
        nominal = float(np.median(speeds[cycles]))
        ok = np.abs(speeds[cycles] - nominal) <= tolerance * nominal
        steps.append(SpeedStep(cycles, cycles[ok], cycles[~ok], nominal))
    return steps


def resample_cycles(
    base: AngleBase,
    time_s: np.ndarray,
    values: np.ndarray,
    start_angle_deg: np.ndarray,
    grid_offset_deg: np.ndarray,
) -> np.ndarray:
    """Resample a channel onto ``start + grid_offset`` for each cycle (numpy.interp).

    Each grid angle is turned into its time on the angle base (linear between pulses, the
    inverse of :meth:`AngleBase.angle_at`), and the channel is interpolated there; between
    two pulses this is the same as interpolating the values against the samples' angles.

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
    numpy.ndarray
        Shape ``(cycles, grid)``; NaN where the angle base or the samples do not cover it.
    """
    grid = np.asarray(start_angle_deg, dtype=float)[:, None] + grid_offset_deg[None, :]
    when = base.time_at(grid.ravel())
    out = np.interp(when, time_s, values, left=np.nan, right=np.nan)
    out[~np.isfinite(when)] = np.nan
    return out.reshape(grid.shape)


def cycle_statistics(matrix: np.ndarray) -> CycleStats:
    """Ensemble mean, cycle-to-cycle standard deviation per angle, and its median.

    Parameters
    ----------
    matrix : numpy.ndarray
        Shape ``(cycles, grid)``, at least two cycles, finite.
    """
    n = matrix.shape[0]
    if n < 2:
        raise ValueError(f"cycle_statistics needs at least 2 cycles, got {n}")
    mean = matrix.mean(axis=0)
    std = matrix.std(axis=0, ddof=1)
    return CycleStats(mean, std, float(np.median(std)), n)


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
