"""Tests of the ``valveid`` command line, run in-process through ``main`` (and once as a process).

Every failure must be exit status 2 with exactly one ``valveid: error:`` line on stderr; every
output file must be what the library computes for the same inputs.
"""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from valveid.cli import _COMMANDS, build_parser, main
from valveid.cli_util import SOLVER_NAMES, parse_speed_range, progress_enabled, sweep_progress
from valveid.dynamics.simulate import SOLVERS, ForwardModel
from valveid.errors import ParameterError
from valveid.io.lift_table import write_lift_table
from valveid.io.records import read_record
from valveid.kinematics.default_cam import default_lift_table
from valveid.parameters import REGISTRY
from valveid.valvetrain import Valvetrain

KINEMATICS_COLUMNS = (
    "cam_angle_deg",
    "cam_lift_mm",
    "follower_angle_deg",
    "contact_x_mm",
    "contact_y_mm",
    "rocker_ratio",
    "kinematic_valve_lift_mm",
)
SIMULATION_COLUMNS = (
    "cam_angle_deg",
    "time_s",
    "valve_lift_mm",
    "valve_velocity_m_s",
    "tappet_disp_mm",
    "follower_angle_deg",
    "force_cam_N",
    "force_valve_N",
    "force_tappet_N",
    "force_seat_N",
)


@pytest.fixture(autouse=True)
def _no_progress(monkeypatch):
    monkeypatch.setenv("VALVEID_NO_PROGRESS", "1")


def run_ok(capsys, *argv: str) -> str:
    """Run ``valveid argv`` expecting success; return stdout."""
    rc = main(list(argv))
    out, err = capsys.readouterr()
    assert rc == 0, err
    return out


def run_error(capsys, *argv: str) -> str:
    """Run ``valveid argv`` expecting exit 2 with one error line; return that line."""
    rc = main(list(argv))
    out, err = capsys.readouterr()
    assert rc == 2
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("valveid: error: ")
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def sim_1000(tmp_path_factory) -> pd.DataFrame:
    """The default valve train at camshaft 1000 rev/min, through the CLI."""
    path = tmp_path_factory.mktemp("sim") / "sim.csv"
    assert main(["simulate", "--cam-rpm", "1000", "-o", str(path)]) == 0
    return pd.read_csv(path)


# --- the parser ------------------------------------------------------------------------------


def test_solver_names_match_the_library():
    assert SOLVER_NAMES == SOLVERS


def test_help_texts_say_camshaft_or_engine_speed_never_bare_rpm():
    parser = build_parser()
    sub = next(a for a in parser._actions if hasattr(a, "choices") and a.choices)
    assert set(sub.choices) == {c.name for c in _COMMANDS}
    for name, subparser in sub.choices.items():
        for action in subparser._actions:
            assert not re.search(r"\brpm\b", action.help or ""), (name, action.help)


def test_usage_error_returns_2_in_process(capsys):
    assert main(["simulate", "-o", "x.csv"]) == 2  # neither --cam-rpm nor --engine-rpm
    assert "--cam-rpm" in capsys.readouterr().err
    assert main(["--version"]) == 0


def test_a_fit_result_given_for_a_posterior_is_named_in_one_line(tmp_path, capsys):
    """Operator error: ``valveid summary`` (or ``predict``, ``report``) given ``fit.json``
    instead of the posterior says which file, and that it is not a posterior."""
    fit = tmp_path / "fit.json"
    fit.write_text('{"format": "valveid-fit"}', encoding="utf-8")
    for command in (["summary"], ["predict", "--cam-rpm", "2000", "-o", str(tmp_path / "b.csv")]):
        line = run_error(capsys, *command, str(fit))
        assert f"{fit}: unreadable as a posterior: it is not an HDF5 file" in line


# --- params and init -------------------------------------------------------------------------


