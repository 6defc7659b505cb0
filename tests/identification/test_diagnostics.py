"""The convergence diagnostics against ArviZ (value for value) and chains with known answers.

ArviZ is the reference implementation of Vehtari et al. (2021): the rank-normalised split R-hat,
bulk and tail ESS and the quantile MCSE of :mod:`valveid.identification.diagnostics` must equal
``arviz.rhat(method="rank")``, ``arviz.ess(method="bulk" | "tail")`` and
``arviz.mcse(method="quantile")`` on the same draws. The stopping rule must hold on well-mixed
ensembles and fail on ensembles that sample different places or too few draws.
"""

from __future__ import annotations

import numpy as np
import pytest

from valveid.identification import diagnostics as diag

az = pytest.importorskip("arviz")


def _ar1(phi: float, steps: int, walkers: int, k: int, seed: int) -> np.ndarray:
    """AR(1) chains, stationary from the start; tau = (1 + phi) / (1 - phi)."""
    rng = np.random.default_rng(seed)
    eps = rng.normal(size=(steps, walkers, k)) * np.sqrt(1 - phi**2)
    x = np.empty_like(eps)
    x[0] = rng.normal(size=(walkers, k))
    for t in range(1, steps):
        x[t] = phi * x[t - 1] + eps[t]
    return x


@pytest.mark.parametrize(
    ("phi", "chains", "draws", "seed"),
    [(0.0, 4, 500, 1), (0.7, 8, 301, 2), (0.95, 3, 1000, 3), (0.5, 16, 40, 4)],
)
def test_rhat_ess_and_mcse_equal_arviz(phi, chains, draws, seed):
    x = _ar1(phi, draws, chains, 1, seed)[:, :, 0].T  # (chains, draws)
    x = x + np.exp(0.5 * x)  # skewed, so bulk and tail differ
    assert diag.rank_rhat(x) == pytest.approx(float(az.rhat(x, method="rank")), rel=1e-12)
    assert diag.ess_bulk(x) == pytest.approx(float(az.ess(x, method="bulk")), rel=1e-10)
    assert diag.ess_tail(x) == pytest.approx(float(az.ess(x, method="tail")), rel=1e-10)
    for p in diag.QUANTILES.values():
        expected = float(az.mcse(x, method="quantile", prob=p))
        assert diag.mcse_quantile(x, p) == pytest.approx(expected, rel=1e-10), p


def test_tau_of_iid_samples_is_one_and_of_ar1_matches_theory():
    tau = diag.integrated_autocorr_time(np.random.default_rng(0).normal(size=(4000, 8, 2)))
    np.testing.assert_allclose(tau, 1.0, atol=0.15)
    for phi in (0.5, 0.9):
        tau = diag.integrated_autocorr_time(_ar1(phi, 5000, 16, 2, seed=1))
        np.testing.assert_allclose(tau, (1 + phi) / (1 - phi), rtol=0.15)
    with pytest.raises(ValueError, match="steps, walkers, k"):
        diag.integrated_autocorr_time(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="steps > 0"):
        diag.integrated_autocorr_time(np.zeros((0, 3, 2)))


def test_bulk_ess_of_ar1_matches_theory():
    """n / tau for an AR(1) of known tau, within the estimator's scatter."""
    phi = 0.8
    chain = _ar1(phi, 4000, 8, 1, seed=5)
    expected = 8 * 4000 * (1 - phi) / (1 + phi)
    assert diag.ess_bulk(chain[:, :, 0].T) == pytest.approx(expected, rel=0.15)


def test_chain_diagnostics_splits_ensembles_and_walkers():
    """R-hat compares the ensembles (each its walkers' draws, step by step), ESS the walkers."""
    chain = _ar1(0.6, 600, 12, 2, seed=6)  # 3 ensembles of 4 walkers
    d = diag.chain_diagnostics(chain, 3, burn=300)
    assert diag.chain_diagnostics(chain, 3).burn_in == diag.burn_in(600) == 150
    kept = chain[300:]
    assert d.burn_in == 300 and d.ensembles == 3 and d.walkers == 12
    per_ensemble = kept.reshape(300, 3, 4, 2).transpose(1, 0, 2, 3).reshape(3, 1200, 2)
    assert d.rhat[1] == pytest.approx(diag.rank_rhat(per_ensemble[:, :, 1]), rel=1e-12)
    # the draws of ensemble 1 in step order are its walkers 4..7, step by step
    np.testing.assert_array_equal(per_ensemble[1, :4, 0], kept[0, 4:8, 0])
    assert d.ess_bulk[0] == pytest.approx(diag.ess_bulk(kept[:, :, 0].T), rel=1e-12)
    assert d.sd[0] == pytest.approx(np.std(kept[:, :, 0], ddof=1))
    for name, p in diag.QUANTILES.items():
        assert d.mcse[name][0] == pytest.approx(diag.mcse_quantile(kept[:, :, 0].T, p))
    with pytest.raises(ValueError, match="ensembles"):
        diag.chain_diagnostics(chain, 5)


def test_stopping_rule_holds_for_mixed_chains_and_fails_otherwise():
    names = ["a", "b"]
    good = diag.chain_diagnostics(_ar1(0.5, 1000, 16, 2, seed=7), 4)
    ok, facts = diag.convergence(good, names)
    assert ok, facts
    assert "R-hat" in facts and "bulk ESS" in facts and "quantile MCSE" in facts
    # one ensemble sampling elsewhere (a mode the others never visit): R-hat fails
    stuck = _ar1(0.5, 1000, 16, 2, seed=7)
    stuck[:, 12:, 1] += 1.0
    d = diag.chain_diagnostics(stuck, 4)
    assert d.rhat[1] > 1.1 and d.rhat[0] < 1.01
    ok, facts = diag.convergence(d, names)
    assert not ok and "R-hat" in facts and "(b)" in facts
    # too few draws: ESS fails although R-hat is fine
    short = diag.chain_diagnostics(_ar1(0.9, 120, 8, 2, seed=8), 4)
    ok, facts = diag.convergence(short, names)
    assert not ok and np.min(short.ess_bulk) < 400
    # one ensemble: no R-hat, no verdict
    ok, facts = diag.convergence(diag.chain_diagnostics(_ar1(0.5, 1000, 16, 2, seed=7), 1), names)
    assert not ok and "2 independent ensembles" in facts
