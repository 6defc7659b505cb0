"""Read channels from an NI TDMS file with npTDMS.

A channel's time comes from its waveform properties (``wf_increment``, ``wf_start_offset``)
or from a time channel named in the channel map (``time_channel``, in s). Its unit is the
property ``unit_string`` or, failing that, ``NI_UnitDescription``. ``synthetic`` is taken
from the file's root property of that name, when present.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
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
        A channel (same group) with the time of every sample, s; None uses each channel's
        waveform properties ``wf_increment`` and ``wf_start_offset``.

    Returns
    -------
    RigFile
        ``format = "tdms"``.

    Raises
    ------
    RigDependencyError
        If npTDMS is not installed.
    MissingFileError
        If the file does not exist.
    InputFileError
        If it is not a readable TDMS file, a group or channel is missing (the message lists
        what the file has) or ambiguous, a channel has no time, or its samples are not finite.
    """
    nptdms = _nptdms()
    file = check_exists(path, "TDMS file")
    name = str(file)
    checksum = file_sha256(file)
    try:
        tdms = nptdms.TdmsFile.read(name)
    except Exception as exc:  # npTDMS raises ValueError, KeyError, OSError ... on bad files
        raise InputFileError(name, f"not a readable TDMS file ({exc})") from None
    groups = {g.name: g for g in tdms.groups()}
    if group is not None and group not in groups:
        msg = f"no group {group!r}; the file has groups: {', '.join(groups) or '(none)'}"
        raise InputFileError(name, msg + "; fix 'group' in the channel map")
    searched = [groups[group]] if group is not None else list(groups.values())
    available = tuple(f"{c.name}" for g in searched for c in g.channels())
    channels = {}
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
        time = _time(name, hits[0], channel, time_channel, values.size)
        unit = next(
            (
                str(channel.properties[p])
                for p in UNIT_PROPERTIES
                if str(channel.properties.get(p, "")).strip()
            ),
            "",
        )
        channels[wanted] = as_samples(name, wanted, time, values, unit)
    metadata = {}
    if "synthetic" in tdms.properties:
        flag = synthetic_flag(tdms.properties["synthetic"])
        if flag is None:
            msg = f"root property synthetic = {tdms.properties['synthetic']!r}; expected a boolean"
            raise InputFileError(name, msg)
        metadata["synthetic"] = flag
    logger.debug("read %s: %s", name, ", ".join(channels))
    return RigFile(name, "tdms", checksum, channels, available, metadata)


def _time(path: str, group: Any, channel: Any, time_channel: str | None, size: int) -> Any:
    if time_channel is not None:
        names = [c.name for c in group.channels()]
        if time_channel not in names:
            missing_channel(path, time_channel, names, f" (time_channel) in group {group.name!r}")
        clock = group[time_channel]
        unit = next(
            (
                str(clock.properties[p])
                for p in UNIT_PROPERTIES
                if str(clock.properties.get(p, "")).strip()
            ),
            "s",
        )
        if unit.strip() != "s":
            msg = f"time channel {time_channel!r} has unit {unit!r}; expected 's'"
            raise InputFileError(path, msg)
        time = np.asarray(clock[:], dtype=float)
        if time.size != size:
            msg = (
                f"channel {channel.name!r} has {size} samples but time channel "
                f"{time_channel!r} has {time.size}"
            )
            raise InputFileError(path, msg + "; expected equal lengths")
        return time
    try:
        return channel.time_track()
    except KeyError:
        msg = (
            f"channel {channel.name!r} has no time: no wf_increment property; give "
            "'time_channel' in the channel map"
        )
        raise InputFileError(path, msg) from None
