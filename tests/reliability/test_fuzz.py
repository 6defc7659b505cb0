"""Fuzzing the readers and the command line with malformed input (hypothesis).

Every reader either parses a file, and then the result satisfies the documented invariants, or
raises a :class:`valveid.errors.ValveidError` subclass whose message names the file; never
another exception. The command line answers bad input with exit status 2 and exactly one
``valveid: error:`` line on stderr, never a traceback. Parameter values outside their bounds
are refused before any solve.

Inputs are valid files mutated in the ways real files go wrong: truncated, characters deleted
or inserted, numbers replaced by huge, tiny, NaN or infinite text, headers with units in the
wrong column name or repeated, rows repeated or swapped, other encodings (UTF-16, latin-1 with
non-ASCII), random bytes and empty files. Runs are derandomised (the same examples every run);
the number of examples per test and the outcomes are counted in ``COUNTS`` and printed by the
last test (``pytest -s``).
"""

from __future__ import annotations

import collections
import contextlib
import io
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from valveid.errors import ParameterError, ValveidError
from valveid.limits import MAX_SPRING_MASSES

COUNTS: collections.Counter = collections.Counter()

FUZZ = settings(
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.function_scoped_fixture,
    ],
)

SPECIAL_NUMBERS = (
    "1e308",
    "-1e308",
    "1e309",
    "-1e309",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "Infinity",
    "1e-320",
    "-0",
    "0",
    "1,5",
    "0x1F",
    "",
    " ",
    "1e",
    "--1",
    "99999999999999999999999999",
    "1_000",
    "12abc",
    "٣",
)
INSERTIONS = (
    ",",
    "\n",
    "#",
    "-",
    "e",
    "9",
    ".",
    " ",
    '"',
    "\x00",
    "é",
    "\ufeff",
    "\r",
    ",,",
    "nan",
    "inf",
    "1e308",
    ";",
    "\t",
    "=",
    "[",
    "]",
    "'",
)
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


# --------------------------------------------------------------------------------------------
# mutations of a valid file
# --------------------------------------------------------------------------------------------


@st.composite
def mutated(draw, base: str, headers: tuple[str, ...] = ()) -> bytes:
    """A valid file's text, mutated once or several times, as bytes."""
    text = base
    for _ in range(draw(st.integers(1, 3))):
        text = draw(_one_mutation(text, headers))
        if isinstance(text, bytes):
            return text
    return text.encode("utf-8")


def _one_mutation(text: str, headers: tuple[str, ...]):
    lines = text.split("\n")
    n = len(text)
    return st.one_of(
        st.integers(0, n).map(lambda k: text[:k]),  # truncated
        st.lists(st.integers(0, max(n - 1, 0)), min_size=1, max_size=6).map(
            lambda ks: "".join(c for i, c in enumerate(text) if i not in set(ks))
        ),  # deleted
        st.tuples(st.integers(0, n), st.sampled_from(INSERTIONS)).map(
            lambda a: text[: a[0]] + a[1] + text[a[0] :]
        ),  # inserted
        st.tuples(st.integers(0, 10**6), st.sampled_from(SPECIAL_NUMBERS)).map(
            lambda a: _replace_number(text, *a)
        ),  # a number replaced
        st.tuples(st.integers(0, len(lines) - 1), st.integers(0, len(lines) - 1)).map(
            lambda ab: "\n".join(_swap(lines, *ab))
        ),  # two lines swapped
        st.integers(0, len(lines) - 1).map(
            lambda i: "\n".join(lines[: i + 1] + lines[i:])
        ),  # a line repeated
        st.integers(0, len(lines) - 1).map(
            lambda i: "\n".join(lines[:i] + lines[i + 1 :])
        ),  # a line removed
        st.sampled_from(headers or ("x",)).map(lambda h: _replace_header(text, h)),
        st.sampled_from(("utf-16", "utf-16-le", "latin-1", "cp1252", "utf-8-sig")).map(
            lambda enc: ("# Ölmessung, Prüfstand Nr. 3 – µm ∆\n" + text).encode(
                enc, errors="replace"
            )
        ),  # another encoding, with non-ASCII
        st.binary(max_size=400),  # random bytes
        st.sampled_from((b"", b"\n", b"   \n\n", b"\xef\xbb\xbf", b"\x00" * 16)),  # empty-ish
        st.binary(min_size=1, max_size=64).map(lambda b: text.encode() + b),  # binary tail
    )


