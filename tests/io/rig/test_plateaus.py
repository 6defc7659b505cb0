"""The plateau detector: known answers, the stated limit on slow ramps, and its invariants."""

from __future__ import annotations

import numpy as np
import pytest

from valveid.io.rig.plateaus import DRIFT_FRACTION, find_steps


def s_ramp(a, b, n):
    """``n`` revolutions of a half-cosine ramp from ``a`` to ``b`` (ends excluded)."""
    x = np.arange(1, n + 1) / (n + 1)
    return a + (b - a) * 0.5 * (1.0 - np.cos(np.pi * x))


def test_steps_and_ramps_known_answer():
    rng = np.random.default_rng(1)
    speeds = np.r_[
        np.full(30, 800.0), s_ramp(800, 1600, 60), np.full(30, 1600.0), s_ramp(1600, 2400, 90)
    ]
    speeds = np.r_[speeds, np.full(30, 2400.0)] * (1.0 + rng.normal(0.0, 2e-4, speeds.size + 30))
    steps, transitions = find_steps(speeds, tolerance=0.005, min_cycles=10)
    assert [round(s.nominal_rpm, -1) for s in steps] == [800, 1600, 2400]
    plateaus = [np.arange(0, 30), np.arange(90, 120), np.arange(210, 240)]
    for step, plateau in zip(steps, plateaus, strict=True):
        assert set(plateau) <= set(step.kept)  # the whole plateau
        extra = np.setdiff1d(step.kept, plateau)  # and at most the ramp's last few revolutions
        assert extra.size <= 6
        assert np.all(np.abs(speeds[step.kept] / step.nominal_rpm - 1.0) <= 0.005)
    assert transitions.size >= 150 - 3 * 6


def test_an_isolated_glitch_is_dropped_not_a_new_step():
    speeds = np.full(40, 2000.0)
    speeds[17] = 2100.0
    (step,), transitions = find_steps(speeds, tolerance=0.005, min_cycles=10)
    np.testing.assert_array_equal(step.dropped, [17])
    assert step.kept.size == 39 and step.cycles.size == 40 and transitions.size == 0


@pytest.mark.parametrize("factor", [0.8, 1.25])
def test_a_linear_ramp_is_a_step_only_below_the_stated_drift(factor):
    """Over min_cycles revolutions a ramp may change by DRIFT_FRACTION x tolerance, no more."""
    tol, n = 0.005, 10
    per_rev = factor * DRIFT_FRACTION * tol / (n - 1)
    speeds = 2000.0 * (1.0 + per_rev * np.arange(200))
    steps, _ = find_steps(speeds, tolerance=tol, min_cycles=n)
    if factor > 1:
        assert steps == []
    else:
        assert steps and all(s.kept.size >= n for s in steps)


@pytest.mark.parametrize("seed", range(6))
def test_invariants_on_random_speed_programmes(seed):
    """Whatever the speeds: every step meets the definition, and steps and transitions
    partition the revolutions."""
    rng = np.random.default_rng(seed)
    pieces = []
    for _ in range(8):
        level = rng.uniform(500, 3000)
        kind = rng.integers(3)
        n = int(rng.integers(3, 40))
        if kind == 0:
            pieces.append(level * (1 + rng.normal(0, 1e-3, n)))
        elif kind == 1:
            pieces.append(np.linspace(level, level * rng.uniform(0.8, 1.2), n))
        else:
            pieces.append(level * (1 + rng.uniform(-0.01, 0.01, n)))
    speeds = np.concatenate(pieces)
    tol, n_min = 0.005, 6
    steps, transitions = find_steps(speeds, tolerance=tol, min_cycles=n_min)
    used = np.concatenate([s.cycles for s in steps] + [transitions])
    assert np.array_equal(np.sort(used), np.arange(speeds.size))
    for step in steps:
        kept = speeds[step.kept]
        med = np.median(kept)
        assert step.nominal_rpm == pytest.approx(med)
        assert kept.size >= n_min
        assert np.all(np.abs(kept - med) <= tol * med * (1 + 1e-12))
        slope = np.polyfit(step.kept, kept, 1)[0]
        span = step.kept[-1] - step.kept[0]
        assert abs(slope) * span <= DRIFT_FRACTION * tol * med * (1 + 1e-9)
        assert np.array_equal(np.sort(np.r_[step.kept, step.dropped]), step.cycles)
