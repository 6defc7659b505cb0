"""Least squares recovers the truth it was given, with honest errors and identifiability.

The records are synthetic: made by valveid's own model at known parameters with seeded
Gaussian noise (2 um on valve lift, 0.5 um on tappet displacement), so each estimate must lie
within 3 standard errors of the truth and the estimated noise within 15 % of the true one.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from valveid.errors import ConfigError
from valveid.identification.identifiability import fisher_summary
from valveid.identification.least_squares import minimize, start_points
from valveid.identification.problem import Problem
from valveid.identification.results import FitResult
from valveid.io.records import make_record

TRUTH = {"alpha": 0.6, "beta": 0.4, "c_cam": 250.0, "c_valve": 120.0, "c_tappet": 90.0}
SIGMA = {"valve_lift_mm": 0.002, "tappet_disp_mm": 0.0005}
SPEEDS = (1000.0, 2000.0, 3000.0)


def noisy_records(vt, speeds, step, seed):
    rng = np.random.default_rng(seed)
    angles = np.arange(-180.0, 180.0, step)
    records = []
    for rpm in speeds:
        frame = vt.simulate(rpm, params=TRUTH, angles_deg=angles).frame
        channels = {
            c: frame[c].to_numpy() + rng.normal(0.0, s, angles.size) for c, s in SIGMA.items()
        }
        records.append(
            make_record(
                angles, rpm, channels, {"source": "synthetic (valveid model)", "seed": seed}
            )
        )
    return records


@pytest.fixture(scope="module")
def fitted(default_vt):
    """5 free parameters, 3 speeds, 1 deg records, noise estimated; 3 starts."""
    records = noisy_records(default_vt, SPEEDS, 1.0, seed=11)
    problem = Problem(records, default_vt)  # default free names, noise to be estimated
    return problem, minimize(problem, starts=3, rng=5)


def test_recovers_the_truth_within_three_standard_errors(fitted):
    problem, result = fitted
    assert result.success, result.message
    assert result.names == ["alpha", "beta", "c_cam", "c_tappet", "c_valve"]
    for name in result.names:
        value, se = result.values[name], result.stderr[name]
        assert np.isfinite(se) and se > 0.0, name
        assert abs(value - TRUTH[name]) < 3.0 * se, (name, value, se)
    # the blend coefficients are determined tightly; the contact dampings are not, at these
    # speeds (no jump, no bounce: they damp only the fast contact modes, which the records
    # barely see), and the fit says so
    assert result.stderr["alpha"] < 0.002 and result.stderr["beta"] < 0.005
    verdicts = {n: v["verdict"] for n, v in result.to_dict()["identifiability"].items()}
    assert verdicts["alpha"] == verdicts["beta"] == "identifiable"
    for name in ("c_cam", "c_tappet", "c_valve"):
        lo, hi = result.bounds[name]
        assert verdicts[name] != "identifiable" or result.stderr[name] < 0.5 * (hi - lo), name


def test_noise_is_estimated_within_15_percent(fitted):
    _, result = fitted
    rows = result.noise["groups"]
    assert len(rows) == 2 * len(SPEEDS)  # one sigma per record and channel
    for row in rows:
        assert row["sigma"] == pytest.approx(SIGMA[row["channel"]], rel=0.15), row
        assert not row["given"] and row["n"] == 360
    # at the optimum the weighted residuals are unit-variance
    assert result.chi_square / result.ndata == pytest.approx(1.0, abs=0.05)
    for row in result.record_rms:
        assert row["valve_lift_mm"] == pytest.approx(SIGMA["valve_lift_mm"], rel=0.2)


def test_starts_statistics_and_diagnostics(fitted):
    problem, result = fitted
    assert len(result.starts) == 3
    assert result.starts[0]["start"] == problem.values(problem.default_theta())
    assert all(
        {"start", "value", "chi_square", "success", "message", "nfev"} <= set(s)
        for s in result.starts
    )
    assert result.chi_square <= min(s["chi_square"] for s in result.starts) + 1e-6
    corr = np.array(result.correlation)
    assert corr.shape == (5, 5)
    np.testing.assert_allclose(np.diag(corr), 1.0)
    assert np.all(np.abs(corr[np.isfinite(corr)]) <= 1.0 + 1e-9)
    assert len(result.fisher_eigenvalues) == 5 and result.condition_number >= 1.0
    # the records' log likelihood, each record and channel's noise at its maximum, from the
    # residuals here: 5 free parameters and 6 noise scales
    raw = problem.with_noise(result.channel_sigma()).raw_residuals(
        [result.values[n] for n in result.names]
    )
    groups = [r for rec in raw for r in rec.values()]
    ll = sum(-0.5 * r.size * (np.log(2 * np.pi * np.mean(r * r)) + 1) for r in groups)
    k, n = 5 + len(groups), sum(r.size for r in groups)
    assert len(groups) == 6 and n == result.ndata
    assert result.aic == pytest.approx(2 * k - 2 * ll, rel=1e-9)
    assert result.bic == pytest.approx(k * np.log(n) - 2 * ll, rel=1e-9)
    # every solve of the least squares succeeded near the truth, and each function evaluation
    # of every start solved at least one parameter set
    assert result.n_failures == 0
    assert result.n_evaluations >= sum(s["nfev"] for s in result.starts)
    for name in ("alpha", "beta"):
        assert result.verdicts[name] == "identifiable", result.identifiability[name]
    assert result.verdicts["c_tappet"] != "identifiable"
    frame = result.to_pandas()
    assert list(frame.index) == result.names and "verdict" in frame


def test_json_round_trip_and_layout(fitted, tmp_path):
    problem, result = fitted
    path = tmp_path / "fit.json"
    result.to_json(path)
    raw = json.loads(path.read_text())
    assert list(raw)[:12] == [
        "format",
        "parameters",
        "correlation",
        "fisher_eigenvalues",
        "condition_number",
        "noise",
        "aic",
        "bic",
        "record_rms",
        "identifiability",
        "success",
        "message",
    ]
    assert {"problem", "starts", "seed", "version"} <= set(raw)
    assert set(raw["parameters"]["alpha"]) == {"value", "stderr", "bounds"}
    again = FitResult.from_json(path)
    assert again.values == result.values
    assert again.stderr == result.stderr
    assert again.noise == result.noise
    assert again.verdicts == result.verdicts
    assert again.seed == 5
    rebuilt = again.problem()
    theta = np.array([[result.values[n] for n in result.names]])
    np.testing.assert_array_equal(rebuilt.noise.sigma, [r["sigma"] for r in result.noise["groups"]])
    assert rebuilt.chi_square(theta)[0] == pytest.approx(result.chi_square, rel=1e-9)


def test_parameter_without_effect_is_not_identifiable(default_vt):
    """At 1000 rpm the tappet contact damping moves the records by ~0.1 noise sd over its box."""
    records = noisy_records(default_vt, (1000.0,), 2.0, seed=3)
    fixed = {k: v for k, v in TRUTH.items() if k not in ("alpha", "c_tappet")}
    problem = Problem(records, default_vt, free=["alpha", "c_tappet"], fixed=fixed, noise=SIGMA)
    # check the premise numerically: the whole box changes chi-square by far less than 1
    chi2 = problem.chi_square(np.array([[0.6, 10.0], [0.6, 1000.0]]))
    assert abs(chi2[0] - chi2[1]) < 0.5
    result = minimize(problem, starts=1, rng=0, profile=True)
    assert result.verdicts["alpha"] == "identifiable"
    assert result.verdicts["c_tappet"] == "not identifiable"
    profile = result.identifiability["c_tappet"]["profile"]
    assert profile["reaches"]["95"] == ["lower", "upper"]
    assert profile["interval"]["95"] == pytest.approx([10.0, 1000.0])
    assert max(profile["statistic"]) < profile["threshold"]["95"]
    assert all(profile["converged"])
    assert abs(result.fisher_weakest_direction["c_tappet"]) > 0.99
    # sigma given: the threshold is the chi-square point, 3.84
    assert profile["threshold"]["95"] == pytest.approx(3.841458820694124)
    # alpha, well determined and nearly linear: its profile interval is the Wald interval
    lo, hi = result.identifiability["alpha"]["profile"]["interval"]["95"]
    value, se = result.values["alpha"], result.stderr["alpha"]
    assert lo == pytest.approx(value - 1.96 * se, abs=0.1 * se)
    assert hi == pytest.approx(value + 1.96 * se, abs=0.1 * se)


def test_a_gaussian_prior_counts_as_a_measurement_of_its_parameter(default_vt):
    """A normal prior (a measured input of ``[known]`` is one) is one more residual of the fit.
    With its sd the records' standard error of alpha and its mean 1.5 of those above their
    estimate, the estimate is the precision-weighted mean, 0.75 standard errors above, with
    1/sqrt(2) of the records' standard error (the product of two Gaussians, exact for the
    linearised problem); beta follows through its correlation, 0.75 rho of its standard error;
    the profile holds the prior too (its interval is the new Wald interval), and the reported
    chi-square is the records' alone."""
    records = noisy_records(default_vt, (1000.0,), 2.0, seed=3)
    fixed = {k: v for k, v in TRUTH.items() if k not in ("alpha", "beta")}
    kw = {"free": ["alpha", "beta"], "fixed": fixed, "noise": SIGMA}
    data = minimize(Problem(records, default_vt, **kw), starts=1, rng=0)
    x, s = data.values["alpha"], data.stderr["alpha"]
    rho = data.correlation[0][1]
    prior = {"alpha": {"dist": "normal", "mu": x + 1.5 * s, "sigma": s}}
    problem = Problem(records, default_vt, priors=prior, **kw)
    result = minimize(problem, starts=1, rng=0, profile=True)
    assert result.values["alpha"] == pytest.approx(x + 0.75 * s, abs=0.1 * s)
    assert result.stderr["alpha"] == pytest.approx(s / np.sqrt(2.0), rel=0.05)
    shift = 0.75 * rho * data.stderr["beta"]
    assert result.values["beta"] - data.values["beta"] == pytest.approx(
        shift, abs=0.1 * data.stderr["beta"]
    )
    lo, hi = result.identifiability["alpha"]["profile"]["interval"]["95"]
    value, se = result.values["alpha"], result.stderr["alpha"]
    assert lo == pytest.approx(value - 1.96 * se, abs=0.1 * se)
    assert hi == pytest.approx(value + 1.96 * se, abs=0.1 * se)
    theta = np.array([[result.values["alpha"], result.values["beta"]]])
    assert result.chi_square == pytest.approx(problem.chi_square(theta)[0], rel=1e-9)


