"""Events come from the solver's located contact switches, not from the output grid.

A bounce is a re-lift of the valve off its seat above a threshold, a separation a contact gap
above a threshold (:class:`valveid.dynamics.events.EventThresholds`); both are measured by the
solver between its steps, so counts and angles are the same whatever output step or angles
are asked for.
"""

from __future__ import annotations

import numpy as np
import pytest

from valveid.dynamics.events import EventThresholds
from valveid.valvetrain import Valvetrain


def event_summary(events) -> dict:
    intervals = {
        "bounces": events.bounces,
        "jump": events.jump,
        **{f"separation_{k}": v for k, v in events.separation.items()},
    }
    out = {k: [(i.start_deg, i.end_deg, i.peak_gap_m) for i in v] for k, v in intervals.items()}
    out["seating"] = (events.seating_angle_deg, events.seating_velocity_m_s)
    out["lift"] = (events.valve_open.start_deg, events.valve_open.end_deg)
    out["below"] = dict(events.below_threshold)
    return out


@pytest.mark.parametrize("cam_rpm", [1250.0, 3000.0, 4000.0])
def test_events_do_not_depend_on_the_output_step(default_vt, cam_rpm):
    """0.5, 0.25 and 0.02 deg output steps and 200 random angles give the same events to the
    last bit: counts, angles, gaps, the seating angle and velocity. (On the output grid, a
    1250 rpm revolution once had no bounce at 0.25 deg and one at 0.02 deg.)"""
    rng = np.random.default_rng(3)
    runs = [default_vt.simulate(cam_rpm, step_deg=s) for s in (0.5, 0.25, 0.02)]
    runs.append(default_vt.simulate(cam_rpm, angles_deg=np.sort(rng.uniform(-180, 180, 200))))
    first = event_summary(runs[0].events)
    for res in runs[1:]:
        assert event_summary(res.events) == first
    if cam_rpm == 4000.0:  # beyond the no-follow speed there is something to compare
        assert first["jump"] and first["bounces"] and first["separation_valve"]


def train_with_thresholds(tmp_path, bounce_um: float, gap_um: float) -> Valvetrain:
    from valveid.config import template

    text = template().replace("bounce_lift_um = 2.0", f"bounce_lift_um = {bounce_um!r}")
    text = text.replace("separation_gap_um = 1.0", f"separation_gap_um = {gap_um!r}")
    path = tmp_path / f"train_{bounce_um}_{gap_um}.toml"
    path.write_text(text)
    return Valvetrain.from_toml(path)


def test_thresholds_decide_what_counts(default_vt, tmp_path):
    """With the thresholds at a picometre, every interval without force counts (the seat's
    ringing at its preload and the brief unloading of the contacts after seating); the default
    thresholds count only those whose gap exceeds them, and report the rest as below threshold.
    Each counted interval's gap exceeds its threshold."""
    assert default_vt.forward_model.thresholds == EventThresholds(2e-6, 1e-6)
    base = default_vt.simulate(4000.0).events
    every = train_with_thresholds(tmp_path, 1e-6, 1e-6).simulate(4000.0).events
    assert all(i.peak_gap_m > 2e-6 for i in base.bounces)
    for k, v in base.separation.items():
        assert all(i.peak_gap_m > 1e-6 for i in v), k
        assert len(every.separation[k]) == len(v) + base.below_threshold[k], k
    assert every.bounce_count == base.bounce_count + base.below_threshold["seat"]
    assert sum(base.below_threshold.values()) > 0  # the thresholds matter at this speed


def test_thresholds_come_from_the_valve_train_file(tmp_path):
    """``[events]`` in the valve-train file sets the thresholds, in micrometres."""
    vt = train_with_thresholds(tmp_path, 5.0, 0.5)
    assert vt.forward_model.thresholds.bounce_lift_m == pytest.approx(5e-6)
    assert vt.forward_model.thresholds.separation_gap_m == pytest.approx(0.5e-6)
