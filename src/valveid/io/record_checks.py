"""Checks shared by every source of a measured record: CSV, Parquet and in-memory arrays.

:mod:`valveid.io.records` parses a file into column arrays and metadata strings; the functions
here check them all the same way: column names (units live in the names), the camshaft speed
and other metadata, finite values, a strictly increasing and gap-free grid of at most one
revolution, and physically plausible magnitudes. A *locator* turns a 0-based sample index into
where the user finds it: a CSV line, a Parquet data row or an array index.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from valveid.errors import InputFileError
from valveid.limits import MAX_CAM_RPM

ANGLE_COLUMN = "cam_angle_deg"
TIME_COLUMN = "time_s"
CHANNELS = ("valve_lift_mm", "tappet_disp_mm", "valve_velocity_m_s")
COLUMNS = (ANGLE_COLUMN, TIME_COLUMN, *CHANNELS)
UNITS = {
    ANGLE_COLUMN: "deg",
    TIME_COLUMN: "s",
    "valve_lift_mm": "mm",
    "tappet_disp_mm": "mm",
    "valve_velocity_m_s": "m/s",
}
PLAUSIBLE_LIMITS = {"valve_lift_mm": 50.0, "tappet_disp_mm": 10.0, "valve_velocity_m_s": 100.0}
"""Largest plausible magnitude of each channel; beyond it the column is surely in other units."""
GAP_FACTOR = 1.5  # a spacing above this times the median spacing is a gap
SPEED_RTOL = 1e-6  # cam_rpm and engine_rpm / 2 must agree this closely (relative)
REVOLUTION_DEG = 360.0

_STEMS = {
    "cam_angle": ANGLE_COLUMN,
    "time": TIME_COLUMN,
    "valve_lift": "valve_lift_mm",
    "tappet_disp": "tappet_disp_mm",
    "valve_velocity": "valve_velocity_m_s",
}
_KEY = re.compile(r"[a-z][a-z0-9_]*\Z")

Locator = Callable[[int], tuple[int | None, str]]
"""Maps a 0-based sample index to (1-based file line or None, label such as ``data row 3``)."""


@dataclass(frozen=True)
class CheckedSamples:
    """The validated content of a record, in the record's units.

    Attributes
    ----------
    cam_rpm : float
        Camshaft speed, rev/min.
    cam_angle_deg : numpy.ndarray
        Strictly increasing cam angles (read-only); converted from ``time_s`` if need be.
    channels : dict of str to numpy.ndarray
        Measured channels (read-only arrays), in the order given.
    metadata : dict of str to str
        All metadata, with ``cam_rpm`` set to a string that parses to exactly ``cam_rpm``.
    """

    cam_rpm: float
    cam_angle_deg: np.ndarray
    channels: dict[str, np.ndarray]
    metadata: dict[str, str]


class Metadata:
    """Metadata gathered from several sources, remembering where each key came from.

    Parameters
    ----------
    path : str
        The record file, named in errors.
    """

    def __init__(self, path: str) -> None:
        self.path = path
        self.values: dict[str, str] = {}
        self.rows: dict[str, int] = {}
        self.origin: dict[str, str] = {}

    def add(self, key: str, value: str, origin: str, row: int | None = None) -> None:
        """Add ``key``; a key already present must have the same value (else an error)."""
        if key in self.values:
            if not _same_value(self.values[key], value):
                msg = (
                    f"metadata {key!r} conflicts: {self.values[key]!r} in {self.origin[key]} "
                    f"but {value!r} in {origin}; give one value"
                )
                raise InputFileError(self.path, msg, row=self.rows.get(key, row))
            return
        self.values[key], self.origin[key] = value, origin
        if row is not None:
            self.rows[key] = row

    def fail(self, key: str, expected: str) -> None:
        """Raise an error about the value of ``key``, naming its line or source."""
        row = self.rows.get(key)
        where = "" if row is not None else f" ({self.origin.get(key, 'metadata')})"
        msg = f"metadata {key} = {self.values[key]!r}{where}: expected {expected}"
        raise InputFileError(self.path, msg, row=row)

    def number(self, key: str, expected: str, test: Callable[[float], bool]) -> float | None:
        """The value of ``key`` as a finite float passing ``test``; None when absent."""
        if key not in self.values:
            return None
        try:
            value = float(self.values[key])
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and test(value)):
            self.fail(key, expected)
        return value


def _same_value(a: str, b: str) -> bool:
    if a == b or (a.lower() == b.lower() and a.lower() in ("true", "false")):
        return True
    try:
        return float(a) == float(b)
    except ValueError:
        return False


def check_key(path: str, key: object, row: int | None = None) -> str:
    """Return ``key`` if it is lower-case letters, digits and underscores, else raise."""
    if isinstance(key, str) and _KEY.match(key):
        return key
    hint = re.sub(r"[^a-z0-9]+", "_", str(key).lower()).strip("_")
    msg = f"metadata key {key!r}: expected lower-case letters, digits and underscores ({hint!r}?)"
    raise InputFileError(path, msg, row=row)


def metadata_text(path: str, key: str, value: object) -> str:
    """Metadata value as stored: strings stripped, booleans ``true``/``false``, numbers exact."""
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return repr(float(value))
    if isinstance(value, str) and "\n" not in value and "\r" not in value:
        return value.strip()
    msg = f"metadata {key!r} = {value!r}: expected a one-line string, a number or a boolean"
    raise InputFileError(path, msg)


def check_columns(path: str, names: list[str], row: int | None = None) -> str:
    """Check column names and return the axis column (``cam_angle_deg`` or ``time_s``).

    Raises
    ------
    InputFileError
        For an empty, duplicate or unknown name (with a wrong-units hint), no or both axis
        columns, or no measurement channel. A header with no known column is not quoted.
    """
    if not any(name in COLUMNS or _column_hint(name) for name in names):
        # Not a record at all: its text is not quoted (it may be anything, e.g. a secret).
        msg = "no known column in the column header: not a record; valid columns are "
        raise InputFileError(path, msg + ", ".join(COLUMNS), row=row)
    seen: dict[str, int] = {}
    for number, name in enumerate(names, start=1):
        if not name:
            raise InputFileError(path, f"column {number} has no name", row=row)
        if name in seen:
            msg = f"duplicate column {name!r} (columns {seen[name]} and {number})"
            raise InputFileError(path, f"{msg}; expected each column once", row=row)
        seen[name] = number
        if name not in COLUMNS:
            msg = f"unknown column {name!r}: {_column_hint(name)}valid columns are "
            raise InputFileError(path, msg + ", ".join(COLUMNS), row=row)
    axes = [name for name in (ANGLE_COLUMN, TIME_COLUMN) if name in seen]
    if len(axes) != 1:
        found = "both {} and {} columns" if axes else "no {} or {} column"
        msg = f"{found.format(ANGLE_COLUMN, TIME_COLUMN)}; expected exactly one of them"
        raise InputFileError(path, msg, row=row)
    if not any(name in CHANNELS for name in seen):
        msg = f"no measurement channel; expected one or more of {', '.join(CHANNELS)}"
        raise InputFileError(path, msg, row=row)
    return axes[0]


def _column_hint(name: str) -> str:
    if any(sep in name for sep in ";\t"):
        return "columns must be separated by commas; "
    lower = name.lower()
    if lower in COLUMNS:
        return f"column names are lower case: expected {lower}; "
    for stem, known in _STEMS.items():
        if lower == stem or lower.startswith(stem + "_"):
            return f"wrong units: expected {known} (in {UNITS[known]}); "
    return ""


def resolve_speed(meta: Metadata, given: float | None = None) -> float:
    """Camshaft speed from ``cam_rpm`` or ``engine_rpm / 2`` (or ``given``), all agreeing.

    Sets ``meta.values["cam_rpm"]`` to the exact speed when it was absent or only close.
    """
    positive = f"a positive, finite speed in rev/min, at most {MAX_CAM_RPM:g} (valveid.limits)"
    cam = meta.number("cam_rpm", positive, lambda v: 0 < v <= MAX_CAM_RPM)
    engine = meta.number(
        "engine_rpm",
        f"a positive, finite speed in rev/min, at most {2.0 * MAX_CAM_RPM:g} (twice the "
        "camshaft's limit)",
        lambda v: 0 < v <= 2.0 * MAX_CAM_RPM,
    )
    if given is not None:
        if not (math.isfinite(given) and 0 < given <= MAX_CAM_RPM):
            raise InputFileError(meta.path, f"cam_rpm = {given!r}: expected {positive}")
        if cam is not None and abs(cam - given) > SPEED_RTOL * given:
            meta.fail("cam_rpm", f"{given!r}, the cam_rpm given")
    speed = given if given is not None else cam
    if speed is None and engine is None:
        msg = (
            "no camshaft speed: add a '# cam_rpm: 1500' line (camshaft rev/min) or "
            "'# engine_rpm: 3000' (crankshaft rev/min; cam_rpm = engine_rpm / 2) before the "
            "header, or a cam_rpm key in the sidecar PATH.meta.toml"
        )
        raise InputFileError(meta.path, msg)
    if speed is None:
        speed = engine / 2.0
    elif engine is not None and abs(engine / 2.0 - speed) > SPEED_RTOL * speed:
        meta.fail("engine_rpm", f"2 x cam_rpm = {2.0 * speed!r} (within {SPEED_RTOL:g} relative)")
    speed = float(speed)
    if cam != speed:
        meta.values["cam_rpm"] = repr(speed)
    return speed


def _check_metadata_values(meta: Metadata) -> None:
    if "synthetic" in meta.values and meta.values["synthetic"].lower() not in ("true", "false"):
        meta.fail("synthetic", "true or false")
    meta.number("noise_mm", "a non-negative noise level in mm", lambda v: v >= 0)
    meta.number("seed", "a non-negative integer", lambda v: v >= 0 and v.is_integer())
    meta.number("cam_angle_at_t0_deg", "a finite angle in degrees", lambda v: True)


def check_samples(
    meta: Metadata,
    axis: str,
    data: dict[str, np.ndarray],
    locate: Locator,
    given_rpm: float | None = None,
) -> CheckedSamples:
    """Check speed, metadata and samples; convert ``time_s`` to cam angle.

    Parameters
    ----------
    meta : Metadata
        Everything gathered from the file, sidecar or caller.
    axis : str
        ``cam_angle_deg`` or ``time_s`` (from :func:`check_columns`).
    data : dict of str to numpy.ndarray
        Equal-length float columns: the axis and the channels.
    locate : Locator
        Names the sample at fault in errors.
    given_rpm : float, optional
        Camshaft speed given by the caller instead of (or agreeing with) the metadata.

    Returns
    -------
    CheckedSamples

    Raises
    ------
    InputFileError
        For a missing or bad speed, bad metadata, fewer than 2 samples, a non-finite value,
        a repeated or decreasing axis value, a gap, a span over 360 deg or an implausible value.
    """
    path = meta.path

    def fail(index: int, message: str) -> None:
        row, label = locate(int(index))
        raise InputFileError(path, f"{label}: {message}" if label else message, row=row)

    speed = resolve_speed(meta, given_rpm)
    _check_metadata_values(meta)
    size = data[axis].size
    if size < 2:
        found = "no data rows" if size == 0 else "only one data row"
        raise InputFileError(path, f"{found}; expected at least 2")
    for name, values in data.items():
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            fail(bad[0], f"column {name}: {float(values[bad[0]])!r}; expected a finite number")
    x = data[axis]
    bad = np.flatnonzero(np.diff(x) <= 0)
    if bad.size:
        i = bad[0] + 1
        how = "repeats" if x[i] == x[i - 1] else "is less than"
        msg = f"column {axis}: {float(x[i])!r} {how} the previous row's {float(x[i - 1])!r}"
        fail(i, f"{msg}; expected strictly increasing values")
    angle = x.copy()
    if axis == TIME_COLUMN:
        angle = float(meta.values.get("cam_angle_at_t0_deg", 0.0)) + 6.0 * speed * x
        bad = np.flatnonzero(~np.isfinite(angle))
        if bad.size:
            fail(
                bad[0],
                f"column {axis}: the cam angle from time and camshaft speed "
                f"({speed!r} rev/min) is not finite; expected a realistic speed",
            )
    _check_grid(angle, fail)
    channels: dict[str, np.ndarray] = {}
    for name in (n for n in data if n in CHANNELS):
        values, limit = data[name].copy(), PLAUSIBLE_LIMITS[name]
        bad = np.flatnonzero(np.abs(values) > limit)
        if bad.size:
            msg = f"column {name}: {float(values[bad[0]])!r} is beyond the plausible"
            unit = UNITS[name]
            fail(bad[0], f"{msg} +/-{limit:g} {unit}: a unit mistake? (expected {unit})")
        values.setflags(write=False)
        channels[name] = values
    angle.setflags(write=False)
    return CheckedSamples(speed, angle, channels, dict(meta.values))


def _check_grid(angle: np.ndarray, fail: Callable[[int, str], None]) -> None:
    """Reject gaps (spacing > GAP_FACTOR x median) and spans of more than one revolution."""
    spacing = np.diff(angle)
    median = float(np.median(spacing))
    bad = np.flatnonzero(spacing > GAP_FACTOR * median)
    if bad.size:
        msg = (
            f"gap of {float(spacing[bad[0]]):.6g} deg in the angle grid ends here, more than "
            f"{GAP_FACTOR:g} x the median spacing {median:.6g} deg; expected evenly spaced "
            "samples with no rows missing"
        )
        fail(bad[0] + 1, msg)
    beyond = np.flatnonzero(angle - angle[0] > REVOLUTION_DEG * (1 + 1e-12))
    if beyond.size:
        msg = (
            f"the record spans {float(angle[-1] - angle[0]):.6g} deg, more than one revolution; "
            "records must be one revolution (360 deg) or less"
        )
        fail(beyond[0], msg)
