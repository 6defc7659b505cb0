"""Hostile input and operator error, command by command: the tired rig engineer's suite.

Every case is a ``valveid`` command line run on real files (the published example's fit result,
posterior and records, copied into a workspace), the way a user mistypes it or a damaged disk
leaves it: an output that is one of the inputs, a special file, a size beyond its stated limit,
a crafted or hand-edited artefact, a degenerate value, a file that is not what it claims. Each
case must end in one of two ways:

* **clean error**: exit status 2, and stderr is one line, ``valveid: error: ...`` (or
  argparse's usage and its one ``error:`` line) that names what is at fault; no traceback;
* **worked**: exit status 0 and a result that is right.

and every input file the command was given is byte for byte what it was. ``COUNTS`` tallies
the cases; the last test prints them (``pytest -s``) and checks there are at least 150.

Cases that could hang or exhaust memory on a regression (a FIFO, ``/dev/zero``) run in a
subprocess with a timeout: :mod:`test_hostile_processes`.
"""

from __future__ import annotations

import collections
import json
import math
import os
import shutil
import stat
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest

from valveid.cli import main
from valveid.limits import MAX_FIT_BYTES, MAX_LIFT_TABLE_BYTES, MAX_RECORD_BYTES, MAX_TOML_BYTES

COUNTS: collections.Counter = collections.Counter()
REC = "records/rec_1600.csv"
REC2 = "records/rec_2400.csv"


def _strict_json(text: str):
    """Parse JSON as RFC 8259 has it: ``NaN``/``Infinity`` are errors."""

    def refuse(name: str):
        raise ValueError(f"{name} is not valid JSON")

    return json.loads(text, parse_constant=refuse)


def _snapshot(ws: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(ws)): p.read_bytes()
        for p in ws.rglob("*")
        if p.is_file() and not p.is_symlink()
    }


def _run(ws: Path, capsys, argv: list[str]) -> tuple[int, str, str]:
    """``valveid ARGV`` in the folder ``ws``: exit status, stdout, stderr."""
    capsys.readouterr()
    cwd = os.getcwd()
    os.chdir(ws)
    try:
        rc = main(argv)
    finally:
        os.chdir(cwd)
    out, err = capsys.readouterr()
    return rc, out, err


def run_case(ws: Path, capsys, argv: list[str], expect: str, needle: str | None = None) -> str:
    """Run one command line in ``ws``; check the outcome, the one line and the intact inputs.

    ``expect`` is ``"error"`` (exit 2, one line naming ``needle``) or ``"worked"`` (exit 0).
    Returns stdout.
    """
    before = _snapshot(ws)
    rc, out, err = _run(ws, capsys, argv)
    COUNTS["tried"] += 1
    assert "Traceback" not in err, err
    if expect == "error":
        lines = [line for line in err.strip().splitlines() if "error:" in line]
        assert rc == 2, (rc, err)
        assert len(lines) == 1, err
        assert err.strip().splitlines()[-1] == lines[0], err
        if needle is not None:
            assert needle in lines[0], lines[0]
        COUNTS["clean error"] += 1
    else:
        assert rc == 0, (rc, err)
        COUNTS["worked"] += 1
    after = _snapshot(ws)
    for name, data in before.items():  # nothing given to the command was changed or lost
        assert after.get(name) == data, f"{name} was changed by {argv}"
    return out


@pytest.fixture
def ws(workspace: Path, tmp_path: Path) -> Path:
    """A fresh copy of the session workspace for one case (cases may write files)."""
    target = tmp_path / "ws"
    shutil.copytree(workspace, target, symlinks=True)
    return target


# --------------------------------------------------------------------------------------------
# 1. an output that is an input, or another output
# --------------------------------------------------------------------------------------------

SAME_FILE: list[tuple[str, list[str], str]] = [
    ("fit -o record", ["fit", REC, REC2, "--free", "alpha", "-o", REC], "overwrite the record"),
    ("fit -o 2nd record", ["fit", REC, REC2, "--free", "alpha", "-o", REC2], "the record"),
    ("fit -o ./x/../record", ["fit", REC, "-o", f"records/../{REC}"], "the record"),
    ("fit -o config", ["fit", REC, "--config", "cfg.toml", "-o", "cfg.toml"], "config"),
    ("fit -o valve train", ["fit", REC, "--valvetrain", "vt.toml", "-o", "vt.toml"], "valve"),
    ("fit -o its lift table", ["fit", REC, "--valvetrain", "vt.toml", "-o", "lift.csv"], "cam"),
    ("fit -o --cam table", ["fit", REC, "--cam", "lift.csv", "-o", "lift.csv"], "cam"),
    ("kinematics --cam -o", ["kinematics", "--cam", "lift.csv", "-o", "lift.csv"], "cam"),
    ("kinematics vt -o vt", ["kinematics", "--valvetrain", "vt.toml", "-o", "vt.toml"], "valve"),
    ("kinematics vt's cam", ["kinematics", "--valvetrain", "vt.toml", "-o", "lift.csv"], "cam"),
    (
        "simulate -o = --record",
        ["simulate", "--cam-rpm", "1000", "-o", "a.csv", "--record", "a.csv"],
        "same file",
    ),
    (
        "simulate -o = --events-json",
        ["simulate", "--cam-rpm", "1000", "-o", "a.csv", "--events-json", "a.csv"],
        "same file",
    ),
    (
        "simulate --record = events",
        ["simulate", "--cam-rpm", "1000", "-o", "s.csv", "--record", "e", "--events-json", "e"],
        "same file",
    ),
    (
        "simulate -o cam",
        ["simulate", "--cam-rpm", "1000", "--cam", "lift.csv", "-o", "lift.csv"],
        "cam",
    ),
    (
        "simulate --record cam",
        [
            "simulate",
            "--cam-rpm",
            "1000",
            "--cam",
            "lift.csv",
            "-o",
            "s.csv",
            "--record",
            "lift.csv",
        ],
        "cam",
    ),
    (
        "sweep -o cam",
        ["sweep", "--cam-rpm", "1000:1200:100", "--cam", "lift.csv", "-o", "lift.csv"],
        "cam",
    ),
    ("sample -o fit.json", ["sample", "fit.json", "-o", "fit.json"], "fit result"),
    ("sample -o record", ["sample", "fit.json", "-o", REC], "record"),
    (
        "sample -o config",
        ["sample", "fit.json", "--config", "cfg.toml", "-o", "cfg.toml"],
        "config",
    ),
    ("export --json posterior", ["export", "posterior.h5", "--json", "posterior.h5"], "posterior"),
    ("export --csv posterior", ["export", "posterior.h5", "--csv", "posterior.h5"], "posterior"),
    ("export --arviz record", ["export", "posterior.h5", "--arviz", REC], "record"),
    (
        "export --arviz posterior",
        ["export", "posterior.h5", "--arviz", "posterior.h5"],
        "posterior",
    ),
    ("export --json record", ["export", "posterior.h5", "--json", REC2], "record"),
    ("export --json = --csv", ["export", "posterior.h5", "--json", "o", "--csv", "o"], "same file"),
    ("export fit --json fit", ["export", "fit.json", "--json", "fit.json"], "fit result"),
    ("export fit --csv record", ["export", "fit.json", "--csv", REC], "record"),
    (
        "predict -o posterior",
        ["predict", "posterior.h5", "--cam-rpm", "2000", "-o", "posterior.h5"],
        "posterior",
    ),
    ("predict -o record", ["predict", "posterior.h5", "--cam-rpm", "2000", "-o", REC], "record"),
    (
        "predict --sweep -o record",
        ["predict", "posterior.h5", "--sweep", "1000:2000:500", "-o", REC],
        "record",
    ),
]


