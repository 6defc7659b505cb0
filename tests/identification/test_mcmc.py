"""Tests of the MCMC machinery on analytic targets: a correlated 3-D Gaussian posterior, and
a real Problem whose likelihood is flat, so its posterior is its prior.

The sampler must recover the known marginals (KS test, with a negative control that must
fail), reproduce its chain from a seed, resume an interrupted chain (in-process and after a
real ``kill -9``) to exactly the chain of an uninterrupted run, and survive failed solves.
"""

from __future__ import annotations

import logging
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest
from scipy import stats

from valveid.errors import ConfigError, InputFileError, MissingFileError
from valveid.identification import checkpoint, diagnostics
from valveid.identification.mcmc import run_mcmc
from valveid.identification.posterior import Posterior
from valveid.identification.results import SamplingResult
from valveid.identification.target import check_start

MEAN = np.array([1.0, -2.0, 0.5])
SD = np.array([1.0, 0.5, 2.0])
CORR = np.array([[1.0, 0.8, 0.2], [0.8, 1.0, -0.3], [0.2, -0.3, 1.0]])
COV = CORR * np.outer(SD, SD)


class GaussianTarget:
    """A correlated normal posterior in a box 20 sd wide each side, batched like a Problem.

    ``fail_fraction`` makes ``log_posterior`` return ``-inf`` at that fraction of points, chosen
    by a deterministic hash of the point (a failed forward solve), counted in ``failures``.
    ``sleep`` slows each call down (to give a subprocess time to be killed mid-run).
    """

    names = ["a", "b", "c"]

    def __init__(self, *, fail_fraction: float = 0.0, sleep: float = 0.0) -> None:
        self.mean = MEAN.copy()
        self.precision = np.linalg.inv(COV)
        self.bounds = np.column_stack([MEAN - 20 * SD, MEAN + 20 * SD])
        self.fail_fraction = fail_fraction
        self.sleep = sleep
        self.failures = 0
        self.evaluations = 0

    def log_posterior(self, theta: np.ndarray) -> np.ndarray:
        if self.sleep:
            time.sleep(self.sleep)
        d = theta - self.mean
        lp = -0.5 * np.einsum("ni,ij,nj->n", d, self.precision, d)
        inside = np.all((theta >= self.bounds[:, 0]) & (theta <= self.bounds[:, 1]), axis=1)
        lp[~inside] = -np.inf
        if self.fail_fraction:
            u = np.modf(np.abs(np.sin(theta @ np.array([12.9898, 78.233, 37.719]))) * 43758.5453)[0]
            failed = inside & (u < self.fail_fraction)
            lp[failed] = -np.inf
            self.failures += int(failed.sum())
        self.evaluations += len(theta)
        return lp


def _run(path: Path, **kw) -> SamplingResult:
    target = kw.pop("target", None) or GaussianTarget()
    options = {"walkers": 8, "ensembles": 2, "max_steps": 300, "check_every": 50, "rng": 11} | kw
    return run_mcmc(target, MEAN, 0.1 * SD, path=path, **options)