def test_params_text_lists_every_parameter(capsys):
    lines = run_ok(capsys, "params").splitlines()
    assert lines[0].split()[:3] == ["name", "unit", "value"]
    names = [line.split()[0] for line in lines[2:]]
    assert names == list(REGISTRY)
    alpha = next(line for line in lines if line.startswith("alpha "))
    assert "[0, 1]" in alpha and "[0.05, 1]" in alpha


def test_params_json_has_values_bounds_and_units(capsys):
    table = json.loads(run_ok(capsys, "params", "--json"))
    assert list(table) == list(REGISTRY)
    assert (table["alpha"]["lower"], table["alpha"]["upper"]) == (0.0, 1.0)
    assert table["alpha"]["fit_lower"] == 0.05
    assert table["valve_mass"]["unit"] == "kg"
    assert table["spring_rate"]["unit"] == "N/m"
    assert table["c_cam"]["unit"] == "N s/m"
    assert table["k_cam"]["scale"] == "log"
    assert table["k_cam"]["derived"] and table["alpha"]["derived"] is None
    expected = Valvetrain.default().parameters
    assert {n: e["value"] for n, e in table.items()} == pytest.approx(expected, rel=1e-12)


def test_init_writes_a_file_that_reads_back_as_the_default(tmp_path, capsys):
    path = tmp_path / "vt.toml"
    run_ok(capsys, "init", "-o", str(path))
    assert Valvetrain.from_toml(path).parameters == pytest.approx(
        Valvetrain.default().parameters, rel=1e-12
    )


def test_init_refuses_to_overwrite_without_force(tmp_path, capsys):
    path = tmp_path / "vt.toml"
    path.write_text("# mine\n")
    assert "--force" in run_error(capsys, "init", "-o", str(path))
    assert path.read_text() == "# mine\n"
    run_ok(capsys, "init", "-o", str(path), "--force")
    assert path.read_text().startswith("# valveid valve-train definition")


def test_params_follow_the_valvetrain_file(tmp_path, capsys):
    path = tmp_path / "vt.toml"
    run_ok(capsys, "init", "-o", str(path))
    path.write_text(path.read_text() + "c_cam = 150.0\n")  # [parameters] is the last table
    table = json.loads(run_ok(capsys, "params", "--json", "--valvetrain", str(path)))
    assert table["c_cam"]["value"] == 150.0


# --- kinematics --------------------------------------------------------------------------------


def test_kinematics_csv_and_summary(tmp_path, capsys):
    path = tmp_path / "kin.csv"
    out = run_ok(capsys, "kinematics", "-o", str(path))
    kin = pd.read_csv(path)
    assert set(KINEMATICS_COLUMNS) <= set(kin.columns)
    assert len(kin) == 720
    assert kin["rocker_ratio"].iloc[0] == pytest.approx(1.47, abs=0.005)
    assert out.count("\n") == 1 and "rocker ratio 1.47" in out and "peak valve lift" in out


def test_kinematics_on_a_cam_file_equal_to_the_builtin_cam(tmp_path, capsys):
    cam = tmp_path / "lift.csv"
    write_lift_table(cam, *default_lift_table())
    run_ok(capsys, "kinematics", "--step-deg", "1", "-o", str(tmp_path / "a.csv"))
    run_ok(
        capsys, "kinematics", "--step-deg", "1", "--cam", str(cam), "-o", str(tmp_path / "b.csv")
    )
    a, b = pd.read_csv(tmp_path / "a.csv"), pd.read_csv(tmp_path / "b.csv")
    assert len(a) == 360
    np.testing.assert_allclose(b["rocker_ratio"], a["rocker_ratio"], rtol=1e-9)


# --- simulate --------------------------------------------------------------------------------