@pytest.mark.parametrize(
    ("argv", "needle"), [c[1:] for c in SAME_FILE], ids=[c[0] for c in SAME_FILE]
)
def test_an_output_that_is_an_input_is_refused(ws, capsys, argv, needle):
    run_case(ws, capsys, argv, "error", needle)


LINKED: list[tuple[str, list[str], str]] = [
    ("fit -o symlink to record", ["fit", REC, "-o", "link"], REC),
    ("fit -o hard link to record", ["fit", REC, "-o", "hard"], REC),
    ("kinematics -o symlink to cam", ["kinematics", "--cam", "lift.csv", "-o", "link"], "lift.csv"),
    (
        "export --json symlink to posterior",
        ["export", "posterior.h5", "--json", "link"],
        "posterior.h5",
    ),
    (
        "predict -o hard link to record",
        ["predict", "posterior.h5", "--cam-rpm", "2000", "-o", "hard"],
        REC2,
    ),
    (
        "report into a folder whose report.pdf is the posterior",
        ["report", "posterior.h5", "--draws", "2", "-o", "out"],
        "out/report.pdf",
    ),
]


@pytest.mark.parametrize(("argv", "target"), [c[1:] for c in LINKED], ids=[c[0] for c in LINKED])
def test_an_output_linked_to_an_input_is_refused(ws, capsys, argv, target):
    if target.startswith("out/"):
        (ws / "out").mkdir()
        os.link(ws / "posterior.h5", ws / target)
    else:
        (ws / "link").symlink_to(ws / target)
        os.link(ws / target, ws / "hard")
    run_case(ws, capsys, argv, "error", "same file")


def test_the_same_record_twice_is_refused(ws, capsys):
    (ws / "again.csv").symlink_to(ws / REC)
    for argv in (["fit", REC, REC, "-o", "f.json"], ["fit", REC, "again.csv", "-o", "f.json"]):
        run_case(ws, capsys, argv, "error", "given twice")


# --------------------------------------------------------------------------------------------
# 5. special files and sizes (in-process: directories, sockets, sparse files over the limit)
# --------------------------------------------------------------------------------------------

READERS: list[tuple[str, Callable[[str], list[str]], str]] = [
    ("record", lambda p: ["fit", p, "-o", "f.json"], "record file"),
    ("cam", lambda p: ["kinematics", "--cam", p, "-o", "k.csv"], "lift table"),
    ("valve train", lambda p: ["kinematics", "--valvetrain", p, "-o", "k.csv"], "valve-train"),
    ("config", lambda p: ["fit", REC, "--config", p, "-o", "f.json"], "identification config"),
    (
        "fit result",
        lambda p: ["export", p + ".json" if not p.endswith(".json") else p, "--json", "o.json"],
        "fit result",
    ),
    ("posterior summary", lambda p: ["summary", p], "posterior"),
    (
        "posterior predict",
        lambda p: ["predict", p, "--cam-rpm", "2000", "-o", "o.csv"],
        "posterior",
    ),
    ("rig file", lambda p: ["import", p, "--map", "map.toml", "-o", "out"], "rig file"),
    ("channel map", lambda p: ["import", REC, "--map", p, "-o", "out"], "channel map"),
]


def _directory(ws: Path, name: str) -> str:
    (ws / name).mkdir()
    return name


def _socket(ws: Path, name: str) -> str:
    import socket

    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(ws / name))
    sock.close()
    return name


SPECIAL = {"directory": _directory, "socket": _socket}


@pytest.mark.parametrize("kind", list(SPECIAL))
@pytest.mark.parametrize(("argv", "what"), [c[1:] for c in READERS], ids=[c[0] for c in READERS])
def test_a_special_file_as_input_is_refused(ws, capsys, kind, argv, what):
    name = "special.json" if "fit result" in what else "special.mf4" if "rig" in what else "sp"
    path = SPECIAL[kind](ws, name)
    out = run_case(ws, capsys, argv(path), "error", path)
    assert out == ""