def _replace_number(text: str, which: int, new: str) -> str:
    matches = list(NUMBER.finditer(text))
    if not matches:
        return text
    m = matches[which % len(matches)]
    return text[: m.start()] + new + text[m.end() :]


def _swap(lines: list[str], a: int, b: int) -> list[str]:
    out = list(lines)
    out[a], out[b] = out[b], out[a]
    return out


def _replace_header(text: str, header: str) -> str:
    """Replace the first line that is not a comment (the header) by ``header``."""
    lines = text.split("\n")
    for i, line in enumerate(lines):
        if line.strip() and not line.startswith("#"):
            lines[i] = header
            break
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# the valid files
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="module")
def lift_text(folder) -> str:
    from valveid.io.lift_table import write_lift_table
    from valveid.kinematics.default_cam import default_lift_table

    angle, lift = default_lift_table()
    path = folder / "valid_lift.csv"
    write_lift_table(path, angle[::4], lift[::4], comment="cam A, 2 deg")
    return path.read_text()


@pytest.fixture(scope="module")
def record_texts(folder) -> tuple[str, str]:
    """A record over cam angle and the same over time (2 deg, 180 rows)."""
    from valveid.io.records import make_record, write_record
    from valveid.valvetrain import Valvetrain

    res = Valvetrain.default().simulate(1500.0, step_deg=2.0)
    frame = res.frame
    rec = make_record(
        frame["cam_angle_deg"],
        1500.0,
        {"valve_lift_mm": frame["valve_lift_mm"], "tappet_disp_mm": frame["tappet_disp_mm"]},
        {"engine": "A", "cylinder": 2},
    )
    path = folder / "valid_record.csv"
    write_record(path, rec)
    by_angle = path.read_text()
    t = frame["time_s"].to_numpy()
    rows = "\n".join(f"{ti!r},{v!r}" for ti, v in zip(t, frame["valve_lift_mm"], strict=True))
    by_time = (
        f"# cam_rpm: 1500.0\n# cam_angle_at_t0_deg: {frame['cam_angle_deg'].iloc[0]!r}\n"
        f"time_s,valve_lift_mm\n{rows}\n"
    )
    return by_angle, by_time


LIFT_HEADERS = (
    "cam_angle_deg,cam_lift_in",
    "cam_angle_rad,cam_lift_mm",
    "angle,lift",
    "cam_angle_deg,cam_angle_deg",
    "cam_lift_mm,cam_lift_mm",
    "cam_angle_deg,cam_lift_mm,cam_lift_mm",
    "cam_lift_mm,cam_angle_deg",
    "Cam Angle (deg),Lift (mm)",
    "cam_angle_deg",
    "",
)
RECORD_HEADERS = (
    "cam_angle_deg,valve_lift_m,tappet_disp_mm",
    "cam_angle_rad,valve_lift_mm",
    "cam_angle_deg,valve_lift_mm,valve_lift_mm",
    "cam_angle_deg,cam_angle_deg,tappet_disp_mm",
    "time_ms,valve_lift_mm,tappet_disp_mm",
    "cam_angle_deg,valve_lift_um,x",
    "valve_lift_mm,cam_angle_deg,tappet_disp_mm",
    "cam_angle_deg,,",
    "cam_angle_deg,valve_velocity_mm_s,tappet_disp_mm",
    "",
)


def _write(folder: Path, name: str, data: bytes) -> Path:
    path = folder / name
    path.write_bytes(data)
    return path


def _refused(exc: BaseException, path: Path, what: str) -> None:
    """A refusal must be a valveid error with a message naming the file."""
    assert isinstance(exc, ValveidError), f"{type(exc).__name__} escaped: {exc!r}"
    assert str(exc).strip(), "empty error message"
    assert str(path) in str(exc), f"message does not name the file: {exc}"
    COUNTS[f"{what}: refused"] += 1


# --------------------------------------------------------------------------------------------
# readers
# --------------------------------------------------------------------------------------------