def test_simulate_writes_the_frame_and_summary(tmp_path, capsys, sim_1000):
    assert set(SIMULATION_COLUMNS) <= set(sim_1000.columns)
    assert len(sim_1000) == 720
    expected = Valvetrain.default().simulate(1000.0).frame
    np.testing.assert_allclose(sim_1000["valve_lift_mm"], expected["valve_lift_mm"], rtol=1e-12)
    out = run_ok(
        capsys,
        "simulate",
        "--cam-rpm",
        "1000",
        "-o",
        str(tmp_path / "s.csv"),
        "--events-json",
        str(tmp_path / "e.json"),
    )
    found = re.search(
        r"camshaft 1000 rev/min \(engine 2000 rev/min\).*peak valve lift "
        r"([\d.]+) mm.*seating velocity (-[\d.]+) m/s.*jump no.*separations: none",
        out,
    )
    assert found, out
    peak_mm, seat_m_s = float(found.group(1)), float(found.group(2))
    events = json.loads((tmp_path / "e.json").read_text())
    assert events["jump"] is False
    # the summary renders the frame and the events (to the digits it prints) ...
    assert peak_mm == pytest.approx(sim_1000["valve_lift_mm"].max(), abs=5e-4)
    assert seat_m_s == pytest.approx(events["seating_velocity_m_s"], abs=5e-5)
    # ... and at 1000 rev/min the valve follows the cam: its peak is the kinematic peak less
    # the train's static compression (under 1 %), and it lands at the kinematic valve
    # velocity at the seating angle (the lift table's slope times the cam speed, within 3 %)
    kin = sim_1000["kinematic_valve_lift_mm"].to_numpy() * 1e-3
    angle = np.radians(sim_1000["cam_angle_deg"].to_numpy())
    assert peak_mm == pytest.approx(kin.max() * 1e3, rel=0.01) and peak_mm < kin.max() * 1e3
    slope = np.gradient(kin, angle)
    at_seat = np.interp(np.radians(events["seating_angle_deg"]), angle, slope)
    assert seat_m_s == pytest.approx(at_seat * 2 * np.pi * 1000.0 / 60.0, rel=0.03)


def test_engine_speed_is_twice_camshaft_speed(tmp_path, capsys, sim_1000):
    path = tmp_path / "engine.csv"
    run_ok(capsys, "simulate", "--engine-rpm", "2000", "-o", str(path))
    pd.testing.assert_frame_equal(pd.read_csv(path), sim_1000)


def test_set_changes_the_result(tmp_path, capsys, sim_1000):
    path = tmp_path / "c300.csv"
    run_ok(capsys, "simulate", "--cam-rpm", "1000", "--set", "c_cam=300", "-o", str(path))
    changed = pd.read_csv(path)
    assert np.max(np.abs(changed["force_cam_N"] - sim_1000["force_cam_N"])) > 1e-3


def test_unknown_set_name_lists_the_valid_names(tmp_path, capsys):
    line = run_error(
        capsys, "simulate", "--cam-rpm", "1000", "--set", "c_cma=300", "-o", str(tmp_path / "x.csv")
    )
    assert "c_cma" in line and "c_cam" in line and "valid names" in line and "alpha" in line


@pytest.mark.parametrize("item", ["alpha=1.5", "alpha=-0.1", "alpha=nan", "alpha", "alpha=x"])
def test_bad_set_values_are_refused_before_any_solve(tmp_path, capsys, monkeypatch, item):
    def no_solve(*args, **kwargs):
        raise AssertionError("a solve ran")

    monkeypatch.setattr(ForwardModel, "solve", no_solve)
    line = run_error(
        capsys, "simulate", "--cam-rpm", "1000", "--set", item, "-o", str(tmp_path / "x.csv")
    )
    assert "alpha" in line
    assert not (tmp_path / "x.csv").exists()