OVERSIZE = [
    ("record", MAX_RECORD_BYTES, lambda p: ["fit", p, "-o", "f.json"], "big.csv"),
    (
        "lift table",
        MAX_LIFT_TABLE_BYTES,
        lambda p: ["kinematics", "--cam", p, "-o", "k.csv"],
        "big.csv",
    ),
    (
        "valve train",
        MAX_TOML_BYTES,
        lambda p: ["kinematics", "--valvetrain", p, "-o", "k.csv"],
        "big.toml",
    ),
    ("config", MAX_TOML_BYTES, lambda p: ["fit", REC, "--config", p, "-o", "f.json"], "big.toml"),
    ("channel map", MAX_TOML_BYTES, lambda p: ["import", REC, "--map", p, "-o", "out"], "big.toml"),
    ("fit result", MAX_FIT_BYTES, lambda p: ["export", p, "--json", "o.json"], "big.json"),
]


@pytest.mark.parametrize(
    ("limit", "argv", "name"), [c[1:] for c in OVERSIZE], ids=[c[0] for c in OVERSIZE]
)
def test_an_input_over_its_size_limit_is_refused_unread(ws, capsys, limit, argv, name):
    with open(ws / name, "wb") as f:  # sparse: no disk used, but its size is over the limit
        f.truncate(limit + 1)
    run_case(ws, capsys, argv(name), "error", "more than the")


def test_a_sidecar_that_is_a_directory_is_refused(ws, capsys):
    (ws / "records" / "rec_1600.csv.meta.toml").mkdir()
    run_case(ws, capsys, ["fit", REC, "-o", "f.json"], "error", "meta.toml")


def _device(ws: Path) -> Path:
    """A character device like ``/dev/null`` inside the workspace (as root), else a FIFO: a
    non-regular output whose replacement by a regular file could do no harm if it happened."""
    path = ws / "devnull"
    try:
        os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    except (PermissionError, OSError):
        os.mkfifo(path)
    return path


@pytest.mark.parametrize(
    "argv",
    [
        ["kinematics", "-o"],
        ["simulate", "--cam-rpm", "1000", "-o"],
        ["export", "posterior.h5", "--json"],
        ["fit", REC, "--free", "alpha", "-o"],
    ],
    ids=["kinematics", "simulate", "export", "fit"],
)
def test_a_device_as_output_is_refused_not_replaced(ws, capsys, argv):
    device = _device(ws)
    before = os.stat(device)
    run_case(ws, capsys, [*argv, "devnull"], "error", "not a regular file")
    after = os.stat(device)
    assert (after.st_ino, after.st_mode) == (before.st_ino, before.st_mode)


# --------------------------------------------------------------------------------------------
# 5. sizes a user controls: every count and step within its stated limit
# --------------------------------------------------------------------------------------------

BOUNDS: list[tuple[str, list[str], str]] = [
    (
        "simulate --step-deg 1e-9",
        ["simulate", "--cam-rpm", "1000", "--step-deg", "1e-9", "-o", "s.csv"],
        "step",
    ),
    ("kinematics --step-deg 1e-9", ["kinematics", "--step-deg", "1e-9", "-o", "k.csv"], "step"),
    (
        "predict --step-deg 1e-9",
        ["predict", "posterior.h5", "--cam-rpm", "2000", "--step-deg", "1e-9", "-o", "p.csv"],
        "step",
    ),
    (
        "predict --draws 0",
        ["predict", "posterior.h5", "--cam-rpm", "2000", "--draws", "0", "-o", "p.csv"],
        "--draws",
    ),
    (
        "predict --draws -3",
        ["predict", "posterior.h5", "--cam-rpm", "2000", "--draws", "-3", "-o", "p.csv"],
        "--draws",
    ),
    (
        "predict --draws 1e12",
        ["predict", "posterior.h5", "--cam-rpm", "2000", "--draws", "1000000000000", "-o", "p.csv"],
        "--draws",
    ),
    (
        "predict --sweep --draws 0",
        ["predict", "posterior.h5", "--sweep", "1000:2000:500", "--draws", "0", "-o", "p.csv"],
        "--draws",
    ),
    (
        "predict --chunks 0",
        ["predict", "posterior.h5", "--sweep", "1000:2000:500", "--chunks", "0", "-o", "p.csv"],
        "--chunks",
    ),
    (
        "predict --workers 0",
        ["predict", "posterior.h5", "--sweep", "1000:2000:500", "--workers", "0", "-o", "p.csv"],
        "--workers",
    ),
    (
        "predict --workers 1e6",
        [
            "predict",
            "posterior.h5",
            "--sweep",
            "1000:2000:500",
            "--workers",
            "1000000",
            "-o",
            "p.csv",
        ],
        "--workers",
    ),
    ("report --draws 0", ["report", "posterior.h5", "--draws", "0", "-o", "rep"], "--draws"),
    ("report --draws -1", ["report", "posterior.h5", "--draws", "-1", "-o", "rep"], "--draws"),
    (
        "export --predictive-draws -1",
        ["export", "posterior.h5", "--arviz", "a.nc", "--predictive-draws", "-1"],
        "--predictive-draws",
    ),
    ("fit --starts 0", ["fit", REC, "--starts", "0", "-o", "f.json"], "--starts"),
    ("fit --starts 1e9", ["fit", REC, "--starts", "1000000000", "-o", "f.json"], "--starts"),
    ("sample --walkers 0", ["sample", "fit.json", "--walkers", "0", "-o", "p.h5"], "--walkers"),
    (
        "sample --walkers 1e9",
        ["sample", "fit.json", "--walkers", "1000000000", "-o", "p.h5"],
        "--walkers",
    ),
    (
        "sample --max-steps 0",
        ["sample", "fit.json", "--max-steps", "0", "-o", "p.h5"],
        "--max-steps",
    ),
    (
        "sample --max-steps 1e12",
        ["sample", "fit.json", "--max-steps", "1000000000000", "-o", "p.h5"],
        "--max-steps",
    ),
    (
        "sample --check-every 0",
        ["sample", "fit.json", "--check-every", "0", "-o", "p.h5"],
        "--check-every",
    ),
    ("fit-many --workers 0", ["fit-many", "records", "--workers", "0", "-o", "fits"], "--workers"),
    ("sweep of 1e9 speeds", ["sweep", "--cam-rpm", "1:1000000000:1", "-o", "s.csv"], "speeds"),
    (
        "predict sweep of 1e9 speeds",
        ["predict", "posterior.h5", "--sweep", "1:1000000000:1", "-o", "s.csv"],
        "speeds",
    ),
    ("sweep 1e16:1e16:1", ["sweep", "--cam-rpm", "1e16:1e16:1", "-o", "out.csv"], "20000"),
    (
        "predict --sweep 1e16:1e16:1",
        ["predict", "posterior.h5", "--sweep", "1e16:1e16:1", "-o", "out.csv"],
        "--sweep",
    ),
    (
        "sweep STEP below precision",
        ["sweep", "--cam-rpm", "1000:1000:1e-14", "-o", "out.csv"],
        "STEP",
    ),
    ("simulate --cam-rpm 1e6", ["simulate", "--cam-rpm", "1000000", "-o", "out.csv"], "limit"),
    (
        "predict --engine-rpm 1e6",
        ["predict", "posterior.h5", "--engine-rpm", "1000000", "-o", "out.csv"],
        "limit",
    ),
]


