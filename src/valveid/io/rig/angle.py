"""Cam angle against time, from encoder or trigger pulses.

An :class:`AngleBase` holds the unwrapped cam angle at knots in time; between knots the angle
is linear in time.

- :func:`encoder_angle`: the knots are the encoder's A edges. They are counted from the edge
  nearest the first index pulse (which is at ``angle_at_index_deg``), and every index interval
  must hold exactly ``pulses_per_rev`` edges.
- :func:`trigger_angle`: one pulse per index interval (360 cam degrees on the camshaft, 180 on
  the crankshaft) fixes the angle only at the pulses. In between, the angle follows a **speed
  profile**: the speed estimated from the trigger periods (each period's mean speed at its
  middle, linear in between) or a speed channel's samples. Within each trigger interval the
  angle is the profile's integral scaled to the interval's exact angle, so every trigger keeps
  its angle and a ramp or a drift is followed. Speed variation within a revolution (ripple at
  cam orders) is invisible to one pulse per revolution and is followed only as far as a speed
  channel resolves it; docs/rig-import.md states the error it leaves.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from valveid.errors import InputFileError

__all__ = ["AngleBase", "encoder_angle", "trigger_angle"]

logger = logging.getLogger(__name__)

_MEMORY = "<memory>"
PROFILE_KNOTS_PER_INTERVAL = 72
"""Knots of a trigger angle per trigger interval (besides the speed samples), enough that the
angle between them is linear to far better than the edge timing."""


@dataclass(frozen=True, eq=False)
class AngleBase:
    """Unwrapped cam angle as a function of time, from pulse knots.

    Attributes
    ----------
    source : str
        ``"encoder"`` or ``"trigger"``.
    knot_time_s : numpy.ndarray
        Knot times, s, increasing.
    knot_angle_deg : numpy.ndarray
        Unwrapped cam angle at each knot, degrees, increasing (the first index pulse is at
        ``angle_at_index_deg``).
    index_time_s : numpy.ndarray
        The index (or trigger) pulse times used.
    deg_per_pulse : float
        Cam degrees between the measured pulses (encoder edges, or triggers).
    profile : str
        How the angle between measured pulses is found, for provenance.
    """

    source: str
    knot_time_s: np.ndarray
    knot_angle_deg: np.ndarray
    index_time_s: np.ndarray
    deg_per_pulse: float
    profile: str = ""

    def angle_at(self, time_s: np.ndarray) -> np.ndarray:
        """Cam angle at ``time_s`` (linear between knots); NaN outside the knots."""
        return np.interp(time_s, self.knot_time_s, self.knot_angle_deg, left=np.nan, right=np.nan)

    def time_at(self, angle_deg: np.ndarray) -> np.ndarray:
        """Time at unwrapped cam angle ``angle_deg``; NaN outside the knots."""
        return np.interp(
            angle_deg, self.knot_angle_deg, self.knot_time_s, left=np.nan, right=np.nan
        )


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
    return AngleBase("encoder", times, angles, index, dtheta, "linear between encoder edges")


def trigger_angle(
    trigger_time_s: np.ndarray,
    *,
    encoder_on: str = "camshaft",
    angle_at_index_deg: float = 0.0,
    speed_time_s: np.ndarray | None = None,
    speed: np.ndarray | None = None,
    speed_name: str = "",
    path: str = _MEMORY,
    channel: str = "trigger",
) -> AngleBase:
    """Cam angle from a once-per-revolution trigger, following a speed profile in between.

    Parameters
    ----------
    trigger_time_s : numpy.ndarray
        Trigger pulse times, s.
    encoder_on : {"camshaft", "crankshaft"}
        A crankshaft trigger is 180 cam degrees from the next.
    angle_at_index_deg : float
        Cam angle of the first trigger.
    speed_time_s, speed : numpy.ndarray, optional
        A speed channel's samples, in any unit proportional to the cam speed (only the
        profile's shape within each trigger interval is used). None: the trigger periods.
    speed_name : str
        The speed channel, for provenance.
    path, channel : str
        Named in errors.

    Returns
    -------
    AngleBase
        ``source = "trigger"``; exactly ``angle_at_index_deg + k * interval`` at trigger ``k``.

    Raises
    ------
    InputFileError
        With fewer than two trigger pulses, or a speed channel that is not positive.
    """
    times = np.asarray(trigger_time_s, dtype=float)
    if times.size < 2:
        found = "no trigger pulse" if times.size == 0 else "only one trigger pulse"
        raise InputFileError(
            path, f"trigger channel {channel!r}: {found}; expected one per revolution"
        )
    per_index = 360.0 if encoder_on == "camshaft" else 180.0
    if speed is None:
        period = np.diff(times)
        at, profile = 0.5 * (times[:-1] + times[1:]), per_index / period
        how = "trigger-period speed profile"
    else:
        at = np.asarray(speed_time_s, dtype=float)
        profile = np.asarray(speed, dtype=float)
        inside = (at >= times[0]) & (at <= times[-1])
        if np.any(profile[inside] <= 0.0):
            msg = (
                f"speed channel {speed_name!r} is not positive between the triggers of "
                f"{channel!r}; expected the shaft speed"
            )
            raise InputFileError(path, msg)
        how = f"speed channel {speed_name!r}"
    fine = times[:-1, None] + np.diff(times)[:, None] * (
        np.arange(PROFILE_KNOTS_PER_INTERVAL) / PROFILE_KNOTS_PER_INTERVAL
    )
    knots = np.union1d(np.r_[fine.ravel(), times[-1]], at[(at > times[0]) & (at < times[-1])])
    rate = np.interp(knots, at, profile)
    area = np.r_[0.0, np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(knots))]
    k = np.clip(np.searchsorted(times, knots, side="right") - 1, 0, times.size - 2)
    at_trigger = np.interp(times, knots, area)
    fraction = (area - at_trigger[k]) / (at_trigger[k + 1] - at_trigger[k])
    angles = angle_at_index_deg + per_index * (k + fraction)
    logger.debug("trigger: %d pulses, angle from the %s", times.size, how)
    return AngleBase("trigger", knots, angles, times, per_index, how)