def _chain(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    with h5py.File(path, "r", locking=False) as f:
        g = f["mcmc"]
        n = int(g.attrs["iteration"])
        return g["chain"][:n], g["log_prob"][:n], g["accepted"][...]


# ------------------------------------------------------------------------------------------
# Recovering a known posterior
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module", params=["de", "stretch"])
def gaussian(request, tmp_path_factory):
    """One converged run on the Gaussian target per kind of moves, shared by the accuracy
    tests (the default differential-evolution moves and emcee's stretch move), its 4
    ensembles started overdispersed (3 sd)."""
    path = tmp_path_factory.mktemp("gauss") / "chain.h5"
    target = GaussianTarget()
    result = run_mcmc(
        target,
        MEAN,
        3 * SD,
        path=path,
        walkers=8,
        ensembles=4,
        max_steps=10000,
        check_every=100,
        moves=request.param,
        rng=2024,
        definition='{"kind": "test"}',
    )
    assert result.moves == request.param
    return target, result, Posterior.load(path)


def test_gaussian_converges_with_sane_diagnostics(gaussian):
    _, res, post = gaussian
    print(
        f"\nsteps={res.steps} tau={res.tau} ess_bulk={res.ess_bulk} ess_tail={res.ess_tail} "
        f"rhat={res.rhat} acceptance={res.acceptance_fraction:.3f} wall={res.wall_s:.1f}s"
    )
    assert res.converged and res.success
    assert res.message.startswith("converged after")
    assert res.steps < 10000 and res.steps % 100 == 0
    # the stopping rule held on the chain after its burn-in
    assert res.burn_in == int(diagnostics.BURN_FRACTION * res.steps)
    assert res.ensembles == 4 and res.walkers == 8
    assert np.all(res.rhat < 1.01)
    assert np.all(res.ess_bulk >= 400) and np.all(res.ess_tail >= 400)
    sd = np.sqrt(np.diag(COV))
    for q, mcse in res.mcse.items():
        assert np.all(mcse <= 0.15 * 1.3 * sd), q  # the rule's 0.15 of the sample sd
    assert np.all((res.tau > 2) & (res.tau < 100))
    # and not long before: the rule is checked every 100 steps and failed at the last check
    values = checkpoint.read(res.path).values[: res.steps - 100]
    burn = diagnostics.burn_in(len(values), post.burn_fraction)
    earlier = diagnostics.chain_diagnostics(values, 4, burn=burn)
    assert not diagnostics.convergence(earlier, list(res.names))[0]
    assert 0.15 < res.acceptance_fraction < 0.8
    assert res.acceptance_per_walker.shape == (32,)
    assert res.n_failures == 0 and res.n_evaluations > 32 * res.steps * 0.99
    assert res.seed == 2024
    assert not Path(str(res.path) + ".snapshot").exists()
    # the reader's diagnostics are ArviZ's on the file's chain after the sampler's burn-in:
    # R-hat across the ensembles, ESS across the walkers
    az = pytest.importorskip("arviz")
    kept = _chain(res.path)[0][res.burn_in :]
    per_ensemble = kept.reshape(len(kept), 4, 8, 3).transpose(1, 0, 2, 3).reshape(4, -1, 3)
    for j in range(3):
        ess = float(az.ess(kept[:, :, j].T, method="bulk"))
        rhat = float(az.rhat(per_ensemble[:, :, j], method="rank"))
        assert post.diagnostics.ess_bulk[j] == pytest.approx(ess, rel=1e-9)
        assert post.rhat[j] == pytest.approx(rhat, rel=1e-9)
    assert post.converged and post.steps == res.steps and post.definition == '{"kind": "test"}'


def _independent(post: Posterior) -> np.ndarray:
    """Post-burn-in samples thinned by twice the largest tau: close to independent draws."""
    chain = _chain(post.path)[0][post.burn_in :: 2 * int(np.ceil(post.tau.max()))]
    return chain.reshape(-1, 3)


def test_marginals_pass_ks_and_negative_controls_fail(gaussian):
    _, _, post = gaussian
    x = _independent(post)
    assert len(x) > 300
    for j in range(3):
        p_true = stats.kstest(x[:, j], stats.norm(MEAN[j], SD[j]).cdf).pvalue
        p_shift = stats.kstest(x[:, j], stats.norm(MEAN[j] + 0.5 * SD[j], SD[j]).cdf).pvalue
        p_wide = stats.kstest(x[:, j], stats.norm(MEAN[j], 1.5 * SD[j]).cdf).pvalue
        print(
            f"\n{post.names[j]}: n={len(x)} p={p_true:.3f} shifted p={p_shift:.1e} "
            f"wide p={p_wide:.1e}"
        )
        assert p_true > 0.01
        assert p_shift < 0.01
        assert p_wide < 0.01


def test_summary_quantiles_match_the_analytic_normal(gaussian):
    """Each reported quantile within 4 of its own Monte Carlo standard errors of the truth."""
    _, _, post = gaussian
    s = post.to_dict()
    assert set(s) >= {"parameters", "converged", "acceptance", "steps", "message", "criteria"}
    assert s["ensembles"] == 4 and s["walkers"] == 8
    assert list(s["parameters"]) == ["a", "b", "c"]
    for j, name in enumerate(post.names):
        p = s["parameters"][name]
        assert {
            "median",
            "q025",
            "q05",
            "q95",
            "q975",
            "mean",
            "std",
            "ess_bulk",
            "ess_tail",
        } <= set(p)
        assert {"rhat", "tau", "bound", "profile_q05", "mcse_q025", "mcse_median"} <= set(p)
        dist = stats.norm(MEAN[j], SD[j])
        for key, q in diagnostics.QUANTILES.items():
            assert abs(p[key] - dist.ppf(q)) < 4 * p[f"mcse_{key}"], (name, key, p[key])
            assert p[f"mcse_{key}"] <= 0.15 * p["std"] + 1e-12
        assert abs(p["mean"] - MEAN[j]) < 4 * SD[j] / np.sqrt(p["ess_bulk"])
        assert abs(p["std"] / SD[j] - 1) < 0.15
        assert p["rhat"] < 1.01 and p["ess_bulk"] >= 400 and p["ess_tail"] >= 400
        assert p["bound"] == "" and p["profile_q05"] is None  # no fit: no profile
    # the joint posterior too: the sample covariance matches
    np.testing.assert_allclose(np.cov(post.samples.T), COV, atol=0.25 * SD.max() ** 2)


def test_posterior_tables_and_draws(gaussian):
    _, _, post = gaussian
    frame = post.to_pandas()
    assert list(frame.columns) == ["a", "b", "c", "log_prob"] and len(frame) == len(post.samples)
    table = post.summary()
    assert list(table.index) == ["a", "b", "c"] and "q975" in table.columns
    assert table.index.name == "parameter" and isinstance(table, pd.DataFrame)
    assert table.loc["b", "q05"] == post.to_dict()["parameters"]["b"]["q05"]
    d1, d2 = post.draws(50, rng=3), post.draws(50, rng=3)
    assert d1.shape == (50, 3) and np.array_equal(d1, d2)
    assert not np.array_equal(d1, post.draws(50, rng=4))
    assert all(any(np.array_equal(row, s) for s in post.samples[:, :]) for row in d1[:3])
    with pytest.raises(ConfigError, match="replace=True"):
        post.draws(len(post.samples) + 1)
    assert post.draws(len(post.samples) + 1, rng=0, replace=True).shape[0] == len(post.samples) + 1
    chain, log_prob = checkpoint.read_chain(post.path)
    assert chain.shape == (post.steps, 32, 3) and log_prob.shape == (post.steps, 32)
    assert post.thin == 1 and post.burn_in == int(post.burn_fraction * post.steps)
    np.testing.assert_array_equal(chain[post.burn_in :].reshape(-1, 3), post.samples)
    fixed = Posterior.load(post.path, burn_in=10, thin=2)
    assert fixed.samples.shape == ((post.steps - 10 + 1) // 2 * 32, 3)
    with pytest.raises(ConfigError, match="burn_in"):
        Posterior.load(post.path, burn_in=post.steps)


# ------------------------------------------------------------------------------------------
# Reproducibility and resuming
# ------------------------------------------------------------------------------------------


def test_same_seed_same_chain_different_seed_different(tmp_path):
    _run(tmp_path / "a.h5", rng=5, max_steps=150)
    _run(tmp_path / "b.h5", rng=5, max_steps=150)
    _run(tmp_path / "c.h5", rng=6, max_steps=150)
    res = _run(tmp_path / "d.h5", rng=np.random.default_rng(5), max_steps=150)
    assert res.seed is None  # a Generator cannot be recorded as a seed
    a, b, c, d = (_chain(tmp_path / f"{n}.h5") for n in "abcd")
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    assert not np.array_equal(a[0][0], c[0][0]) and not np.array_equal(a[0][-1], c[0][-1])
    assert np.array_equal(a[0], d[0])  # default_rng(5) is the stream of rng=5


def test_existing_chain_is_not_overwritten_by_accident(tmp_path):
    path = tmp_path / "a.h5"
    _run(path, max_steps=20)
    with pytest.raises(ConfigError, match="resume=True"):
        _run(path, max_steps=20)
    assert _run(path, max_steps=30, overwrite=True).steps == 30


@pytest.mark.parametrize("stop", [150, 130])  # at a check (multiple of 50) and between checks
def test_resume_in_process_equals_uninterrupted(tmp_path, stop):
    whole = _run(tmp_path / "whole.h5")
    assert whole.steps == 300 and not whole.converged
    assert "not converged after 300 steps (max_steps=300)" in whole.message

    path = tmp_path / "part.h5"
    first = _run(path, max_steps=stop)
    assert first.steps == stop and checkpoint.iteration(path) == stop
    assert Posterior.load(path).steps == stop  # readable between sessions
    again = _run(path, max_steps=300, resume=True, rng=999)  # stored state wins over seed
    assert again.steps == 300 and again.seed == 11
    for x, y in zip(_chain(tmp_path / "whole.h5"), _chain(path), strict=True):
        assert np.array_equal(x, y)
    np.testing.assert_array_equal(again.acceptance_per_walker, whole.acceptance_per_walker)
    np.testing.assert_allclose(again.tau, whole.tau)
    assert Posterior.load(path).steps == 300
    # resuming a finished chain with the same max_steps does nothing and keeps it intact
    assert _run(path, max_steps=300, resume=True).steps == 300
    assert np.array_equal(_chain(path)[0], _chain(tmp_path / "whole.h5")[0])


class AdaptingTarget(GaussianTarget):
    """A target whose density moves with the walkers it was last shown (``adapt``): its
    mean is shifted by a tenth of their mean's offset, so a chain depends on every adaptation,
    and a resume that showed it other walkers (or none) would go elsewhere."""

    def __init__(self) -> None:
        super().__init__()
        self.shown: list[np.ndarray] = []

    def adapt(self, theta: np.ndarray) -> None:
        self.shown.append(theta.copy())
        self.mean = MEAN + 0.1 * (theta.mean(axis=0) - MEAN)


@pytest.mark.parametrize("stop", [150, 130])
def test_a_target_that_adapts_sees_the_walkers_of_every_check_and_resumes_exactly(tmp_path, stop):
    """The sampler shows an adapting target its walkers after every check that more steps
    follow; a resumed chain shows it those of its last check before its next step, so it
    continues as the uninterrupted one did."""
    whole_target = AdaptingTarget()
    _run(tmp_path / "whole.h5", target=whole_target)
    chain = _chain(tmp_path / "whole.h5")[0]
    assert len(whole_target.shown) == 5  # after steps 50 ... 250 (300 is the last)
    for i, shown in enumerate(whole_target.shown):
        np.testing.assert_array_equal(shown, chain[50 * (i + 1) - 1])
    path = tmp_path / "part.h5"
    _run(path, target=AdaptingTarget(), max_steps=stop)
    _run(path, target=AdaptingTarget(), max_steps=300, resume=True)
    for x, y in zip(_chain(tmp_path / "whole.h5"), _chain(path), strict=True):
        assert np.array_equal(x, y)


def test_a_finished_chain_file_is_compact_and_still_resumes_exactly(tmp_path):
    """Each step rewrites the random state, and HDF5 keeps the old space; a finished run
    rewrites its file to hold only the data."""
    path = tmp_path / "c.h5"
    _run(path, max_steps=300)
    data_bytes = 300 * 16 * (3 + 1) * 8  # chain and log-probability of 2 ensembles of 8
    assert path.stat().st_size < 2 * data_bytes + 100_000, path.stat().st_size
    _run(path, max_steps=400, resume=True)
    _run(tmp_path / "whole.h5", max_steps=400)
    assert np.array_equal(_chain(path)[0], _chain(tmp_path / "whole.h5")[0])


def test_resume_recounts_acceptances_of_a_step_interrupted_mid_write(tmp_path):
    """A kill after emcee added a step's acceptances but before it advanced ``iteration``
    leaves the count one step ahead; the resume redoes that step and must not count it twice."""
    whole = tmp_path / "whole.h5"
    _run(whole, max_steps=100)
    path = tmp_path / "killed.h5"
    _run(path, max_steps=60)
    with h5py.File(path, "a") as f:
        counts = f["mcmc"]["accepted"][...]
        f["mcmc"]["accepted"][:] = counts + 1  # the 61st step's acceptances, written early
    _run(path, max_steps=100, resume=True)
    assert np.array_equal(_chain(path)[2], _chain(whole)[2])
    assert np.array_equal(_chain(path)[0], _chain(whole)[0])


def test_resume_recovers_from_the_snapshot_when_the_file_is_damaged(tmp_path, caplog):
    _run(tmp_path / "whole.h5", max_steps=200)
    path = tmp_path / "part.h5"
    _run(path, max_steps=100)
    shutil.copyfile(path, str(path) + ".snapshot")  # what a run leaves at its last check
    with open(path, "r+b") as fh:  # damage the main file as a crash mid-flush might
        fh.truncate(os.path.getsize(path) // 2)
    assert checkpoint.iteration(path) == 100
    with caplog.at_level(logging.WARNING, logger="valveid.identification.mcmc"):
        res = _run(path, max_steps=200, resume=True)
    assert "snapshot" in caplog.text and res.steps == 200
    assert np.array_equal(_chain(path)[0], _chain(tmp_path / "whole.h5")[0])


_SCRIPT = """
import sys
sys.path.insert(0, {test_dir!r})
import numpy as np
from test_mcmc import MEAN, SD, GaussianTarget
from valveid.identification.mcmc import run_mcmc
run_mcmc(GaussianTarget(sleep=0.005), MEAN, 0.1 * SD, path=sys.argv[1], walkers=8,
       ensembles=2, max_steps=300, check_every=25, rng=77)
"""


def test_resume_after_kill_9_loses_no_finished_step(tmp_path, caplog):
    path = tmp_path / "killed.h5"
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent(_SCRIPT.format(test_dir=str(Path(__file__).parent))))
    proc = subprocess.Popen(
        [sys.executable, str(script), str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 60
        n = 0
        while time.monotonic() < deadline and proc.poll() is None:
            if path.exists():
                try:
                    n = checkpoint.iteration(path)
                except InputFileError:
                    n = 0
            if n >= 40:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()[1].decode()[-2000:]
        assert n >= 40, "the sampler did not get going within 60 s"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL

    after_kill = checkpoint.iteration(path)  # the file (or its snapshot) reads back
    assert 40 <= after_kill < 300
    chain_at_kill = _chain(path)[0] if Posterior.load(path).path == path else None

    with caplog.at_level(logging.INFO, logger="valveid.identification.mcmc"):
        resumed = run_mcmc(
            GaussianTarget(),
            MEAN,
            0.1 * SD,
            path=path,
            walkers=8,
            max_steps=300,
            check_every=25,
            resume=True,
        )
    start = [r.args[1] for r in caplog.records if r.msg.startswith("resuming")]
    assert start and start[0] >= after_kill
    assert resumed.steps == 300

    whole = run_mcmc(
        GaussianTarget(),
        MEAN,
        0.1 * SD,
        path=tmp_path / "whole.h5",
        walkers=8,
        ensembles=2,
        max_steps=300,
        check_every=25,
        rng=77,
    )
    assert whole.steps == 300
    final, reference = _chain(path), _chain(tmp_path / "whole.h5")
    for x, y in zip(final, reference, strict=True):
        assert np.array_equal(x, y)
    if chain_at_kill is not None:  # the steps finished before the kill are untouched
        assert np.array_equal(final[0][: len(chain_at_kill)], chain_at_kill)


# ------------------------------------------------------------------------------------------
# Failed solves, bad input, progress
# ------------------------------------------------------------------------------------------


def test_failed_solves_are_survived_and_counted(tmp_path):
    target = GaussianTarget(fail_fraction=0.2)
    res = _run(tmp_path / "f.h5", target=target, max_steps=400)
    assert res.steps == 400
    assert res.n_failures == target.failures > 0
    assert res.n_evaluations == target.evaluations
    rate = res.n_failures / res.n_evaluations
    print(f"\nfailure rate {rate:.3f} of {res.n_evaluations} evaluations")
    assert 0.15 < rate < 0.25
    chain, log_prob, _ = _chain(tmp_path / "f.h5")
    assert np.all(np.isfinite(log_prob)) and np.all(np.isfinite(chain))
    assert 0.1 < res.acceptance_fraction < 0.8
    assert Posterior.load(tmp_path / "f.h5").to_dict()["n_failures"] == res.n_failures


def test_target_without_counters_reports_no_failure_count(tmp_path):
    class Plain:
        names = ["x", "y"]
        bounds = np.array([[-5.0, 5.0], [-5.0, 5.0]])

        def log_posterior(self, theta):
            return -0.5 * np.sum(theta**2, axis=1)

    res = run_mcmc(
        Plain(),
        np.zeros(2),
        np.ones(2),
        path=tmp_path / "p.h5",
        walkers=8,
        ensembles=3,
        max_steps=40,
        check_every=20,
        rng=1,
    )
    assert res.n_failures is None and res.n_evaluations == 24 + 40 * 24
    assert Posterior.load(tmp_path / "p.h5").to_dict()["n_failures"] is None


def test_walkers_start_inside_the_box_where_the_posterior_is_finite(tmp_path):
    target = GaussianTarget(fail_fraction=0.2)
    start = target.bounds[:, 0] + 0.01 * SD  # at the lower edge: reflection keeps them in
    res = run_mcmc(
        target, start, SD, path=tmp_path / "e.h5", walkers=8, max_steps=1, check_every=1, rng=3
    )
    first = _chain(tmp_path / "e.h5")[0][0]
    assert res.steps == 1 and np.all(first >= target.bounds[:, 0])


def test_impossible_target_raises(tmp_path):
    class Never(GaussianTarget):
        def log_posterior(self, theta):
            return np.full(len(theta), -np.inf)

    with pytest.raises(ConfigError, match="could not place"):
        _run(tmp_path / "n.h5", target=Never())


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"walkers": 5}, "even"),
        ({"walkers": 4}, "at least"),
        ({"ensembles": 0}, "ensembles must be an integer >= 2"),
        ({"ensembles": 1}, "R-hat compares independent ensembles"),
        ({"max_steps": 0}, "max_steps"),
        ({"rng": -1}, "seed"),
        ({"moves": "walk"}, "unknown moves 'walk'; valid: de, stretch"),
    ],
)
def test_bad_options_are_rejected(tmp_path, options, match):
    with pytest.raises(ConfigError, match=match):
        _run(tmp_path / "x.h5", **options)


