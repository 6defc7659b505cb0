"""Tests of the measured-record format: round trips, conversions, sidecars and every check."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from valveid.errors import InputFileError, MissingFileError, ValveidError
from valveid.io.atomic import atomic_write, atomic_write_bytes, atomic_write_text
from valveid.io.records import (
    CHANNELS,
    Record,
    make_record,
    read_record,
    sidecar_path,
    write_record,
)


def _pyarrow():
    """pyarrow and pyarrow.parquet, or skip the test that needs them (the Parquet ones)."""
    return pytest.importorskip("pyarrow"), pytest.importorskip("pyarrow.parquet")


ANGLES = np.arange(0.0, 360.0, 10.0)  # 36 rows, 0 .. 350 deg
HEADER = "cam_angle_deg,valve_lift_mm"


def _rows(angles: np.ndarray = ANGLES) -> list[str]:
    return [f"{a!r},{0.01 * a!r}" for a in angles.tolist()]


def _csv(rows: list[str] | None = None, header: str = HEADER, meta: tuple = ("cam_rpm: 1500",)):
    """CSV text: metadata lines (lines 1..len(meta)), the header, then the data rows."""
    lines = [f"# {m}" for m in meta] + [header] + (_rows() if rows is None else rows)
    return "\n".join(lines) + "\n"


def _replace(index: int, text: str) -> list[str]:
    rows = _rows()
    rows[index] = text
    return rows


def _write(tmp_path: Path, text: str, name: str = "rec.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _record(**metadata: object) -> Record:
    angle = np.linspace(-180.0, 179.5, 720)  # spacing 0.5 deg, not exact in binary
    lift = 9.3 * np.clip(np.cos(np.radians(angle)), 0.0, None) ** 2 + 1e-7 / 3
    tappet = 0.01 * np.sin(np.radians(angle)) / 7.0
    channels = {"valve_lift_mm": lift, "tappet_disp_mm": tappet}
    return make_record(angle, 1234.5678901234, channels, metadata or None)


# --- round trips and conversions -----------------------------------------------------------


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_round_trip_is_exact_and_keeps_metadata(tmp_path: Path, suffix: str) -> None:
    if suffix == ".parquet":
        _pyarrow()
    original = _record(source="rig 3: cylinder 2", synthetic=True, noise_mm=0.0125, seed=7)
    path = tmp_path / f"rec{suffix}"
    write_record(path, original)
    back = read_record(path)
    assert back.path == str(path)
    assert back.cam_rpm == original.cam_rpm
    np.testing.assert_array_equal(back.cam_angle_deg, original.cam_angle_deg)
    assert list(back.channels) == ["valve_lift_mm", "tappet_disp_mm"]
    for name, values in original.channels.items():
        np.testing.assert_array_equal(back.channels[name], values)
    assert back.metadata == original.metadata
    assert back.metadata["source"] == "rig 3: cylinder 2"
    assert back.metadata["synthetic"] == "true"
    assert back.metadata["seed"] == "7"
    assert float(back.metadata["cam_rpm"]) == original.cam_rpm
    if suffix == ".csv":
        assert path.read_text().startswith("# cam_rpm: 1234.5678901234\n")


def test_time_column_is_converted_to_cam_angle(tmp_path: Path) -> None:
    time = np.arange(20) * 1e-4  # at 1000 cam rev/min = 6000 deg/s: 0.6 deg steps
    rows = [f"{t!r},{0.5 * i}" for i, t in enumerate(time.tolist())]
    meta = ("cam_rpm: 1000", "cam_angle_at_t0_deg: -90")
    text = _csv(rows, header="time_s,valve_lift_mm", meta=meta)
    rec = read_record(_write(tmp_path, text))
    np.testing.assert_allclose(rec.cam_angle_deg, -90.0 + 6000.0 * time, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec.time_s, time, rtol=0, atol=1e-15)
    np.testing.assert_allclose(rec.cam_angle_rad, np.radians(rec.cam_angle_deg))
    frame = rec.to_pandas()
    assert list(frame.columns) == ["cam_angle_deg", "time_s", "valve_lift_mm"]
    assert frame.attrs["cam_rpm"] == 1000.0


def test_time_column_starts_at_zero_angle_by_default(tmp_path: Path) -> None:
    text = _csv(["0.0,0", "0.001,0", "0.002,0"], header="time_s,valve_lift_mm")
    rec = read_record(_write(tmp_path, text))
    np.testing.assert_allclose(rec.cam_angle_deg, [0.0, 9.0, 18.0])


@pytest.mark.parametrize(
    ("meta", "cam_rpm"),
    [
        (("engine_rpm: 3000",), 1500.0),
        (("engine_rpm: 3000", "cam_rpm: 1500"), 1500.0),
        (("cam_rpm: 1500.0000001", "engine_rpm: 3000"), 1500.0000001),
    ],
)
def test_engine_rpm_gives_half_the_cam_speed(tmp_path: Path, meta: tuple, cam_rpm: float) -> None:
    rec = read_record(_write(tmp_path, _csv(meta=meta)))
    assert rec.cam_rpm == cam_rpm
    assert float(rec.metadata["cam_rpm"]) == cam_rpm
    assert rec.metadata["engine_rpm"] == "3000"
    np.testing.assert_allclose(rec.time_s[1], 10.0 / (6.0 * cam_rpm))


def test_sidecar_supplies_and_adds_metadata(tmp_path: Path) -> None:
    path = _write(tmp_path, _csv(meta=("source: header", "seed: 3")))
    text = 'cam_rpm = 1200\nseed = 3\nsynthetic = false\ndescription = "from the sidecar"\n'
    sidecar_path(path).write_text(text)
    assert sidecar_path(path).name == "rec.csv.meta.toml"
    rec = read_record(path)
    assert rec.cam_rpm == 1200.0
    assert rec.metadata == {
        "source": "header",
        "seed": "3",
        "cam_rpm": "1200",
        "synthetic": "false",
        "description": "from the sidecar",
    }


def test_parquet_metadata_and_sidecar_are_merged(tmp_path: Path) -> None:
    pa, pq = _pyarrow()
    path = tmp_path / "rec.parquet"
    table = pa.table({"cam_angle_deg": ANGLES, "tappet_disp_mm": np.zeros(ANGLES.size)})
    pq.write_table(table.replace_schema_metadata({b"engine_rpm": b"2000"}), path)
    sidecar_path(path).write_text('source = "bench"\n')
    rec = read_record(path)
    assert rec.cam_rpm == 1000.0
    assert rec.metadata == {"engine_rpm": "2000", "source": "bench", "cam_rpm": "1000.0"}


def test_bom_crlf_blank_lines_and_plain_comments_are_accepted(tmp_path: Path) -> None:
    text = "# recorded on rig 3 by the night shift\n\n" + _csv()
    path = tmp_path / "rec.csv"
    path.write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    rec = read_record(path)
    assert rec.cam_angle_deg.size == ANGLES.size
    assert rec.metadata == {"cam_rpm": "1500"}


def test_record_arrays_are_read_only() -> None:
    rec = _record()
    with pytest.raises(ValueError, match="read-only"):
        rec.cam_angle_deg[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        rec.channels["valve_lift_mm"][0] = 1.0


def test_full_revolution_with_closing_row_is_accepted(tmp_path: Path) -> None:
    rec = read_record(_write(tmp_path, _csv(_rows(np.arange(0.0, 361.0, 10.0)))))
    assert rec.cam_angle_deg[-1] - rec.cam_angle_deg[0] == 360.0


# --- errors in CSV files -------------------------------------------------------------------

WRONG_UNITS = [
    ("valve_lift_m", "valve_lift_mm"),
    ("valve_lift_in", "valve_lift_mm"),
    ("valve_lift_um", "valve_lift_mm"),
    ("tappet_disp_um", "tappet_disp_mm"),
    ("valve_velocity_mm_s", "valve_velocity_m_s"),
    ("cam_angle_rad", "cam_angle_deg"),
]

# (text, line at fault or None, fragments the message must contain)
CSV_ERRORS = [
    pytest.param("", None, ["empty"], id="empty"),
    pytest.param(" \n\n", None, ["empty"], id="blank"),
    pytest.param("# cam_rpm: 1500\n", None, ["no column header"], id="no-header"),
    pytest.param(_csv([]), None, ["no data rows", "line 2"], id="no-data-rows"),
    pytest.param(_csv(_rows()[:1]), None, ["only one data row"], id="one-row"),
    pytest.param(_csv(meta=("source: x",)), None, ["no camshaft speed", "cam_rpm"], id="no-speed"),
    pytest.param(_csv(meta=("cam_rpm: fast",)), 1, ["cam_rpm", "'fast'", "positive"], id="rpm-nan"),
    pytest.param(_csv(meta=("cam_rpm: -5",)), 1, ["cam_rpm", "'-5'", "positive"], id="rpm-neg"),
    pytest.param(_csv(meta=("cam_rpm: 0",)), 1, ["cam_rpm", "positive"], id="rpm-zero"),
    pytest.param(_csv(meta=("engine_rpm: inf",)), 1, ["engine_rpm", "finite"], id="rpm-inf"),
    pytest.param(
        _csv(meta=("cam_rpm: 1500", "engine_rpm: 3100")),
        2,
        ["engine_rpm", "'3100'", "2 x cam_rpm = 3000.0"],
        id="rpm-disagree",
    ),
    pytest.param(
        _csv(header="cam_angle_deg,lift"),
        2,
        ["unknown column 'lift'", "valid columns are cam_angle_deg, time_s, valve_lift_mm"],
        id="unknown-column",
    ),
    *[
        pytest.param(
            _csv(header=f"cam_angle_deg,{bad}"),
            2,
            [f"unknown column '{bad}'", f"wrong units: expected {good}"],
            id=f"units-{bad}",
        )
        for bad, good in WRONG_UNITS
    ],
    pytest.param(
        _csv(header="cam_angle_deg;valve_lift_mm"), 2, ["separated by commas"], id="semicolons"
    ),
    pytest.param(
        _csv([f"{a},1,2" for a in ANGLES], header="cam_angle_deg,valve_lift_mm,valve_lift_mm"),
        2,
        ["duplicate column 'valve_lift_mm'", "columns 2 and 3"],
        id="duplicate-column",
    ),
    pytest.param(
        _csv(["1"] * 3, header="valve_lift_mm"), 2, ["no cam_angle_deg or time_s"], id="no-axis"
    ),
    pytest.param(
        _csv(["0,0,0"], header="cam_angle_deg,time_s,valve_lift_mm"),
        2,
        ["both cam_angle_deg and time_s", "exactly one"],
        id="both-axes",
    ),
    pytest.param(
        _csv(["0", "1"], header="cam_angle_deg"), 2, ["no measurement channel"], id="no-channel"
    ),
    pytest.param(_csv(_replace(4, "40.0,0.4,9")), 7, ["3 fields", "expected 2"], id="fields"),
    pytest.param(_csv(_replace(4, "40.0")), 7, ["1 field;", "expected 2"], id="fields-short"),
    pytest.param(
        _csv(_replace(5, "50.0,abc")),
        8,
        ["column valve_lift_mm", "'abc' is not a number"],
        id="nan",
    ),
    pytest.param(
        _csv(_replace(5, ",0.5")), 8, ["column cam_angle_deg", "empty field"], id="empty-field"
    ),
    pytest.param(
        _csv(_replace(6, "60.0,nan")), 9, ["column valve_lift_mm", "nan", "finite"], id="nan-value"
    ),
    pytest.param(
        _csv(_replace(6, "inf,0")), 9, ["column cam_angle_deg", "inf", "finite"], id="inf-angle"
    ),
    pytest.param(
        _csv(_replace(3, "20.0,0.3")),
        6,
        ["column cam_angle_deg", "20.0 repeats", "strictly increasing"],
        id="duplicate-angle",
    ),
    pytest.param(
        _csv(_replace(3, "15.0,0.3")),
        6,
        ["column cam_angle_deg", "15.0 is less than", "strictly increasing"],
        id="decreasing-angle",
    ),
    pytest.param(
        _csv(["0.0,0", "0.001,0", "0.001,0"], header="time_s,valve_lift_mm"),
        5,
        ["column time_s", "0.001 repeats"],
        id="duplicate-time",
    ),
    pytest.param(
        _csv(_rows()[:10] + _rows()[12:]),  # 90 deg on line 12, then 120 deg on line 13
        13,
        ["gap of 30 deg", "median spacing 10 deg"],
        id="gap",
    ),
    pytest.param(
        _csv(_rows(np.arange(0.0, 400.0, 10.0))),  # 370 deg, the first beyond 360, line 40
        40,
        ["spans 390 deg", "one revolution (360 deg) or less"],
        id="over-one-revolution",
    ),
    pytest.param(
        _csv(_replace(9, "90.0,5000")),
        12,
        ["column valve_lift_mm", "5000.0", "+/-50 mm", "unit mistake"],
        id="implausible-lift",
    ),
    pytest.param(
        _csv(["0,20", "1,0"], header="cam_angle_deg,tappet_disp_mm"),
        3,
        ["column tappet_disp_mm", "+/-10 mm", "unit mistake"],
        id="implausible-tappet",
    ),
    pytest.param(
        _csv(["0,0", "1,-500"], header="cam_angle_deg,valve_velocity_m_s"),
        4,
        ["column valve_velocity_m_s", "-500.0", "+/-100 m/s", "unit mistake"],
        id="implausible-velocity",
    ),
    pytest.param(
        _csv(meta=("cam_rpm: 1500", "cam_rpm: 1600")),
        1,
        ["'cam_rpm' conflicts", "'1500' in line 1", "'1600' in line 2"],
        id="header-conflict",
    ),
    pytest.param(_csv(meta=("Cam_RPM: 1500",)), 1, ["'Cam_RPM'", "'cam_rpm'?"], id="bad-key"),
    pytest.param(
        _csv() + "# source: late\n", 39, ["metadata line after the column header"], id="late-meta"
    ),
    pytest.param(
        _csv(meta=("cam_rpm: 1500", "synthetic: maybe")),
        2,
        ["synthetic", "true or false"],
        id="syn",
    ),
    pytest.param(_csv(meta=("cam_rpm: 1500", "seed: 1.5")), 2, ["seed", "integer"], id="seed"),
    pytest.param(
        _csv(meta=("cam_rpm: 1500", "noise_mm: -1")), 2, ["noise_mm", "non-negative"], id="noise"
    ),
]


@pytest.mark.parametrize(("text", "row", "fragments"), CSV_ERRORS)
def test_csv_errors_name_file_line_and_column(
    tmp_path: Path, text: str, row: int | None, fragments: list[str]
) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(InputFileError) as info:
        read_record(path)
    message = str(info.value)
    assert message.startswith(str(path))
    assert info.value.path == str(path)
    assert info.value.row == row
    if row is not None:
        assert message.startswith(f"{path}, line {row}: ")
    for fragment in fragments:
        assert fragment in message


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.csv"
    with pytest.raises(MissingFileError) as info:
        read_record(path)
    assert isinstance(info.value, FileNotFoundError)
    assert str(path) in str(info.value)
    assert "not found" in str(info.value)


@pytest.mark.parametrize(
    "data",
    [b"\x89PNG\r\n\x1a\n\xff\xfe\x00\x01", b"cam_angle_deg,valve_lift_mm\n\x00\x00\n"],
    ids=["undecodable", "nul-bytes"],
)
def test_binary_file_is_not_utf8_text(tmp_path: Path, data: bytes) -> None:
    path = tmp_path / "rec.csv"
    path.write_bytes(data)
    with pytest.raises(InputFileError, match="not a UTF-8 text file") as info:
        read_record(path)
    assert str(path) in str(info.value)


def test_sidecar_conflict_names_both_sources(tmp_path: Path) -> None:
    path = _write(tmp_path, _csv())
    sidecar_path(path).write_text("cam_rpm = 1600\n")
    with pytest.raises(InputFileError) as info:
        read_record(path)
    message = str(info.value)
    assert message.startswith(f"{path}, line 1: ")
    assert "'1500' in line 1" in message
    assert f"'1600' in sidecar {sidecar_path(path)}" in message


def test_sidecar_that_agrees_numerically_is_no_conflict(tmp_path: Path) -> None:
    path = _write(tmp_path, _csv(meta=("cam_rpm: 1500.0", "synthetic: True")))
    sidecar_path(path).write_text("cam_rpm = 1500\nsynthetic = true\n")
    assert read_record(path).cam_rpm == 1500.0


@pytest.mark.parametrize(
    ("text", "fragment"),
    [("cam_rpm = \n", "not valid TOML"), ("cam_rpm = [1, 2]\n", "one-line string, a number")],
)
def test_bad_sidecar_is_named(tmp_path: Path, text: str, fragment: str) -> None:
    path = _write(tmp_path, _csv())
    sidecar_path(path).write_text(text)
    with pytest.raises(InputFileError, match=fragment) as info:
        read_record(path)
    assert info.value.path == str(sidecar_path(path))


# --- errors in Parquet files ---------------------------------------------------------------


def _parquet(tmp_path: Path, columns: dict, metadata: dict | None = None) -> Path:
    pa, pq = _pyarrow()
    path = tmp_path / "rec.parquet"
    meta = {b"cam_rpm": b"1500"} if metadata is None else metadata
    pq.write_table(pa.table(columns).replace_schema_metadata(meta), path)
    return path


def _lift(index: int, value: float | None) -> list[float | None]:
    values: list[float | None] = [0.0] * ANGLES.size
    values[index] = value
    return values


PARQUET_ERRORS = [
    pytest.param({"valve_lift_mm": _lift(2, 0.1)}, {}, ["no camshaft speed"], id="no-speed"),
    pytest.param(
        {"valve_lift_mm": _lift(2, np.nan)},
        None,
        ["data row 3", "column valve_lift_mm", "finite"],
        id="nan",
    ),
    pytest.param(
        {"valve_lift_mm": _lift(4, None)}, None, ["data row 5", "valve_lift_mm", "null"], id="null"
    ),
    pytest.param(
        {"valve_lift_mm": _lift(7, 60.0)}, None, ["data row 8", "+/-50 mm"], id="implausible"
    ),
    pytest.param(
        {"valve_lift_um": _lift(0, 0.0)}, None, ["wrong units: expected valve_lift_mm"], id="units"
    ),
    pytest.param(
        {"valve_lift_mm": ["a"] * ANGLES.size}, None, ["column valve_lift_mm", "string"], id="type"
    ),
]


@pytest.mark.parametrize(("channels", "metadata", "fragments"), PARQUET_ERRORS)
def test_parquet_errors_name_file_data_row_and_column(
    tmp_path: Path, channels: dict, metadata: dict | None, fragments: list[str]
) -> None:
    path = _parquet(tmp_path, {"cam_angle_deg": ANGLES, **channels}, metadata)
    with pytest.raises(InputFileError) as info:
        read_record(path)
    assert str(info.value).startswith(f"{path}: ")
    for fragment in fragments:
        assert fragment in str(info.value)


def test_parquet_repeated_angle_names_data_row(tmp_path: Path) -> None:
    angles = ANGLES.copy()
    angles[10] = angles[9]
    path = _parquet(tmp_path, {"cam_angle_deg": angles, "valve_lift_mm": np.zeros(angles.size)})
    with pytest.raises(InputFileError, match=r"data row 11: column cam_angle_deg: 90.0 repeats"):
        read_record(path)


def test_file_that_is_not_parquet(tmp_path: Path) -> None:
    _pyarrow()
    path = _write(tmp_path, _csv(), name="rec.parquet")
    with pytest.raises(InputFileError, match="not a readable Parquet file") as info:
        read_record(path)
    assert info.value.path == str(path)


# --- make_record and write_record ----------------------------------------------------------

MEMORY_ERRORS = [
    pytest.param(ANGLES, 1500, {"valve_lift_mm": np.zeros(3)}, None, "equal lengths", id="length"),
    pytest.param(ANGLES, 1500, {"lift": np.zeros(36)}, None, "unknown column 'lift'", id="name"),
    pytest.param(ANGLES, 1500, {}, None, "no measurement channel", id="no-channel"),
    pytest.param(np.zeros((6, 6)), 1500, {"valve_lift_mm": 0}, None, "1-D", id="2d"),
    pytest.param(ANGLES, -1.0, {"valve_lift_mm": np.zeros(36)}, None, "positive", id="rpm"),
    pytest.param(
        ANGLES, "x", {"valve_lift_mm": np.zeros(36)}, None, "expected a number", id="rpm-s"
    ),
    pytest.param(
        ANGLES, 1500, {"valve_lift_mm": np.zeros(36)}, {"engine_rpm": 4000}, "2 x cam_rpm", id="eng"
    ),
    pytest.param(
        ANGLES, 1500, {"valve_lift_mm": np.zeros(36)}, {"cam_rpm": "1400"}, "1500.0", id="cam"
    ),
    pytest.param(
        ANGLES[::-1], 1500, {"valve_lift_mm": np.zeros(36)}, None, "index 1: column", id="order"
    ),
    pytest.param(
        ANGLES, 1500, {"valve_lift_mm": np.full(36, 0.07)}, {"Seed": 1}, "lower-case", id="key"
    ),
    pytest.param(
        ANGLES, 1500, {"valve_lift_mm": np.zeros(36)}, {"description": "a\nb"}, "one-line", id="nl"
    ),
]


@pytest.mark.parametrize(("angle", "rpm", "channels", "metadata", "fragment"), MEMORY_ERRORS)
def test_make_record_errors_name_memory(
    angle: np.ndarray, rpm: object, channels: dict, metadata: dict | None, fragment: str
) -> None:
    with pytest.raises(InputFileError) as info:
        make_record(angle, rpm, channels, metadata)
    assert str(info.value).startswith("<memory>: ")
    assert isinstance(info.value, ValveidError)
    assert fragment in str(info.value)


def test_make_record_names_given_path_and_keeps_it() -> None:
    with pytest.raises(InputFileError, match=r"^sim/run1: index 5: column valve_lift_mm"):
        make_record(ANGLES, 1500, {"valve_lift_mm": _lift(5, np.inf)}, path="sim/run1")
    rec = make_record(ANGLES, 1500, {"valve_lift_mm": np.zeros(36)}, path="sim/run1")
    assert rec.path == "sim/run1"
    assert set(rec.channels) <= set(CHANNELS)


def test_write_rejects_unknown_suffix_and_invalid_record(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match=r"unknown suffix '\.xlsx'"):
        write_record(tmp_path / "rec.xlsx", _record())
    bad = Record(None, 1500.0, ANGLES[::-1], {"valve_lift_mm": np.zeros(36)}, {})
    with pytest.raises(InputFileError, match=r"^<memory>: index 1"):
        write_record(tmp_path / "rec.csv", bad)
    assert not (tmp_path / "rec.csv").exists()


# --- atomic writes -------------------------------------------------------------------------


def test_atomic_write_replaces_only_on_success(tmp_path: Path) -> None:
    path = tmp_path / "out.txt"
    atomic_write_text(path, "old\n")
    with pytest.raises(RuntimeError), atomic_write(path) as handle:
        handle.write("half")
        raise RuntimeError("interrupted")
    assert path.read_text() == "old\n"
    assert os.listdir(tmp_path) == ["out.txt"]
    atomic_write_bytes(path, b"new\n")
    assert path.read_bytes() == b"new\n"
    assert os.listdir(tmp_path) == ["out.txt"]


def test_atomic_write_keeps_permissions(tmp_path: Path) -> None:
    path = tmp_path / "out.txt"
    path.write_text("old")
    path.chmod(0o640)
    atomic_write_text(path, "new")
    assert path.stat().st_mode & 0o777 == 0o640
    fresh = tmp_path / "fresh.txt"
    atomic_write_text(fresh, "x")
    umask = os.umask(0)
    os.umask(umask)
    assert fresh.stat().st_mode & 0o777 == 0o666 & ~umask
