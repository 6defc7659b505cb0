"""The neutral content of a rig file, whatever its format: named, time-stamped channels.

:mod:`valveid.io.rig.mdf` and :mod:`valveid.io.rig.tdms` both return a :class:`RigFile`;
everything after them (:mod:`valveid.io.rig.angle`, :mod:`valveid.io.rig.importer`) sees only
this structure. Units are the file's own, as strings (``""`` when the file states none).
"""

from __future__ import annotations

import hashlib
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from valveid.errors import InputFileError, MissingFileError, ValveidError

__all__ = [
    "ChannelData",
    "RigDependencyError",
    "RigFile",
    "file_sha256",
    "normalise_unit",
    "synthetic_flag",
]

_RIG_HINT = "pip install valveid[rig]"


class RigDependencyError(ValveidError, ImportError):
    """An optional library for reading rig files (asammdf, npTDMS) is not installed.

    Parameters
    ----------
    library : str
        The import name that failed, e.g. ``"asammdf"``.
    what : str
        What it is needed for, e.g. ``"reading MDF4 files"``.
    """

    def __init__(self, library: str, what: str) -> None:
        self.library = library
        super().__init__(f"{what} needs {library}, which is not installed: {_RIG_HINT}")


@dataclass(frozen=True, eq=False)
class ChannelData:
    """One channel as the file holds it.

    Attributes
    ----------
    name : str
        The channel's name in the file.
    time_s : numpy.ndarray
        Sample times, s, strictly increasing.
    values : numpy.ndarray
        Samples as floats, in ``unit``.
    unit : str
        The unit the file states for the channel; ``""`` when it states none.
    group : str
        The acquisition group holding it (a TDMS group, an MDF channel group), for messages.
    """

    name: str
    time_s: np.ndarray
    values: np.ndarray
    unit: str = ""
    group: str = ""

    @property
    def where(self) -> str:
        """``channel 'X' (group 'G')`` for messages."""
        return f"channel {self.name!r}" + (f" (group {self.group!r})" if self.group else "")


@dataclass(frozen=True, eq=False)
class RigFile:
    """The channels read from one rig file.

    Attributes
    ----------
    path : str
        The file.
    format : str
        ``"mdf"`` or ``"tdms"``.
    sha256 : str
        Hex SHA-256 of the file's bytes.
    channels : dict of str to ChannelData
        The channels asked for, by their names in the file.
    available : tuple of str
        Every channel name the file holds (for error messages).
    metadata : dict of str to str
        File-level facts the importer uses, e.g. ``synthetic`` when the file states it.
    """

    path: str
    format: str
    sha256: str
    channels: dict[str, ChannelData]
    available: tuple[str, ...] = ()
    metadata: dict[str, str] = field(default_factory=dict)


_MICRO = str.maketrans({"\u00b5": "u", "\u03bc": "u"})


def normalise_unit(unit: str) -> str:
    """A unit string as compared: stripped, spaces removed, micro sign / Greek mu as ``u``."""
    return unit.strip().translate(_MICRO).replace(" ", "")


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def check_exists(path: str | os.PathLike[str], what: str) -> Path:
    """Return ``path`` as a Path, or raise MissingFileError / InputFileError."""
    path = Path(path)
    if not path.exists():
        raise MissingFileError(str(path), what)
    if path.is_dir():
        raise InputFileError(str(path), f"is a directory; expected {what}")
    return path


def missing_channel(path: str, name: str, available: Iterable[str], where: str = "") -> None:
    """Raise the error for a channel the file lacks, listing the channels it has."""
    names = sorted(set(available))
    shown = ", ".join(names[:60]) + (f", ... ({len(names)} in all)" if len(names) > 60 else "")
    msg = f"no channel {name!r}{where}; the file has: {shown or '(no channels)'}"
    raise InputFileError(path, msg + "; fix the name in the channel map")


def as_samples(
    path: str, name: str, time_s: object, values: object, unit: str, group: str = ""
) -> ChannelData:
    """Check one channel's arrays (1-D, equal length, finite, increasing time) and wrap them."""
    label = ChannelData(name, np.empty(0), np.empty(0), group=group).where
    try:
        t = np.asarray(time_s, dtype=float).ravel()
        v = np.asarray(values, dtype=float).ravel()
    except (TypeError, ValueError):
        raise InputFileError(path, f"{label}: samples are not numbers") from None
    if t.size != v.size:
        raise InputFileError(path, f"{label} has {v.size} samples but {t.size} time stamps")
    if t.size < 2:
        raise InputFileError(path, f"{label} has {t.size} samples; expected many")
    bad = np.flatnonzero(~np.isfinite(v))
    if bad.size:
        msg = f"{label}: sample {bad[0]} (t = {t[bad[0]]:.6g} s) is {v[bad[0]]!r}"
        raise InputFileError(path, f"{msg}; expected finite numbers")
    step = np.diff(t)
    bad = np.flatnonzero(~(step > 0))
    if bad.size:
        msg = f"{label}: time does not increase at sample {bad[0] + 1} "
        raise InputFileError(path, msg + f"(t = {t[bad[0] + 1]!r} s); expected increasing time")
    return ChannelData(name, t, v, unit.strip(), group)


_SYNTHETIC_XML = re.compile(r'name\s*=\s*"synthetic"[^>]*>\s*(true|false)\s*<', re.I)
_SYNTHETIC_TEXT = re.compile(r"\bsynthetic\s*[:=]\s*(true|false)\b", re.I)


def synthetic_flag(value: object) -> str | None:
    """``"true"``/``"false"`` when ``value`` (a property or comment text) states it, else None."""
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, int | np.integer) and int(value) in (0, 1):
        return "true" if int(value) else "false"
    if isinstance(value, str):
        text = value.strip().lower()
        if text in ("true", "false"):
            return text
        match = _SYNTHETIC_XML.search(value) or _SYNTHETIC_TEXT.search(value)
        if match:
            return match.group(1).lower()
    return None