def test_profiles_converge_to_their_threshold_with_sigma_estimated(default_vt):
    """Sigmas estimated: the threshold is the F-calibrated one (above 3.84); the profile walks
    in adaptive steps, every re-fit converges, and the statistic at the interval's ends is the
    threshold (the crossing refined by a re-fit)."""
    records = noisy_records(default_vt, (1500.0, 3000.0), 4.0, seed=8)
    fixed = {k: v for k, v in TRUTH.items() if k not in ("alpha", "beta")}
    problem = Problem(records, default_vt, free=["alpha", "beta"], fixed=fixed)
    result = minimize(problem, starts=1, rng=0, profile=True)
    for name in ("alpha", "beta"):
        prof = result.identifiability[name]["profile"]
        t = prof["threshold"]["95"]
        n, k = result.ndata, 2 + 4
        assert t == pytest.approx(n * np.log1p(stats.f.ppf(0.95, 1, n - k) / (n - k)))
        assert t > 3.8415
        assert all(prof["converged"]) and prof["reaches"]["95"] == []
        grid, d = np.array(prof["grid"]), np.array(prof["statistic"])
        lo, hi = prof["interval"]["95"]
        for end in (lo, hi):  # a re-fitted point sits at each end, its statistic there
            nearest = np.argmin(np.abs(grid - end))
            assert abs(grid[nearest] - end) < 0.02 * (hi - lo)
            assert d[nearest] == pytest.approx(t, abs=0.3)
        assert len(grid) < 30  # adaptive steps, not a dense grid
        assert prof["interval"]["90"][0] > lo and prof["interval"]["90"][1] < hi


