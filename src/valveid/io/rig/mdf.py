"""Read channels from an ASAM MDF file (MDF4, also MDF3) with asammdf.

Each channel keeps its own time base (MDF channel groups may be sampled at different rates)
and the unit its channel block states. ``synthetic`` is taken from the header comment when it
says so (an ``<e name="synthetic">true</e>`` common property, or ``synthetic: true`` text).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from typing import Any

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
            try:
                signal = mdf.get(wanted, group=group, index=index, raw=False)
            except Exception as exc:
                raise InputFileError(name, f"channel {wanted!r}: cannot read ({exc})") from None
            unit = signal.unit if isinstance(signal.unit, str) else ""
            channels[wanted] = as_samples(name, wanted, signal.timestamps, signal.samples, unit)
        metadata = {}
        flag = synthetic_flag(getattr(mdf.header, "comment", "") or "")
        if flag is not None:
            metadata["synthetic"] = flag
    finally:
        mdf.close()
    logger.debug("read %s: %s", name, ", ".join(channels))
    return RigFile(name, "mdf", checksum, channels, available, metadata)
