"""Pulses to cam angle, revolutions and statistics on small arrays with exact answers."""

from __future__ import annotations

import numpy as np
import pytest

from valveid.errors import InputFileError
from valveid.io.rig.angle import encoder_angle, trigger_angle
from valveid.io.rig.cycles import split_cycles
from valveid.io.rig.edges import counter_edges, rising_edges
from valveid.io.rig.statistics import cycle_statistics, resample_cycles, sensor_noise


def test_rising_edges_interpolate_the_level_crossing():
    t = np.arange(10.0)
    v = np.array([0, 0, 1, 1, 0, 0, 0.25, 0.75, 1, 0], dtype=float)
    np.testing.assert_allclose(rising_edges(t, v), [1.5, 6.5])
    np.testing.assert_allclose(rising_edges(t, v, threshold=0.25), [1.25, 6.0])


def test_rising_edges_constant_channel_is_an_error():
    with pytest.raises(InputFileError, match="'Z' is constant"):
        rising_edges(np.arange(5.0), np.zeros(5), path="f.mf4", channel="Z")


def test_counter_edges_spread_jumps_evenly():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(counter_edges(t, np.array([5, 6, 6, 8])), [0.5, 2.25, 2.75])
    with pytest.raises(InputFileError, match="decreases at t = 2 s"):
        counter_edges(t, np.array([0, 1, 0, 2]), path="f.tdms")


def test_encoder_angle_counts_from_the_index():
    edges = np.arange(0.0, 30.0)  # one edge per second, 10 per revolution
    base = encoder_angle(
        edges, np.array([3.1, 13.0, 22.9]), pulses_per_rev=10, angle_at_index_deg=20.0
    )
    np.testing.assert_allclose(base.knot_time_s[[0, -1]], [3.0, 23.0])
    np.testing.assert_allclose(base.angle_at(np.array([3.0, 3.5, 13.0])), [20.0, 38.0, 380.0])
    assert np.isnan(base.angle_at(np.array([1.0]))[0])
    crank = encoder_angle(edges, np.array([3.0, 13.0]), pulses_per_rev=10, encoder_on="crankshaft")
    assert crank.deg_per_pulse == 18.0


def test_encoder_angle_detects_missing_pulses_and_no_index():
    edges = np.delete(np.arange(0.0, 30.0), 15)
    with pytest.raises(InputFileError, match="9 pulses between the index pulses") as info:
        encoder_angle(
            edges,
            np.array([3.0, 13.0, 23.0]),
            pulses_per_rev=10,
            path="r.mf4",
            channel="ENC_A",
            index_channel="ENC_Z",
        )
    assert "ENC_A" in str(info.value) and "ENC_Z" in str(info.value)
    with pytest.raises(InputFileError, match="'ENC_Z': no index pulse"):
        encoder_angle(edges, np.empty(0), pulses_per_rev=10, index_channel="ENC_Z")


def test_split_cycles_speeds_and_variation():
    # 36 pulses/rev; revolution k takes (1 + k/10) s; speed constant within each revolution
    durations = 1.0 + np.arange(4) / 10.0
    times = np.concatenate(
        [
            t0 + d * np.arange(36) / 36
            for t0, d in zip(np.r_[0, np.cumsum(durations)[:-1]], durations, strict=True)
        ]
    )
    times = np.r_[times, durations.sum()]
    base = encoder_angle(times, times[::36], pulses_per_rev=36, angle_at_index_deg=-180.0)
    cycles = split_cycles(base, grid_start_deg=-180.0)
    np.testing.assert_allclose(cycles.cam_rpm, 60.0 / durations)
    np.testing.assert_allclose(cycles.speed_variation, 0.0, atol=1e-9)
    shifted = split_cycles(base, grid_start_deg=0.0)  # half a revolution later: 3 cycles
    assert len(shifted) == 3


def test_resample_and_statistics_of_a_linear_signal():
    base = trigger_angle(np.array([0.0, 1.0, 2.0, 3.0]), angle_at_index_deg=0.0)
    t = np.linspace(0.0, 3.0, 3001)
    matrix, factor = resample_cycles(
        base, t, 2.0 * ((t * 360.0) % 360.0), np.array([0.0, 360.0]), np.arange(0.0, 360.0, 45.0)
    )
    np.testing.assert_allclose(matrix, [2.0 * np.arange(0.0, 360.0, 45.0)] * 2, atol=1e-9)
    # grid times 0.125 s apart on samples 1 ms apart: every grid point lands on a sample
    np.testing.assert_allclose(factor, 1.0, atol=1e-9)
    stats = cycle_statistics(np.array([[0.0, 1.0], [2.0, 3.0]]), 180.0)
    np.testing.assert_allclose(stats.mean, [1.0, 2.0])
    assert stats.spread == pytest.approx(np.sqrt(2.0)) and stats.n_cycles == 2
    assert stats.mean_stderr == pytest.approx(1.0) and stats.model is None


def test_sensor_noise_of_white_noise_on_a_smooth_signal():
    rng = np.random.default_rng(3)
    x = np.linspace(0, 1, 20_000)
    assert sensor_noise(np.sin(6 * x) + rng.normal(0, 0.1, x.size)) == pytest.approx(0.1, rel=0.05)
