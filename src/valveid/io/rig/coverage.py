"""Time coverage of rig channels, sample by sample: gaps, and the spans every channel covers.

A DAQ that loses samples (a buffer overrun, a paused group) leaves a longer step between two
time stamps. A step longer than ``(1 + tolerance)`` times the channel's nominal sample interval
(the median step) is a **gap**: nothing is known between those two samples, so no value may be
interpolated across it. Gaps of different channels that overlap are merged into one
:class:`Gap` naming them all. :func:`continuous_spans` returns the time spans in which every
channel given has samples without a gap; the importer splits the file there.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from valveid.io.rig.rigfile import ChannelData

__all__ = ["Gap", "channel_gaps", "continuous_spans", "find_gaps", "nominal_interval"]

GAP_TOLERANCE = 0.5
"""Default: a step beyond 1.5 nominal sample intervals is a gap."""


@dataclass(frozen=True)
class Gap:
    """A time span in which one or more channels have no sample.

    Attributes
    ----------
    start_s, end_s : float
        The last sample before the gap and the first after it (the widest over the channels
        merged), s.
    channels : tuple of str
        ``channel 'X' (group 'G')`` of each channel with a gap there.
    samples_missing : int
        The most samples any of those channels lost there (the step over its nominal
        interval, less one).
    """

    start_s: float
    end_s: float
    channels: tuple[str, ...]
    samples_missing: int

    @property
    def length_s(self) -> float:
        """``end_s - start_s``: the time without samples, s."""
        return self.end_s - self.start_s

    def describe(self) -> str:
        """One phrase: where, how long and in which channels."""
        return (
            f"a gap of {self.length_s * 1e3:.4g} ms at t = {self.start_s:.6f} s "
            f"({self.samples_missing} samples missing) in {', '.join(self.channels)}"
        )


def nominal_interval(time_s: np.ndarray) -> float:
    """The channel's sample interval: the median step between time stamps, s."""
    return float(np.median(np.diff(time_s)))


def channel_gaps(data: ChannelData, tolerance: float = GAP_TOLERANCE) -> list[Gap]:
    """The gaps of one channel: steps longer than ``(1 + tolerance)`` nominal intervals.

    Parameters
    ----------
    data : ChannelData
        Time stamps strictly increasing (as :class:`~valveid.io.rig.rigfile.RigFile` holds).
    tolerance : float
        Allowed excess of a step over the nominal interval, as a fraction of it.
    """
    t = data.time_s
    step = np.diff(t)
    nominal = nominal_interval(t)
    where = np.flatnonzero(step > (1.0 + tolerance) * nominal)
    return [
        Gap(float(t[i]), float(t[i + 1]), (data.where,), int(round(step[i] / nominal)) - 1)
        for i in where
    ]


def find_gaps(channels: Iterable[ChannelData], tolerance: float = GAP_TOLERANCE) -> list[Gap]:
    """Every channel's gaps, overlapping ones merged, in time order."""
    gaps = sorted(
        (g for c in channels for g in channel_gaps(c, tolerance)), key=lambda g: g.start_s
    )
    merged: list[Gap] = []
    for gap in gaps:
        if merged and gap.start_s <= merged[-1].end_s:
            last = merged[-1]
            merged[-1] = Gap(
                last.start_s,
                max(last.end_s, gap.end_s),
                tuple(dict.fromkeys(last.channels + gap.channels)),
                max(last.samples_missing, gap.samples_missing),
            )
        else:
            merged.append(gap)
    return merged


def continuous_spans(
    channels: Iterable[ChannelData], tolerance: float = GAP_TOLERANCE
) -> list[tuple[float, float]]:
    """Time spans in which every channel has samples and none has a gap, in time order.

    Each span runs from a sample to a sample of every channel (its ends are the latest first
    sample and the earliest last sample, or a gap's edges), so values can be interpolated
    anywhere inside it. Empty when the channels never overlap.
    """
    channels = list(channels)
    start = max(float(c.time_s[0]) for c in channels)
    end = min(float(c.time_s[-1]) for c in channels)
    spans = []
    for gap in find_gaps(channels, tolerance):
        if gap.end_s <= start or gap.start_s >= end:
            continue
        if gap.start_s > start:
            spans.append((start, gap.start_s))
        start = gap.end_s
    if end > start:
        spans.append((start, end))
    return spans