@settings(FUZZ, max_examples=800)
@given(data=st.data())
def test_read_lift_table_parses_or_refuses(folder, lift_text, data):
    from valveid.io.lift_table import MIN_POINTS, read_lift_table

    path = _write(folder, "lift.csv", data.draw(mutated(lift_text, LIFT_HEADERS)))
    COUNTS["lift table: cases"] += 1
    try:
        angle, lift = read_lift_table(path)
    except Exception as exc:  # noqa: BLE001 - the property is about the type
        _refused(exc, path, "lift table")
        return
    COUNTS["lift table: parsed"] += 1
    assert angle.ndim == lift.ndim == 1 and angle.shape == lift.shape
    assert angle.size >= MIN_POINTS
    assert np.all(np.isfinite(angle)) and np.all(np.isfinite(lift))
    assert np.all(np.diff(angle) > 0)
    assert angle[-1] - angle[0] < 360.0
    assert np.all(lift >= 0.0) and lift.min() <= 1e-3


@settings(FUZZ, max_examples=800)
@given(data=st.data(), which=st.sampled_from([0, 1]))
def test_read_record_parses_or_refuses(folder, record_texts, data, which):
    from valveid.io.records import CHANNELS, PLAUSIBLE_LIMITS, read_record

    path = _write(folder, "record.csv", data.draw(mutated(record_texts[which], RECORD_HEADERS)))
    COUNTS["record CSV: cases"] += 1
    try:
        rec = read_record(path)
    except Exception as exc:  # noqa: BLE001
        _refused(exc, path, "record CSV")
        return
    COUNTS["record CSV: parsed"] += 1
    angle = rec.cam_angle_deg
    assert math.isfinite(rec.cam_rpm) and rec.cam_rpm > 0
    assert float(rec.metadata["cam_rpm"]) == rec.cam_rpm
    assert angle.ndim == 1 and angle.size >= 2
    assert np.all(np.isfinite(angle)), "non-finite cam angles accepted"
    assert np.all(np.diff(angle) > 0)
    assert angle[-1] - angle[0] <= 360.0 * (1 + 1e-12)
    assert rec.channels and set(rec.channels) <= set(CHANNELS)
    for name, values in rec.channels.items():
        assert values.shape == angle.shape
        assert np.all(np.isfinite(values))
        assert np.all(np.abs(values) <= PLAUSIBLE_LIMITS[name])
    assert np.all(np.isfinite(rec.time_s))


TOML_VALUES = (
    "-1.0",
    "0.0",
    "0",
    "nan",
    "inf",
    "-inf",
    "+inf",
    "1e308",
    "-1e308",
    "1e-320",
    '"text"',
    "true",
    "[1, 2]",
    "{}",
    "99999999999999999999",
    "1.5",
    "2.5e3",
    "-0.0",
    '"default"',
    '"missing.csv"',
    "0x10",
    "1979-05-27",
)
TOML_EXTRA = (
    "[parameters]\nalpha = 1.5",
    "[parameters]\nk_cam = -1.0",
    "[parameters]\nnosuch = 1",
    "[parameters]\nc_cam = nan",
    "[parameters]\nvalve_mass = 0.0",
    "[parameters]\nc_seat = 1e308",
    "[parameters]\nbeta = 0.5",
    "[extra]\nx = 1",
    '[cam]\nlift_table = "other.csv"',
    "[masses]\nvalve_kg = 1.0",
)


@st.composite
def fuzzed_toml(draw, base: str) -> bytes:
    kind = draw(st.sampled_from(("mutate", "value", "extra")))
    if kind == "mutate":
        return draw(mutated(base))
    lines = base.split("\n")
    if kind == "value":
        keys = [i for i, line in enumerate(lines) if "=" in line and not line.startswith("#")]
        for _ in range(draw(st.integers(1, 3))):
            i = draw(st.sampled_from(keys))
            key, _, rest = lines[i].partition("=")
            comment = rest[rest.index("#") :] if "#" in rest else ""
            lines[i] = f"{key}= {draw(st.sampled_from(TOML_VALUES))}  {comment}"
        return "\n".join(lines).encode()
    return (base + "\n" + draw(st.sampled_from(TOML_EXTRA)) + "\n").encode()


