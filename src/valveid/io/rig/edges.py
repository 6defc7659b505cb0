"""Pulse times from sampled rig channels: the edges the cam angle is built on.

:func:`rising_edges` finds where a sampled pulse train rises through a level (interpolated
between samples); :func:`counter_edges` where a pulse-count channel steps up. Both are pure
functions of one channel's arrays, used on one continuous span of the file at a time
(:mod:`valveid.io.rig.coverage`), so no edge is ever placed inside a gap.
"""

from __future__ import annotations

import numpy as np

from valveid.errors import InputFileError

__all__ = ["counter_edges", "rising_edges"]

_MEMORY = "<memory>"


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
