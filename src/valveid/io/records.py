"""Measured records: rig channels over at most one camshaft revolution (docs/data-format.md).

A record holds the cam angle grid, the camshaft speed and one or more measured channels
(valve lift, tappet displacement, valve velocity), with units in the column names. It is read
from CSV (``# key: value`` metadata lines, a header, numeric rows) or Parquet, with optional
metadata in a sidecar ``PATH.meta.toml``; :mod:`valveid.io.record_checks` checks every source
the same way. Errors name the file, the line (CSV) or data row (Parquet) and the column at
fault, and say what was expected.

Examples
--------
>>> import numpy as np
>>> rec = make_record(np.arange(0.0, 360.0, 0.5), 1500.0,
...                   {"valve_lift_mm": np.zeros(720)}, {"source": "doctest"})
>>> rec.metadata
{'source': 'doctest', 'cam_rpm': '1500.0'}
>>> float(rec.time_s[-1])  # 359.5 deg at 9000 deg/s
0.03994444444444444
"""

from __future__ import annotations

import logging
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from valveid.errors import InputFileError
from valveid.io.atomic import atomic_write, atomic_write_text
from valveid.io.file_checks import (
    MAX_RECORD_BYTES,
    MAX_TOML_BYTES,
    check_input,
    read_input_bytes,
)
from valveid.io.record_checks import (
    ANGLE_COLUMN,
    CHANNELS,
    PLAUSIBLE_LIMITS,
    TIME_COLUMN,
    UNITS,
    CheckedSamples,
    Locator,
    Metadata,
    check_columns,
    check_key,
    check_samples,
    metadata_text,
)

__all__ = [
    "ANGLE_COLUMN",
    "CHANNELS",
    "PLAUSIBLE_LIMITS",
    "TIME_COLUMN",
    "Record",
    "make_record",
    "read_record",
    "record_files",
    "sidecar_path",
    "write_record",
]

logger = logging.getLogger(__name__)

_MEMORY = "<memory>"
_Parsed = tuple[Metadata, str, dict[str, np.ndarray], Locator]  # meta, axis, columns, locator
_HEADER_META = re.compile(r"#\s*(\S+?)\s*:(.*)\Z")  # "# key: value"; the key is one word


@dataclass(frozen=True, eq=False)
class Record:
    """One measured (or synthetic) record over at most one camshaft revolution.

    Build records with :func:`make_record` or :func:`read_record`, which validate them.

    Attributes
    ----------
    path : str or None
        The file it was read from, if any.
    cam_rpm : float
        Camshaft speed, rev/min (half the engine speed).
    cam_angle_deg : numpy.ndarray
        Strictly increasing cam angles, degrees, spanning at most 360 degrees (read-only).
    channels : dict of str to numpy.ndarray
        Measured channels, keys among :data:`CHANNELS`, each as long as ``cam_angle_deg``.
    metadata : dict of str to str
        All metadata; always holds ``cam_rpm``, as a string that parses to exactly ``cam_rpm``.
    """

    path: str | None
    cam_rpm: float
    cam_angle_deg: np.ndarray
    channels: dict[str, np.ndarray]
    metadata: dict[str, str] = field(default_factory=dict)

    @property
    def time_s(self) -> np.ndarray:
        """Time since the first sample, s: ``(angle - angle[0]) / (6 * cam_rpm)``."""
        return (self.cam_angle_deg - self.cam_angle_deg[0]) / (6.0 * self.cam_rpm)

    @property
    def cam_angle_rad(self) -> np.ndarray:
        """Cam angles, radians."""
        return np.radians(self.cam_angle_deg)

    def to_pandas(self) -> pd.DataFrame:
        """Samples as a table (angle, time, channels); ``attrs`` hold path, speed, metadata."""
        columns = {ANGLE_COLUMN: self.cam_angle_deg, TIME_COLUMN: self.time_s, **self.channels}
        frame = pd.DataFrame(columns)
        frame.attrs.update(path=self.path, cam_rpm=self.cam_rpm, metadata=dict(self.metadata))
        return frame


def sidecar_path(path: str | os.PathLike[str]) -> Path:
    """The optional metadata sidecar of a record file: ``PATH.meta.toml``."""
    return Path(f"{os.fspath(path)}.meta.toml")


def record_files(path: str | os.PathLike[str]) -> list[tuple[Path, str]]:
    """The files reading a record reads: the record and, if it exists, its sidecar, each with
    what it is (inputs that no output may replace, :func:`valveid.io.file_checks.check_outputs`).
    """
    files = [(Path(path), "record")]
    side = sidecar_path(path)
    if os.path.lexists(side):
        files.append((side, "record's sidecar"))
    return files