def test_record_holds_the_truth_and_noise_of_the_given_sigma(tmp_path, capsys, sim_1000):
    args = [
        "simulate",
        "--cam-rpm",
        "1000",
        "--set",
        "alpha=0.35",
        "-o",
        str(tmp_path / "s.csv"),
        "--noise-mm",
        "0.02",
        "--seed",
        "7",
    ]
    run_ok(
        capsys,
        *args,
        "--record",
        str(tmp_path / "r1.csv"),
        "--channels",
        "valve_lift_mm,tappet_disp_mm,valve_velocity_m_s",
    )
    rec = read_record(tmp_path / "r1.csv")
    truth = pd.read_csv(tmp_path / "s.csv")
    assert rec.cam_rpm == 1000.0
    assert float(rec.metadata["param_alpha"]) == 0.35
    assert {f"param_{n}" for n in REGISTRY} <= set(rec.metadata)
    assert rec.metadata["synthetic"] == "true" and rec.metadata["seed"] == "7"
    assert float(rec.metadata["noise_mm"]) == 0.02 and rec.metadata["solver"] == "compiled"
    np.testing.assert_array_equal(rec.cam_angle_deg, truth["cam_angle_deg"])
    for channel in ("valve_lift_mm", "tappet_disp_mm"):
        noise = rec.channels[channel] - truth[channel].to_numpy()
        assert np.std(noise) == pytest.approx(0.02, rel=0.1)
        assert abs(np.mean(noise)) < 0.005
    np.testing.assert_array_equal(rec.channels["valve_velocity_m_s"], truth["valve_velocity_m_s"])
    assert not np.array_equal(truth["valve_lift_mm"], sim_1000["valve_lift_mm"])  # alpha used

    run_ok(
        capsys,
        *args,
        "--record",
        str(tmp_path / "r2.csv"),
        "--channels",
        "valve_lift_mm,tappet_disp_mm,valve_velocity_m_s",
    )
    assert (tmp_path / "r1.csv").read_bytes() == (tmp_path / "r2.csv").read_bytes()
    run_ok(capsys, *args[:-1], "8", "--record", str(tmp_path / "r3.csv"))
    assert (
        read_record(tmp_path / "r3.csv").channels["valve_lift_mm"][0]
        != rec.channels["valve_lift_mm"][0]
    )


def test_record_options_need_record(tmp_path, capsys):
    line = run_error(
        capsys, "simulate", "--cam-rpm", "1000", "--noise-mm", "0.01", "-o", str(tmp_path / "x.csv")
    )
    assert "--noise-mm needs --record" in line


# --- sweep -----------------------------------------------------------------------------------


def test_sweep_finds_the_no_follow_speed(tmp_path, capsys):
    path = tmp_path / "sweep.csv"
    out = run_ok(
        capsys, "sweep", "--cam-rpm", "3000:3800:200", "--resolution-rpm", "50", "-o", str(path)
    )
    table = pd.read_csv(path)
    assert {3000.0, 3200.0, 3400.0, 3600.0, 3800.0} <= set(table["cam_rpm"])
    jump = float(re.search(r"no-follow \(jump\) speed: camshaft ([\d.]+) rev/min", out).group(1))
    assert 3000.0 < jump <= 3800.0
    assert f"engine {2 * jump:g} rev/min" in out
    assert table.loc[table["cam_rpm"] == jump, "jump"].item()
    below = table[table["cam_rpm"] < jump]
    assert not below["jump"].any() and jump - below["cam_rpm"].max() <= 50.0


def test_sweep_without_jump_says_so(tmp_path, capsys):
    out = run_ok(capsys, "sweep", "--cam-rpm", "500:1000:500", "-o", str(tmp_path / "s.csv"))
    assert "no jump (no-follow) found between camshaft 500 and 1000 rev/min" in out


