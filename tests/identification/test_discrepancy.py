"""The Kalman filter of the Matern-3/2 discrepancy against dense Gaussian-process algebra, and
its hyperparameters recovered from simulated residuals."""

from __future__ import annotations

import numpy as np
import pytest

from valveid.identification.discrepancy import Discrepancy, fit_hyperparameters


def dense_covariance(x: np.ndarray, lam: float, ell: float) -> np.ndarray:
    """``I + lam * k`` with the Matern-3/2 correlation written out here."""
    d = np.abs(x[:, None] - x[None, :]) * np.sqrt(3.0) / ell
    return np.eye(x.size) + lam * (1.0 + d) * np.exp(-d)


@pytest.mark.parametrize(("lam", "ell"), [(0.5, 3.0), (5.0, 0.7), (0.01, 20.0)])
def test_filter_is_the_dense_gaussian_likelihood(lam, ell):
    """Q = r^T C^-1 r and sum log S = log det C for a dense C, at uneven angles (1e-9
    relative); the whitened residuals are L^-1 r for the Cholesky factor L of C."""
    rng = np.random.default_rng(5)
    x = np.sort(rng.uniform(-60.0, 80.0, 300))
    r = rng.normal(size=x.size)
    c = dense_covariance(x, lam, ell)
    chol = np.linalg.cholesky(c)
    z, q, log_s = Discrepancy(lam, ell).terms(r, x)
    assert q[0] == pytest.approx(r @ np.linalg.solve(c, r), rel=1e-9)
    assert log_s[0] == pytest.approx(np.linalg.slogdet(c)[1], rel=1e-9)
    np.testing.assert_allclose(z, np.linalg.solve(chol, r), rtol=1e-8, atol=1e-10)


def test_rows_are_filtered_alike_and_lam_zero_is_white():
    rng = np.random.default_rng(6)
    x = np.arange(100) * 0.5
    r = rng.normal(size=(4, 100))
    d = Discrepancy(2.0, 4.0)
    z, q, log_s = d.terms(r, x)
    for j in range(4):
        zj, qj, sj = d.terms(r[j], x)
        np.testing.assert_array_equal(z[j], zj)
        assert q[j] == qj[0] and log_s[j] == sj[0]
    white = Discrepancy(0.0, 1.0)
    _, q0, s0 = white.terms(r, x)
    np.testing.assert_allclose(q0, np.sum(r * r, axis=1))
    assert np.all(s0 == 0.0)


def test_hyperparameters_are_recovered_from_a_simulated_discrepancy():
    """Residuals drawn from the model itself (lam 2, ell 6 deg, sigma 3): the type-II
    estimates come within a factor 1.6 of lam and 1.4 of ell, and sigma within 10 %; white
    residuals give lam = 0 or a negligible one (gain below 3 log units)."""
    rng = np.random.default_rng(8)
    x = np.arange(-90.0, 90.0, 0.25)
    c = 9.0 * dense_covariance(x, 2.0, 6.0)
    r = np.linalg.cholesky(c) @ rng.normal(size=x.size)
    fit = fit_hyperparameters(r, x)
    assert fit.discrepancy.lam == pytest.approx(2.0, rel=0.6)
    assert fit.discrepancy.ell_deg == pytest.approx(6.0, rel=0.4)
    assert fit.sigma == pytest.approx(3.0, rel=0.1)
    assert fit.gain > 50.0
    white = fit_hyperparameters(3.0 * rng.normal(size=x.size), x)
    assert white.gain < 3.0
    assert white.sigma == pytest.approx(3.0, rel=0.1)
