"""The verdict's model choice: whether a candidate that the selection rule cannot tell from the
selected one would move an identified parameter, in the selected posterior's standard
deviations.

The posterior is the selected model's alone. Where a tied candidate puts an estimate a posterior
sd or more away (on dataset A the 4-mass spring with the cam-error terms, tied with the 8-mass
one, puts beta about 2 sd lower), the intervals leave that spread out, and the verdict says so.
"""

from __future__ import annotations

from types import SimpleNamespace

import pandas as pd
import pytest

from valveid.identification.report_data import MODEL_CHOICE_SD, model_choice
from valveid.reporting.verdict import _model_choice

TABLE = pd.DataFrame(
    {
        "parameter": ["alpha", "beta", "c_cam", "phase_shared"],
        "nuisance": [False, False, False, True],
        "identifiability": ["identifiable", "identifiable", "poorly identified", "identifiable"],
    }
)
SUMMARY = {
    "parameters": {
        "alpha": {"std": 0.001},
        "beta": {"std": 0.004},
        "c_cam": {"std": 200.0},
        "phase_shared": {"std": 0.001},
    }
}


def row(name, *, alpha, beta, selected=False, tied=False, diff=None, se=None, bic=0.0):
    estimates = {"alpha": alpha, "beta": beta, "c_cam": 500.0 + 900.0 * tied}
    return {
        "candidate": name,
        "estimates": estimates,
        "bic": bic,
        "held_out_diff": diff,
        "held_out_diff_se": se,
        "tied": tied,
        "selected": selected,
    }


def selection(*rows, rule="loso"):
    return {"rule": rule, "selected": rows[0]["candidate"], "candidates": list(rows)}


def test_a_tied_candidate_is_measured_in_posterior_sd_of_the_identified_parameters():
    """Known answer: (its estimate - the selected one's) / the posterior sd, for the identified
    physical parameters only (not the poorly identified damping, not a nuisance term); the
    candidates the rule tells apart are left out."""
    sel = selection(
        row("8", alpha=0.6520, beta=0.4440, selected=True, diff=0.0, se=0.0),
        row("4", alpha=0.6518, beta=0.4364, tied=True, diff=8.7, se=5.3, bic=30.0),
        row("2", alpha=0.6510, beta=0.4250, diff=127.0, se=18.0, bic=150.0),
    )
    choice = model_choice(sel, TABLE, SUMMARY)
    assert (choice.selected, choice.rule, choice.candidates) == ("8", "loso", 3)
    (tied,) = choice.tied
    assert tied.candidate == "4" and set(tied.shift_sd) == {"alpha", "beta"}
    assert tied.shift_sd["alpha"] == pytest.approx(-0.2)
    assert tied.shift_sd["beta"] == pytest.approx(-1.9)
    assert (tied.held_out_diff, tied.held_out_diff_se, tied.delta_bic) == (8.7, 5.3, 30.0)
    assert choice.matters
    assert model_choice({}, TABLE, SUMMARY) is None  # one model fitted: no table
    for r in sel["candidates"]:  # a table that does not say which are tied
        del r["tied"]
    assert model_choice(sel, TABLE, SUMMARY) is None


def test_the_verdict_warns_when_the_model_choice_moves_an_estimate_by_a_posterior_sd():
    """A tied candidate 1.9 sd away: a warning that names it, its held-out difference, each
    shift and that the intervals leave the spread out. 0.5 sd away: good, the same numbers.
    No tie: good. Under the BIC rule the tie is stated by its BIC. One model: not assessed."""
    far = selection(
        row("8", alpha=0.6520, beta=0.4440, selected=True, diff=0.0, se=0.0),
        row("4", alpha=0.6518, beta=0.4364, tied=True, diff=8.7, se=5.3),
    )
    found = _model_choice(SimpleNamespace(model_choice=model_choice(far, TABLE, SUMMARY)))
    assert found.status == "warning" and found.label == "Model choice"
    assert "8 selected from 2 candidates (the best leave-one-speed-out score)" in found.text
    assert "4 (8.7 ± 5.3 behind in held-out log density): alpha -0.2 sd, beta -1.9 sd" in (
        found.text
    )
    assert "The intervals are the selected model's and leave this spread out." in found.text
    near_beta = 0.4440 - 0.5 * MODEL_CHOICE_SD * 0.004
    near = selection(
        row("8", alpha=0.6520, beta=0.4440, selected=True, diff=0.0, se=0.0),
        row("4", alpha=0.6520, beta=near_beta, tied=True, diff=1.0, se=0.5),
    )
    found = _model_choice(SimpleNamespace(model_choice=model_choice(near, TABLE, SUMMARY)))
    assert found.status == "good" and "beta -0.5 sd" in found.text
    assert "leave this spread" not in found.text
    apart = selection(
        row("8", alpha=0.6520, beta=0.4440, selected=True, diff=0.0, se=0.0),
        row("4", alpha=0.6518, beta=0.4364, diff=30.0, se=5.0),
    )
    found = _model_choice(SimpleNamespace(model_choice=model_choice(apart, TABLE, SUMMARY)))
    assert found.status == "good" and "tells every other one from it" in found.text
    by_bic = selection(
        row("8", alpha=0.6520, beta=0.4440, selected=True),
        row("4", alpha=0.6518, beta=0.4364, tied=True, bic=1.2),
        rule="bic",
    )
    found = _model_choice(SimpleNamespace(model_choice=model_choice(by_bic, TABLE, SUMMARY)))
    assert found.status == "warning" and "(the lowest BIC)" in found.text
    assert "4 (BIC +1.2): alpha -0.2 sd, beta -1.9 sd" in found.text
    found = _model_choice(SimpleNamespace(model_choice=None))
    assert found.status == "not assessed"