FILE_BOUNDS: list[tuple[str, str, str, list[str], str]] = [
    (
        "[spring] masses = 1e6",
        "vt.toml",
        "masses = 2",
        ["kinematics", "--valvetrain", "vt.toml", "-o", "k.csv"],
        "spring.masses",
    ),
    (
        "[sample] walkers = 1e9",
        "cfg.toml",
        "",
        ["sample", "fit.json", "--config", "cfg.toml", "-o", "p.h5"],
        "sample.walkers",
    ),
    (
        "[sample] max_steps = 1e12",
        "cfg.toml",
        "",
        ["sample", "fit.json", "--config", "cfg.toml", "-o", "p.h5"],
        "sample.max_steps",
    ),
    (
        "[fit] starts = 1e9",
        "cfg.toml",
        "starts = 2",
        ["fit", REC, "--config", "cfg.toml", "-o", "f.json"],
        "fit.starts",
    ),
    (
        "[models] spring_masses = [1e6]",
        "cfg.toml",
        "",
        ["fit", REC, "--config", "cfg.toml", "-o", "f.json"],
        "spring_masses",
    ),
    (
        "grid_step_deg = 1e-7",
        "map.toml",
        "",
        ["import", REC, "--map", "map.toml", "-o", "out"],
        "grid_step_deg",
    ),
]

_REPLACEMENTS = {
    "[spring] masses = 1e6": "masses = 1000000",
    "[sample] walkers = 1e9": "[sample]\nwalkers = 1000000000\n",
    "[sample] max_steps = 1e12": "[sample]\nmax_steps = 1000000000000\n",
    "[fit] starts = 1e9": "starts = 1000000000",
    "[models] spring_masses = [1e6]": "[models]\nspring_masses = [1000000]\n",
    "grid_step_deg = 1e-7": "grid_step_deg = 1e-7\n",
}


@pytest.mark.parametrize(
    ("case", "file", "old", "argv", "needle"), FILE_BOUNDS, ids=[c[0] for c in FILE_BOUNDS]
)
def test_a_size_in_a_file_beyond_its_limit_is_refused(ws, capsys, case, file, old, argv, needle):
    text = (ws / file).read_text()
    new = _REPLACEMENTS[case]
    if old:
        assert old in text
        text = text.replace(old, new, 1)
    else:
        text = new + text if file == "map.toml" else text + new
    (ws / file).write_text(text)
    run_case(ws, capsys, argv, "error", needle)


# --------------------------------------------------------------------------------------------
# 6, 10. crafted or hand-edited fit results
# --------------------------------------------------------------------------------------------


def _drop(key: str):
    return lambda d: d.pop(key)


def _set(*path_value):
    *path, value = path_value

    def edit(d):
        for key in path[:-1]:
            d = d[key]
        d[path[-1]] = value

    return edit


def _noise(value=None, *, drop: bool = False):
    """Edit the fit's noise in whichever layout it has: per record (``noise.groups``) or one
    sigma per channel (``noise_sigma``, results before per-record noise)."""

    def edit(d):
        key = "noise" if "noise" in d else "noise_sigma"
        if drop:
            d.pop("noise", None)
            d.pop("noise_sigma", None)
        elif value == "whole":
            d[key] = []
        elif key == "noise":
            d["noise"]["groups"][0]["sigma"] = value
        else:
            d["noise_sigma"]["valve_lift_mm"] = value

    return edit


def _rename_parameter(d):
    d["parameters"]["alpha_renamed"] = d["parameters"].pop("alpha")


