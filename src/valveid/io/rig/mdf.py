"""Read channels from an ASAM MDF file (MDF4, also MDF3) with asammdf.

Each channel keeps its own channel group's time base: the group's master channel, with its
conversion applied (a DAQ may store raw clock ticks with a linear conversion whose offset is
the group's start), so groups sampled at different rates and started at different moments
are on one time axis. The master must be synchronised to time (not angle, distance or a
record index) and in s, ms, us or ns; a group without a master has no time and is refused.
Each channel has the unit its channel block states. ``synthetic`` is taken from the header
comment when it says so (an ``<e name="synthetic">true</e>`` common property, or
``synthetic: true`` text).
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
    normalise_unit,
    synthetic_flag,
)

__all__ = ["read_mdf"]

logger = logging.getLogger(__name__)


def _asammdf() -> Any:
    try:
        import asammdf
    except ImportError as exc:
        raise RigDependencyError("asammdf", "reading MDF files") from exc
    return asammdf


def read_mdf(path: str | os.PathLike[str], names: Sequence[str]) -> RigFile:
    """Read the named channels of an MDF file.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.mf4`` / ``.mdf`` / ``.dat`` file.
    names : sequence of str
        Channel names as the file spells them. A name found in several channel groups is
        an error (rename it on the rig, or export one group).

    Returns
    -------
    RigFile
        ``format = "mdf"``; each channel with its time stamps (s), float values and the
        unit from its channel block (``""`` when none).

    Raises
    ------
    RigDependencyError
        If asammdf is not installed.
    MissingFileError
        If the file does not exist.
    InputFileError
        If it is not a readable MDF file, a channel is missing (the message lists the
        channels it has) or ambiguous, or its samples are not finite numbers on increasing
        time stamps.
    """
    asammdf = _asammdf()
    file = check_exists(path, "MDF file")
    name = str(file)
    checksum = file_sha256(file)
    try:
        mdf = asammdf.MDF(name)
    except Exception as exc:  # asammdf raises many types for foreign or broken files
        raise InputFileError(name, f"not a readable MDF file ({exc})") from None
    try:
        available = tuple(n for n in mdf.channels_db if n)
        channels = {}
        for wanted in dict.fromkeys(names):
            where = mdf.channels_db.get(wanted)
            if not where:
                missing_channel(name, wanted, available)
            if len(where) > 1:
                groups = ", ".join(str(g) for g, _ in where)
                msg = f"channel {wanted!r} is in several channel groups ({groups}); expected one"
                raise InputFileError(name, msg)
            group, index = where[0]
            label, scale = _master(name, mdf, group, wanted)
            try:
                signal = mdf.get(wanted, group=group, index=index, raw=False)
            except Exception as exc:
                raise InputFileError(name, f"channel {wanted!r}: cannot read ({exc})") from None
            unit = signal.unit if isinstance(signal.unit, str) else ""
            time = np.asarray(signal.timestamps, dtype=float) * scale
            channels[wanted] = as_samples(name, wanted, time, signal.samples, unit, label)
        metadata = {}
        flag = synthetic_flag(getattr(mdf.header, "comment", "") or "")
        if flag is not None:
            metadata["synthetic"] = flag
    finally:
        mdf.close()
    logger.debug("read %s: %s", name, ", ".join(channels))
    return RigFile(name, "mdf", checksum, channels, available, metadata)


TIME_UNITS = {"s": 1.0, "": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
"""A time master's unit -> seconds."""
_SYNC = {0: "nothing", 2: "angle", 3: "distance", 4: "a record index"}


def _master(path: str, mdf: Any, group: int, wanted: str) -> tuple[str, float]:
    """The channel group's name for messages, and its time master's unit in s; checked."""
    block = mdf.groups[group].channel_group
    label = next(
        (
            str(v).strip()
            for v in (getattr(block, "acq_name", ""), getattr(block, "comment", ""))
            if v and str(v).strip()
        ),
        f"channel group {group}",
    )
    where = f"channel {wanted!r} (group {label!r})"
    master = mdf.masters_db.get(group)
    if master is None:
        msg = f"{where}: its channel group has no master channel, so its samples have no time"
        raise InputFileError(path, msg + "; expected a time master in every group read")
    channel = mdf.groups[group].channels[master]
    sync = getattr(channel, "sync_type", 1)
    if sync != 1:
        msg = (
            f"{where}: the group's master {channel.name!r} is synchronised to "
            f"{_SYNC.get(sync, f'sync type {sync}')}, not time; expected time-sampled data"
        )
        raise InputFileError(path, msg)
    unit = normalise_unit(str(getattr(channel, "unit", "") or ""))
    if unit not in TIME_UNITS:
        msg = f"{where}: the group's master {channel.name!r} has unit {unit!r}; expected s"
        raise InputFileError(path, msg)
    return label, TIME_UNITS[unit]
