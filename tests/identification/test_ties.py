"""Candidates the records cannot tell apart: the held-out score's paired difference, and the
cam-error terms tried on every candidate tied with the best.

The cam's error does not depend on the spring model, so when two spring candidates predict the
held-out speeds alike, the score test's harmonics go on both: the terms can reorder candidates
that the records barely separate (a draw of dataset A's truth chose the 4-mass spring with the
terms, where the 8-mass one with them fits better).
"""

from __future__ import annotations

import importlib
from types import SimpleNamespace

import numpy as np
import pytest

from valveid.identification.cam_error import HarmonicStep
from valveid.identification.criteria import Criteria
from valveid.identification.fit_file import FitConfig, ModelsConfig
from valveid.identification.holdout import HeldOut, score_difference
from valveid.pipeline.identify import (
    TIE_BIC,
    TIE_SCORE,
    TIE_SE,
    Candidate,
    indistinguishable,
    select,
    selection_table,
)
from valveid.valvetrain import Valvetrain

identify_module = importlib.import_module("valveid.pipeline.identify")


def held_out(*folds: np.ndarray, speeds=(1600.0, 2400.0, 3000.0)) -> list[HeldOut]:
    """Held-out predictions with the given pointwise log densities, one array per speed (the
    first speeds of ``speeds``)."""
    return [
        HeldOut(s, [f"rec_{s:04.0f}.csv"], 0.9, 0.9, {}, {}, float(d.mean()), {}, d)
        for s, d in zip(speeds[: len(folds)], folds, strict=True)
    ]


def candidate(
    name: str, folds: list[np.ndarray], *, bic: float = 0.0, masses: int = 8, cam=()
) -> Candidate:
    """A stand-in candidate: its held-out densities, BIC and spring; its fit's values name the
    spring."""
    fit = SimpleNamespace(values={"alpha": 0.6, "beta": 0.4, "masses": masses})
    crit = Criteria(log_likelihood=-bic / 2.0, k=0, n=100)
    changes = {"spring.masses": masses}
    verdict = SimpleNamespace(verdict="adequate", adequate=True)
    return Candidate(name, changes, fit, crit, held_out(*folds), verdict, cam_error=tuple(cam))


def test_the_score_difference_is_the_paired_sum_and_its_standard_error():
    """Known answer: the difference of the summed densities over every held-out sample, and
    ``sqrt(n var(d))`` of the pointwise differences; a constant shift has no error; candidates
    that held out other speeds or other samples cannot be compared."""
    rng = np.random.default_rng(3)
    a = [rng.normal(size=50), rng.normal(size=30)]
    b = [x - rng.normal(0.2, 0.5, x.size) for x in a]
    d = np.concatenate(a) - np.concatenate(b)
    diff, se = score_difference(held_out(*a), held_out(*b))
    assert diff == pytest.approx(d.sum(), rel=1e-12)
    assert se == pytest.approx(np.sqrt(80 * np.var(d, ddof=1)), rel=1e-12)
    diff, se = score_difference(held_out(*a), held_out(*[x - 0.1 for x in a]))
    assert diff == pytest.approx(8.0) and se == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="same held-out samples"):
        score_difference(held_out(*a), held_out(*a, speeds=(1600.0, 3000.0)))
    with pytest.raises(ValueError, match="same held-out samples"):
        score_difference(held_out(*a), held_out(a[0], a[1][:-1]))


def test_a_tie_is_a_small_difference_or_one_within_two_standard_errors():
    """Under the held-out rule a candidate short of the best by less than TIE_SCORE, or by
    more but within TIE_SE standard errors, is tied; one far behind with a small error is
    not. Under the BIC rule, a BIC within TIE_BIC of the best's."""
    base = np.zeros(400)
    best = candidate("best", [base, base])
    close = candidate("close", [base - 0.5 * TIE_SCORE / 800, base - 0.5 * TIE_SCORE / 800])
    noisy = candidate("noisy", [base - 0.03 + np.tile([0.5, -0.5], 200), base])  # 12 +- 10
    clear = candidate("clear", [base - 0.05, base - 0.05])  # 40 +- 0
    diff, se = score_difference(best.held_out, noisy.held_out)
    assert TIE_SCORE < diff < TIE_SE * se
    assert indistinguishable([best, close, noisy, clear], best, "loso") == [close, noisy]
    by_bic = [candidate("a", [base], bic=0.0), candidate("b", [base], bic=0.5 * TIE_BIC)]
    by_bic.append(candidate("c", [base], bic=2.0 * TIE_BIC))
    assert indistinguishable(by_bic, by_bic[0], "bic") == [by_bic[1]]


def test_the_selection_table_says_which_candidates_are_tied_with_the_selected_one():
    """fit.json's table marks the candidates the rule cannot tell from the selected one (the
    report's model choice reads it), and gives each candidate's estimates of its free names."""
    base = np.zeros(400)
    best = candidate("best", [base, base])
    close = candidate("close", [base - 0.5 * TIE_SCORE / 800, base - 0.5 * TIE_SCORE / 800])
    clear = candidate("clear", [base - 0.05, base - 0.05])
    for c in (best, close, clear):
        c.free = ["alpha", "beta"]
    rows = selection_table([best, close, clear], best, "loso")["candidates"]
    assert [(r["candidate"], r["tied"], r["selected"]) for r in rows] == [
        ("best", False, True),
        ("close", True, False),
        ("clear", False, False),
    ]
    assert all(r["estimates"] == {"alpha": 0.6, "beta": 0.4} for r in rows)


def test_the_cam_error_terms_go_on_every_candidate_tied_with_the_best(monkeypatch):
    """fit_candidates, its fits replaced by stand-ins: the 8-mass spring is best, the 4-mass one
    ties it, the 2-mass one is far behind. The proposed harmonic goes on the 8- and the 4-mass
    candidates (each fitted once, from its own optimum), not on the 2-mass one; the 4-mass
    candidate with the terms predicts best and is selected."""
    base = np.zeros(300)
    scores = {2: -0.2, 4: -0.001, 8: 0.0}
    calls = []

    def fake_assess(records, vt, config, changes, free, *, nuisance, starts, rng, **kw):
        masses = changes["spring.masses"]
        cam = kw.get("cam_error", ())
        calls.append((masses, cam, starts, kw.get("start")))
        shift = scores[masses] + (0.02 * (masses == 4) + 0.01 * (masses == 8) if cam else 0.0)
        return candidate(f"{masses}{cam}", [base + shift], masses=masses, cam=cam)

    step = HarmonicStep(7, 90.0, 18.8, 2.0)
    monkeypatch.setattr(identify_module, "_assess", fake_assess)
    monkeypatch.setattr(identify_module, "cam_error_harmonics", lambda *a: ((7,), [step]))
    config = FitConfig(free=["alpha", "beta"], models=ModelsConfig(spring_masses=(2, 4, 8)))
    said = []
    cands, steps = identify_module.fit_candidates(
        [],
        Valvetrain.default(),
        config,
        free=["alpha", "beta"],
        nuisance={},
        starts=2,
        rng=1,
        say=said.append,
    )
    assert steps == [step]
    cam_calls = [c for c in calls if c[1]]
    assert [(m, cam, starts) for m, cam, starts, _ in cam_calls] == [(8, (7,), 1), (4, (7,), 1)]
    # each from its own optimum
    assert [start.values["masses"] for *_, start in cam_calls] == [8, 4]
    assert any("also on 4" in line for line in said)
    chosen = select(cands, "loso")
    assert chosen.cam_error == (7,) and chosen.changes == {"spring.masses": 4}