_RULE_CHECKS = {
    "positive": lambda v: v > 0,
    "non-negative": lambda v: v >= 0,
    "fraction": lambda v: 0 <= v <= 1,
    "any": lambda v: True,
    "spring masses": lambda v: 1 <= v <= MAX_SPRING_MASSES and v == int(v),
}


@settings(FUZZ, max_examples=800)
@given(data=st.data())
def test_read_config_parses_or_refuses(folder, data):
    from valveid.config import SCHEMA, read_config, template
    from valveid.parameters import REGISTRY

    path = _write(folder, "train.toml", data.draw(fuzzed_toml(template())))
    COUNTS["valve-train TOML: cases"] += 1
    try:
        cfg = read_config(path)
    except Exception as exc:  # noqa: BLE001
        _refused(exc, path, "valve-train TOML")
        return
    COUNTS["valve-train TOML: parsed"] += 1
    for sec, keys in SCHEMA.items():
        assert set(cfg.sections[sec]) == set(keys)
        for name, key in keys.items():
            value = cfg.sections[sec][name]
            if key.rule == "text":
                assert isinstance(value, str)
                continue
            assert isinstance(value, float) and math.isfinite(value)
            assert _RULE_CHECKS[key.rule](value / key.to_si), f"{sec}.{name} = {value}"
    for name, value in cfg.parameters.items():
        s = REGISTRY[name]
        assert math.isfinite(value) and s.lower <= value <= s.upper


# --------------------------------------------------------------------------------------------
# the command line
# --------------------------------------------------------------------------------------------


def _run_cli(argv: list[str], stdout: list[str] | None = None) -> tuple[int, str]:
    from valveid.cli import main

    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = main(argv)
    if stdout is not None:
        stdout.append(out.getvalue())
    return rc, err.getvalue()


def _check_cli(rc: int, err: str, path: Path, what: str) -> None:
    assert "Traceback" not in err
    if rc == 0:
        COUNTS[f"{what}: accepted"] += 1
        return
    lines = err.strip().splitlines()
    assert rc == 2, f"exit status {rc}: {err}"
    assert len(lines) == 1, f"expected one error line, got {lines}"
    assert lines[0].startswith("valveid: error: ") and len(lines[0]) > len("valveid: error: ")
    # the fuzzed file, or a file it names (a lift table relative to a valve-train file)
    assert path.name in lines[0] or str(path.parent) in lines[0], (
        f"the error does not name {path.name}: {lines[0]}"
    )
    COUNTS[f"{what}: refused"] += 1


@settings(FUZZ, max_examples=120)
@given(data=st.data())
def test_cli_valvetrain_file(folder, data):
    from valveid.config import template

    path = _write(folder, "cli_train.toml", data.draw(fuzzed_toml(template())))
    COUNTS["CLI --valvetrain: cases"] += 1
    out: list[str] = []
    rc, err = _run_cli(["params", "--valvetrain", str(path), "--json"], out)
    _check_cli(rc, err, path, "CLI --valvetrain")
    if rc == 0:  # an accepted file gives model parameters inside the registry bounds
        import json

        for entry in json.loads(out[0]).values():
            v = entry["value"]
            inside = math.isfinite(v) and entry["lower"] <= v <= entry["upper"]
            assert inside, f"accepted file {path} derives {entry} outside its bounds"


@settings(FUZZ, max_examples=200)
@given(data=st.data())
def test_cli_cam_file(folder, lift_text, data):
    path = _write(folder, "cli_cam.csv", data.draw(mutated(lift_text, LIFT_HEADERS)))
    COUNTS["CLI --cam: cases"] += 1
    rc, err = _run_cli(
        ["kinematics", "--cam", str(path), "--step-deg", "2", "-o", str(folder / "cli_kin.csv")]
    )
    _check_cli(rc, err, path, "CLI --cam")


class _Fitted(Exception):
    """Raised by the stand-in for the least squares: the record was read, the problem built."""