def test_no_wald_error_at_a_bound_and_the_profile_says_why(default_vt):
    """An estimate pinned at the box's end gets no standard error; the message names it."""
    records = noisy_records(default_vt, (1500.0,), 4.0, seed=9)
    fixed = {k: v for k, v in TRUTH.items() if k != "alpha"}
    problem = Problem(
        records, default_vt, free=["alpha"], fixed=fixed, noise=SIGMA, bounds={"alpha": (0.62, 0.9)}
    )
    result = minimize(problem, starts=1, rng=0, profile=True)
    assert result.values["alpha"] == pytest.approx(0.62)  # the truth (0.6) is outside the box
    assert np.isnan(result.stderr["alpha"])
    assert "at a bound of the box (no standard error): alpha" in result.message
    verdict = result.identifiability["alpha"]
    assert verdict["verdict"] == "poorly identified"
    assert any("no Wald standard error" in r for r in verdict["reasons"])
    assert verdict["profile"]["interval"]["95"][0] == pytest.approx(0.62)
    assert verdict["profile"]["reaches"]["95"] == ["lower"]


def test_a_failed_perturbed_solve_is_retried_then_reported(default_vt, monkeypatch, caplog):
    """Finite differences of alpha whose first step fails: retried with a shorter step; when
    every step fails, the column is NaN and named, never a zero."""
    import logging

    from valveid.identification import problem as problem_module

    records = noisy_records(default_vt, (1500.0,), 6.0, seed=4)
    fixed = {k: v for k, v in TRUTH.items() if k not in ("alpha", "beta")}
    problem = Problem(records, default_vt, free=["alpha", "beta"], fixed=fixed, noise=SIGMA)
    theta = np.array([0.6, 0.4])
    res0, reference = problem.jacobian(theta)
    real = problem_module.Problem._solve
    limit = {"alpha": np.inf}

    def failing(self, phys):
        dense, ok = real(self, phys)
        return dense, ok & (np.abs(phys[:, 0] - 0.6) < limit["alpha"])

    monkeypatch.setattr(problem_module.Problem, "_solve", failing)
    width = 0.95  # alpha's box, 0.05 to 1
    limit["alpha"] = 0.5 * 1e-2 * width  # the full step fails, a quarter step solves
    _, jac = problem.jacobian(theta)
    assert np.all(np.isfinite(jac))
    np.testing.assert_allclose(
        jac[:, 0], reference[:, 0], rtol=0.05, atol=1e-3 * np.abs(reference[:, 0]).max()
    )
    limit["alpha"] = 1e-9  # every step of alpha fails
    with caplog.at_level(logging.WARNING):
        _, jac = problem.jacobian(theta)
    assert np.all(np.isnan(jac[:, 0])) and np.all(np.isfinite(jac[:, 1]))
    assert "derivative of alpha" in caplog.text
    np.testing.assert_array_equal(problem.jacobian(theta)[0], res0)


