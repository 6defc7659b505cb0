"""The noise model against independent answers: quadrature, scipy's densities, the analytic
posterior of a linear regression with unknown noise, and an outlier that only Student-t
noise shrugs off.

Every reference is computed here from first principles (numerical integration over sigma,
``scipy.stats``), never from the module under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, optimize, stats

from valveid.errors import ConfigError
from valveid.identification.likelihood import NoiseGroup, NoiseModel
from valveid.identification.mcmc import run_mcmc
from valveid.identification.posterior import Posterior


def _groups(*sizes: int, channel: str = "valve_lift_mm") -> list[NoiseGroup]:
    out, at = [], 0
    for i, n in enumerate(sizes):
        out.append(NoiseGroup(i, channel, at, at + n))
        at += n
    return out


def _marginal_by_quadrature(r: np.ndarray, logpdf) -> float:
    """log of the integral over sigma of prod p(r | sigma) / sigma (Jeffreys), in log sigma."""
    u0 = math.log(np.sqrt(np.mean(r * r)))
    peak = logpdf(r, math.exp(u0))

    def f(u: float) -> float:
        return math.exp(logpdf(r, math.exp(u)) - peak)

    value, _ = integrate.quad(f, u0 - 3.0, u0 + 3.0, points=[u0], limit=200, epsabs=0, epsrel=1e-11)
    return peak + math.log(value)


def _normal(r, s):
    return float(stats.norm.logpdf(r, scale=s).sum())


def _student(nu):
    return lambda r, s: float(stats.t.logpdf(r, nu, scale=s).sum())


@pytest.fixture(scope="module")
def residuals():
    rng = np.random.default_rng(3)
    return 0.002 * rng.standard_normal((2, 40)), 0.002 * rng.standard_t(4.0, (2, 150))


def test_white_noise_with_sigma_integrated_out_is_the_exact_marginal(residuals):
    r, _ = residuals
    model = NoiseModel.build(_groups(40))
    ll = model.log_likelihood(r)
    for row, value in zip(r, ll, strict=True):
        assert value == pytest.approx(_marginal_by_quadrature(row, _normal), abs=1e-7)
    # the theta dependence is -(n/2) log SS (pyPESTO's analytic inner optimum)
    ss = np.sum(r * r, axis=1)
    assert ll[0] - ll[1] == pytest.approx(-20.0 * math.log(ss[0] / ss[1]), rel=1e-12)


def test_given_sigma_gives_the_plain_densities(residuals):
    r, rt = residuals
    white = NoiseModel.build(_groups(40), {"valve_lift_mm": 0.0025})
    np.testing.assert_allclose(
        white.log_likelihood(r), stats.norm.logpdf(r, scale=0.0025).sum(axis=1), rtol=1e-12
    )
    t = NoiseModel.build(_groups(150), {"valve_lift_mm": 0.002, "kind": "student_t", "nu": 4})
    np.testing.assert_allclose(
        t.log_likelihood(rt), stats.t.logpdf(rt, 4.0, scale=0.002).sum(axis=1), rtol=1e-12
    )


def test_student_t_sigma_integrated_by_laplace_matches_quadrature(residuals):
    _, rt = residuals
    model = NoiseModel.build(_groups(150), {"kind": "student_t", "nu": 4.0})
    ll = model.log_likelihood(rt)
    exact = [_marginal_by_quadrature(row, _student(4.0)) for row in rt]
    # Laplace's error is O(1/n) in the log-likelihood and nearly the same for both rows
    assert np.max(np.abs(ll - exact)) < 0.01
    assert ll[0] - ll[1] == pytest.approx(exact[0] - exact[1], abs=2e-4)


@pytest.mark.parametrize("kind", ["white", "student_t"])
def test_profile_log_likelihood_maximises_over_sigma(residuals, kind):
    r = residuals[0 if kind == "white" else 1]
    model = NoiseModel.build(_groups(r.shape[1]), {"kind": kind})
    logpdf = _normal if kind == "white" else _student(model.nu)
    for row, value in zip(r, model.profile_log_likelihood(r), strict=True):
        best = optimize.minimize_scalar(
            lambda u, row=row: -logpdf(row, math.exp(u)), bracket=(-8.0, -5.0), tol=1e-12
        )
        assert value == pytest.approx(-best.fun, abs=1e-8)


def test_groups_have_their_own_sigma_and_failed_rows_are_minus_inf():
    rng = np.random.default_rng(5)
    r = np.concatenate([0.001 * rng.standard_normal(60), 0.01 * rng.standard_normal(90)])
    model = NoiseModel.build(_groups(60, 90))
    both = [_marginal_by_quadrature(r[:60], _normal), _marginal_by_quadrature(r[60:], _normal)]
    rows = np.vstack([r, np.full(150, np.nan)])
    ll = model.log_likelihood(rows)
    assert ll[0] == pytest.approx(sum(both), abs=1e-7) and ll[1] == -np.inf
    est = model.estimate(r, k=0)
    np.testing.assert_allclose(
        est.sigma, [np.sqrt(np.mean(r[:60] ** 2)), np.sqrt(np.mean(r[60:] ** 2))], rtol=1e-12
    )
    # k fitted parameters: their degrees of freedom shared in proportion to the samples
    est3 = model.estimate(r, k=3)
    np.testing.assert_allclose(
        est3.sigma**2, [np.sum(r[:60] ** 2) / (60 - 1.2), np.sum(r[60:] ** 2) / (90 - 1.8)]
    )
    assert est3.channel_sigma()["valve_lift_mm"] == pytest.approx(
        np.sqrt((60 * est3.sigma[0] ** 2 + 90 * est3.sigma[1] ** 2) / 150)
    )


def test_student_t_estimate_is_the_maximum_likelihood_scale(residuals):
    """EM with reweighting (least squares) and Newton on the likelihood (MCMC) agree."""
    _, rt = residuals
    model = NoiseModel.build(_groups(150), {"kind": "student_t"})
    est = model.estimate(rt[0], k=0)
    best = optimize.minimize_scalar(
        lambda u: -_student(4.0)(rt[0], math.exp(u)), bracket=(-8.0, -5.0), tol=1e-12
    )
    assert est.sigma[0] == pytest.approx(math.exp(best.x), rel=1e-6)
    w = (5.0) / (4.0 + (rt[0] / est.sigma[0]) ** 2)
    np.testing.assert_allclose(est.weights, w, rtol=1e-12)
    np.testing.assert_allclose(est.scale(), est.sigma[0] / np.sqrt(w), rtol=1e-12)


def test_sigma_draws_follow_the_scaled_inverse_chi_square():
    rng = np.random.default_rng(11)
    r = 0.003 * rng.standard_normal((1, 25))
    model = NoiseModel.build(_groups(25))
    ss = float(np.sum(r * r))
    draws = model.sample_sigma(np.repeat(r, 4000, axis=0), np.random.default_rng(1))[:, 0]
    truth = stats.invgamma(12.5, scale=ss / 2)  # sigma^2 | r ~ Inv-Gamma(n/2, SS/2)
    assert stats.kstest(draws**2, truth.cdf).pvalue > 0.01
    wrong = stats.invgamma(12.5 - 4, scale=ss / 2)  # a few degrees of freedom off: detected
    assert stats.kstest(draws**2, wrong.cdf).pvalue < 0.01
    given = NoiseModel.build(_groups(25), {"valve_lift_mm": 0.004})
    assert np.all(given.sample_sigma(r, rng) == 0.004)


def test_bad_noise_tables_are_refused():
    groups = _groups(10)
    with pytest.raises(ConfigError, match="unknown channel.*valid: kind, nu"):
        NoiseModel.build(groups, {"valve_lift": 0.1})
    with pytest.raises(ConfigError, match="unknown noise kind 'cauchy'; valid: white, student_t"):
        NoiseModel.build(groups, {"kind": "cauchy"})
    with pytest.raises(ConfigError, match="nu must be a positive number"):
        NoiseModel.build(groups, {"kind": "student_t", "nu": -1})
    with pytest.raises(ConfigError, match="must be positive"):
        NoiseModel.build(groups, {"valve_lift_mm": 0.0})
    with pytest.raises(ConfigError, match="contiguous"):
        NoiseModel.build(
            [NoiseGroup(0, "valve_lift_mm", 0, 5), NoiseGroup(1, "valve_lift_mm", 6, 9)]
        )
    with pytest.raises(ConfigError, match="other records"):
        NoiseModel.build(_groups(11), NoiseModel.build(groups))


def test_round_trip_and_the_layout_before_per_record_noise():
    groups = _groups(10, 20) + [NoiseGroup(1, "tappet_disp_mm", 30, 40)]
    model = NoiseModel.build(groups, {"tappet_disp_mm": 0.001, "kind": "student_t", "nu": 6})
    model = model.with_sigma(np.array([0.002, 0.003, 0.5]))  # the given sigma is kept
    again = NoiseModel.from_dict(groups, model.to_dict())
    np.testing.assert_array_equal(again.sigma, [0.002, 0.003, 0.001])
    assert again.kind == "student_t" and again.nu == 6 and again.given.tolist() == [0, 0, 1]
    old = {"sigma": {"valve_lift_mm": 0.004, "tappet_disp_mm": 0.001}, "given": ["tappet_disp_mm"]}
    legacy = NoiseModel.from_dict(groups, old)
    np.testing.assert_array_equal(legacy.sigma, [0.004, 0.004, 0.001])
    assert legacy.kind == "white" and legacy.given.tolist() == [0, 0, 1]


class _LinearRegression:
    """y = a + b x + e, e ~ N(0, sigma^2) with sigma unknown: the marginal posterior of (a, b)
    under flat priors and p(sigma) ~ 1/sigma is a bivariate t with n - 2 degrees of freedom
    (Gelman et al., BDA3 section 14.2)."""

    names = ["a", "b"]

    def __init__(self, n: int = 5, seed: int = 4) -> None:
        rng = np.random.default_rng(seed)
        self.x = np.linspace(-1.0, 1.0, n)
        self.y = 0.3 + 1.2 * self.x + 0.5 * rng.standard_normal(n)
        self.noise = NoiseModel.build(_groups(n))
        self.bounds = np.array([[-20.0, 20.0], [-20.0, 20.0]])
        design = np.column_stack([np.ones(n), self.x])
        self.mean, ss = np.linalg.lstsq(design, self.y, rcond=None)[:2]
        s2 = float(ss[0]) / (n - 2)
        self.scale = np.sqrt(s2 * np.diag(np.linalg.inv(design.T @ design)))
        self.dof = n - 2

    def log_posterior(self, theta):
        raw = theta[:, :1] + theta[:, 1:] * self.x[None, :] - self.y[None, :]
        return self.noise.log_likelihood(raw)


@pytest.mark.slow  # CI budget; the calibration tests sample with the sigmas integrated out
def test_mcmc_with_sigma_integrated_out_recovers_the_analytic_student_t(tmp_path):
    """Few points (n = 5), so the t tails are heavy: a plug-in sigma (normal marginals) is a
    negative control that must fail."""
    target = _LinearRegression()
    run_mcmc(
        target,
        target.mean,
        target.scale,
        path=tmp_path / "lin.h5",
        walkers=8,
        ensembles=4,
        max_steps=8000,
        check_every=8000,
        rng=9,
    )
    post = Posterior.load(tmp_path / "lin.h5")
    assert post.converged, post.message
    steps = post.samples.reshape(-1, post.walkers * post.ensembles, 2)
    x = steps[:: 2 * int(np.ceil(post.tau.max()))].reshape(-1, 2)  # about independent draws
    assert len(x) > 1000
    for j in range(2):
        t = stats.t(target.dof, loc=target.mean[j], scale=target.scale[j])
        assert stats.kstest(x[:, j], t.cdf).pvalue > 0.01
        plug_in = stats.norm(loc=target.mean[j], scale=target.scale[j])
        assert stats.kstest(x[:, j], plug_in.cdf).pvalue < 0.01


def test_a_guess_moves_only_the_estimated_sigmas():
    """with_guess starts the estimated groups from a related fit's sigmas by channel; a given
    sigma, a channel the guess lacks and the Student-t weights stay as they were."""
    groups = [
        NoiseGroup(0, "valve_lift_mm", 0, 3),
        NoiseGroup(0, "tappet_disp_mm", 3, 5),
        NoiseGroup(1, "valve_lift_mm", 5, 8),
    ]
    noise = NoiseModel.build(groups, {"tappet_disp_mm": 0.001})
    guessed = noise.with_guess({"valve_lift_mm": 0.004, "tappet_disp_mm": 0.5})
    assert guessed.sigma.tolist() == [0.004, 0.001, 0.004]
    assert guessed.given.tolist() == noise.given.tolist()
    kept = NoiseModel.build(groups).with_guess({"tappet_disp_mm": 0.002})
    assert kept.sigma.tolist() == [noise.sigma[0], 0.002, noise.sigma[2]]