def test_speed_range_parsing():
    np.testing.assert_array_equal(parse_speed_range("2800:3400:200"), [2800, 3000, 3200, 3400])
    np.testing.assert_array_equal(parse_speed_range("1000:1000:50"), [1000])
    assert parse_speed_range("1:2000:1").size == 2000
    with pytest.raises(ParameterError, match="2001 speeds"):
        parse_speed_range("1:2001:1")
    with pytest.raises(ParameterError, match="above the highest camshaft speed 20000"):
        parse_speed_range("1e16:1e16:1")  # np.arange of it would be empty
    with pytest.raises(ParameterError, match="last speed 20005"):
        parse_speed_range("19990:20000:15")
    with pytest.raises(ParameterError, match="STEP 1e-14 is too small"):
        parse_speed_range("1000:1000:1e-14")
    with pytest.raises(ParameterError, match="^--sweep '0:1:1'"):
        parse_speed_range("0:1:1", flag="--sweep")


def test_progress_only_on_a_terminal_without_the_variable(monkeypatch):
    class Terminal:
        def isatty(self):
            return True

    assert not progress_enabled(Terminal())  # VALVEID_NO_PROGRESS set by the fixture
    monkeypatch.delenv("VALVEID_NO_PROGRESS")
    assert progress_enabled(Terminal())
    assert not progress_enabled(open(os.devnull, "w"))


def test_sweep_progress_bar_grows_for_bisection_speeds(monkeypatch):
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    stream = Terminal()
    monkeypatch.delenv("VALVEID_NO_PROGRESS")
    monkeypatch.setattr(sys, "stderr", stream)
    bar, update = sweep_progress(2)
    with bar:
        for speed in (1000.0, 2000.0, 1500.0):  # the grid, then one bisection speed
            update({"cam_rpm": speed})
        assert (bar.n, bar.total) == (3, 3)
    assert "sweep" in stream.getvalue()


# --- bad inputs ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["params", "--valvetrain", "{tmp}/missing.toml"], "valve-train file not found"),
        (["params", "--valvetrain", "{tmp}/bad.toml"], "not valid TOML"),
        (["kinematics", "--cam", "{tmp}/missing.csv", "-o", "{tmp}/k.csv"], "not found"),
        (
            ["simulate", "--cam-rpm", "1000", "--cam", "{tmp}/missing.csv", "-o", "{tmp}/s.csv"],
            "not found",
        ),
        (["simulate", "--cam-rpm", "1000", "-o", "{tmp}/no/dir/s.csv"], "does not exist"),
        (["simulate", "--cam-rpm", "0", "-o", "{tmp}/s.csv"], "positive"),
        (["sweep", "--cam-rpm", "a:b:c", "-o", "{tmp}/s.csv"], "START:STOP:STEP"),
        (["sweep", "--cam-rpm", "1000:2000", "-o", "{tmp}/s.csv"], "START:STOP:STEP"),
        (["sweep", "--cam-rpm", "1000:2000:0", "-o", "{tmp}/s.csv"], "STEP must be positive"),
        (["sweep", "--cam-rpm", "2000:1000:100", "-o", "{tmp}/s.csv"], "below START"),
        (["sweep", "--cam-rpm", "1:5000:1", "-o", "{tmp}/s.csv"], "more than 2000"),
    ],
)
def test_bad_inputs_exit_2_with_one_line(tmp_path, capsys, argv, expected):
    (tmp_path / "bad.toml").write_text("[cam\nlift_table = 'default'\n")
    line = run_error(capsys, *(a.format(tmp=tmp_path) for a in argv))
    assert expected in line


def test_a_real_process_exits_2_with_one_line_and_no_traceback(tmp_path):
    script = Path(sys.executable).with_name("valveid")
    commands = [[sys.executable, "-m", "valveid", "sweep", "--cam-rpm", "1:x:1", "-o", "s.csv"]]
    if script.exists():
        commands.append([str(script), "params", "--valvetrain", "missing.toml"])
    for command in commands:
        done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=60)
        assert done.returncode == 2
        assert done.stdout == ""
        assert len(done.stderr.splitlines()) == 1 and "Traceback" not in done.stderr
        assert done.stderr.startswith("valveid: error: ")
