"""Read channels from an NI TDMS file with npTDMS, on one time axis for every group.

A channel's time comes from its waveform properties, or from a time channel:

- waveform: sample ``i`` is at ``wf_start_time + wf_start_offset + i * wf_increment`` (each
  property from the channel, else from its group; ``wf_xunit_string``, when given, must be
  ``s``);
- a time channel: when the map names ``time_channel`` and the channel's group has a channel
  of that name, its samples are the times: TDMS time stamps (absolute), or seconds from the
  group's ``wf_start_time`` (from zero when it has none).

Groups started at different moments carry it in ``wf_start_time`` (what NI DAQs write) or in
``wf_start_offset``: both are honoured, so every channel is on one axis, in seconds from the
earliest start among the channels read. A file in which some of those channels have an
absolute start and others do not cannot be aligned and is refused. Time stamps are read at
their full resolution (2^-64 s), not rounded to microseconds. The unit is the property
``unit_string`` or, failing that, ``NI_UnitDescription``; scaled channels (``NI_Scale``
properties, e.g. ADC counts with a linear scale) are read scaled. ``synthetic`` is taken from
the file's root property of that name, when present.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np

from valveid.errors import InputFileError
from valveid.io.rig.rigfile import (
    RigDependencyError,
    RigFile,
    as_samples,
    check_exists,
    file_sha256,
    missing_channel,
    synthetic_flag,
)

__all__ = ["read_tdms", "UNIT_PROPERTIES"]

logger = logging.getLogger(__name__)

UNIT_PROPERTIES = ("unit_string", "NI_UnitDescription")
"""Channel properties holding the unit, first match wins."""


def _nptdms() -> Any:
    try:
        import nptdms
    except ImportError as exc:
        raise RigDependencyError("npTDMS", "reading TDMS files") from exc
    return nptdms


def read_tdms(
    path: str | os.PathLike[str],
    names: Sequence[str],
    *,
    group: str | None = None,
    time_channel: str | None = None,
) -> RigFile:
    """Read the named channels of a TDMS file.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.tdms`` file.
    names : sequence of str
        Channel names as the file spells them.
    group : str, optional
        The group holding them; None searches every group (a name in several groups is
        then an error that asks for ``group``).
    time_channel : str, optional
        In every group that has a channel of this name, that channel holds the time of
        each sample (see the module's description); other groups use their waveform
        properties.

    Returns
    -------
    RigFile
        ``format = "tdms"``; times in s from the earliest start of the channels read.

    Raises
    ------
    RigDependencyError
        If npTDMS is not installed.
    MissingFileError
        If the file does not exist.
    InputFileError
        If it is not a readable TDMS file, a group or channel is missing (the message lists
        what the file has) or ambiguous, a channel has no time, its time properties are
        malformed or cannot be aligned with the others, or its samples are not finite.
    """
    nptdms = _nptdms()
    file = check_exists(path, "TDMS file")
    name = str(file)
    checksum = file_sha256(file)
    try:
        tdms = nptdms.TdmsFile.read(name, raw_timestamps=True)
    except Exception as exc:  # npTDMS raises ValueError, KeyError, OSError ... on bad files
        raise InputFileError(name, f"not a readable TDMS file ({exc})") from None
    groups = {g.name: g for g in tdms.groups()}
    if group is not None and group not in groups:
        msg = f"no group {group!r}; the file has groups: {', '.join(groups) or '(none)'}"
        raise InputFileError(name, msg + "; fix 'group' in the channel map")
    searched = [groups[group]] if group is not None else list(groups.values())
    available = tuple(f"{c.name}" for g in searched for c in g.channels())
    found = {}
    for wanted in dict.fromkeys(names):
        hits = [g for g in searched if wanted in [c.name for c in g.channels()]]
        if not hits:
            where = f" in group {group!r}" if group is not None else ""
            missing_channel(name, wanted, available, where)
        if len(hits) > 1:
            msg = (
                f"channel {wanted!r} is in several groups ({', '.join(g.name for g in hits)}); "
                "set 'group' in the channel map"
            )
            raise InputFileError(name, msg)
        channel = hits[0][wanted]
        values = np.asarray(channel[:])
        found[wanted] = (hits[0], channel, values, _timing(name, hits[0], channel, time_channel))
    times = _align(name, {k: v[3] for k, v in found.items()})
    channels = {}
    for wanted, (grp, channel, values, _) in found.items():
        unit = _unit(channel, "")
        channels[wanted] = as_samples(name, wanted, times[wanted], values, unit, grp.name)
    metadata = {}
    if "synthetic" in tdms.properties:
        flag = synthetic_flag(tdms.properties["synthetic"])
        if flag is None:
            msg = f"root property synthetic = {tdms.properties['synthetic']!r}; expected a boolean"
            raise InputFileError(name, msg)
        metadata["synthetic"] = flag
    logger.debug("read %s: %s", name, ", ".join(channels))
    return RigFile(name, "tdms", checksum, channels, available, metadata)


def _unit(obj: Any, default: str) -> str:
    return next(
        (str(obj.properties[p]) for p in UNIT_PROPERTIES if str(obj.properties.get(p, "")).strip()),
        default,
    )


_Instant = tuple[int, float]  # whole seconds since the TDMS epoch, and a fraction of one


@dataclass(frozen=True)
class _Timing:
    """A channel's sample times from its own start, and that start's wall-clock time."""

    relative_s: np.ndarray
    start: _Instant | None
    label: str


def _instant(value: Any) -> _Instant | None:
    """A TDMS time stamp (or a numpy / Python datetime) as (seconds, fraction); else None."""
    if hasattr(value, "seconds") and hasattr(value, "second_fractions"):
        return int(value.seconds), float(value.second_fractions) * 2.0**-64
    if isinstance(value, datetime):
        if value.tzinfo is not None:
            value = value.astimezone(UTC).replace(tzinfo=None)
        value = np.datetime64(value, "ns")
    if isinstance(value, np.datetime64):
        ns = int((value - _EPOCH).astype("timedelta64[ns]").astype(np.int64))
        return ns // 1_000_000_000, (ns % 1_000_000_000) * 1e-9
    return None


_EPOCH = np.datetime64("1904-01-01T00:00:00", "ns")


def _property(group: Any, channel: Any, key: str) -> Any:
    """A waveform property of the channel, else of its group; None when neither has it."""
    for obj in (channel, group):
        if key in obj.properties:
            return obj.properties[key]
    return None


def _timing(path: str, group: Any, channel: Any, time_channel: str | None) -> _Timing:
    label = f"channel {channel.name!r} (group {group.name!r})"
    size = len(channel)
    start_value = _property(group, channel, "wf_start_time")
    start = None if start_value is None else _instant(start_value)
    if start_value is not None and start is None:
        msg = f"{label}: wf_start_time = {start_value!r} is not a time stamp"
        raise InputFileError(path, msg)
    names = [c.name for c in group.channels()]
    if time_channel is not None and time_channel in names:
        clock = group[time_channel]
        data = clock[:]
        if len(data) != size:
            msg = (
                f"{label} has {size} samples but time channel {time_channel!r} has "
                f"{len(data)}; expected equal lengths"
            )
            raise InputFileError(path, msg)
        if getattr(data, "dtype", None) is not None and data.dtype.names:  # TDMS time stamps
            seconds = data["seconds"].astype(np.int64)
            fractions = data["second_fractions"].astype(float) * 2.0**-64
            first = (int(seconds[0]), float(fractions[0]))
            relative = (seconds - first[0]).astype(float) + (fractions - first[1])
            return _Timing(relative, first, f"{label}, time channel {time_channel!r}")
        unit = _unit(clock, "s")
        if unit.strip() != "s":
            msg = f"time channel {time_channel!r} has unit {unit!r}; expected 's'"
            raise InputFileError(path, msg)
        return _Timing(np.asarray(data, dtype=float), start, label)
    increment = _property(group, channel, "wf_increment")
    if increment is None:
        msg = (
            f"{label} has no time: no wf_increment property (channel or group) and no "
            "time channel; give 'time_channel' in the channel map"
        )
        raise InputFileError(path, msg)
    unit = _property(group, channel, "wf_xunit_string")
    if unit is not None and str(unit).strip() not in ("", "s"):
        msg = f"{label}: wf_xunit_string = {unit!r}; expected time-sampled data in s"
        raise InputFileError(path, msg)
    offset = _property(group, channel, "wf_start_offset")
    try:
        increment = float(increment)
        offset = 0.0 if offset is None else float(offset)
    except (TypeError, ValueError):
        msg = f"{label}: wf_increment / wf_start_offset are not numbers"
        raise InputFileError(path, msg) from None
    if not (math.isfinite(increment) and increment > 0 and math.isfinite(offset)):
        msg = f"{label}: wf_increment = {increment!r}, wf_start_offset = {offset!r}"
        raise InputFileError(path, msg + "; expected a positive increment, s")
    return _Timing(offset + increment * np.arange(size, dtype=float), start, label)


def _align(path: str, timings: dict[str, _Timing]) -> dict[str, np.ndarray]:
    """Every channel's times on one axis: s from the earliest absolute start, if any."""
    with_start = [t for t in timings.values() if t.start is not None]
    if not with_start:
        return {k: t.relative_s for k, t in timings.items()}
    without = [t.label for t in timings.values() if t.start is None]
    if without:
        msg = (
            f"{with_start[0].label} has a start time (wf_start_time) but {without[0]} has "
            "none, so the two cannot be aligned; expected start times on every group read"
        )
        raise InputFileError(path, msg)
    ref = min(t.start for t in with_start)  # type: ignore[type-var]
    return {
        k: (t.start[0] - ref[0]) + (t.start[1] - ref[1]) + t.relative_s  # type: ignore[index]
        for k, t in timings.items()
    }