def test_fisher_summary_of_no_parameter_with_a_derivative_is_empty():
    """Every perturbed solve failed: no column, so no eigenvalue and no weakest direction."""
    summary = fisher_summary(np.zeros((12, 0)), [])
    assert summary["eigenvalues"] == [] and summary["weakest_direction"] == {}
    assert summary["sensitivity"] == {} and summary["condition_number"] == np.inf
    assert summary["fisher"].shape == (0, 0)


def test_start_points_are_seeded_and_inside_the_box(default_vt):
    records = noisy_records(default_vt, (1500.0,), 6.0, seed=1)
    problem = Problem(records, default_vt, noise=SIGMA)
    a = start_points(problem, 6, np.random.default_rng(42))
    b = start_points(problem, 6, np.random.default_rng(42))
    np.testing.assert_array_equal(a, b)
    assert a.shape == (6, 5)
    assert np.all((a >= problem.bounds[:, 0]) & (a <= problem.bounds[:, 1]))
    np.testing.assert_array_equal(a[0], problem.default_theta())


def test_bad_options_are_rejected(default_vt):
    records = noisy_records(default_vt, (1500.0,), 6.0, seed=1)
    problem = Problem(records, default_vt, free=["alpha"], noise=SIGMA)
    with pytest.raises(ConfigError, match="valid: least_squares"):
        minimize(problem, method="bfgs")
    with pytest.raises(ConfigError, match="starts must be at least 1"):
        minimize(problem, starts=0)


