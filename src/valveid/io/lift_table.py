"""Read and write cam lift tables: flat-follower lift ``S`` (mm) over one camshaft revolution.

The file is a UTF-8 CSV (a BOM is accepted) whose header names exactly the columns
``cam_angle_deg`` and ``cam_lift_mm``, in either order. Lines starting with ``#`` are comments
and blank lines are ignored, anywhere in the file. Each error names the file, the 1-based
physical line and the column at fault, and says what was expected.
"""

from __future__ import annotations

import csv
import math
import os

import numpy as np

from valveid.errors import InputFileError, close_matches
from valveid.io.atomic import atomic_write
from valveid.io.file_checks import MAX_LIFT_TABLE_BYTES, read_input_bytes
from valveid.limits import MAX_CAM_LIFT_MM

ANGLE = "cam_angle_deg"
LIFT = "cam_lift_mm"
COLUMNS = (ANGLE, LIFT)
MIN_POINTS = 36
CLOSING_ANGLE_TOL_DEG = 1e-6  # a last row this close to first + 360 deg is a closing row,
CLOSING_LIFT_TOL_MM = 1e-6  # dropped when its lift equals the first row's this closely
BASE_CIRCLE_TOL_MM = 1e-3  # the lowest lift must be this close to zero
WRAP_LIFT_TOL_MM = 0.05  # first and last rows' lift must agree this closely
_EXPECTED = f"expected a header naming exactly the columns {ANGLE}, {LIFT}"

_Row = tuple[int, float, float]  # (physical line, angle, lift)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _suggest(name: str, missing: list[str]) -> str | None:
    """Return the expected column an unknown column name was probably meant to be."""
    low = name.lower()
    for col, keys in ((LIFT, ("lift",)), (ANGLE, ("angle", "theta", "deg"))):
        if col in missing and any(k in low for k in keys):
            return col
    close = close_matches(low, missing)
    return close[0] if close else None


def _column_index(path: str, line: int, header: list[str]) -> dict[str, int]:
    """Check the header row and return the position of each expected column."""
    found = ", ".join(map(repr, header))
    missing = [c for c in COLUMNS if c not in header]
    extra = [h for h in header if h not in COLUMNS]
    dupes = sorted({repr(h) for h in header if header.count(h) > 1})
    if all(_is_number(h) for h in header):
        msg = f"no header row (found data {found}); {_EXPECTED}"
    elif not any(h in COLUMNS or _suggest(h, list(COLUMNS)) for h in header):
        # Not a lift table at all: its first line is not quoted (it may be anything).
        msg = f"the first line is not a lift-table header; {_EXPECTED}"
    elif dupes:
        msg = f"duplicate column(s) {', '.join(dupes)}; {_EXPECTED}"
    elif missing:
        hints = [f"{h!r} -> {s!r}" for h in extra if (s := _suggest(h, missing))]
        hint = f" (rename {', '.join(hints)}; lift must be in mm)" if hints else ""
        msg = f"missing column(s) {', '.join(missing)}: found {found}; {_EXPECTED}{hint}"
    elif extra:
        msg = f"unexpected extra column(s) {', '.join(map(repr, extra))}; {_EXPECTED}"
    else:
        return {c: header.index(c) for c in COLUMNS}
    raise InputFileError(path, msg, row=line)


def _read_text(path: str) -> str:
    """Return the file's text with newlines normalised; raise valveid errors if unreadable."""
    raw = read_input_bytes(path, "lift table file", MAX_LIFT_TABLE_BYTES)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        msg = f"not a UTF-8 text CSV (undecodable byte at offset {exc.start})"
        raise InputFileError(path, msg) from None
    if "\x00" in text:
        raise InputFileError(path, "not a UTF-8 text CSV (contains NUL bytes)")
    return text.replace("\r\n", "\n").replace("\r", "\n")


def _parse_value(path: str, line: int, column: str, text: str) -> float:
    """Parse one field as a finite float."""
    try:
        value = float(text)
    except ValueError:
        msg = f"column {column}: {text!r} is not a number; expected a decimal number"
        raise InputFileError(path, msg, row=line) from None
    if not math.isfinite(value):
        msg = f"column {column}: value {text!r} is not finite; expected a finite number"
        raise InputFileError(path, msg, row=line)
    return value


def _parse_rows(path: str, text: str) -> list[_Row]:
    """Parse header and data rows, checking each row on its own and against the previous one."""
    index: dict[str, int] | None = None
    rows: list[_Row] = []
    for line, raw in enumerate(text.split("\n"), start=1):
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        fields = [f.strip() for f in next(csv.reader([raw]))]
        if index is None:
            index = _column_index(path, line, fields)
            continue
        if len(fields) != len(COLUMNS):
            msg = f"expected {len(COLUMNS)} fields ({ANGLE}, {LIFT}), found {len(fields)}"
            raise InputFileError(path, msg, row=line)
        angle = _parse_value(path, line, ANGLE, fields[index[ANGLE]])
        lift = _parse_value(path, line, LIFT, fields[index[LIFT]])
        if rows and angle <= rows[-1][1]:
            msg = (
                f"column {ANGLE}: {angle:g} deg does not exceed {rows[-1][1]:g} deg on line "
                f"{rows[-1][0]}; angles must be strictly increasing"
            )
            raise InputFileError(path, msg, row=line)
        if lift < 0:
            msg = f"column {LIFT}: negative lift {lift:g} mm; expected S >= 0 from the base circle"
            raise InputFileError(path, msg, row=line)
        rows.append((line, angle, lift))
    if index is None:
        raise InputFileError(path, f"empty file, no header row; {_EXPECTED}")
    return rows