def test_bad_start_and_scale_are_rejected(tmp_path):
    t = GaussianTarget()
    with pytest.raises(ConfigError, match="outside the bounds"):
        run_mcmc(t, MEAN + 100 * SD, SD, path=tmp_path / "x.h5")
    with pytest.raises(ConfigError, match="3 values"):
        run_mcmc(t, MEAN[:2], SD[:2], path=tmp_path / "x.h5")
    with pytest.raises(ConfigError, match="positive"):
        run_mcmc(t, MEAN, 0 * SD, path=tmp_path / "x.h5")
    with pytest.raises(ConfigError, match="log_posterior"):
        run_mcmc(object(), MEAN, SD, path=tmp_path / "x.h5")


def test_a_covariance_is_judged_positive_definite_whatever_the_parameters_units():
    # a cam-error amplitude in m beside a damping in N s/m: variances over 22 decades, where
    # the eigenvalues of the covariance itself drown in rounding (some come out negative)
    rng = np.random.default_rng(0)
    k = 10
    names, bounds = [f"p{i}" for i in range(k)], np.array([[-1.0, 1.0]] * k)
    indefinite = np.eye(k)
    indefinite[:3, :3] = [[1.0, 0.9, -0.9], [0.9, 1.0, 0.9], [-0.9, 0.9, 1.0]]
    for _ in range(50):
        a = rng.standard_normal((k, 2 * k))
        corr = a @ a.T / np.sqrt(np.outer(np.sum(a * a, axis=1), np.sum(a * a, axis=1)))
        sd = 10.0 ** rng.uniform(-7.0, 4.0, k)
        _, cov = check_start(names, bounds, np.zeros(k), corr * np.outer(sd, sd), 2)
        assert np.array_equal(cov, 0.5 * (cov + cov.T))
        with pytest.raises(ConfigError, match="positive definite"):
            check_start(names, bounds, np.zeros(k), indefinite * np.outer(sd, sd), 2)