def test_result_json_refers_to_record_files_relative_to_itself(default_vt, tmp_path):
    from valveid.io.records import read_record, write_record

    work = tmp_path / "project"
    (work / "data").mkdir(parents=True)
    (work / "out").mkdir()
    write_record(work / "data" / "r.csv", noisy_records(default_vt, (1500.0,), 6.0, seed=2)[0])
    problem = Problem(
        [read_record(work / "data" / "r.csv")],
        default_vt,
        free=["alpha"],
        fixed={k: v for k, v in TRUTH.items() if k != "alpha"},
        noise=SIGMA,
    )
    result = minimize(problem, starts=1, rng=0)
    result.to_json(work / "out" / "fit.json")
    stored = json.loads((work / "out" / "fit.json").read_text())["problem"]["records"]
    assert [r["path"] for r in stored] == ["../data/r.csv"]
    moved = tmp_path / "moved"
    (work).rename(moved)
    again = FitResult.from_json(moved / "out" / "fit.json")
    theta = np.array([[again.values["alpha"]]])
    assert again.problem().chi_square(theta)[0] == pytest.approx(result.chi_square, rel=1e-9)


def test_phase_and_offset_nuisance_are_recovered(default_vt):
    rng = np.random.default_rng(7)
    angles = np.arange(-150.0, 150.0, 2.0)
    phase, offset = 0.6, 0.03  # cam deg, mm
    frame = default_vt.simulate(2000.0, params=TRUTH, angles_deg=angles + phase).frame
    lift = frame["valve_lift_mm"].to_numpy() + offset + rng.normal(0, 0.002, angles.size)
    tappet = frame["tappet_disp_mm"].to_numpy() + rng.normal(0, 0.0005, angles.size)
    record = make_record(angles, 2000.0, {"valve_lift_mm": lift, "tappet_disp_mm": tappet})
    problem = Problem(
        [record],
        default_vt,
        free=["alpha"],
        fixed={k: v for k, v in TRUTH.items() if k != "alpha"},
        nuisance=True,
        noise={"valve_lift_mm": 0.002},
    )  # tappet noise estimated
    result = minimize(problem, starts=2, rng=3)
    truth = {
        "alpha": 0.6,
        "phase_r0": phase,
        "offset_valve_lift_mm_r0": offset,
        "offset_tappet_disp_mm_r0": 0.0,
    }
    for name, value in truth.items():
        assert abs(result.values[name] - value) < 3 * result.stderr[name], name
        assert result.verdicts[name] == "identifiable", name
    rows = {r["channel"]: r for r in result.noise["groups"]}
    assert rows["valve_lift_mm"]["sigma"] == 0.002 and rows["valve_lift_mm"]["given"]
    assert rows["tappet_disp_mm"]["sigma"] == pytest.approx(0.0005, rel=0.15)
    assert result.problem_definition["noise"]["given"] == {"valve_lift_mm": 0.002}


