"""The identification commands end to end on a small synthetic record: fit, sample, summary,
config files, and their one-line errors."""

from __future__ import annotations

import json

import pytest

from valveid.cli import main


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli_fit")
    path = folder / "rec_1500.csv"
    assert (
        main(
            [
                "simulate",
                "--cam-rpm",
                "1500",
                "--set",
                "alpha=0.7",
                "--step-deg",
                "2",
                "-o",
                str(folder / "sim.csv"),
                "--record",
                str(path),
                "--noise-mm",
                "0.002",
                "--seed",
                "3",
            ]
        )
        == 0
    )
    return path


def test_fit_sample_summary(record, tmp_path, capsys):
    config = tmp_path / "fit.toml"
    config.write_text(
        '[fit]\nfree = ["alpha", "beta"]\nstarts = 2\n[fixed]\nc_seat = 600.0\n'
        "[bounds]\nbeta = [0.05, 0.9]\n"
    )
    fit_json = tmp_path / "fit.json"
    assert (
        main(["fit", str(record), "--config", str(config), "--no-profile", "-o", str(fit_json)])
        == 0
    )
    out = capsys.readouterr().out
    assert "alpha" in out and "identifiability" in out
    fit = json.loads(fit_json.read_text())
    assert set(fit["parameters"]) == {"alpha", "beta"}
    assert fit["parameters"]["beta"]["bounds"] == [0.05, 0.9]
    assert fit["parameters"]["alpha"]["value"] == pytest.approx(0.7, abs=0.02)
    assert fit["problem"]["fixed"] == {"c_seat": 600.0}
    assert not (tmp_path / "fit.json.starts.jsonl").exists(), "journal removed once written"
    post = tmp_path / "post.h5"
    assert (
        main(
            [
                "sample",
                str(fit_json),
                "-o",
                str(post),
                "--walkers",
                "6",
                "--max-steps",
                "30",
                "--check-every",
                "10",
            ]
        )
        == 0
    )
    assert "not converged after 30 steps" in capsys.readouterr().out
    assert (
        main(["sample", str(fit_json), "-o", str(post), "--walkers", "6", "--max-steps", "30"]) == 2
    ), "an existing chain is not silently overwritten"
    assert "resume" in capsys.readouterr().err
    assert (
        main(
            [
                "sample",
                str(fit_json),
                "-o",
                str(post),
                "--resume",
                "--max-steps",
                "40",
                "--moves",
                "stretch",
            ]
        )
        == 2
    ), "a resumed chain keeps the moves it was sampled with"
    assert "moves='de', not 'stretch'" in capsys.readouterr().err
    assert (
        main(
            [
                "sample",
                str(fit_json),
                "-o",
                str(tmp_path / "walk.h5"),
                "--walkers",
                "6",
                "--max-steps",
                "10",
                "--moves",
                "walk",
            ]
        )
        == 2
    )
    assert "unknown moves 'walk'; valid: de, stretch" in capsys.readouterr().err
    assert main(["summary", str(post)]) == 0
    assert "rhat" in capsys.readouterr().out