def test_bad_log_posterior_output_is_an_error(tmp_path):
    class NaN(GaussianTarget):
        def log_posterior(self, theta):
            return np.full(len(theta), np.nan)

    class Scalar(GaussianTarget):
        def log_posterior(self, theta):
            return np.zeros(1)

    with pytest.raises(ValueError, match="return -inf"):
        _run(tmp_path / "a.h5", target=NaN())
    with pytest.raises(ValueError, match="shape"):
        _run(tmp_path / "b.h5", target=Scalar())


def test_resume_checks_the_file(tmp_path):
    with pytest.raises(MissingFileError):
        _run(tmp_path / "none.h5", resume=True)
    path = tmp_path / "a.h5"
    _run(path, max_steps=20, definition="{}")

    class Renamed(GaussianTarget):
        names = ["a", "b", "z"]

    with pytest.raises(ConfigError, match="holds a chain of"):
        _run(path, target=Renamed(), resume=True)
    with pytest.raises(ConfigError, match="walkers"):
        _run(path, walkers=32, resume=True)
    with pytest.raises(ConfigError, match="ensembles=2, not 4"):
        _run(path, ensembles=4, resume=True)
    with pytest.raises(ConfigError, match="moves='de', not 'stretch'"):
        _run(path, moves="stretch", resume=True)
    assert _run(path, max_steps=30, resume=True).moves == "de"  # the stored moves continue
    with pytest.raises(ConfigError, match="definition"):
        _run(path, resume=True, definition='{"other": 1}')
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(InputFileError, match="junk.h5: unreadable as a posterior: it is not an"):
        _run(tmp_path / "junk.h5", resume=True)
    with h5py.File(tmp_path / "empty.h5", "w"):
        pass  # HDF5, but no chain in it
    with pytest.raises(InputFileError, match="empty.h5: not a valveid MCMC checkpoint") as info:
        _run(tmp_path / "empty.h5", resume=True)
    assert "valveid sample and valveid identify write the posterior" in str(info.value)


