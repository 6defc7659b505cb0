"""Tests of the convergence diagnostics against chains with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from valveid.identification.diagnostics import (
    burn_in_and_thin,
    chain_diagnostics,
    effective_sample_size,
    gelman_rubin_rhat,
    integrated_autocorr_time,
    is_converged,
)


def _ar1(phi: float, steps: int, walkers: int, k: int, seed: int) -> np.ndarray:
    """AR(1) chains, stationary from the start; tau = (1 + phi) / (1 - phi)."""
    rng = np.random.default_rng(seed)
    eps = rng.normal(size=(steps, walkers, k)) * np.sqrt(1 - phi**2)
    x = np.empty_like(eps)
    x[0] = rng.normal(size=(walkers, k))
    for t in range(1, steps):
        x[t] = phi * x[t - 1] + eps[t]
    return x


def test_tau_of_iid_samples_is_one():
    tau = integrated_autocorr_time(np.random.default_rng(0).normal(size=(4000, 8, 2)))
    np.testing.assert_allclose(tau, 1.0, atol=0.15)


@pytest.mark.parametrize("phi", [0.5, 0.9])
def test_tau_of_ar1_matches_theory(phi):
    tau = integrated_autocorr_time(_ar1(phi, 5000, 16, 2, seed=1))
    np.testing.assert_allclose(tau, (1 + phi) / (1 - phi), rtol=0.15)


def test_tau_rejects_wrong_shapes():
    with pytest.raises(ValueError, match="steps, walkers, k"):
        integrated_autocorr_time(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="steps > 0"):
        integrated_autocorr_time(np.zeros((0, 3, 2)))


def test_effective_sample_size():
    np.testing.assert_allclose(
        effective_sample_size(32, 1000, np.array([10.0, 40.0])), [3200.0, 800.0]
    )
    ess = effective_sample_size(8, 100, np.array([np.nan, 0.0, 2.0]))
    assert np.isnan(ess[0]) and np.isnan(ess[1]) and ess[2] == 400.0


def test_rhat_near_one_for_iid_groups():
    rng = np.random.default_rng(2)
    rhat = gelman_rubin_rhat(rng.normal(size=(4, 2000, 3)))
    assert rhat.shape == (3,) and np.all(np.abs(rhat - 1) < 0.01)


def test_rhat_above_threshold_for_groups_with_different_means():
    rng = np.random.default_rng(3)
    groups = rng.normal(size=(4, 2000, 2)) + np.array([0.0, 0.0, 0.0, 1.0])[:, None, None]
    assert np.all(gelman_rubin_rhat(groups) > 1.1)
    single = gelman_rubin_rhat(groups[..., 0])  # (m, n) input gives a scalar
    assert single.shape == () and single > 1.1


def test_rhat_matches_the_formula():
    g = np.array([[0.0, 1.0, 2.0], [1.0, 2.0, 3.0]])  # means 1, 2; within variances 1, 1
    n, w, b_over_n = 3, 1.0, 0.5
    expected = np.sqrt(((n - 1) / n * w + b_over_n) / w)
    assert gelman_rubin_rhat(g) == pytest.approx(expected)


def test_rhat_rejects_too_few_groups_or_samples():
    with pytest.raises(ValueError, match="m >= 2"):
        gelman_rubin_rhat(np.zeros((1, 10, 2)))
    with pytest.raises(ValueError, match="n >= 2"):
        gelman_rubin_rhat(np.zeros((3, 1)))


def test_convergence_rule():
    tau = np.array([10.0, 20.0])
    assert not is_converged(2000, tau, None)  # no previous check
    assert is_converged(1001, tau, tau * 1.005)  # 1001 > 50 * 20, change 0.5 %
    assert not is_converged(1000, tau, tau)  # not longer than 50 tau
    assert not is_converged(5000, tau, tau * 1.02)  # tau still moving 2 %
    assert not is_converged(5000, np.array([np.nan, 1.0]), tau)


def test_burn_in_and_thin():
    assert burn_in_and_thin(np.array([10.0, 30.5]), 1000) == (61, 5)
    assert burn_in_and_thin(np.array([10.0, 30.5]), 100) == (50, 5)  # at most half the chain
    assert burn_in_and_thin(np.array([np.nan, 3.0]), 100) == (0, 1)
    assert burn_in_and_thin(np.array([0.5]), 100) == (1, 1)


def test_chain_diagnostics_of_ar1_ensemble():
    chain = _ar1(0.8, 3000, 16, 2, seed=4)
    d = chain_diagnostics(chain)
    np.testing.assert_allclose(d.tau, 9.0, rtol=0.15)
    assert d.steps == 3000 and d.walkers == 16
    assert d.burn_in == int(2 * d.tau.max()) and d.thin == int(d.tau.min() / 2)
    np.testing.assert_allclose(d.ess, 16 * (3000 - d.burn_in) / d.tau)
    assert np.all(np.abs(d.rhat - 1) < 0.02)
    shifted = chain.copy()
    shifted[:, 12:] += 2.0  # the last group of walkers samples elsewhere
    assert np.all(chain_diagnostics(shifted).rhat > 1.1)
