"""The cycle model separates offset, gain, phase, angle noise and sensor noise it was given."""

from __future__ import annotations

import numpy as np
import pytest

from valveid.io.rig.statistics import cycle_statistics

STEP = 0.5
GRID = np.arange(0.0, 360.0, STEP)


def bump(phi):
    x = ((phi - 180.0 + 180.0) % 360.0 - 180.0) / 65.0
    return np.where(np.abs(x) < 1, 9.0 * np.clip(1 - x**2, 0, None) ** 3, 0.0)


def cycles(n=60, offset=0.002, gain=0.004, phase=0.08, angle_noise=0.0, noise=0.004, seed=0):
    rng = np.random.default_rng(seed)
    o = rng.normal(0, offset, n)
    g = rng.normal(0, gain, n)
    p = rng.normal(0, phase, n)
    a = p[:, None] + rng.normal(0, angle_noise, (n, GRID.size))
    factor = rng.uniform(0.5, 1.0, (n, GRID.size))  # the share of noise variance each keeps
    y = o[:, None] + (1 + g[:, None]) * bump(GRID + a)
    y += rng.normal(0, 1, y.shape) * noise * np.sqrt(factor)
    return y, factor, o, g, p


def test_offset_gain_and_phase_recovered_cycle_by_cycle():
    y, factor, o, g, p = cycles()
    model = cycle_statistics(y, STEP, factor).model
    np.testing.assert_allclose(model.offset, o - o.mean(), atol=6e-4)
    np.testing.assert_allclose(model.gain, g - g.mean(), atol=2e-4)
    np.testing.assert_allclose(model.phase_deg, p - p.mean(), atol=5e-3)
    assert model.sensor_noise == pytest.approx(0.004, rel=0.03)
    assert model.angle_noise_deg < 0.003


def test_angle_noise_within_a_cycle_is_told_from_sensor_noise():
    y, factor, *_ = cycles(angle_noise=0.03)
    stats = cycle_statistics(y, STEP, factor)
    assert stats.model.angle_noise_deg == pytest.approx(0.03, rel=0.1)
    assert stats.model.sensor_noise == pytest.approx(0.004, rel=0.05)
    # the single spread mixes everything: on the flanks the angle noise dominates it
    assert np.max(stats.std) > 3 * 0.004


def test_no_event_no_model():
    rng = np.random.default_rng(1)
    stats = cycle_statistics(rng.normal(0, 0.004, (30, GRID.size)), STEP)
    assert stats.model is None
    assert stats.spread == pytest.approx(0.004, rel=0.05)
    assert stats.mean_stderr == pytest.approx(stats.spread / np.sqrt(30))