def test_progress_bar_goes_to_stderr(tmp_path, capsys):
    _run(tmp_path / "a.h5", max_steps=20, progress=True)
    out = capsys.readouterr()
    assert "MCMC" in out.err and out.out == ""
    _run(tmp_path / "b.h5", max_steps=20)
    assert capsys.readouterr().err == ""


def test_result_exports(tmp_path):
    res = _run(tmp_path / "a.h5", max_steps=100)
    d = res.to_dict()
    assert d["names"] == ["a", "b", "c"] and d["steps"] == 100 and d["walkers"] == 8
    assert d["ensembles"] == 2 and set(d["mcse"]) == set(diagnostics.QUANTILES)
    frame = res.to_pandas()
    assert list(frame.index) == ["a", "b", "c"]
    assert list(frame.columns)[:4] == ["tau", "ess_bulk", "ess_tail", "rhat"]


class _HalfNormal:
    """A standard normal cut at 0 and 3: the posterior piles against the lower bound."""

    names = ["x", "y"]
    bounds = np.array([[0.0, 3.0], [-6.0, 6.0]])

    def log_posterior(self, theta):
        inside = np.all((theta >= self.bounds[:, 0]) & (theta <= self.bounds[:, 1]), axis=1)
        return np.where(inside, -0.5 * np.sum(theta**2, axis=1), -np.inf)


