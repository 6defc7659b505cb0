"""Predictions: censored no-follow brackets, the batched bisection, and what a record scatters by.

The bisection is checked against known no-follow speeds (a jump rule with a threshold per
set), the quantiles of censored brackets against hand-made ones, and the noise and mounting
draws of :func:`record_scatter` against their stated distributions, on the surrogate train.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from surrogate import surrogate_valvetrain

from valveid.dynamics.sweep import bisect_brackets, bisect_no_follow
from valveid.identification.likelihood import NoiseModel
from valveid.identification.predict import NoFollow, record_scatter
from valveid.identification.problem import Problem
from valveid.io.records import make_record


def test_batched_bisection_brackets_every_known_speed_with_one_call_per_speed():
    truth = np.array([3210.0, 3260.0, 3210.0, 3499.0, 3301.0])
    calls = []

    def jumps(speed, rows):
        calls.append((speed, rows.size))
        return truth[rows] <= speed

    lo, hi = bisect_brackets(jumps, np.full(5, 3000.0), np.full(5, 3500.0), 10.0)
    assert np.all((lo < truth) & (truth <= hi)) and np.all(hi - lo <= 10.0)
    speeds = [s for s, _ in calls]
    assert len(speeds) == len(set(speeds)), "sets with the same midpoint are asked together"
    assert calls[0] == (3250.0, 5)
    # the scalar form is the same algorithm
    assert bisect_no_follow(lambda s: s >= 3210.0, 3000.0, 3500.0, 10.0) == (
        lo[0],
        hi[0],
    )


def test_no_follow_quantiles_are_brackets_and_censored_ends_say_so():
    rng = np.random.default_rng(1)
    speeds = rng.normal(3500.0, 100.0, 200)
    lower = np.floor(speeds / 10.0) * 10.0
    upper = lower + 10.0
    nf = NoFollow(lower, upper, (3000.0, 4000.0), 10.0)
    for p in (0.05, 0.5, 0.95):
        lo, hi = nf.quantile(p)
        assert lo <= np.quantile(speeds, p, method="inverted_cdf") <= hi and hi - lo <= 10.0
    d = nf.summary()
    assert d["lower"] <= np.quantile(speeds, 0.05) and d["upper"] >= np.quantile(speeds, 0.95)
    assert "90 % interval" in nf.text() and "resolution 10 rev/min" in nf.text()
    # 30 % of the draws follow over the whole sweep: the upper end is above it, the median not
    cut = speeds > np.quantile(speeds, 0.7)
    censored = NoFollow(
        np.where(cut, 4000.0, lower), np.where(cut, np.inf, upper), (3000.0, 4000.0), 10.0
    )
    d = censored.summary()
    assert d["upper"] is None and d["upper_censored"] and d["above"] == int(cut.sum())
    assert d["median"] == pytest.approx(np.median(speeds), abs=10.0)
    assert "above the sweep (> 4000)" in censored.text()
    # the old interval used the jumping draws alone: too low and too narrow
    old = np.quantile(speeds[~cut], 0.95)
    assert old < np.quantile(speeds, 0.95)
    # draws that jump at the first speed are left-censored, not set to it
    early = NoFollow(np.full(5, -np.inf), np.full(5, 3000.0), (3000.0, 4000.0), 10.0)
    assert early.below == 5 and early.summary()["median"] is None
    assert "below the sweep (< 3000)" in early.text()
    both = NoFollow.concat([nf, censored])
    assert both.lower.size == 400 and np.array_equal(both.upper[:200], upper)


@pytest.fixture(scope="module")
def problem():
    """Two records of the surrogate train, 1 um and 4 um of valve noise, offsets per record."""
    rng = np.random.default_rng(2)
    angles = np.arange(-180.0, 180.0, 2.0)
    vt = surrogate_valvetrain()
    template = [
        make_record(angles, s, {"valve_lift_mm": np.zeros(angles.size)}) for s in (1600.0, 3000.0)
    ]
    nuisance = {"phase": True, "offset": True, "phase_bound_deg": 0.5, "offset_bound": 0.05}
    base = Problem(template, vt, free=["alpha", "beta"], nuisance=nuisance)
    truth = np.array([0.6, 0.4, 0.01, 0.2, -0.03, -0.1])  # offsets and phases of the mountings
    model = base.predict_batch(truth[None, :])
    records = [
        make_record(
            angles,
            r.cam_rpm,
            {"valve_lift_mm": m["valve_lift_mm"][0] + s * rng.standard_normal(angles.size)},
        )
        for r, m, s in zip(template, model, (0.001, 0.004), strict=True)
    ]
    return base.with_records(records), truth


def test_record_scatter_draws_sigma_and_a_new_mounting_as_stated(problem):
    prob, truth = problem
    assert prob.names == [
        "alpha",
        "beta",
        "offset_valve_lift_mm_r0",
        "phase_r0",
        "offset_valve_lift_mm_r1",
        "phase_r1",
    ]
    draws = np.repeat(truth[None, :], 4000, axis=0)
    rng = np.random.default_rng(3)
    raw = prob.raw_residuals_batch(truth[None, :])[0]
    ss = [np.sum(raw[g.start : g.stop] ** 2) for g in prob.noise_groups]
    for speed, g in ((1600.0, 0), (3000.0, 1)):
        scatter = record_scatter(prob, draws, speed, rng=rng)
        # at a measured speed the sigma of the record there, drawn from SS / chi2_n
        expected = stats.invgamma(prob.noise_groups[g].n / 2, scale=ss[g] / 2)
        assert stats.kstest(scatter.sigma["valve_lift_mm"] ** 2, expected.cdf).pvalue > 0.001
        # a new mounting: offsets N(0, mean square of the records' offsets), phases likewise
        offsets, phases = truth[[2, 4]], truth[[3, 5]]
        assert np.std(scatter.offset["valve_lift_mm"]) == pytest.approx(
            np.sqrt(np.mean(offsets**2)), rel=0.05
        )
        assert np.std(scatter.phase_deg) == pytest.approx(np.sqrt(np.mean(phases**2)), rel=0.05)
        assert abs(np.mean(scatter.phase_deg)) < 0.01
    # elsewhere a record chosen at random per draw: a mixture of the two sigmas
    mixed = record_scatter(prob, draws, 2200.0, rng=rng).sigma["valve_lift_mm"]
    small = mixed < 0.002
    assert 0.45 < small.mean() < 0.55
    assert np.median(mixed[small]) == pytest.approx(0.001, rel=0.2)
    assert np.median(mixed[~small]) == pytest.approx(0.004, rel=0.2)


def test_without_nuisance_a_new_record_has_no_mounting_term(problem):
    prob, truth = problem
    plain = Problem(prob.records, prob.valvetrain, free=["alpha", "beta"])
    scatter = record_scatter(plain, np.repeat(truth[None, :2], 10, axis=0), 1600.0, rng=0)
    assert np.all(scatter.offset["valve_lift_mm"] == 0) and np.all(scatter.phase_deg == 0)
    given = NoiseModel.build(plain.noise_groups, {"valve_lift_mm": 0.002})
    fixed = record_scatter(plain.with_noise(given), np.repeat(truth[None, :2], 10, axis=0), 1600.0)
    assert np.all(fixed.sigma["valve_lift_mm"] == 0.002)