def _drop_closing_row(path: str, rows: list[_Row]) -> list[_Row]:
    """Reject a span over 360 deg; drop a closing row at first + 360 with the first's lift."""
    (_, first, lift0), (line, last, lift1) = rows[0], rows[-1]
    if last - first > 360 + CLOSING_ANGLE_TOL_DEG:
        msg = (
            f"column {ANGLE}: angles span {last - first:g} deg ({first:g} to {last:g}); expected "
            "less than one revolution (360 deg), or a closing row at exactly first + 360"
        )
        raise InputFileError(path, msg, row=line)
    if last - first < 360 - CLOSING_ANGLE_TOL_DEG:
        return rows
    if abs(lift1 - lift0) > CLOSING_LIFT_TOL_MM:
        msg = (
            f"column {LIFT}: non-periodic: lift at {first:g} deg ({lift0:g} mm) differs from "
            f"lift at {first:g}+360 deg ({lift1:g} mm); expected equal within "
            f"{CLOSING_LIFT_TOL_MM:g} mm"
        )
        raise InputFileError(path, msg, row=line)
    return rows[:-1]


def _check_revolution(path: str, line: np.ndarray, angle: np.ndarray, lift: np.ndarray) -> None:
    """Check coverage of the revolution, the base circle and periodicity across the wrap."""
    step = float(np.median(np.diff(angle)))
    if angle[0] + 360 - (angle[-1] + step) > 1.5 * step:
        msg = (
            f"column {ANGLE}: table does not cover one revolution: angles {angle[0]:g} to "
            f"{angle[-1]:g} deg with median spacing {step:g}; expected the last angle plus one "
            "spacing to reach first + 360 deg within 1.5 spacings"
        )
        raise InputFileError(path, msg)
    high = int(np.argmax(lift))
    if lift[high] > MAX_CAM_LIFT_MM:
        msg = f"column {LIFT}: lift {lift[high]:g} mm is above the limit of {MAX_CAM_LIFT_MM:g} mm"
        raise InputFileError(path, msg, row=int(line[high]))
    low = int(np.argmin(lift))
    if lift[low] > BASE_CIRCLE_TOL_MM:
        msg = (
            f"column {LIFT}: lowest lift is {lift[low]:g} mm, not 0; the table must be "
            "flat-follower lift measured from the base circle (minimum 0 within "
            f"{BASE_CIRCLE_TOL_MM:g} mm)"
        )
        raise InputFileError(path, msg, row=int(line[low]))
    if abs(lift[-1] - lift[0]) > WRAP_LIFT_TOL_MM:
        msg = (
            f"column {LIFT}: non-periodic: lift {lift[-1]:g} mm on the last row differs from "
            f"{lift[0]:g} mm on the first row (line {line[0]}) by more than "
            f"{WRAP_LIFT_TOL_MM:g} mm across the wrap"
        )
        raise InputFileError(path, msg, row=int(line[-1]))


def read_lift_table(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a cam lift table CSV: (cam_angle_deg, cam_lift_mm) over one revolution.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file (format in the module docstring).

    Returns
    -------
    cam_angle_deg : numpy.ndarray
        Strictly increasing float angles spanning less than 360 deg; a closing row at exactly
        ``first + 360`` deg with the first row's lift (within 1e-6 mm) is dropped.
    cam_lift_mm : numpy.ndarray
        Flat-follower lift, non-negative, 0 (within 1e-3 mm) on the base circle.

    Raises
    ------
    MissingFileError
        The file does not exist, or the path is a directory.
    InputFileError
        The file is not UTF-8 text, its header or a row is malformed, or the table does not
        describe one revolution of lift measured from the base circle.
    """
    path = os.fspath(path)
    rows = _parse_rows(path, _read_text(path))
    if rows:
        rows = _drop_closing_row(path, rows)
    if len(rows) < MIN_POINTS:
        msg = f"too few points: {len(rows)} rows over one revolution, need at least {MIN_POINTS}"
        raise InputFileError(path, msg)
    line, angle, lift = (np.array(c) for c in zip(*rows, strict=True))
    _check_revolution(path, line, angle, lift)
    return angle, lift


def write_lift_table(
    path: str | os.PathLike,
    cam_angle_deg: np.ndarray,
    cam_lift_mm: np.ndarray,
    *,
    comment: str | None = None,
) -> None:
    """Write a cam lift table in the format :func:`read_lift_table` reads, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination; written to a temporary file in the same directory, then moved into place
        with :func:`os.replace` (:func:`valveid.io.atomic.atomic_write`).
    cam_angle_deg, cam_lift_mm : numpy.ndarray
        1-D arrays of equal length, written at full (round-trip) precision.
    comment : str, optional
        Written first, each of its lines prefixed with ``#`` and a space.

    Raises
    ------
    InputFileError
        The arrays are not 1-D or differ in length.
    OSError
        The file cannot be written; an existing file at ``path`` is then left untouched.
    """
    path = os.fspath(path)
    angle = np.asarray(cam_angle_deg, dtype=float)
    lift = np.asarray(cam_lift_mm, dtype=float)
    if angle.ndim != 1 or angle.shape != lift.shape:
        msg = f"cannot write: expected 1-D {ANGLE} and {LIFT} of equal length, got shapes "
        raise InputFileError(path, f"{msg}{angle.shape} and {lift.shape}")
    with atomic_write(path, mode="w", encoding="utf-8") as fh:
        for text in comment.splitlines() if comment is not None else []:
            fh.write(f"# {text}".rstrip() + "\n")
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(COLUMNS)
        writer.writerows((repr(float(a)), repr(float(s))) for a, s in zip(angle, lift, strict=True))