FIT_EDITS: list[tuple[str, Callable[[dict], None], str]] = [
    ("noise []", _noise("whole"), "noise"),
    ("noise: a string sigma", _noise("x"), "sigma"),
    ("noise: a negative sigma", _noise(-1.0), "sigma"),
    ("parameter renamed, still free", _rename_parameter, "alpha"),
    ("records a string", _set("problem", "records", "rec.csv"), "problem.records"),
    ("records empty", _set("problem", "records", []), "problem.records"),
    ("record entry a number", _set("problem", "records", [5]), "problem.records[0]"),
    ("record path a number", _set("problem", "records", [{"path": 5}]), "path"),
    ("free 5", _set("problem", "free", 5), "problem.free"),
    ("free names twice", _set("problem", "free", ["alpha", "alpha"]), "problem.free"),
    ("free unknown", _set("problem", "free", ["nope"]), "nope"),
    ("parameters []", _set("parameters", []), "parameters"),
    ("parameters {}", _set("parameters", {}), "parameters"),
    ("value a string", _set("parameters", "alpha", "value", "0.5"), "parameters.alpha.value"),
    ("value null", _set("parameters", "alpha", "value", None), "parameters.alpha.value"),
    ("stderr a list", _set("parameters", "alpha", "stderr", [1]), "parameters.alpha.stderr"),
    ("bounds reversed", _set("parameters", "alpha", "bounds", [1.0, 0.0]), "bounds"),
    ("bounds of 3", _set("parameters", "alpha", "bounds", [0, 1, 2]), "bounds"),
    ("correlation not square", _set("correlation", [[1.0]]), "correlation"),
    ("correlation strings", _set("correlation", "x"), "correlation"),
    ("fisher_eigenvalues object", _set("fisher_eigenvalues", {}), "fisher_eigenvalues"),
    ("aic a string", _set("aic", "low"), "aic"),
    ("success 'yes'", _set("success", "yes"), "success"),
    ("message a number", _set("message", 5), "message"),
    ("ndata -1", _set("ndata", -1), "ndata"),
    ("n_failures 1.5", _set("n_failures", 1.5), "n_failures"),
    ("record_rms object", _set("record_rms", {}), "record_rms"),
    ("identifiability list", _set("identifiability", []), "identifiability"),
    ("starts a string", _set("starts", "8"), "starts"),
    ("problem a list", _set("problem", []), "problem"),
    ("valvetrain file 5", _set("problem", "valvetrain", "file", 5), "valvetrain.file"),
    ("settings unknown key", _set("problem", "settings", "warp", 9.0), "warp"),
    ("settings a string", _set("problem", "settings", "rtol", "tight"), "settings.rtol"),
    ("noise given unknown", _set("problem", "noise", "given", ["nope_mm"]), "noise.given"),
    ("format missing", _drop("format"), "format"),
    ("format other", _set("format", "valveid-fit/99"), "format"),
    ("correlation missing", _drop("correlation"), "correlation"),
    ("noise missing", _noise(drop=True), "noise"),
    ("record sha256 malformed", _set("problem", "records", 0, "sha256", "zz"), "sha256"),
]


@pytest.mark.parametrize(
    ("edit", "needle"), [c[1:] for c in FIT_EDITS], ids=[c[0] for c in FIT_EDITS]
)
@pytest.mark.parametrize("command", ["export", "sample"])
def test_a_crafted_fit_result_is_refused_with_its_key(ws, capsys, edit, needle, command):
    d = json.loads((ws / "fit.json").read_text())
    edit(d)
    (ws / "bad.json").write_text(json.dumps(d))
    argv = (
        ["export", "bad.json", "--json", "o.json"]
        if command == "export"
        else ["sample", "bad.json", "-o", "p.h5", "--max-steps", "1"]
    )
    run_case(ws, capsys, argv, "error", needle)
    assert not (ws / "o.json").exists() and not (ws / "p.h5").exists()


RAW_FIT: list[tuple[str, bytes, str]] = [
    ("empty file", b"", "not valid JSON"),
    ("200,000 nested brackets", b"[" * 200_000 + b"]" * 200_000, "nested deeper"),
    ("NaN literal", b'{"format": NaN}', "NaN"),
    ("Infinity literal", b'{"format": "valveid-fit/1", "aic": Infinity}', "Infinity"),
    ("truncated", b'{"format": "valveid-fit/1", "parameters": {', "not valid JSON"),
    ("binary", bytes(range(256)), "UTF-8"),
    ("UTF-16", '{"format": "valveid-fit/1"}'.encode("utf-16"), "fit result"),
    ("a JSON list", b"[1, 2, 3]", "not a valveid fit result"),
    ("a JSON string", b'"valveid-fit/1"', "not a valveid fit result"),
]


@pytest.mark.parametrize(("data", "needle"), [c[1:] for c in RAW_FIT], ids=[c[0] for c in RAW_FIT])
def test_a_malformed_fit_file_is_refused(ws, capsys, data, needle):
    (ws / "bad.json").write_bytes(data)
    run_case(ws, capsys, ["export", "bad.json", "--json", "o.json"], "error", needle)


def test_a_fit_result_repointed_at_other_records_is_refused(ws, capsys):
    run_case(
        ws,
        capsys,
        ["fit", REC, "--free", "alpha", "--starts", "1", "--no-profile", "-o", "mine.json"],
        "worked",
    )
    d = json.loads((ws / "mine.json").read_text())
    d["problem"]["records"][0]["path"] = REC2  # another speed's record, same layout
    (ws / "mine.json").write_text(json.dumps(d))
    run_case(
        ws,
        capsys,
        ["sample", "mine.json", "-o", "p.h5", "--max-steps", "1"],
        "error",
        "not the file that was fitted",
    )


# --------------------------------------------------------------------------------------------
# 10. error text that would leak a file
# --------------------------------------------------------------------------------------------

SECRET = "root:x:0:0:secret-first-line:/root:/bin/bash\nsecond:x:1:1::/:/bin/sh\n"


@pytest.mark.parametrize(
    "argv",
    [
        ["fit", "secret", "-o", "f.json"],
        ["kinematics", "--cam", "secret", "-o", "k.csv"],
        ["export", "bad.json", "--json", "o.json"],
        ["sample", "bad.json", "-o", "p.h5"],
    ],
    ids=["record", "cam", "fit result's record (export)", "fit result's record (sample)"],
)
def test_a_foreign_file_is_not_echoed(ws, capsys, argv):
    (ws / "secret").write_text(SECRET)
    d = json.loads((ws / "fit.json").read_text())
    d["problem"]["records"][0]["path"] = "secret"
    (ws / "bad.json").write_text(json.dumps(d))
    if argv[0] == "export":  # export reads the fit result only: its records are untouched
        run_case(ws, capsys, argv, "worked")
        return
    rc, _, err = _run(ws, capsys, argv)
    COUNTS["tried"] += 1
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "secret-first-line" not in err and "root:x" not in err, err
    COUNTS["clean error"] += 1


