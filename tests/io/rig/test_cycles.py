"""Within-revolution speed and the trigger's speed profile, on pulse times with exact answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from valveid.io.rig.angle import encoder_angle, trigger_angle
from valveid.io.rig.cycles import interpolation_error_deg, split_cycles, step_speed

RPM = 2000.0
OMEGA = 6.0 * RPM  # deg/s


def rippled_times(theta, ripple):
    """Times at cam angles ``theta`` for a speed ``OMEGA (1 + sum a cos(k theta + p))``.

    ``t(theta) = integral dtheta / omega``, by a fine cumulative sum (exact enough here).
    """
    fine = np.linspace(theta.min(), theta.max(), 200 * theta.size + 1)
    rel = np.ones_like(fine)
    for k, a, p in ripple:
        rel += a * np.cos(k * np.radians(fine) + p)
    dt = np.diff(fine) / (OMEGA * 0.5 * (rel[1:] + rel[:-1]))
    return np.interp(theta, fine, np.r_[0.0, np.cumsum(dt)])


RIPPLE = [(2, 0.008, 0.5), (4, 0.004, 1.9)]


def true_peak(ripple):
    x = np.radians(np.linspace(0.0, 360.0, 36001))
    return float(np.max(np.abs(sum(a * np.cos(k * x + p) for k, a, p in ripple))))


@pytest.mark.parametrize("jitter_s", [0.0, 1e-6])
def test_encoder_speed_variation_is_the_ripple_not_the_edge_noise(jitter_s):
    rng = np.random.default_rng(2)
    theta = np.arange(0.0, 360.0 * 12 + 0.5, 1.0)
    t = rippled_times(theta, RIPPLE) + rng.normal(0.0, jitter_s, theta.size)
    base = encoder_angle(t, t[::360], pulses_per_rev=360)
    cycles = split_cycles(base, 0.0)
    variation, error = step_speed(cycles, np.arange(len(cycles)))
    assert variation == pytest.approx(true_peak(RIPPLE), rel=0.01)
    # 1 us of edge noise is 1.2 % of the ripple's speed change over one pulse: differences of
    # pulse times (10-degree windows) are off by far more than the smoothed estimate
    window = np.diff(t[::10]) / np.diff(theta[::10])
    crude = np.max(np.abs(window.mean() / window - 1.0))
    if jitter_s:
        assert crude > 1.2 * true_peak(RIPPLE)
    assert error < 1e-3  # a 1-degree encoder follows this ripple


def test_interpolation_error_for_a_trigger_is_the_ripple_angle():
    """Linear between once-per-revolution pulses misses ``w(phi) - w(phi_trigger)``."""
    u = np.linspace(0.0, 1.0, 1441)
    x = 2 * np.pi * u
    relative = 1.0 + 0.008 * np.cos(2 * x + 0.5)
    w = np.degrees(0.008 / 2 * np.sin(2 * x + 0.5))  # angle ahead of uniform rotation
    for phase in (0.0, 90.0, 200.0):
        expected = np.max(np.abs(w - np.interp(phase / 360.0, u, w)))
        got = interpolation_error_deg(relative, 360.0, phase)
        assert got == pytest.approx(expected, rel=0.02)
    assert interpolation_error_deg(relative, 1.0, 0.0) < 1e-4
    assert math.isnan(interpolation_error_deg(np.full(1441, np.nan), 360.0, 0.0))


def test_trigger_angle_follows_a_speed_channel():
    """A speed channel at 50 kHz resolves the ripple; the angle follows it between triggers."""
    theta_trig = 360.0 * np.arange(8)
    trig = rippled_times(theta_trig, RIPPLE)
    fine_theta = np.linspace(0.0, 360.0 * 7, 7 * 3600 + 1)
    fine_t = rippled_times(fine_theta, RIPPLE)
    t_speed = np.arange(0.0, trig[-1], 2e-5)
    theta_speed = np.interp(t_speed, fine_t, fine_theta)
    speed = 1.0 + sum(a * np.cos(k * np.radians(theta_speed) + p) for k, a, p in RIPPLE)
    base = trigger_angle(trig, speed_time_s=t_speed, speed=speed * 123.0, speed_name="N")
    assert base.profile == "speed channel 'N'"
    inside = (fine_t > trig[0]) & (fine_t < trig[-1])
    assert np.max(np.abs(base.angle_at(fine_t[inside]) - fine_theta[inside])) < 0.005
    plain = trigger_angle(trig)
    assert np.max(np.abs(plain.angle_at(fine_t[inside]) - fine_theta[inside])) > 0.3
    cycles = split_cycles(base, 0.0, speed_time_s=t_speed, speed=speed)
    variation, error = step_speed(cycles, np.arange(len(cycles)))
    assert variation == pytest.approx(true_peak(RIPPLE), rel=0.01)
    assert error < 0.01


def test_split_cycles_keeps_whole_revolutions_in_every_piece():
    t = np.arange(0.0, 3601.0) / 3600.0
    base = encoder_angle(t, t[::360], pulses_per_rev=360, angle_at_index_deg=47.0)
    cycles = split_cycles(base, 47.0, piece=3)
    assert len(cycles) == 10 and np.all(cycles.piece == 3)
    np.testing.assert_allclose(cycles.cam_rpm, 600.0)
    assert np.all(cycles.speed_variation < 1e-9)
