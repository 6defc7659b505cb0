"""A trigger's angle between pulses follows the speed profile of the trigger periods."""

from __future__ import annotations

import numpy as np

from valveid.io.rig.angle import trigger_angle


def test_trigger_angle_follows_a_constant_acceleration():
    """Trigger periods shrink under acceleration; their speed profile makes the angle exact."""
    alpha, w0 = 20000.0, 6000.0  # deg/s^2, deg/s
    trig = (-w0 + np.sqrt(w0**2 + 2 * alpha * 360.0 * np.arange(12))) / alpha
    base = trigger_angle(trig, angle_at_index_deg=10.0)
    np.testing.assert_allclose(base.angle_at(trig), 10.0 + 360.0 * np.arange(12), atol=1e-9)
    t = np.linspace(trig[1], trig[-2], 5000)
    truth = 10.0 + w0 * t + 0.5 * alpha * t**2
    assert np.max(np.abs(base.angle_at(t) - truth)) < 0.01
    linear = np.interp(t, trig, 10.0 + 360.0 * np.arange(12))
    assert np.max(np.abs(linear - truth)) > 0.5  # what linear interpolation would give