@pytest.fixture
def fit_cli(monkeypatch):
    """``valveid fit`` with the least squares replaced (the readers are what is fuzzed).

    Works around ``cli_identify._run_fit`` reading ``args.set`` while ``add_set_option``
    stores ``--set`` as ``args.overrides`` (reported; see test_fit_cli_reads_set_option).
    """
    import valveid.cli_identify as cli_identify
    import valveid.pipeline.steps as steps

    def no_fit(*args, **kwargs):
        raise _Fitted

    monkeypatch.setattr(steps, "minimize", no_fit)
    original = cli_identify.add_set_option

    def both_names(parser):  # harmless once _run_fit reads args.overrides
        original(parser)
        parser.set_defaults(set=[])

    monkeypatch.setattr(cli_identify, "add_set_option", both_names)


@settings(FUZZ, max_examples=200)
@given(data=st.data(), which=st.sampled_from([0, 1]))
def test_cli_fit_record(folder, record_texts, fit_cli, data, which):
    path = _write(folder, "cli_record.csv", data.draw(mutated(record_texts[which], RECORD_HEADERS)))
    COUNTS["CLI fit RECORD: cases"] += 1
    try:
        rc, err = _run_cli(
            [
                "fit",
                str(path),
                "--free",
                "alpha",
                "--starts",
                "1",
                "--no-profile",
                "-o",
                str(folder / "cli_fit.json"),
            ]
        )
    except _Fitted:
        COUNTS["CLI fit RECORD: accepted"] += 1
        return
    _check_cli(rc, err, path, "CLI fit RECORD")


def test_fit_cli_reads_set_option(folder, record_texts, monkeypatch):
    import valveid.pipeline.steps as steps

    def no_fit(*args, **kwargs):
        raise _Fitted

    monkeypatch.setattr(steps, "minimize", no_fit)
    path = _write(folder, "set_record.csv", record_texts[0].encode())
    with pytest.raises(_Fitted):
        _run_cli(
            [
                "fit",
                str(path),
                "--set",
                "c_seat=700",
                "--free",
                "alpha",
                "-o",
                str(folder / "set_fit.json"),
            ]
        )


# --------------------------------------------------------------------------------------------
# parameter values
# --------------------------------------------------------------------------------------------


class _Solved(Exception):
    """Raised by the stand-in solvers: the values were accepted and a solve began."""


@pytest.fixture
def no_solver(monkeypatch):
    import valveid.dynamics.simulate as simulate
    from valveid.dynamics.solvers import compiled

    def solver(*args, **kwargs):
        raise _Solved

    monkeypatch.setattr(compiled, "solve_periodic", solver)
    monkeypatch.setattr(compiled, "solve_periodic_batch", solver)
    monkeypatch.setattr(simulate, "solve_periodic_reference", solver)


def _bad_value(name: str):
    from valveid.parameters import REGISTRY

    s = REGISTRY[name]
    span = max(abs(s.upper - s.lower), 1.0)
    below = (
        st.floats(-1e308, s.lower, exclude_max=True, allow_nan=False)
        if s.lower > -1e308
        else st.nothing()
    )
    above = st.floats(s.upper, 1e308, exclude_min=True, allow_nan=False)
    return st.one_of(
        below,
        above,
        st.sampled_from([math.nan, math.inf, -math.inf, s.lower - 1e-9 * span, -s.upper]),
    )


PHYSICAL_SAMPLE = (
    "valve_mass",
    "follower_mass",
    "tappet_mass",
    "follower_inertia",
    "k_cam",
    "k_valve",
    "k_tappet",
    "k_seat",
    "spring_rate",
    "spring_preload",
    "c_cam",
    "c_seat",
    "alpha",
    "beta",
    "tappet_ct",
    "spring_f0",
)


@settings(FUZZ, max_examples=200)
@given(data=st.data(), name=st.sampled_from(PHYSICAL_SAMPLE))
def test_simulate_refuses_impossible_parameters_before_solving(default_vt, no_solver, data, name):
    value = data.draw(_bad_value(name))
    COUNTS["params= out of bounds: cases"] += 1
    with pytest.raises(ParameterError, match=name):
        default_vt.simulate(1500.0, params={name: value})
    COUNTS["params= out of bounds: refused"] += 1


