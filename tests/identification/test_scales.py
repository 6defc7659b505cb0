"""Log-scale parameters: the optimiser and the sampler move their logarithm, and the posterior of
the values stays what it is.

* the coordinates map back exactly enough, and the Jacobian is that of ``x = exp(u)``;
* a problem takes its free parameters' scales from the registry (stiffnesses are log) and
  refuses a log scale on a box that reaches zero;
* the Latin-hypercube starts of a log parameter are log-uniform (a linear scale as the negative
  control puts almost none in the lowest decade), and least squares recovers a stiffness
  known to a decade from any of them;
* MCMC on a log scale samples a known log-normal posterior (KS test), and the same sampler
  without the Jacobian term (the negative control) does not; the stored coordinates are logs,
  every reader gives values, and a resumed chain equals an uninterrupted one.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy import stats

from valveid.errors import ParameterError
from valveid.identification import checkpoint
from valveid.identification.least_squares import minimize, start_points
from valveid.identification.mcmc import run_mcmc
from valveid.identification.posterior import Posterior
from valveid.identification.problem import Problem
from valveid.identification.scales import Scales
from valveid.io.records import make_record

# --------------------------------------------------------------------------------------------
# coordinates
# --------------------------------------------------------------------------------------------


def test_coordinates_round_trip_and_jacobian():
    s = Scales(("linear", "log", "log"))
    x = np.array([[-0.3, 1e5, 2.5e9], [0.0, 1e-3, 1.0]])
    u = s.to_internal(x)
    assert np.array_equal(u[:, 0], x[:, 0])
    np.testing.assert_allclose(u[:, 1:], np.log(x[:, 1:]))
    np.testing.assert_allclose(s.to_physical(u), x, rtol=1e-15)
    # log |dx/du| by finite differences of x(u) on each log column
    h = 1e-6
    for row in u:
        dx = [
            (s.to_physical(row + h * e) - s.to_physical(row - h * e))[j] / (2 * h)
            for j, e in enumerate(np.eye(3))
        ]
        assert s.log_jacobian(row[None])[0] == pytest.approx(np.log(np.abs(dx)).sum(), rel=1e-6)
    box = s.box(np.array([[-1.0, 1.0], [1e4, 1e9], [1.0, np.e]]))
    np.testing.assert_allclose(box, [[-1.0, 1.0], [np.log(1e4), np.log(1e9)], [0.0, 1.0]])
    assert np.array_equal(
        s.spread(np.array([0.5, 1e6, 2.0]), np.array([0.1, 1e5, 1.0])), np.array([0.1, 0.1, 0.5])
    )


def test_a_proposal_beyond_the_box_maps_to_infinity_without_a_warning():
    """The sampler's proposals can land far outside the box in log coordinates; their values
    are inf (which the prior rejects), not an overflow warning on the user's terminal."""
    s = Scales(("linear", "log"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        x = s.to_physical(np.array([[1e4, 1e4], [1.0, -1e4]]))
    assert np.array_equal(x, [[1e4, np.inf], [1.0, 0.0]])


def test_linear_scales_are_the_identity():
    s = Scales.linear(2)
    x = np.array([[0.1, 2.0]])
    assert s.to_internal(x) is x and s.to_physical(x) is x and not s.any_log


def test_log_scale_needs_a_positive_box():
    with pytest.raises(ParameterError, match="c_cam moves on a log scale.*positive box"):
        Scales(("log",)).check_box(["c_cam"], np.array([[0.0, 1000.0]]))
    with pytest.raises(ParameterError, match="unknown scale"):
        Scales(("logarithmic",))


# --------------------------------------------------------------------------------------------
# the problem and least squares
# --------------------------------------------------------------------------------------------


def _record(vt, params, rpm=2000.0, sigma=0.001, seed=3):
    angles = np.arange(-180.0, 180.0, 3.0)
    frame = vt.simulate(rpm, params=params, angles_deg=angles).frame
    rng = np.random.default_rng(seed)
    tappet = frame["tappet_disp_mm"].to_numpy() + rng.normal(0.0, sigma, angles.size)
    return make_record(angles, rpm, {"tappet_disp_mm": tappet})


def test_problem_takes_the_registry_scales_and_checks_overrides(default_vt):
    rec = _record(default_vt, {})
    prob = Problem([rec], default_vt, free=["beta", "k_valve", "tappet_ke"], nuisance=True)
    assert prob.scales.kinds[:3] == ("linear", "log", "log")
    assert set(prob.scales.kinds[3:]) == {"linear"}  # nuisance terms
    linear = Problem([rec], default_vt, free=["k_valve"], scales={"k_valve": "linear"})
    assert linear.scales.kinds == ("linear",)
    # the contact dampings are log by default, in a box from 10 N s/m (a positive lower bound)
    assert Problem([rec], default_vt, free=["c_cam"]).scales.kinds == ("log",)
    with pytest.raises(ParameterError, match="positive box"):
        Problem([rec], default_vt, free=["c_cam"], bounds={"c_cam": (0, 900)})
    flat = Problem(
        [rec], default_vt, free=["c_cam"], scales={"c_cam": "linear"}, bounds={"c_cam": (0, 900)}
    )
    assert flat.scales.kinds == ("linear",) and flat.priors["c_cam"].dist == "uniform"
    damped = Problem([rec], default_vt, free=["c_cam"], bounds={"c_cam": (10, 900)})
    assert damped.scales.kinds == ("log",) and damped.priors["c_cam"].dist == "loguniform"
    with pytest.raises(ParameterError, match="non-free"):
        Problem([rec], default_vt, free=["alpha"], scales={"beta": "log"})
    again = Problem.from_dict(damped.to_dict())
    assert again.scales == damped.scales
    assert again.for_sampling(again.default_theta()).scales == damped.scales


def test_starts_are_log_uniform_on_a_log_scale(default_vt):
    rec = _record(default_vt, {})
    box = {"tappet_ke": (1e5, 1e8)}
    log = Problem([rec], default_vt, free=["tappet_ke"], bounds=box)
    linear = Problem(
        [rec], default_vt, free=["tappet_ke"], bounds=box, scales={"tappet_ke": "linear"}
    )
    decades = np.array([1e5, 1e6, 1e7, 1e8])
    on_log = np.histogram(start_points(log, 31, np.random.default_rng(0))[1:, 0], decades)[0]
    on_linear = np.histogram(start_points(linear, 31, np.random.default_rng(0))[1:, 0], decades)[0]
    assert on_log.tolist() == [10, 10, 10]  # Latin hypercube: exactly a third per decade
    assert on_linear[0] == 0 and on_linear[2] >= 26  # negative control


def test_least_squares_recovers_a_stiffness_on_its_log_scale(default_vt):
    truth = 3.0 * default_vt.parameters["tappet_ke"]
    rec = _record(default_vt, {"tappet_ke": truth})
    prob = Problem([rec], default_vt, free=["tappet_ke"], noise={"tappet_disp_mm": 0.001})
    result = minimize(prob, starts=3, rng=1)
    assert result.values["tappet_ke"] == pytest.approx(truth, rel=0.02)
    spread = [s["start"]["tappet_ke"] for s in result.starts[1:]]
    assert max(spread) / min(spread) > 10, "log-uniform starts span decades"
    assert 0.0 < result.stderr["tappet_ke"] < 0.05 * truth


# --------------------------------------------------------------------------------------------
# MCMC
# --------------------------------------------------------------------------------------------

MU, S = np.log(2e7), 0.5  # log-normal posterior of a stiffness, N/m


class LogNormal:
    """``x`` log-normal (log scale), ``y`` standard normal (linear), in a box."""

    names = ["k", "y"]
    bounds = np.array([[1e5, 1e10], [-10.0, 10.0]])
    scales = Scales(("log", "linear"))

    def __init__(self, jacobian_cancelled: bool = False) -> None:
        self.jacobian_cancelled = jacobian_cancelled

    def log_posterior(self, theta: np.ndarray) -> np.ndarray:
        k, y = theta[:, 0], theta[:, 1]
        lp = stats.lognorm(S, scale=np.exp(MU)).logpdf(k) + stats.norm.logpdf(y)
        if self.jacobian_cancelled:  # what sampling log(k) without the Jacobian would target
            lp = lp - np.log(k)
        inside = np.all((theta >= self.bounds[:, 0]) & (theta <= self.bounds[:, 1]), axis=1)
        return np.where(inside, lp, -np.inf)


def _sample(path, target, steps=3000, **kw):
    return run_mcmc(
        target,
        np.array([np.exp(MU), 0.0]),
        np.array([0.1 * np.exp(MU), 0.1]),
        path=path,
        walkers=16,
        max_steps=steps,
        check_every=500,
        rng=4,
        **kw,
    )


@pytest.fixture(scope="module")
def log_chain(tmp_path_factory):
    path = tmp_path_factory.mktemp("log") / "chain.h5"
    _sample(path, LogNormal())
    return path


def _independent(post: Posterior) -> np.ndarray:
    step = int(np.ceil(np.nanmax(post.tau)))
    return post.samples.reshape(-1, post.walkers, 2)[::step].reshape(-1, 2)


def test_mcmc_on_a_log_scale_samples_the_log_normal(log_chain, tmp_path):
    post = Posterior.load(log_chain)
    x = _independent(post)
    assert len(x) > 500
    truth = stats.lognorm(S, scale=np.exp(MU))
    # draws thinned by tau are still correlated across one ensemble's walkers, so the KS
    # p-value is only approximate: the right sampler must pass at 1e-3, the wrong one below
    # fail at 1e-6
    assert stats.kstest(x[:, 0], truth.cdf).pvalue > 1e-3
    assert stats.kstest(x[:, 1], stats.norm.cdf).pvalue > 1e-3
    # negative control: moving log(k) without the Jacobian term samples another distribution
    _sample(tmp_path / "wrong.h5", LogNormal(jacobian_cancelled=True))
    wrong = _independent(Posterior.load(tmp_path / "wrong.h5"))
    assert stats.kstest(wrong[:, 0], truth.cdf).pvalue < 1e-6
    assert np.median(np.log(wrong[:, 0])) == pytest.approx(MU - S**2, abs=0.1)


def test_the_checkpoint_stores_logs_and_readers_give_values(log_chain):
    stored = checkpoint.read(log_chain)
    assert stored.header.scales.kinds == ("log", "linear")
    assert np.all(stored.coords[:, :, 0] < 30)  # logs of ~2e7, not the stiffness itself
    chain, log_prob = checkpoint.read_chain(log_chain)
    np.testing.assert_allclose(chain[:, :, 0], np.exp(stored.coords[:, :, 0]))
    np.testing.assert_allclose(
        log_prob.ravel(), LogNormal().log_posterior(chain.reshape(-1, 2)), rtol=1e-12
    )
    post = Posterior.load(log_chain)
    np.testing.assert_allclose(post.log_prob, LogNormal().log_posterior(post.samples), rtol=1e-12)


def test_a_resumed_log_scale_chain_equals_the_uninterrupted_one(tmp_path):
    whole = tmp_path / "whole.h5"
    part = tmp_path / "part.h5"
    _sample(whole, LogNormal(), steps=120)
    _sample(part, LogNormal(), steps=70)
    run_mcmc(LogNormal(), path=part, max_steps=120, resume=True)
    a, b = checkpoint.read(whole), checkpoint.read(part)
    assert np.array_equal(a.coords, b.coords) and np.array_equal(a.log_prob, b.log_prob)

    class Linear(LogNormal):
        scales = Scales.linear(2)

    with pytest.raises(Exception, match="scales"):
        run_mcmc(Linear(), path=part, max_steps=130, resume=True)