def test_fit_errors_are_one_line(record, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[fit]\nfree = ['alpha']\nstartz = 2\n")
    cases = [
        ["fit", str(record), "--config", str(bad), "-o", str(tmp_path / "f.json")],
        ["fit", str(record), "--free", "alpha,nope", "-o", str(tmp_path / "f.json")],
        ["fit", str(tmp_path / "missing.csv"), "-o", str(tmp_path / "f.json")],
        ["sample", str(tmp_path / "missing.json"), "-o", str(tmp_path / "p.h5")],
    ]
    for argv in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("valveid: error:"), (argv, err)


BAD_KEYS = {
    "phase bound a list": ("[nuisance]\nphase_bound_deg = [1]", "'nuisance.phase_bound_deg'"),
    "phase bound infinite": ("[nuisance]\nphase_bound_deg = inf", "'nuisance.phase_bound_deg'"),
    "offset bound a string": ('[nuisance]\noffset_bound = "abc"', "'nuisance.offset_bound'"),
    "offset channels a number": ("[nuisance]\noffset_channels = 5", "'nuisance.offset_channels'"),
    "offset channels a string": (
        '[nuisance]\noffset_channels = "valve_lift_mm"',
        "'nuisance.offset_channels'",
    ),
    "prior a number": ("[priors]\nalpha = 5", "'priors.alpha'"),
    "prior bound a bool": (
        '[priors.alpha]\ndist = "uniform"\nlower = true\nupper = 0.9',
        "must be numbers",
    ),
    "profile a string": ('[fit]\nprofile = "false"', "'fit.profile' must be true or false"),
    "holdout auto a string": ('[holdout]\nauto = "no"', "'holdout.auto' must be true or false"),
    "nuisance phase a string": (
        '[nuisance]\nphase = "false"',
        "'nuisance.phase' must be true or false",
    ),
    "nuisance shared a number": ("[nuisance]\nshared = 1", "'nuisance.shared' must be true"),
    "fixed a bool": ("[fixed]\nc_seat = true", "'fixed.c_seat' must be a number"),
    "fixed a quoted number": ('[fixed]\nc_seat = "600"', "'fixed.c_seat' must be a number"),
    "held-out speed beyond the limit": ("[holdout]\nspeeds = [1e6]", "'holdout.speeds'"),
}


@pytest.mark.parametrize("case", list(BAD_KEYS))
def test_a_malformed_config_key_is_one_line_naming_it(record, tmp_path, capsys, case):
    text, needle = BAD_KEYS[case]
    config = tmp_path / "bad.toml"
    config.write_text(text + "\n")
    argv = ["fit", str(record), "--free", "alpha", "--starts", "1", "--no-profile"]
    argv += ["--config", str(config), "-o", str(tmp_path / "f.json")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("valveid: error:"), err
    assert needle in err[0], err[0]
    assert not (tmp_path / "f.json").exists()


def test_fit_many_over_subfolders_with_a_process_pool(record, tmp_path, capsys):
    import shutil

    for engine in ("engine_a", "engine_b"):
        (tmp_path / "records" / engine).mkdir(parents=True)
        shutil.copy(record, tmp_path / "records" / engine / record.name)
    out = tmp_path / "fits"
    assert (
        main(
            [
                "fit-many",
                str(tmp_path / "records"),
                "--free",
                "alpha",
                "--starts",
                "1",
                "--no-profile",
                "--workers",
                "2",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert "2 of 2 groups fitted" in capsys.readouterr().out
    a = json.loads((out / "engine_a.json").read_text())
    b = json.loads((out / "engine_b.json").read_text())
    assert a["parameters"]["alpha"]["value"] == pytest.approx(0.7, abs=0.02)
    assert b["parameters"]["alpha"]["value"] == pytest.approx(
        a["parameters"]["alpha"]["value"], abs=1e-3
    )


def test_config_sections_set_what_the_options_do_not(record, tmp_path, capsys):
    """``[fit]`` sets the starts and seed of ``valveid fit``, ``[sample]`` the walkers, steps,
    check interval, moves and seed of ``valveid sample --config``; an option given wins."""
    import h5py

    from valveid.identification import checkpoint

    config = tmp_path / "fit.toml"
    config.write_text(
        '[fit]\nfree = ["alpha"]\nstarts = 3\nseed = 7\n'
        "[sample]\nwalkers = 6\nensembles = 3\nmax_steps = 20\ncheck_every = 10\nseed = 3\n"
        'moves = "stretch"\n'
    )
    fit_json = tmp_path / "fit.json"
    assert (
        main(["fit", str(record), "--config", str(config), "--no-profile", "-o", str(fit_json)])
        == 0
    )
    fit = json.loads(fit_json.read_text())
    assert len(fit["starts"]) == 3 and fit["seed"] == 7
    assert (
        main(
            [
                "fit",
                str(record),
                "--config",
                str(config),
                "--no-profile",
                "--starts",
                "1",
                "--seed",
                "2",
                "-o",
                str(fit_json),
            ]
        )
        == 0
    )
    fit = json.loads(fit_json.read_text())
    assert len(fit["starts"]) == 1 and fit["seed"] == 2, "options win over [fit]"

    post = tmp_path / "post.h5"
    assert main(["sample", str(fit_json), "--config", str(config), "-o", str(post)]) == 0
    header = checkpoint.read_header(post)
    assert (header.walkers, header.ensembles, header.iteration) == (18, 3, 20)
    assert header.check_every == 10
    assert (header.seed, header.moves) == (3, "stretch")
    other = tmp_path / "other.h5"
    assert (
        main(
            [
                "sample",
                str(fit_json),
                "--config",
                str(config),
                "--walkers",
                "4",
                "--ensembles",
                "2",
                "--max-steps",
                "10",
                "--seed",
                "5",
                "--moves",
                "de",
                "-o",
                str(other),
            ]
        )
        == 0
    )
    header = checkpoint.read_header(other)
    assert (header.walkers, header.iteration, header.seed, header.moves) == (8, 10, 5, "de")
    with h5py.File(other, "r") as f:  # the checkpoint holds what was sampled, nothing more
        assert f["mcmc"]["chain"].shape[:2] == (10, 8)
    capsys.readouterr()


def test_a_bad_sample_section_is_refused(record, tmp_path, capsys):
    config = tmp_path / "bad.toml"
    config.write_text('[sample]\nmoves = "walk"\n')
    argv = [
        "sample",
        str(tmp_path / "fit.json"),
        "--config",
        str(config),
        "-o",
        str(tmp_path / "p.h5"),
    ]
    (tmp_path / "fit.json").write_text("{}")
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sample.moves" in err[0] and "valid: de, stretch" in err[0]