def test_interrupted_multistart_continues_from_its_journal(default_vt, tmp_path, monkeypatch):
    """A fit killed after two starts, rerun with the same journal, runs only the other starts and
    ends where an uninterrupted fit ends."""
    from valveid.identification import least_squares

    records = noisy_records(default_vt, (1500.0,), 2.0, seed=3)
    problem = Problem(
        records,
        default_vt,
        free=["alpha", "beta"],
        noise={"valve_lift_mm": 0.002, "tappet_disp_mm": 0.0005},
    )
    whole = minimize(problem, starts=4, rng=2)
    journal = tmp_path / "fit.json.starts.jsonl"
    real = least_squares._minimize
    calls = {"n": 0}

    def dies_after_two(*args, **kwargs):
        if calls["n"] == 2:
            raise KeyboardInterrupt
        calls["n"] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(least_squares, "_minimize", dies_after_two)
    with pytest.raises(KeyboardInterrupt):
        minimize(problem, starts=4, rng=2, journal=journal)
    assert len(journal.read_text().splitlines()) == 3  # header + two finished starts
    calls["n"] = -10
    resumed = minimize(problem, starts=4, rng=2, journal=journal)
    assert calls["n"] == -10 + 2, "only the two unfinished starts may run again"
    for name in whole.names:
        assert resumed.values[name] == pytest.approx(whole.values[name], rel=1e-9)
    other = minimize(problem, starts=4, rng=3, journal=journal)  # another fit: journal replaced
    assert other.starts[1]["start"] != resumed.starts[1]["start"]


def test_python_api_mirrors_the_cli(default_vt, tmp_path):
    """``valveid.fit(records)`` gives a fit result and ``valveid.sample(result, path)`` a
    posterior, like ``valveid fit`` and ``valveid sample``."""
    import valveid

    records = noisy_records(default_vt, (1500.0,), 2.0, seed=4)
    result = valveid.fit(records, free=["alpha", "beta"], starts=2, rng=1, profile=False)
    assert isinstance(result, valveid.FitResult) and result.success
    sampled = valveid.sample(
        result, tmp_path / "post.h5", walkers=6, max_steps=40, check_every=20, rng=1
    )
    posterior = valveid.Posterior.load(sampled.path)
    assert isinstance(posterior, valveid.Posterior)
    assert list(posterior.names) == ["alpha", "beta"] and posterior.steps == 40


def test_student_t_noise_shrugs_off_outliers(default_vt):
    """5 % of the samples spiked by 25 sigma (probe glitches): white noise inflates its sigma
    several times; Student-t noise (reweighted least squares) keeps it and the truth."""
    rng = np.random.default_rng(12)
    angles = np.arange(-180.0, 180.0, 2.0)
    frame = default_vt.simulate(1500.0, params=TRUTH, angles_deg=angles).frame
    lift = frame["valve_lift_mm"].to_numpy() + rng.normal(0.0, 0.002, angles.size)
    spikes = rng.random(angles.size) < 0.05
    lift[spikes] += rng.choice([-0.05, 0.05], spikes.sum())
    record = make_record(angles, 1500.0, {"valve_lift_mm": lift})
    fixed = {k: v for k, v in TRUTH.items() if k not in ("alpha", "beta")}
    fits = {
        kind: minimize(
            Problem(
                [record], default_vt, free=["alpha", "beta"], fixed=fixed, noise={"kind": kind}
            ),
            starts=1,
            rng=0,
        )
        for kind in ("white", "student_t")
    }
    white, robust = fits["white"].noise["groups"][0], fits["student_t"].noise["groups"][0]
    assert white["sigma"] > 3 * 0.002
    assert robust["sigma"] == pytest.approx(0.002, rel=0.3)
    for name in ("alpha", "beta"):
        t = fits["student_t"]
        assert abs(t.values[name] - TRUTH[name]) < 3 * t.stderr[name], name
        assert t.stderr[name] < 0.5 * fits["white"].stderr[name], name
