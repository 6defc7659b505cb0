"""Tests for valveid.io.lift_table: round trips, accepted variants and every rejected input."""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from valveid.errors import InputFileError, MissingFileError
from valveid.io.lift_table import read_lift_table, write_lift_table

STEP = 5.0
N = 72  # 0, 5, ..., 355 deg


def _lift(angle: np.ndarray) -> np.ndarray:
    """A smooth lobe of 8 mm over 90..210 deg, base circle (0) elsewhere."""
    x = np.clip((angle - 90.0) / 120.0, 0.0, 1.0)
    return 8.0 * np.sin(np.pi * x) ** 2


ANGLES = np.arange(N) * STEP
LIFTS = _lift(ANGLES)


def _lines() -> list[str]:
    """A valid file as physical lines: 2 comments, a blank, header, rows, a mid-table comment."""
    rows = [f"{a!r},{s!r}" for a, s in zip(ANGLES.tolist(), LIFTS.tolist(), strict=True)]
    return [
        "# provenance: test cam",
        "# lift in mm",
        "",
        "cam_angle_deg,cam_lift_mm",
        *rows[:10],
        "# mid-table comment",
        *rows[10:],
    ]


def line_of(k: int) -> int:
    """Physical line (1-based) of data row k in :func:`_lines`."""
    return 5 + k if k < 10 else 6 + k


def index_of(k: int) -> int:
    """Index in the :func:`_lines` list of data row k."""
    return line_of(k) - 1


def _write(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _set(k: int, text: str) -> Callable[[list[str]], None]:
    def mutate(lines: list[str]) -> None:
        lines[index_of(k)] = text

    return mutate


def test_valid_file_reads_exactly(tmp_path: Path) -> None:
    angle, lift = read_lift_table(_write(tmp_path / "cam.csv", _lines()))
    assert angle.dtype == np.float64 and lift.dtype == np.float64
    np.testing.assert_array_equal(angle, ANGLES)
    np.testing.assert_array_equal(lift, LIFTS)


def test_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    angle = np.sort(rng.uniform(-180.0, 175.0, 100))
    angle[0], angle[-1] = -180.0, 179.0
    lift = np.abs(rng.normal(0.0, 3.0, 100))
    lift[0] = lift[-1] = lift[50] = 0.0
    path = tmp_path / "rt.csv"
    write_lift_table(path, angle, lift, comment="measured 2024\nrig B")
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# measured 2024\n# rig B\ncam_angle_deg,cam_lift_mm\n")
    got_angle, got_lift = read_lift_table(path)
    np.testing.assert_array_equal(got_angle, angle)
    np.testing.assert_array_equal(got_lift, lift)
    assert os.listdir(tmp_path) == ["rt.csv"]  # no temporary file left behind


def test_write_rejects_mismatched_arrays(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match=r"shapes \(72,\) and \(71,\)"):
        write_lift_table(tmp_path / "bad.csv", ANGLES, LIFTS[:-1])
    assert not (tmp_path / "bad.csv").exists()


@pytest.mark.parametrize("closing_lift", [0.0, 5e-7])
def test_closing_row_at_plus_360_is_dropped(tmp_path: Path, closing_lift: float) -> None:
    lines = [*_lines(), f"360.0,{closing_lift!r}"]
    angle, lift = read_lift_table(_write(tmp_path / "closed.csv", lines))
    np.testing.assert_array_equal(angle, ANGLES)
    np.testing.assert_array_equal(lift, LIFTS)


def test_variants_accepted(tmp_path: Path) -> None:
    """Swapped columns, spaces around names and values, BOM, CRLF, trailing comment."""
    rows = [f" {s!r} , {a!r} " for a, s in zip(ANGLES.tolist(), LIFTS.tolist(), strict=True)]
    text = "\r\n".join(["# c", " cam_lift_mm ,  cam_angle_deg", *rows, "", "# end"]) + "\r\n"
    path = tmp_path / "variant.csv"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    angle, lift = read_lift_table(path)
    np.testing.assert_array_equal(angle, ANGLES)
    np.testing.assert_array_equal(lift, LIFTS)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MissingFileError, match=r"nope\.csv: lift table file not found"):
        read_lift_table(tmp_path / "nope.csv")


def test_directory_given(tmp_path: Path) -> None:
    (tmp_path / "adir").mkdir()
    with pytest.raises(InputFileError, match=r"adir: .*directory"):
        read_lift_table(tmp_path / "adir")


def _raise_lift(delta: float) -> Callable[[list[str]], None]:
    def mutate(lines: list[str]) -> None:
        for k in range(N):
            a, s = lines[index_of(k)].split(",")
            lines[index_of(k)] = f"{a},{float(s) + delta!r}"

    return mutate


