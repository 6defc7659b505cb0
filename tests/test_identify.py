"""``valveid identify``: candidates compared, the best sampled, held-out speeds, the files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from valveid import datasets
from valveid.cli import main

DATA = datasets.path("model_synthetic_B")


def records(*speeds: str) -> list[str]:
    return [str(DATA / f"rec_{s}.csv") for s in speeds]


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    folder = tmp_path_factory.mktemp("identify")
    config = folder / "fit.toml"
    config.write_text(
        '[fit]\nfree = ["alpha", "beta"]\n[models]\nspring_masses = [2, 4]\nselect = "bic"\n'
        'discrepancy = "gp"\n'
    )
    out = folder / "out"
    rc = main(
        ["identify", *records("1600", "3000"), "--config", str(config), "--quick", "-o", str(out)]
    )
    assert rc == 0
    return out


def test_identify_writes_every_file_with_the_comparison(identified):
    """fit.json holds the comparison table (both candidates, their criteria and held-out
    scores, the rule and the selected one, which has the lowest BIC), the adequacy and the
    held-out speeds; summary.json has each parameter's median, std and quantiles."""
    for name in ("fit.json", "posterior.h5", "summary.json", "report.html", "report.pdf"):
        assert (identified / name).is_file(), name
    fit = json.loads((identified / "fit.json").read_text())
    table = fit["assessment"]["model_selection"]
    rows = {r["candidate"]: r for r in table["candidates"]}
    assert set(rows) == {"spring.masses=2", "spring.masses=4"} and table["rule"] == "bic"
    chosen = rows[table["selected"]]
    assert chosen["selected"] and chosen["bic"] == min(r["bic"] for r in rows.values())
    assert all(len(r["held_out_coverage"]) == 2 for r in rows.values())
    # how far behind the selected one each predicts the held-out samples, with its error
    assert chosen["held_out_diff"] == 0.0 and chosen["held_out_diff_se"] == 0.0
    other = next(r for r in rows.values() if not r["selected"])
    assert other["held_out_diff_se"] > 0.0 and np.isfinite(other["held_out_diff"])
    assert {c["cam_rpm"] for c in fit["assessment"]["adequacy"]["channels"]} == {1600.0, 3000.0}
    assert len(fit["assessment"]["held_out"]) == 2
    page = (identified / "report.html").read_text()  # the report shows what fit.json holds
    for table_id in ("table-model-selection", "table-adequacy", "table-held-out"):
        assert f'id="{table_id}"' in page or table_id in page, table_id
    assert "not assessed" not in page
    steps = table["cam_error_test"]  # "auto" by default: the score test ran, proposing nothing
    assert steps and not any(s["proposed"] for s in steps)
    assert all(r["cam_error_harmonics"] == [] for r in rows.values())
    summary = json.loads((identified / "summary.json").read_text())
    for name in ("alpha", "beta"):
        entry = summary["parameters"][name]
        assert {"median", "std", "q025", "q05", "q95", "q975"} <= set(entry)
        assert entry["q025"] <= entry["median"] <= entry["q975"] and entry["std"] > 0


def test_the_chosen_discrepancy_is_what_the_chain_sampled(identified):
    """[models] discrepancy = "gp": fit.json's problem carries one discrepancy per record and
    channel, the posterior's problem samples with it, and every candidate's criteria count its
    hyperparameters (two per group, also where lam is 0) beside the free parameters, the
    nuisance terms and one noise scale per group."""
    from valveid.identification.discrepancy import DiscrepancyLikelihood
    from valveid.identification.posterior import Posterior

    fit = json.loads((identified / "fit.json").read_text())
    rows = fit["problem"]["discrepancy"]["groups"]
    assert {(r["record"], r["channel"]) for r in rows} == {
        (i, c) for i in (0, 1) for c in ("valve_lift_mm", "tappet_disp_mm")
    }
    problem = Posterior.load(identified / "posterior.h5").problem()
    assert isinstance(problem.likelihood, DiscrepancyLikelihood)
    lam = {(r["record"], r["channel"]): r["lam"] for r in rows}
    assert [d.lam for d in problem.likelihood.discrepancies] == [
        lam[(g.record, g.channel)] for g in problem.noise_groups
    ]
    for cand in fit["assessment"]["model_selection"]["candidates"]:
        assert cand["k"] == len(problem.names) + 4 + 2 * 4


def test_a_held_out_speed_is_left_out_and_predicted(tmp_path):
    """--holdout 3000: the fit uses the other two records only, and fit.json reports the
    posterior-predictive coverage of the held-out record."""
    config = tmp_path / "fit.toml"
    config.write_text('[fit]\nfree = ["alpha"]\n[models]\nspring_masses = [2]\n')
    out = tmp_path / "out"
    rc = main(
        [
            "identify",
            *records("1600", "2400", "3000"),
            "--config",
            str(config),
            "--holdout",
            "3000",
            "--quick",
            "-o",
            str(out),
        ]
    )
    assert rc == 0
    fit = json.loads((out / "fit.json").read_text())
    used = [Path(r["path"]).name for r in fit["problem"]["records"]]
    assert used == ["rec_1600.csv", "rec_2400.csv"]
    held = fit["assessment"]["held_out_posterior"]
    assert [r["record"] for r in held["records"]] == ["rec_3000.csv"]
    assert 0.0 <= held["coverage"] <= 1.0 and held["level"] == 0.9


def test_a_held_out_speed_with_per_record_nuisance_terms_is_refused_before_fitting(
    tmp_path, capsys
):
    """A held-out record's own phase and offsets cannot be known from the others (they were
    taken by name, from the training record of the same index): refused in one line, before a
    candidate is fitted."""
    config = tmp_path / "fit.toml"
    config.write_text("[nuisance]\nphase = true\noffset = true\nshared = false\n")
    out = tmp_path / "o"
    rc = main(
        ["identify", *records("1600", "3000"), "--config", str(config), "--holdout", "3000"]
        + ["--quick", "-o", str(out)]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "nuisance.shared = true" in err[0]
    assert not (out / "fit.json").exists()


def test_a_held_out_speed_without_records_is_refused(tmp_path, capsys):
    rc = main(
        [
            "identify",
            *records("1600", "3000"),
            "--holdout",
            "5000",
            "--quick",
            "-o",
            str(tmp_path / "o"),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "5000" in err[0] and "1600" in err[0]
