"""The Kalman filter of the Matern-3/2 discrepancy against dense Gaussian-process algebra, its
hyperparameters recovered from simulated residuals, and the problem's likelihood with it
against the white noise model, a dense Gaussian density and a quadrature over sigma."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats
from surrogate import surrogate_valvetrain

from valveid import datasets
from valveid.identification.criteria import criteria
from valveid.identification.discrepancy import (
    Discrepancy,
    DiscrepancyLikelihood,
    fit_discrepancies,
    fit_hyperparameters,
)
from valveid.identification.problem import Problem
from valveid.io.records import make_record, read_record
from valveid.valvetrain import Valvetrain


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


def _surrogate_problem(noise=None) -> Problem:
    angles = np.arange(-180.0, 180.0, 3.0)
    zeros = {c: np.zeros(angles.size) for c in ("valve_lift_mm", "tappet_disp_mm")}
    records = [make_record(angles, rpm, zeros) for rpm in (1600.0, 3000.0)]
    return Problem(records, surrogate_valvetrain(), free=["alpha", "beta"], noise=noise)


def test_the_criteria_count_every_group_s_hyperparameters_whatever_their_estimate():
    """Two hyperparameters per record channel that carries a discrepancy, also where lam was
    estimated at 0: on white residuals type-II maximum likelihood finds a small lam by chance
    in many groups, and a count that followed the estimates would move BIC by about log n per
    group with the noise alone; without a discrepancy, none."""
    problem = _surrogate_problem()
    theta = problem.default_theta()
    groups = [(g.record, g.channel) for g in problem.noise_groups]
    white = {g: Discrepancy() for g in groups}
    found = {**white, groups[0]: Discrepancy(0.1, 5.0)}
    counted = {criteria(problem, theta, table).k for table in (white, found)}
    assert counted == {problem.k + 3 * len(groups)}
    assert criteria(problem, theta).k == problem.k + len(groups)


@pytest.mark.parametrize("given", [False, True])
def test_the_term_without_discrepancy_is_the_white_noise_model(given):
    """lam = 0 in every group: the term's log-likelihood is the noise model's, with the sigmas
    integrated out (Jeffreys) or given (sum of normal log densities written out here)."""
    noise = {"valve_lift_mm": 0.002, "tappet_disp_mm": 0.001} if given else None
    problem = _surrogate_problem(noise)
    rng = np.random.default_rng(2)
    raw = rng.normal(0.0, 0.0015, size=(3, problem.ndata))
    term = DiscrepancyLikelihood.of(problem, {})
    got = term.log_likelihood(raw)
    if given:
        sigma = problem.noise.per_sample(problem.noise.sigma)
        expected = stats.norm.logpdf(raw, scale=sigma).sum(axis=1)
    else:
        expected = problem.noise.log_likelihood(raw)
    np.testing.assert_allclose(got, expected, rtol=1e-10)
    raw[1, 5] = np.nan  # a failed solve
    assert term.log_likelihood(raw)[1] == -np.inf


def test_the_term_is_the_dense_gaussian_process_likelihood():
    """Given sigmas: the multivariate normal density of covariance sigma^2 (I + lam K), K the
    Matern-3/2 correlation written out here; estimated sigmas: that density times the
    Jeffreys prior 1/sigma, integrated over sigma by quadrature."""
    from scipy import integrate

    problem = _surrogate_problem({"valve_lift_mm": 0.002, "tappet_disp_mm": 0.001})
    rng = np.random.default_rng(3)
    raw = rng.normal(0.0, 0.002, size=(1, problem.ndata))
    table = {
        (g.record, g.channel): Discrepancy(0.5 + j, 2.0 + 3.0 * j)
        for j, g in enumerate(problem.noise_groups)
    }
    term = DiscrepancyLikelihood.of(problem, table)
    expected = 0.0
    for g, s in zip(problem.noise_groups, problem.noise.sigma, strict=True):
        d = table[(g.record, g.channel)]
        x = problem.records[g.record].cam_angle_deg
        cov = s**2 * dense_covariance(x, d.lam, d.ell_deg)
        expected += stats.multivariate_normal(np.zeros(x.size), cov).logpdf(
            raw[0, g.start : g.stop]
        )
    assert term.log_likelihood(raw)[0] == pytest.approx(expected, rel=1e-9)

    estimated = DiscrepancyLikelihood.of(_surrogate_problem(), table)
    g = problem.noise_groups[0]
    one = DiscrepancyLikelihood(
        (g,), (estimated.angles_deg[0],), (estimated.discrepancies[0],), (None,)
    )
    r = raw[:, g.start : g.stop]
    x = problem.records[g.record].cam_angle_deg
    corr = dense_covariance(
        x, table[(g.record, g.channel)].lam, table[(g.record, g.channel)].ell_deg
    )
    logdet = np.linalg.slogdet(corr)[1]
    quad_form = float(r[0] @ np.linalg.solve(corr, r[0]))

    def integrand(log_sigma: float) -> float:  # density times 1/sigma, d sigma = sigma d log sigma
        s2 = math.exp(2.0 * log_sigma)
        log_density = -0.5 * (g.n * math.log(2 * math.pi * s2) + logdet + quad_form / s2)
        return math.exp(log_density - ref)

    s_hat = math.sqrt(quad_form / g.n)
    ref = -0.5 * (g.n * math.log(2 * math.pi * s_hat**2) + logdet + g.n)
    area, _ = integrate.quad(integrand, math.log(s_hat) - 1.0, math.log(s_hat) + 1.0, limit=200)
    assert one.log_likelihood(raw)[0] == pytest.approx(ref + math.log(area), abs=1e-6)


def test_the_discrepancy_travels_with_the_problem_definition():
    """A problem with the term, written and read back, has the same log-likelihood; the
    fitted hyperparameters of a residual with a strong smooth misfit are not white."""
    record = read_record(datasets.records("rig_synthetic_A")[0])
    problem = Problem([record], Valvetrain.default(), free=["alpha", "beta"])
    theta = np.array([0.6, 0.4])
    fits = fit_discrepancies(problem, theta)
    assert set(fits) == {(g.record, g.channel) for g in problem.noise_groups}
    table = {k: Discrepancy(1.0, 5.0) for k in fits}
    with_term = problem.with_likelihood(DiscrepancyLikelihood.of(problem, table))
    again = Problem.from_dict(with_term.to_dict())
    assert again.to_dict()["discrepancy"] == with_term.to_dict()["discrepancy"]
    th = np.array([theta, theta * 1.01])
    np.testing.assert_allclose(again.log_likelihood(th), with_term.log_likelihood(th), rtol=1e-12)
    assert "discrepancy" not in problem.to_dict()
