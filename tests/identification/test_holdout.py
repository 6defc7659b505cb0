"""The parameter covariance a held-out speed's band carries, and the prior variances it falls
back on where the training records determine nothing."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import integrate, stats

from valveid.identification.fit_config import Prior
from valveid.identification.holdout import _covariance


@pytest.mark.parametrize(
    ("prior", "reference"),
    [
        (Prior("uniform", 2.0, 14.0), stats.uniform(2.0, 12.0)),
        (Prior("normal", 3.0, 0.4), stats.norm(3.0, 0.4)),
        (Prior("lognormal", math.log(200.0), 0.6), stats.lognorm(0.6, scale=200.0)),
        (Prior("loguniform", 10.0, 1000.0), stats.loguniform(10.0, 1000.0)),
    ],
    ids=["uniform", "normal", "lognormal", "loguniform"],
)
def test_a_prior_s_variance_is_scipy_s(prior, reference):
    assert prior.variance() == pytest.approx(reference.var(), rel=1e-12)


def test_the_log_uniform_variance_by_quadrature():
    """Independent of scipy: the moments of the density 1 / (x log(b / a)) on [a, b]."""
    a, b = 10.0, 1000.0
    w = math.log(b / a)
    m1 = integrate.quad(lambda x: 1.0 / w, a, b)[0]
    m2 = integrate.quad(lambda x: x / w, a, b)[0]
    assert Prior("loguniform", a, b).variance() == pytest.approx(m2 - m1 * m1, rel=1e-10)


def test_an_undetermined_parameter_keeps_its_prior_s_variance_and_a_bound_one_none():
    """alpha determined (its standard error and correlation with beta carried), c_cam not at
    all (an infinite standard error: its prior's variance, uncorrelated, where it used to add
    nothing to the band), c_valve at a bound of its box (no standard error: held there)."""
    names = ["alpha", "beta", "c_cam", "c_valve"]
    fit = SimpleNamespace(
        names=names,
        stderr={"alpha": 0.01, "beta": 0.02, "c_cam": math.inf, "c_valve": math.nan},
        correlation=[
            [1.0, -0.5, math.nan, math.nan],
            [-0.5, 1.0, math.nan, math.nan],
            [math.nan, math.nan, 1.0, math.nan],
            [math.nan, math.nan, math.nan, 1.0],
        ],
    )
    box = Prior("loguniform", 10.0, 1000.0)
    problem = SimpleNamespace(
        names=["beta", "alpha", "c_cam", "c_valve"],
        priors={"alpha": None, "beta": None, "c_cam": box, "c_valve": box},
    )
    cov = _covariance(fit, problem)
    expected = np.zeros((4, 4))
    expected[:2, :2] = [[0.02**2, -0.5 * 0.02 * 0.01], [-0.5 * 0.02 * 0.01, 0.01**2]]
    expected[2, 2] = box.variance()
    np.testing.assert_allclose(cov, expected, rtol=1e-12, atol=0.0)