@settings(FUZZ, max_examples=60)
@given(data=st.data(), name=st.sampled_from(PHYSICAL_SAMPLE))
def test_cli_set_refuses_impossible_parameters_before_solving(folder, no_solver, data, name):
    value = data.draw(_bad_value(name))
    COUNTS["--set out of bounds: cases"] += 1
    # repr, or the shortest exponent form that still rounds outside the bounds
    text = repr(value) if not data.draw(st.booleans()) else f"{value:.17e}"
    rc, err = _run_cli(
        [
            "simulate",
            "--cam-rpm",
            "1500",
            "--set",
            f"{name}={text}",
            "-o",
            str(folder / "set_sim.csv"),
        ]
    )
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("valveid: error: --set")
    assert name in lines[0] and "Traceback" not in err
    COUNTS["--set out of bounds: refused"] += 1


@pytest.mark.parametrize(
    "item",
    [
        "alpha=-0.1",
        "alpha=1.01",
        "beta=2",
        "valve_mass=-0.08",
        "k_cam=-8e7",
        "k_valve=0",
        "c_cam=-1",
        "spring_rate=nan",
        "c_seat=inf",
        "alpha=abc",
        "alpha=",
        "=1",
        "alpha",
        "nosuch=1",
        "alpha=0.5,beta=0.2",
    ],
)
def test_cli_set_examples(folder, no_solver, item):
    rc, err = _run_cli(
        ["simulate", "--cam-rpm", "1500", "--set", item, "-o", str(folder / "set_sim.csv")]
    )
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("valveid: error: "), err
    assert "Traceback" not in err


def test_inside_bounds_reaches_the_solver(default_vt, no_solver):
    """The negative control: values inside the bounds are passed on to a solve."""
    with pytest.raises(_Solved):
        default_vt.simulate(1500.0, params={"alpha": 0.0, "beta": 1.0, "c_cam": 0.0})


# --------------------------------------------------------------------------------------------
# regression tests of the bugs the fuzzing found (all fixed)
# --------------------------------------------------------------------------------------------


def test_known_config_inf_overflow(folder):
    from valveid.config import read_config, template

    text = template().replace("base_circle_radius_mm = 18.0", "base_circle_radius_mm = inf")
    path = _write(folder, "inf.toml", text.encode())
    with pytest.raises(ValveidError, match="base_circle_radius_mm"):
        read_config(path)


def test_known_hertz_fit_of_extreme_values(folder):
    from valveid.cli import main

    text = template_with("cam_pad_width_mm = 2.36", "cam_pad_width_mm = 1e308")
    text = text.replace('values = "table2"', 'values = "derived"')  # the Hertz path
    path = _write(folder, "huge.toml", text.encode())
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["params", "--valvetrain", str(path)]) == 2


def test_known_geometry_error_names_the_file(folder):
    text = template_with("pad_arm_mm = 21.87", "pad_arm_mm = 2.0")
    path = _write(folder, "bad_geometry.toml", text.encode())
    rc, err = _run_cli(["params", "--valvetrain", str(path)])
    assert rc == 2 and path.name in err


def test_known_derived_values_are_checked_against_bounds(folder):
    text = template_with("rate_N_per_m = 35000.0", "rate_N_per_m = 1e7")
    path = _write(folder, "stiff_spring.toml", text.encode())
    rc, err = _run_cli(["params", "--valvetrain", str(path)])
    assert rc == 2 and "spring_rate" in err


def test_known_time_axis_overflow(folder):
    from valveid.io.records import read_record

    path = _write(
        folder,
        "time_overflow.csv",
        b"# cam_rpm: 1e308\ntime_s,valve_lift_mm\n0,0\n0.001,0.1\n0.002,0.2\n",
    )
    with np.errstate(all="ignore"), pytest.raises(ValveidError, match="time_overflow"):
        read_record(path)


def template_with(old: str, new: str) -> str:
    from valveid.config import template

    text = template()
    assert old in text
    return text.replace(old, new)


def test_zz_print_fuzz_counts():
    """Print the fuzz counts (run with ``-s``); a report, not a check."""
    width = max(map(len, COUNTS), default=0)
    print("\nfuzz cases by reader and outcome:")
    for key in sorted(COUNTS):
        print(f"  {key:<{width}}  {COUNTS[key]}")
    cases = sum(v for k, v in COUNTS.items() if k.endswith(": cases"))
    print(f"  total cases: {cases}")