# --------------------------------------------------------------------------------------------
# 6, 10. crafted or damaged posteriors
# --------------------------------------------------------------------------------------------


def _bytes_chain(f):
    shape = f["mcmc/chain"].shape
    del f["mcmc/chain"]
    f["mcmc"].create_dataset("chain", data=np.full(shape, b"x", dtype="S1"))


def _names(value):
    return lambda f: f["valveid"].attrs.__setitem__("names", value)


def _duplicate_name(f):
    names = json.loads(f["valveid"].attrs["names"])
    names[1] = names[0]
    f["valveid"].attrs["names"] = json.dumps(names)


def _external(f):
    del f["valveid/bounds"]
    f["valveid"]["bounds"] = h5py.ExternalLink("/etc/passwd", "/x")


def _external_root(f):
    f["elsewhere"] = h5py.ExternalLink("other.h5", "/mcmc")


def _soft_loop(f):
    f["valveid"]["loop"] = h5py.SoftLink("/valveid/loop")


def _chain_value(value):
    def edit(f):
        f["mcmc/chain"][5, 0, 0] = value

    return edit


def _attr(group, key, value):
    return lambda f: f[group].attrs.__setitem__(key, value)


def _del_attr(group, key):
    return lambda f: f[group].attrs.__delitem__(key)


def _replace_dataset(group, key, data):
    def edit(f):
        del f[group][key]
        f[group].create_dataset(key, data=data)

    return edit


def _definition(text):
    def edit(f):
        del f["valveid/definition"]
        f["valveid"].create_dataset("definition", data=text, dtype=h5py.string_dtype())

    return edit


def _fit_definition(change):
    def edit(f):
        d = json.loads(f["valveid/definition"][()].decode())
        change(d)
        _definition(json.dumps(d))(f)

    return edit


POSTERIOR_EDITS: list[tuple[str, Callable, str]] = [
    ("chain of byte strings", _bytes_chain, "/mcmc/chain"),
    ('names = "5"', _names("5"), "names"),
    ("names not JSON", _names("alpha,beta"), "names"),
    ("names a number list", _names("[1, 2, 3, 4, 5, 6, 7, 8]"), "names"),
    ("too few names", _names('["alpha"]'), "names"),
    ("duplicate names", _duplicate_name, "twice"),
    ("names missing", _del_attr("valveid", "names"), "names"),
    ("external link into /etc/passwd", _external, "external link"),
    ("external link at the root", _external_root, "external link"),
    ("soft-link loop", _soft_loop, "soft link"),
    ("NaN in the chain", _chain_value(np.nan), "not finite"),
    ("infinity in the chain", _chain_value(np.inf), "not finite"),
    ("iteration beyond the rows", _attr("mcmc", "iteration", 10**6), "rows"),
    ("iteration negative", _attr("mcmc", "iteration", -4), "iteration"),
    ("iteration a string", _attr("mcmc", "iteration", "many"), "iteration"),
    ("nwalkers wrong", _attr("mcmc", "nwalkers", 7), "shape"),
    ("ndim 0", _attr("mcmc", "ndim", 0), "ndim"),
    ("ensembles 0", _attr("valveid", "ensembles", 0), "ensembles"),
    ("random state key cut", _attr("mcmc", "random_state_1", np.zeros(3, "u4")), "random state"),
    ("random state a string", _attr("mcmc", "random_state_2", "x"), "random state"),
    ("random state missing", _del_attr("mcmc", "random_state_4"), "random state"),
    ("check_every 0", _attr("valveid", "check_every", 0), "check_every"),
    ("scales unknown", _attr("valveid", "scales", '["warp"]'), "scales"),
    ("bounds wrong shape", _replace_dataset("valveid", "bounds", np.zeros(3)), "bounds"),
    ("log_prob of strings", _replace_dataset("mcmc", "log_prob", np.array([b"a"])), "log_prob"),
    ("accepted missing", lambda f: f["mcmc"].__delitem__("accepted"), "accepted"),
    ("no valveid group", lambda f: f.__delitem__("valveid"), "valveid"),
    ("definition a number", _replace_dataset("valveid", "definition", 5.0), "definition"),
    ("definition not JSON", _definition("{not json"), "definition"),
    ("definition nested deep", _definition("[" * 100_000 + "]" * 100_000), "nested deeper"),
    ("definition noise []", _fit_definition(_noise("whole")), "noise"),
    ("definition free renamed", _fit_definition(_rename_parameter), "alpha"),
]


@pytest.mark.parametrize(
    ("edit", "needle"), [c[1:] for c in POSTERIOR_EDITS], ids=[c[0] for c in POSTERIOR_EDITS]
)
@pytest.mark.parametrize("command", ["summary --json", "predict", "export"])
def test_a_crafted_posterior_is_refused(ws, capsys, edit, needle, command):
    needs_fit = "definition" in needle or needle in ("noise", "alpha")
    if command == "summary --json" and needs_fit:
        command = "predict"  # summary of a chain without a valid fit result still refuses it
    with h5py.File(ws / "posterior.h5", "a") as f:
        edit(f)
    argv = {
        "summary --json": ["summary", "posterior.h5", "--json"],
        "predict": ["predict", "posterior.h5", "--cam-rpm", "2000", "--draws", "2", "-o", "p.csv"],
        "export": ["export", "posterior.h5", "--json", "o.json"],
    }[command]
    run_case(ws, capsys, argv, "error", needle)