@pytest.mark.parametrize("unbounded", [False, True])
def test_mass_against_a_bound_is_sampled_and_flagged(tmp_path, unbounded):
    """On the box itself or on the box mapped onto the real line (the logit's Jacobian in the
    density): the truncated normal either way, and the summary says the box limits x."""
    path = tmp_path / "h.h5"
    run_mcmc(
        _HalfNormal(),
        np.array([0.5, 0.0]),
        np.array([1.0, 1.0]),
        path=path,
        walkers=6,
        ensembles=4,
        max_steps=3000,
        check_every=3000,
        unbounded=unbounded,
        rng=4,
    )
    assert checkpoint.read_header(path).unbounded is unbounded
    post = Posterior.load(path)
    x = post.samples.reshape(-1, 24, 2)[:: 2 * int(np.ceil(post.tau.max()))].reshape(-1, 2)
    truth = stats.truncnorm(0.0, 3.0)
    p_truth = stats.kstest(x[:, 0], truth.cdf).pvalue
    p_wide = stats.kstest(x[:, 0], stats.truncnorm(0.0, 3.0, scale=1.2).cdf).pvalue
    print(f"\nKS p: truth {p_truth:.3g}, 20 % wider {p_wide:.3g}, {len(x)} draws")
    assert p_truth > 0.001 and p_wide < 0.001
    assert post.at_bound() == ["lower", ""]
    assert post.summary().loc["x", "bound"] == "lower"


