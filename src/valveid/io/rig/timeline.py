"""A rig file's time line: where the cam angle is known, which revolutions every channel covers.

:func:`build_timeline` turns the channels of a :class:`~valveid.io.rig.rigfile.RigFile` into

- **pieces**: the continuous spans (:func:`~valveid.io.rig.coverage.continuous_spans`) of the
  angle channels (encoder and index, or trigger and speed channel), each with its own
  :class:`~valveid.io.rig.angle.AngleBase`, so no pulse is looked for inside a gap and an
  encoder's pulse count is checked only where its samples are continuous;
- **revolutions** of every piece (:func:`~valveid.io.rig.cycles.split_cycles`);
- **segments**: the continuous spans of every channel the map uses. A revolution inside a
  segment can be used; one that straddles a gap of any channel is dropped and counted
  against that gap (:class:`GapSplit`); one outside the span that all channels cover (the
  file's ends, groups started at different times) is counted as uncovered.

When the angle channels themselves have a gap, the revolutions inside it were never seen:
their number is estimated from the gap's length and the neighbouring speeds (``about``).
On the crankshaft an index pulse comes every 180 cam degrees, so after such a gap the next
index may be either of the cam cycle's two: the piece after the gap is tied to the one before
it by the angle the speed before the gap predicts, as long as a speed change of
:data:`CRANK_TIE_SPEED_CHANGE` over the gap could not move that prediction by 45 degrees;
after a longer gap the piece is taken as at the start of a file, and that is warned about.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np

from valveid.errors import InputFileError
from valveid.io.rig.angle import AngleBase, encoder_angle, trigger_angle
from valveid.io.rig.channel_map import ChannelMap
from valveid.io.rig.coverage import Gap, continuous_spans, find_gaps
from valveid.io.rig.cycles import CycleTable, split_cycles
from valveid.io.rig.edges import counter_edges, rising_edges
from valveid.io.rig.rigfile import ChannelData, RigFile

__all__ = ["CRANK_TIE_SPEED_CHANGE", "GapSplit", "Timeline", "angle_base", "build_timeline"]

logger = logging.getLogger(__name__)

SPEED_CHANNEL_AGREEMENT = 0.05
"""A trigger's speed channel must give the trigger periods' speed within 5 % (median)."""
CRANK_TIE_SPEED_CHANGE = 0.05
"""The largest relative speed change assumed across a gap when tying a crank angle over it."""


@dataclass(frozen=True)
class GapSplit:
    """A gap where the file is split, and the revolutions it cost.

    Attributes
    ----------
    gap : Gap
    revolutions : int
        Revolutions of the angle source that straddle the gap (dropped), plus, where the
        angle channels have the gap too, the revolutions estimated to lie in it.
    estimated : bool
        True when part of ``revolutions`` is that estimate.
    """

    gap: Gap
    revolutions: int
    estimated: bool = False

    def describe(self) -> str:
        """One sentence for the log and the summary."""
        count = f"about {self.revolutions}" if self.estimated else f"{self.revolutions}"
        word = "revolution" if self.revolutions == 1 else "revolutions"
        return f"{self.gap.describe()}: the file is split there, {count} {word} dropped"


@dataclass(frozen=True, eq=False)
class Timeline:
    """Angle pieces, revolutions and their coverage (:func:`build_timeline`).

    Attributes
    ----------
    pieces : tuple of AngleBase
        One per continuous span of the angle channels (``CycleTable.piece`` indexes it).
    cycles : CycleTable
        Every whole revolution of every piece, in time order.
    segment : numpy.ndarray
        Per revolution: the continuous span of all channels holding it, or -1.
    gaps : tuple of GapSplit
    uncovered : int
        Revolutions outside the span every channel covers (not at a gap).
    warnings : tuple of str
        Crank angles that could not be tied across a gap.
    """

    pieces: tuple[AngleBase, ...]
    cycles: CycleTable
    segment: np.ndarray
    gaps: tuple[GapSplit, ...]
    uncovered: int
    warnings: tuple[str, ...] = ()


def _inside(data: ChannelData, start: float, end: float) -> tuple[np.ndarray, np.ndarray]:
    keep = (data.time_s >= start) & (data.time_s <= end)
    return data.time_s[keep], data.values[keep]


def angle_base(
    rig: RigFile, cmap: ChannelMap, start: float = -np.inf, end: float = np.inf
) -> AngleBase | None:
    """The angle base of the map's angle channels between ``start`` and ``end`` (s).

    None when that span holds fewer than two index (or trigger) pulses and is not the whole
    file; with the whole file that is an error.

    Raises
    ------
    InputFileError
        Missing or miscounted pulses (:func:`~valveid.io.rig.angle.encoder_angle`), too few
        pulses in the whole file, or a speed channel that is not positive.
    """
    src = cmap.angle
    whole = not (np.isfinite(start) or np.isfinite(end))
    t, v = _inside(rig.channels[src.channel], start, end)
    if src.kind == "encoder" and src.signal == "counter":
        edges = counter_edges(t, v, path=rig.path, channel=src.channel)
    else:
        edges = rising_edges(t, v, threshold=src.threshold, path=rig.path, channel=src.channel)
    if src.kind == "trigger":
        if edges.size < 2 and not whole:
            return None
        speed_t = speed = None
        if src.speed_channel is not None:
            speed_t, speed = _inside(rig.channels[src.speed_channel], start, end)
            speed = speed * src.speed_factor
        return trigger_angle(
            edges,
            encoder_on=src.encoder_on,
            angle_at_index_deg=src.angle_at_index_deg,
            speed_time_s=speed_t,
            speed=speed,
            speed_name=src.speed_channel or "",
            path=rig.path,
            channel=src.channel,
        )
    assert src.index_channel is not None and src.pulses_per_rev is not None
    ti, vi = _inside(rig.channels[src.index_channel], start, end)
    try:
        index = rising_edges(
            ti, vi, threshold=src.index_threshold, path=rig.path, channel=src.index_channel
        )
    except InputFileError:
        index = np.empty(0)
    if index.size < 2 and not whole:
        return None
    return encoder_angle(
        edges,
        index,
        pulses_per_rev=src.pulses_per_rev,
        encoder_on=src.encoder_on,
        angle_at_index_deg=src.angle_at_index_deg,
        path=rig.path,
        channel=src.channel,
        index_channel=src.index_channel,
    )


def build_timeline(rig: RigFile, cmap: ChannelMap) -> Timeline:
    """Pieces, revolutions, segments and gaps of ``rig`` under ``cmap`` (see the module).

    Raises
    ------
    InputFileError
        As :func:`angle_base`; when a speed channel disagrees with the trigger periods; when
        the angle channels and the others share no time at all.
    """
    tol = cmap.gap_tolerance
    angle_data = [rig.channels[n] for n in cmap.angle.file_channels]
    names = dict.fromkeys([s.name for s in cmap.channels.values()] + list(cmap.angle.file_channels))
    every = [rig.channels[n] for n in names]
    spans = continuous_spans(angle_data, tol)
    if not spans:
        msg = "the angle channels " + ", ".join(c.where for c in angle_data)
        raise InputFileError(rig.path, msg + " share no time; expected them recorded together")
    whole = len(spans) == 1
    pieces, tables, warnings = [], [], []
    for start, end in spans:
        base = angle_base(rig, cmap) if whole else angle_base(rig, cmap, start, end)
        if base is None:
            continue
        if pieces and cmap.angle.encoder_on == "crankshaft":
            base, tied = _tie_crank_phase(pieces[-1], base)
            if not tied:
                warnings.append(
                    f"crank angle after the gap ending at t = {base.knot_time_s[0]:.6f} s: the "
                    "gap is too long to tell which of the cam cycle's two crank revolutions "
                    f"the next index begins, so it is taken at {cmap.angle.angle_at_index_deg:g}"
                    " deg as at a file start; the records after it may be 180 cam deg off"
                )
        speed_t = speed = None
        if cmap.angle.speed_channel is not None:
            speed_t, speed = _inside(rig.channels[cmap.angle.speed_channel], start, end)
        tables.append(
            split_cycles(
                base, cmap.grid_start_deg, piece=len(pieces), speed_time_s=speed_t, speed=speed
            )
        )
        pieces.append(base)
    cycles = CycleTable.concatenate(tables)
    if cmap.angle.speed_channel is not None:
        _check_speed_channel(rig, cmap, cycles)
    segments = continuous_spans(every, tol)
    segment = np.full(len(cycles), -1)
    for k, (start, end) in enumerate(segments):
        segment[(cycles.start_s >= start) & (cycles.end_s <= end)] = k
    gaps = _gap_splits(find_gaps(every, tol), cycles, segment)
    at_gaps = np.zeros(len(cycles), dtype=bool)
    for split in gaps:
        at_gaps |= (cycles.end_s > split.gap.start_s) & (cycles.start_s < split.gap.end_s)
    uncovered = int(np.sum((segment < 0) & ~at_gaps))
    for text in [split.describe() for split in gaps] + warnings:
        logger.warning("%s: %s", rig.path, text)
    return Timeline(tuple(pieces), cycles, segment, tuple(gaps), uncovered, tuple(warnings))


def _tie_crank_phase(before: AngleBase, after: AngleBase) -> tuple[AngleBase, bool]:
    """``after`` shifted by 180 cam degrees where the speed before the gap says so.

    Returns the piece and whether the tie is sure (see :data:`CRANK_TIE_SPEED_CHANGE`).
    """
    t_end, a_end = float(before.knot_time_s[-1]), float(before.knot_angle_deg[-1])
    a_back = max(float(before.knot_angle_deg[0]), a_end - 360.0)
    t_back = float(before.time_at(np.array([a_back]))[0])
    speed = (a_end - a_back) / (t_end - t_back)
    elapsed = float(after.knot_time_s[0]) - t_end
    offset = (a_end + speed * elapsed - float(after.knot_angle_deg[0])) % 360.0
    shift = 180.0 if 90.0 <= offset < 270.0 else 0.0
    tied = CRANK_TIE_SPEED_CHANGE * speed * elapsed < 45.0
    return replace(after, knot_angle_deg=after.knot_angle_deg + shift), tied


def _gap_splits(gaps: list[Gap], cycles: CycleTable, segment: np.ndarray) -> list[GapSplit]:
    """Each gap with the revolutions it cost (exact where the angle is known across it)."""
    out = []
    for gap in gaps:
        straddle = (cycles.end_s > gap.start_s) & (cycles.start_s < gap.end_s)
        count, estimated = int(np.sum(straddle & (segment < 0))), False
        before = np.flatnonzero(cycles.end_s <= gap.start_s)
        after = np.flatnonzero(cycles.start_s >= gap.end_s)
        if before.size and after.size and cycles.piece[before[-1]] != cycles.piece[after[0]]:
            # the angle is not known across the gap: estimate what it swallowed
            i, j = before[-1], after[0]
            rpm = 0.5 * (cycles.cam_rpm[i] + cycles.cam_rpm[j])
            unseen = (cycles.start_s[j] - cycles.end_s[i]) * rpm / 60.0
            count, estimated = count + max(1, round(unseen)), True
        out.append(GapSplit(gap, count, estimated))
    return out


def _check_speed_channel(rig: RigFile, cmap: ChannelMap, cycles: CycleTable) -> None:
    """The speed channel, converted, must agree with the trigger periods (median ratio)."""
    src = cmap.angle
    data = rig.channels[src.speed_channel]  # type: ignore[index]
    mid = 0.5 * (cycles.start_s + cycles.end_s)
    measured = np.interp(mid, data.time_s, data.values) * src.speed_factor / 6.0
    ratio = float(np.median(measured / cycles.cam_rpm)) if len(cycles) else 1.0
    if abs(ratio - 1.0) > SPEED_CHANNEL_AGREEMENT:
        msg = (
            f"speed {data.where} gives {ratio:.3g} times the camshaft speed of the "
            f"trigger {src.channel!r} (speed_unit = {src.speed_unit!r}, speed_on = "
            f"{src.speed_on!r}); expected the same speed within "
            f"{SPEED_CHANNEL_AGREEMENT:.0%}: check speed_unit, speed_on and the channel"
        )
        raise InputFileError(rig.path, msg)