def read_record(path: str | os.PathLike[str]) -> Record:
    """Read and validate a record from CSV, or Parquet when the suffix is ``.parquet``.

    Parameters
    ----------
    path : str or os.PathLike
        The record file. Metadata in ``PATH.meta.toml``, if present, is merged in.

    Returns
    -------
    Record

    Raises
    ------
    MissingFileError
        If the file does not exist.
    InputFileError
        If the file, its metadata or its sidecar is malformed (docs/data-format.md lists the
        checks), is not a regular file, or is larger than
        :data:`~valveid.io.file_checks.MAX_RECORD_BYTES`; the message names the file, the line
        or data row and the column.
    """
    path = check_input(path, "record file", MAX_RECORD_BYTES)
    reader = _read_parquet if path.suffix.lower() == ".parquet" else _read_csv
    meta, axis, data, locate = reader(path)
    checked = check_samples(meta, axis, data, locate)
    logger.debug("read %s: %d samples of %s", path, checked.cam_angle_deg.size, list(data))
    return _record(str(path), checked)


def write_record(path: str | os.PathLike[str], record: Record) -> None:
    """Write a record atomically as CSV (``.csv``, ``.txt``) or Parquet (``.parquet``).

    CSV gets one ``# key: value`` line per metadata key (``cam_rpm`` first), the header and
    rows of ``repr`` floats, so reading the file back gives the same numbers exactly. Parquet
    gets float64 columns and the metadata as key-value schema metadata.

    Parameters
    ----------
    path : str or os.PathLike
        Destination; the suffix picks the format. An existing file is replaced only once the
        new one is complete (:func:`valveid.io.atomic.atomic_write`).
    record : Record
        Validated again first (errors name ``<memory>``), so no invalid file is written.

    Raises
    ------
    InputFileError
        If the record is invalid, the suffix is unknown, or Parquet is asked for without
        pyarrow installed.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".txt", ".parquet"):
        msg = f"unknown suffix {path.suffix!r}; expected .csv or .parquet"
        raise InputFileError(str(path), msg)
    rec = make_record(record.cam_angle_deg, record.cam_rpm, record.channels, record.metadata)
    meta = {"cam_rpm": rec.metadata["cam_rpm"], **rec.metadata}
    columns = {ANGLE_COLUMN: rec.cam_angle_deg, **rec.channels}
    if suffix == ".parquet":
        pa, pq = _pyarrow(str(path))
        arrays = {name: pa.array(values, type=pa.float64()) for name, values in columns.items()}
        schema_meta = {key.encode(): value.encode() for key, value in meta.items()}
        with atomic_write(path, mode="wb") as handle:
            pq.write_table(pa.table(arrays, metadata=schema_meta), handle)
        return
    lines = [f"# {key}: {value}".rstrip() for key, value in meta.items()]
    lines.append(",".join(columns))
    rows = np.column_stack(list(columns.values())).tolist()
    lines.extend(",".join(map(repr, row)) for row in rows)
    atomic_write_text(path, "\n".join(lines) + "\n")


def make_record(
    cam_angle_deg: Any,
    cam_rpm: float,
    channels: Mapping[str, Any],
    metadata: Mapping[str, Any] | None = None,
    path: str | None = None,
) -> Record:
    """Build a validated record from arrays (the simulator's synthetic records use this).

    Parameters
    ----------
    cam_angle_deg : array_like
        Strictly increasing cam angles, degrees, at most 360 degrees from first to last.
    cam_rpm : float
        Camshaft speed, rev/min; metadata ``cam_rpm`` / ``engine_rpm``, if given, must agree.
    channels : mapping of str to array_like
        One or more of :data:`CHANNELS`, each as long as ``cam_angle_deg``.
    metadata : mapping of str to str, number or bool, optional
        Lower-case keys; values are stored as strings (``True`` becomes ``"true"``).
    path : str, optional
        Recorded as ``Record.path`` and named in errors (``<memory>`` when None).

    Returns
    -------
    Record

    Raises
    ------
    InputFileError
        Under the checks of :func:`read_record`; samples are named by 0-based index.
    """
    name = _MEMORY if path is None else str(path)
    meta = Metadata(name)
    for key, value in (metadata or {}).items():
        meta.add(check_key(name, key), metadata_text(name, key, value), "metadata")
    try:
        speed = float(cam_rpm)
    except (TypeError, ValueError):
        raise InputFileError(name, f"cam_rpm = {cam_rpm!r}: expected a number (rev/min)") from None
    check_columns(name, [ANGLE_COLUMN, *channels])
    arrays = [(ANGLE_COLUMN, cam_angle_deg), *channels.items()]
    data = {col: _as_vector(name, col, values) for col, values in arrays}
    size = data[ANGLE_COLUMN].size
    for col, values in data.items():
        if values.size != size:
            msg = f"channel {col} has {values.size} samples but {ANGLE_COLUMN} has {size}"
            raise InputFileError(name, f"{msg}; expected equal lengths")
    checked = check_samples(meta, ANGLE_COLUMN, data, lambda i: (None, f"index {i}"), speed)
    return _record(path, checked)


def _record(path: str | None, checked: CheckedSamples) -> Record:
    c = checked
    return Record(path, c.cam_rpm, c.cam_angle_deg, c.channels, c.metadata)


def _as_vector(path: str, name: str, values: Any) -> np.ndarray:
    try:
        array = np.array(values, dtype=float)
    except (TypeError, ValueError):
        raise InputFileError(path, f"{name}: expected an array of numbers") from None
    if array.ndim != 1:
        raise InputFileError(path, f"{name} has shape {array.shape}; expected a 1-D array")
    return array


def _read_sidecar(path: Path, meta: Metadata) -> None:
    """Merge ``PATH.meta.toml`` into ``meta``, if it exists."""
    side = sidecar_path(path)
    if not side.exists():
        return
    try:
        table = tomllib.loads(
            read_input_bytes(side, "record sidecar", MAX_TOML_BYTES).decode("utf-8-sig")
        )
    except UnicodeDecodeError:
        raise InputFileError(str(side), "not a UTF-8 text file; expected a TOML table") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputFileError(str(side), f"not valid TOML ({exc})") from None
    for key, value in table.items():
        text = metadata_text(str(side), key, value)
        meta.add(check_key(str(side), key), text, f"sidecar {side}")


def _read_csv(path: Path) -> _Parsed:
    """Parse a CSV record into metadata, axis name, float columns and a line locator."""
    name = str(path)
    raw = read_input_bytes(path, "record file", MAX_RECORD_BYTES)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        msg = f"not a UTF-8 text file (undecodable byte at offset {exc.start})"
        raise InputFileError(name, f"{msg}; expected a CSV record or a .parquet file") from None
    if "\x00" in text:
        raise InputFileError(name, "not a UTF-8 text file (contains NUL bytes)")
    if not text.strip():
        raise InputFileError(name, "the file is empty; expected metadata lines, a header, rows")
    meta = Metadata(name)
    header: tuple[int, list[str]] | None = None
    rows: list[tuple[int, list[str]]] = []
    for number, line in enumerate(text.split("\n"), start=1):
        line = line.strip()
        if not line:
            continue
        if line.startswith("#"):
            match = _HEADER_META.match(line)
            if match and header is not None:
                msg = "metadata line after the column header; expected it before the header"
                raise InputFileError(name, msg, row=number)
            if match:
                key = check_key(name, match.group(1), row=number)
                meta.add(key, match.group(2).strip(), f"line {number}", row=number)
        elif header is None:
            header = number, [col.strip().strip('"').strip() for col in line.split(",")]
        else:
            rows.append((number, line.split(",")))
    if header is None:
        msg = f"no column header and no data rows; expected e.g. '{ANGLE_COLUMN},valve_lift_mm'"
        raise InputFileError(name, msg)
    header_line, names = header
    axis = check_columns(name, names, row=header_line)
    if not rows:
        msg = f"no data rows after the column header (line {header_line}); expected at least 2"
        raise InputFileError(name, msg)
    _read_sidecar(path, meta)
    table = np.empty((len(rows), len(names)))
    for k, (number, fields) in enumerate(rows):
        if len(fields) != len(names):
            found = f"{len(fields)} field{'s' if len(fields) != 1 else ''}"
            msg = f"{found}; expected {len(names)} ({','.join(names)})"
            raise InputFileError(name, msg, row=number)
        for j, value in enumerate(fields):
            try:
                table[k, j] = float(value)
            except ValueError:
                shown = f"{value.strip()!r} is not a number" if value.strip() else "empty field"
                msg = f"column {names[j]}: {shown}; expected a number in {UNITS[names[j]]}"
                raise InputFileError(name, msg, row=number) from None
    lines = [number for number, _ in rows]
    data = {col: table[:, j] for j, col in enumerate(names)}
    return meta, axis, data, lambda i: (lines[i], "")


def _pyarrow(path: str) -> tuple[Any, Any]:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        msg = "Parquet needs pyarrow: pip install pyarrow (or use CSV)"
        raise InputFileError(path, msg) from exc
    return pa, pq


def _read_parquet(path: Path) -> _Parsed:
    """Parse a Parquet record into metadata, axis name, float columns and a row locator."""
    name = str(path)
    pa, pq = _pyarrow(name)
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        raise InputFileError(name, f"not a readable Parquet file ({exc})") from None
    meta = Metadata(name)
    for raw_key, raw_value in (table.schema.metadata or {}).items():
        try:
            key, value = raw_key.decode("utf-8"), raw_value.decode("utf-8")
        except UnicodeDecodeError:
            raise InputFileError(name, f"Parquet metadata {raw_key!r} is not UTF-8") from None
        if key != "pandas" and not key.startswith("ARROW:"):
            text = metadata_text(name, key, value)
            meta.add(check_key(name, key), text, "the Parquet metadata")
    names = list(table.column_names)
    axis = check_columns(name, names)
    _read_sidecar(path, meta)
    data: dict[str, np.ndarray] = {}
    for j, col in enumerate(names):
        column = table.column(j)
        if not (pa.types.is_floating(column.type) or pa.types.is_integer(column.type)):
            raise InputFileError(name, f"column {col} has type {column.type}; expected numbers")
        if column.null_count:
            first = int(np.flatnonzero(column.is_null().to_numpy(zero_copy_only=False))[0])
            msg = f"data row {first + 1}: column {col} is empty (null); expected a number"
            raise InputFileError(name, msg)
        data[col] = np.asarray(column.to_numpy(), dtype=float)
    return meta, axis, data, lambda i: (None, f"data row {i + 1}")