def test_unbounded_chain_resumes_exactly(tmp_path):
    options = {"walkers": 6, "ensembles": 2, "check_every": 25, "unbounded": True, "rng": 8}
    start, scale = np.array([0.5, 0.0]), np.array([1.0, 1.0])
    run_mcmc(_HalfNormal(), start, scale, path=tmp_path / "w.h5", max_steps=100, **options)
    run_mcmc(_HalfNormal(), start, scale, path=tmp_path / "p.h5", max_steps=60, **options)
    run_mcmc(_HalfNormal(), path=tmp_path / "p.h5", max_steps=100, resume=True)
    for a, b in zip(_chain(tmp_path / "w.h5"), _chain(tmp_path / "p.h5"), strict=True):
        assert np.array_equal(a, b)
    values = checkpoint.read(tmp_path / "p.h5").values
    assert np.all((values[..., 0] > 0.0) & (values[..., 0] < 3.0))


def test_the_burn_in_fraction_travels_with_the_chain(tmp_path, monkeypatch):
    """A chain keeps the burn-in fraction it was started with, through a resume under another
    default; a file from before the fraction was stored reads with the old half; a damaged
    value is refused by name."""
    path = tmp_path / "c.h5"
    first = _run(path, max_steps=100)
    fraction = diagnostics.BURN_FRACTION
    assert checkpoint.read_header(path).burn_fraction == fraction
    assert first.burn_in == int(fraction * 100)
    monkeypatch.setattr(diagnostics, "BURN_FRACTION", 0.6)  # a later default: not this chain's
    resumed = run_mcmc(GaussianTarget(), path=path, max_steps=200, resume=True)
    post = Posterior.load(path)
    assert resumed.burn_in == post.burn_in == int(fraction * 200)
    assert post.burn_fraction == fraction
    with h5py.File(path, "a") as f:  # as a file written before the fraction was stored
        del f[checkpoint.META_GROUP].attrs["burn_fraction"]
    old = Posterior.load(path)
    assert old.burn_fraction == diagnostics.LEGACY_BURN_FRACTION == 0.5
    assert old.burn_in == 100
    legacy = run_mcmc(GaussianTarget(), path=path, max_steps=250, resume=True)
    assert legacy.steps >= 200  # its rule burns the half, not this version's fraction
    assert legacy.burn_in == Posterior.load(path).burn_in == legacy.steps // 2
    with h5py.File(path, "a") as f:
        f[checkpoint.META_GROUP].attrs["burn_fraction"] = 1.5
    with pytest.raises(InputFileError, match="burn_fraction"):
        Posterior.load(path)