# (id, mutate, expected row, column or None, message fragment)
CASES: list[tuple[str, Callable[[list[str]], None], int | None, str | None, str]] = [
    ("empty", lambda ls: ls.clear(), None, None, "empty file, no header row"),
    ("comments only", lambda ls: ls.__setitem__(slice(3, None), []), None, None, "no header"),
    ("no header", lambda ls: ls.pop(3), 4, None, "no header row"),
    (
        "lift_mm",
        lambda ls: ls.__setitem__(3, "cam_angle_deg,lift_mm"),
        4,
        "cam_lift_mm",
        "found 'cam_angle_deg', 'lift_mm'; expected a header naming exactly",
    ),
    (
        "cam_lift_in",
        lambda ls: ls.__setitem__(3, "cam_angle_deg,cam_lift_in"),
        4,
        "cam_lift_mm",
        "rename 'cam_lift_in' -> 'cam_lift_mm'",
    ),
    (
        "angle",
        lambda ls: ls.__setitem__(3, "angle,cam_lift_mm"),
        4,
        "cam_angle_deg",
        "rename 'angle' -> 'cam_angle_deg'",
    ),
    (
        "typo",
        lambda ls: ls.__setitem__(3, "cam_lift_mm,cam_angel_dg"),
        4,
        "cam_angle_deg",
        "rename 'cam_angel_dg' -> 'cam_angle_deg'",
    ),
    (
        "duplicate",
        lambda ls: ls.__setitem__(3, "cam_lift_mm,cam_lift_mm"),
        4,
        "cam_lift_mm",
        "duplicate column",
    ),
    (
        "extra",
        lambda ls: ls.__setitem__(3, "cam_angle_deg,cam_lift_mm,note"),
        4,
        "'note'",
        "unexpected extra column",
    ),
    ("field count", _set(3, "15.0,0.0,7"), line_of(3), "cam_lift_mm", "expected 2 fields"),
    ("not a number", _set(12, "60.0,abc"), line_of(12), "cam_lift_mm", "'abc' is not a number"),
    ("empty value", _set(2, ",0.0"), line_of(2), "cam_angle_deg", "'' is not a number"),
    ("nan", _set(20, "100.0,nan"), line_of(20), "cam_lift_mm", "not finite"),
    ("inf", _set(30, "inf,1.0"), line_of(30), "cam_angle_deg", "not finite"),
    (
        "not increasing",
        _set(15, "70.0,0.0"),
        line_of(15),
        "cam_angle_deg",
        f"does not exceed 70 deg on line {line_of(14)}; angles must be strictly increasing",
    ),
    ("negative lift", _set(40, "200.0,-0.5"), line_of(40), "cam_lift_mm", "negative lift"),
    (
        "too few",
        lambda ls: ls.__setitem__(slice(index_of(35), None), []),
        None,
        None,
        "too few points: 35 rows",
    ),
    (
        "span over 360",
        lambda ls: ls.append("361.0,0.0"),
        len(_lines()) + 1,
        "cam_angle_deg",
        "angles span 361 deg",
    ),
    (
        "closing row lift",
        lambda ls: ls.append("360.0,0.001"),
        len(_lines()) + 1,
        "cam_lift_mm",
        "non-periodic: lift at 0 deg (0 mm) differs from lift at 0+360",
    ),
    (
        "short span",
        lambda ls: ls.__setitem__(slice(index_of(60), None), []),
        None,
        "cam_angle_deg",
        "does not cover one revolution",
    ),
    (
        "above base circle",
        _raise_lift(0.01),
        line_of(0),
        "cam_lift_mm",
        "lowest lift is 0.01 mm, not 0; the table must be flat-follower lift measured from",
    ),
    (
        "wrap mismatch",
        _set(N - 1, "355.0,0.06"),
        line_of(N - 1),
        "cam_lift_mm",
        "non-periodic: lift 0.06 mm on the last row differs from 0 mm on the first row (line 5)",
    ),
]


@pytest.mark.parametrize(
    ("mutate", "row", "column", "fragment"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_rejected(
    tmp_path: Path,
    mutate: Callable[[list[str]], None],
    row: int | None,
    column: str | None,
    fragment: str,
) -> None:
    lines = _lines()
    mutate(lines)
    path = _write(tmp_path / "bad_table.csv", lines) if lines else tmp_path / "bad_table.csv"
    if not lines:
        path.write_bytes(b"")
    with pytest.raises(InputFileError) as info:
        read_lift_table(path)
    message = str(info.value)
    assert not isinstance(info.value, MissingFileError)
    assert str(path) in message
    assert info.value.row == row
    if row is None:
        assert not re.search(r"line \d+:", message)
    else:
        assert f"bad_table.csv, line {row}: " in message
    if column is not None:
        assert column in message
    assert fragment in message


@pytest.mark.parametrize(
    "data",
    [b"\x89PNG\r\n\x1a\n\xff\xfe\x00", b"cam_angle_deg,\x00\x00"],
    ids=["undecodable", "nul bytes"],
)
def test_binary_file(tmp_path: Path, data: bytes) -> None:
    path = tmp_path / "image.csv"
    path.write_bytes(data)
    with pytest.raises(InputFileError, match=r"image\.csv: not a UTF-8 text CSV"):
        read_lift_table(path)