RAW_POSTERIOR: list[tuple[str, Callable[[bytes], bytes]]] = [
    ("empty", lambda b: b""),
    ("truncated to half", lambda b: b[: len(b) // 2]),
    ("random bytes", lambda b: np.random.default_rng(1).bytes(4096)),
    ("a CSV under an .h5 name", lambda b: b"cam_angle_deg,valve_lift_mm\n0,1\n"),
]


@pytest.mark.parametrize("damage", [c[1] for c in RAW_POSTERIOR], ids=[c[0] for c in RAW_POSTERIOR])
def test_a_damaged_posterior_without_snapshot_is_refused(ws, capsys, damage):
    path = ws / "posterior.h5"
    path.write_bytes(damage(path.read_bytes()))
    run_case(ws, capsys, ["summary", "posterior.h5"], "error", "posterior.h5")


# --------------------------------------------------------------------------------------------
# 6. numbers in JSON output are valid JSON
# --------------------------------------------------------------------------------------------


def _stuck_walkers(f):
    """Every walker still at its start: no autocorrelation time, ESS or R-hat exist (NaN)."""
    chain = f["mcmc/chain"]
    chain[...] = chain[0][None, :, :]


@pytest.mark.parametrize("command", ["summary", "export", "export fit"])
def test_json_output_has_no_nan_or_infinity(ws, capsys, command):
    with h5py.File(ws / "posterior.h5", "a") as f:
        _stuck_walkers(f)
    d = json.loads((ws / "fit.json").read_text())
    d["parameters"]["c_cam"]["stderr"] = None  # a standard error that could not be computed
    (ws / "fit.json").write_text(json.dumps(d))
    argv = {
        "summary": ["summary", "posterior.h5", "--json"],
        "export": ["export", "posterior.h5", "--json", "o.json"],
        "export fit": ["export", "fit.json", "--json", "o.json"],
    }[command]
    out = run_case(ws, capsys, argv, "worked")
    doc = _strict_json(out if command == "summary" else (ws / "o.json").read_text())
    values = [v for p in doc["parameters"].values() for v in p.values() if not isinstance(v, list)]
    assert None in values  # the missing statistics are there, as null
    assert all(
        v is None or isinstance(v, str) or (isinstance(v, (int, float)) and math.isfinite(v))
        for v in values
    )


# --------------------------------------------------------------------------------------------
# 7, 8. contradictions and degenerate values
# --------------------------------------------------------------------------------------------

DEGENERATE: list[tuple[str, list[str], str]] = [
    ("predict --cam-rpm 0", ["predict", "posterior.h5", "--cam-rpm", "0", "-o", "p.csv"], "0"),
    ("predict --cam-rpm -5", ["predict", "posterior.h5", "--cam-rpm", "-5", "-o", "p.csv"], "5"),
    (
        "predict --cam-rpm nan",
        ["predict", "posterior.h5", "--cam-rpm", "nan", "-o", "p.csv"],
        "nan",
    ),
    ("simulate --cam-rpm inf", ["simulate", "--cam-rpm", "inf", "-o", "s.csv"], "inf"),
    (
        "simulate --set alpha=nan",
        ["simulate", "--cam-rpm", "1000", "--set", "alpha=nan", "-o", "s.csv"],
        "alpha",
    ),
    (
        "simulate --set alpha=7",
        ["simulate", "--cam-rpm", "1000", "--set", "alpha=7", "-o", "s.csv"],
        "alpha",
    ),
    (
        "simulate --set nope=1",
        ["simulate", "--cam-rpm", "1000", "--set", "nope=1", "-o", "s.csv"],
        "nope",
    ),
    (
        "simulate --noise-mm -1",
        ["simulate", "--cam-rpm", "1000", "--record", "r.csv", "--noise-mm", "-1", "-o", "s.csv"],
        "--noise-mm",
    ),
    ("sweep STOP < START", ["sweep", "--cam-rpm", "2000:1000:100", "-o", "s.csv"], "STOP"),
    (
        "report --margin-cam-rpm -1",
        ["report", "posterior.h5", "--margin-cam-rpm", "-1", "-o", "rep"],
        "margin",
    ),
    ("export nothing asked", ["export", "posterior.h5"], "at least one"),
    ("fit no free name", ["fit", REC, "--free", ",", "-o", "f.json"], "--free"),
    ("fit unknown free name", ["fit", REC, "--free", "alpah", "-o", "f.json"], "alpah"),
    ("summary of a missing file", ["summary", "none.h5"], "none.h5"),
    ("fit of a missing record", ["fit", "none.csv", "-o", "f.json"], "none.csv"),
]


@pytest.mark.parametrize(
    ("argv", "needle"), [c[1:] for c in DEGENERATE], ids=[c[0] for c in DEGENERATE]
)
def test_a_degenerate_value_is_refused(ws, capsys, argv, needle):
    run_case(ws, capsys, argv, "error", needle)


def test_a_record_of_another_valve_train_is_warned_about(ws, capsys, caplog):
    text = (ws / REC).read_text()
    (ws / "other.csv").write_text("# valvetrain: engine_B.toml\n" + text)
    before = _snapshot(ws)
    argv = ["fit", "other.csv", "--free", "alpha", "--starts", "1", "--no-profile", "-o", "f.json"]
    rc, _, err = _run(ws, capsys, argv)
    COUNTS["tried"] += 1
    assert rc in (0, 1) and "engine_B.toml" in err and "other.csv" in err, err
    assert _snapshot(ws).items() >= before.items()
    COUNTS["worked"] += 1


# --------------------------------------------------------------------------------------------
# a record's sidecar, camshaft speeds, options that exclude each other, odd file names
# --------------------------------------------------------------------------------------------

SIDECAR = f"{REC}.meta.toml"
SIDECAR_OUTPUTS: list[tuple[str, list[str]]] = [
    ("fit -o sidecar", ["fit", REC, "--free", "alpha", "--starts", "1", "-o", SIDECAR]),
    ("export --json sidecar", ["export", "posterior.h5", "--json", SIDECAR]),
    ("export fit --csv sidecar", ["export", "fit.json", "--csv", SIDECAR]),
    ("sample -o sidecar", ["sample", "fit.json", "-o", SIDECAR]),
    ("predict -o sidecar", ["predict", "posterior.h5", "--cam-rpm", "2000", "-o", SIDECAR]),
]


@pytest.mark.parametrize(
    "argv", [c[1] for c in SIDECAR_OUTPUTS], ids=[c[0] for c in SIDECAR_OUTPUTS]
)
def test_an_output_that_is_a_record_s_sidecar_is_refused(ws, capsys, argv):
    """The sidecar ``PATH.meta.toml`` is read with its record: an input like the record."""
    (ws / SIDECAR).write_text("cylinder = 1\n")
    run_case(ws, capsys, argv, "error", "record's sidecar")


def test_a_record_faster_than_any_camshaft_is_refused(ws, capsys):
    text = (ws / REC).read_text()
    (ws / "fast.csv").write_text(text.replace("# cam_rpm: 1600.0", "# cam_rpm: 1000000", 1))
    argv = ["fit", "fast.csv", "--free", "alpha", "--starts", "1", "--no-profile", "-o", "f.json"]
    run_case(ws, capsys, argv, "error", "cam_rpm")


def test_a_fit_no_start_of_which_solves_is_an_error_not_a_result(ws, capsys):
    """A sigma whose weights overflow: every solve fails, and the fit says so in one line."""
    (ws / "tiny.toml").write_text("[noise]\nvalve_lift_mm = 1e-320\n")
    argv = ["fit", REC, "--free", "alpha", "--starts", "1", "--no-profile"]
    argv += ["--config", "tiny.toml", "-o", "f.json"]
    run_case(ws, capsys, argv, "error", "no least-squares start could be solved")
    assert not (ws / "f.json").exists() and not (ws / "f.json.starts.jsonl").exists()
    argv = ["identify", REC, "--config", "tiny.toml", "--quick", "-o", "id"]
    run_case(ws, capsys, argv, "error", "no least-squares start could be solved")
    assert not (ws / "id" / "fit.json").exists()


OPTIONS: list[tuple[str, list[str], str]] = [
    (
        "sample --resume --overwrite",
        ["sample", "fit.json", "--resume", "--overwrite", "-o", "p.h5"],
        "--resume",
    ),
    ("sample onto an existing chain", ["sample", "fit.json", "-o", "posterior.h5"], "--resume"),
    (
        "report --margin-engine-rpm inf",
        ["report", "posterior.h5", "--draws", "2", "--margin-engine-rpm", "inf", "-o", "rep"],
        "--margin-engine-rpm",
    ),
    (
        "report --margin-cam-rpm nan",
        ["report", "posterior.h5", "--draws", "2", "--margin-cam-rpm", "nan", "-o", "rep"],
        "--margin-cam-rpm",
    ),
    ("fit --seed -1", ["fit", REC, "--seed", "-1", "-o", "f.json"], "--seed"),
    (
        "predict --seed -1",
        ["predict", "posterior.h5", "--cam-rpm", "2000", "--seed", "-1", "-o", "p.csv"],
        "--seed",
    ),
    ("report --seed -1", ["report", "posterior.h5", "--seed", "-1", "-o", "rep"], "--seed"),
]


@pytest.mark.parametrize(
    ("argv", "needle"), [c[1:] for c in BOUNDS + OPTIONS], ids=[c[0] for c in BOUNDS + OPTIONS]
)
def test_an_option_beyond_its_limit_or_misused_is_refused_in_its_words_before_writing(
    ws, capsys, argv, needle
):
    """A size or camshaft speed beyond its limit, or an option given wrongly: one line that
    names the option or the value, and nothing written."""
    before = set(_snapshot(ws))
    run_case(ws, capsys, argv, "error", needle)
    assert set(_snapshot(ws)) == before, f"{argv} wrote before refusing"


def test_a_record_whose_file_name_is_not_utf8_is_reported(ws, capsys):
    """A name of undecodable bytes is shown with U+FFFD in the figures, the HTML and the PDF."""
    odd = os.fsdecode(b"rec_\xff.csv")
    shutil.copyfile(ws / REC, ws / "records" / odd)

    def rename(d):
        for r in d["problem"]["records"]:
            if r["path"] == REC:
                r["path"] = f"records/{odd}"
        for r in d["record_rms"]:
            if r["path"] == Path(REC).name:
                r["path"] = odd

    with h5py.File(ws / "posterior.h5", "a") as f:
        _fit_definition(rename)(f)
    run_case(ws, capsys, ["report", "posterior.h5", "--draws", "2", "-o", "rep"], "worked")
    assert "rec_\ufffd.csv" in (ws / "rep" / "report.html").read_text(encoding="utf-8")


# --------------------------------------------------------------------------------------------
# commands that must keep working
# --------------------------------------------------------------------------------------------

WORKS: list[tuple[str, list[str]]] = [
    ("params --json", ["params", "--json"]),
    ("summary", ["summary", "posterior.h5"]),
    ("summary --json", ["summary", "posterior.h5", "--json"]),
    ("export --json --csv", ["export", "posterior.h5", "--json", "o.json", "--csv", "o.csv"]),
    ("export fit", ["export", "fit.json", "--json", "f2.json", "--csv", "f.csv"]),
    ("kinematics --valvetrain", ["kinematics", "--valvetrain", "vt.toml", "-o", "k.csv"]),
    (
        "kinematics --cam --step-deg 1",
        ["kinematics", "--cam", "lift.csv", "--step-deg", "1", "-o", "k.csv"],
    ),
    ("init", ["init", "-o", "new.toml"]),
]


@pytest.mark.parametrize("argv", [c[1] for c in WORKS], ids=[c[0] for c in WORKS])
def test_valid_commands_still_work(ws, capsys, argv):
    out = run_case(ws, capsys, argv, "worked")
    if "--json" in argv and argv[0] in ("params", "summary"):
        _strict_json(out)


def test_counts(capsys):
    """The tally of this file's cases (run with ``pytest -s`` to see it)."""
    with capsys.disabled():
        print(f"\nhostile-input CLI cases: {dict(COUNTS)}")
    assert COUNTS["tried"] >= 150
    assert COUNTS["tried"] == COUNTS["clean error"] + COUNTS["worked"]