# ------------------------------------------------------------------------------------------
# A flat likelihood: the sampler must give back the prior
# ------------------------------------------------------------------------------------------

PRIOR_MU, PRIOR_SD = 0.55, 0.08


class _FlatLikelihood:
    """The same log-likelihood wherever the solve succeeded: the posterior is the prior."""

    def log_likelihood(self, raw: np.ndarray) -> np.ndarray:
        return np.where(np.all(np.isfinite(raw), axis=1), 0.0, -np.inf)


@pytest.fixture(scope="module")
def prior_draws(tmp_path_factory):
    """A real Problem (on the surrogate train of surrogate.py) with a normal prior on alpha
    and the default log-uniform one on c_cam (log scale), sampled under a flat likelihood;
    post-burn-in draws thinned by twice the largest tau, and the box."""
    from surrogate import surrogate_valvetrain

    from valveid.identification.problem import Problem
    from valveid.io.records import make_record

    angles = np.arange(-180.0, 180.0, 6.0)
    zeros = {c: np.zeros(angles.size) for c in ("valve_lift_mm", "tappet_disp_mm")}
    problem = Problem(
        [make_record(angles, 1500.0, zeros)],
        surrogate_valvetrain(),
        free=["alpha", "c_cam"],
        noise={"valve_lift_mm": 0.002, "tappet_disp_mm": 0.002},
        priors={"alpha": {"dist": "normal", "mu": PRIOR_MU, "sigma": PRIOR_SD}},
    ).with_likelihood(_FlatLikelihood())
    start = np.array([PRIOR_MU, np.sqrt(np.prod(problem.bounds[1]))])
    path = tmp_path_factory.mktemp("prior") / "chain.h5"
    run_mcmc(
        problem,
        start,
        0.2 * (problem.bounds[:, 1] - problem.bounds[:, 0]),
        path=path,
        walkers=8,
        ensembles=4,
        max_steps=8000,
        check_every=100,
        rng=2026,
    )
    post = Posterior.load(path)
    assert post.converged
    values = checkpoint.read(path).values  # the chain holds log c_cam: back to values
    chain = values[post.burn_in :: 2 * int(np.ceil(post.tau.max()))]
    return chain.reshape(-1, 2), problem.bounds


def test_flat_likelihood_gives_back_the_prior(prior_draws):
    """KS against the normal prior on alpha (truncated to the box) and the log-uniform prior on
    c_cam pass; the same tests against the prior shifted by half a sd, and against a uniform
    c_cam, fail (the negative controls: the test can see a wrong distribution)."""
    x, box = prior_draws
    assert len(x) > 300
    (a_lo, a_hi), (c_lo, c_hi) = box

    def truncated(mu):
        lo, hi = (a_lo - mu) / PRIOR_SD, (a_hi - mu) / PRIOR_SD
        return stats.truncnorm(lo, hi, loc=mu, scale=PRIOR_SD)

    p_alpha = stats.kstest(x[:, 0], truncated(PRIOR_MU).cdf).pvalue
    p_shift = stats.kstest(x[:, 0], truncated(PRIOR_MU + 0.5 * PRIOR_SD).cdf).pvalue
    p_c = stats.kstest(x[:, 1], stats.loguniform(c_lo, c_hi).cdf).pvalue
    p_c_uniform = stats.kstest(x[:, 1], stats.uniform(c_lo, c_hi - c_lo).cdf).pvalue
    print(
        f"\nprior recovery: n={len(x)} alpha p={p_alpha:.3f} (shifted {p_shift:.1e}), "
        f"c_cam p={p_c:.3f} (uniform {p_c_uniform:.1e})"
    )
    # near-independent draws: each pass fails by chance once in a thousand seeds
    assert p_alpha > 1e-3 and p_c > 1e-3
    assert p_shift < 1e-3 and p_c_uniform < 1e-3
