"""``valveid COMMAND --help`` for every command: every option explained, with its default shown;
``-v``, ``-q`` and ``--no-progress`` do what they say."""

from __future__ import annotations

import argparse
import logging

import pytest

from valveid import defaults
from valveid.cli import _COMMANDS, build_parser, main
from valveid.cli_util import HelpFormatter, progress_enabled, session

COMMANDS = [c.name for c in _COMMANDS]


def _subparser(name: str) -> argparse.ArgumentParser:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def _options(name: str) -> list[argparse.Action]:
    return [a for a in _subparser(name)._actions if not isinstance(a, argparse._HelpAction)]


@pytest.mark.parametrize("name", COMMANDS)
def test_help_runs_and_lists_every_option(name, capsys):
    assert main([name, "--help"]) == 0
    text = capsys.readouterr().out
    for action in _options(name):
        for flag in action.option_strings:
            assert flag in text, (name, flag)


@pytest.mark.parametrize("name", COMMANDS)
def test_every_option_has_help_and_a_shown_default(name):
    formatter = HelpFormatter(prog=f"valveid {name}")
    for action in _options(name):
        assert action.help and action.help.strip(), (name, action.dest, "no help text")
        shown = formatter._expand_help(action)
        if action.option_strings:
            assert "default:" in shown or "required" in shown, (name, action.dest, shown)
            if action.default not in (None, False, argparse.SUPPRESS) and not isinstance(
                action.default, list
            ):
                assert str(action.default) in shown, (name, action.dest, shown)
        else:
            assert action.metavar, (name, action.dest, "positional without a metavar")


@pytest.mark.parametrize("name", COMMANDS)
def test_every_value_option_has_a_metavar_or_choices(name):
    for action in _options(name):
        if action.option_strings and action.nargs != 0:
            assert action.metavar or action.choices, (name, action.dest)


def test_shown_defaults_are_the_library_defaults():
    shown = {
        ("fit", "starts"): defaults.STARTS,
        ("fit", "seed"): defaults.SEED,
        ("sample", "walkers"): defaults.WALKERS,
        ("sample", "ensembles"): defaults.ENSEMBLES,
        ("sample", "max_steps"): defaults.MAX_STEPS,
        ("sample", "check_every"): defaults.CHECK_EVERY,
        ("sample", "moves"): defaults.MOVES,
        ("predict", "draws"): defaults.PREDICT_DRAWS,
        ("report", "draws"): defaults.REPORT_DRAWS,
        ("export", "predictive_draws"): defaults.PREDICTIVE_DRAWS,
        ("sweep", "resolution_rpm"): defaults.RESOLUTION_RPM,
        ("simulate", "step_deg"): defaults.OUTPUT_STEP_DEG,
    }
    for (name, dest), value in shown.items():
        action = next(a for a in _options(name) if a.dest == dest)
        assert action.default == value, (name, dest)
    moves = next(a for a in _options("sample") if a.dest == "moves")
    assert tuple(moves.choices) == defaults.MOVE_NAMES


def test_output_option_says_what_happens_to_an_existing_file():
    for name in ("simulate", "kinematics", "sweep", "predict", "fit"):
        out = next(a for a in _options(name) if a.dest == "output")
        assert "atomically" in out.help and "replaced" in out.help, name
    sample = next(a for a in _options("sample") if a.dest == "output")
    assert "every step" in sample.help and "--overwrite" in sample.help
    assert "replaced atomically" not in sample.help
    init = next(a for a in _options("init") if a.dest == "output")
    assert "--force" in init.help


def test_verbosity_sets_the_level_of_valveid_messages(capsys):
    log = logging.getLogger("valveid.test")
    for argv, shown, hidden in [
        ([], ["warning"], ["info"]),
        (["-v"], ["info", "warning"], ["debug"]),
        (["-vv"], ["debug", "info"], []),
        (["-q"], ["error"], ["warning"]),
    ]:
        args = build_parser().parse_args(["params", *argv])
        with session(args):
            log.debug("debug message")
            log.info("info message")
            log.warning("warning message")
            log.error("error message")
        err = capsys.readouterr().err
        for level in shown:
            assert f"valveid: {level}: {level} message" in err, (argv, err)
        for level in hidden:
            assert f"{level} message" not in err, (argv, err)
    assert logging.getLogger("valveid").level == logging.NOTSET  # restored


def test_no_progress_and_quiet_turn_the_bars_off(monkeypatch):
    class Terminal:
        def isatty(self):
            return True

    monkeypatch.delenv("VALVEID_NO_PROGRESS", raising=False)
    assert progress_enabled(Terminal())
    for flag in ("--no-progress", "-q"):
        with session(build_parser().parse_args(["params", flag])):
            assert not progress_enabled(Terminal()), flag
    with session(build_parser().parse_args(["params"])):
        assert progress_enabled(Terminal())
    assert progress_enabled(Terminal())


def test_a_command_logs_at_debug_with_vv(tmp_path, capsys, monkeypatch):
    """``valveid fit -vv`` shows the record reader's debug line before the (stubbed) fit."""
    import valveid.pipeline.steps as steps
    from valveid.errors import ConfigError

    def stop(*args, **kwargs):
        raise ConfigError("stopped before the least squares")

    monkeypatch.setattr(steps, "minimize", stop)
    rec = tmp_path / "rec.csv"
    assert (
        main(
            [
                "simulate",
                "--cam-rpm",
                "1500",
                "--step-deg",
                "5",
                "-o",
                str(tmp_path / "s.csv"),
                "--record",
                str(rec),
            ]
        )
        == 0
    )
    capsys.readouterr()
    argv = ["fit", str(rec), "--free", "alpha", "-o", str(tmp_path / "f.json")]
    assert main([*argv, "-vv"]) == 2
    err = capsys.readouterr().err
    assert f"valveid: debug: read {rec}" in err and "stopped before" in err
    assert main(argv) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "valveid: error: stopped before the least squares"
    ]
