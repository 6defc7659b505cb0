"""Behaviour over camshaft speed: where the follower leaves the cam, and the tappet's travel."""

from __future__ import annotations

import numpy as np
import pytest

SWEEP_RPM = [2000.0, 2500.0, 3000.0, 3250.0, 3750.0, 4000.0, 4250.0]


@pytest.fixture(scope="module")
def sweep(default_vt):
    return default_vt.sweep(SWEEP_RPM)


def test_no_follow_speed_is_above_3000_camshaft_rpm(sweep):
    """The default train follows the cam to above 3000 camshaft rpm (6000 engine rpm) and jumps
    below 3750 (it is near 3480); bisection brackets the no-follow speed to its 10 rpm
    resolution."""
    assert sweep.no_follow_cam_rpm is not None
    assert 3000.0 < sweep.no_follow_cam_rpm <= 3750.0
    assert sweep.no_follow_cam_rpm - sweep.last_follow_cam_rpm <= sweep.resolution_rpm
    assert set(SWEEP_RPM) <= set(sweep.table["cam_rpm"])


def test_jump_appears_at_the_no_follow_speed_and_not_below(sweep):
    """Every speed below the no-follow speed has no jump; every speed at or above it jumps (the
    jump does not come and go with speed on this grid), with the cam force reaching zero and
    the follower lifting off the cam by more than the 1 um separation threshold during the lift
    event; below it, any unloading of the cam contact stays under that threshold."""
    table = sweep.table
    below = table[table["cam_rpm"] < sweep.no_follow_cam_rpm]
    above = table[table["cam_rpm"] >= sweep.no_follow_cam_rpm]
    assert len(below) >= 3 and len(above) >= 3
    assert not below["jump"].any()
    assert above["jump"].all()
    assert np.all(above["jump_deg"] > 0.0)
    assert np.all(above["min_force_cam_lift_N"] <= 0.0)
    assert np.all(above["cam_gap_lift_um"] > 1.0)
    assert np.all(below["cam_gap_lift_um"] <= 1.0)
    assert np.all(below["min_force_cam_lift_N"] >= 0.0)


def test_separation_grows_with_speed(sweep):
    """At and beyond the no-follow speed the follower is off the cam for longer the faster the
    camshaft turns."""
    table = sweep.table
    spans = table.loc[table["cam_rpm"] >= sweep.no_follow_cam_rpm, "jump_deg"].to_numpy()
    assert spans.size >= 3
    assert np.all(np.diff(spans) > 0.0)


def test_cam_force_margin_falls_towards_the_no_follow_speed(sweep):
    """Below the no-follow speed the smallest cam force of the lift event falls as speed rises
    (inertia grows with speed squared) until it is used up just below it (< 10 % of its
    2000 rpm value): the jump comes from a margin running out, not from a sudden switch."""
    table = sweep.table
    below = table[table["cam_rpm"] < sweep.no_follow_cam_rpm]
    margin = below["min_force_cam_lift_N"].to_numpy()
    positive = margin[margin > 0.0]
    assert positive.size >= 3 and np.all(np.diff(positive) < 0.0)
    assert np.all(np.diff(margin) <= 0.0)
    assert margin[-1] < 0.1 * margin[0]


@pytest.mark.parametrize("cam_rpm", [1000.0, 2000.0])
def test_tappet_travel_stays_near_a_tenth_of_a_millimetre(default_vt, cam_rpm):
    """Paper: the plunger moves at most about 0.1 mm, an order of magnitude below the cam lift
    (which is why the contact search holds the pivot fixed). max |Yt| <= 0.13 mm at moderate
    speed, and it does move (> 0.02 mm: the lash adjuster carries the follower's load)."""
    res = default_vt.simulate(cam_rpm, step_deg=0.25)
    assert res.success
    travel = res.frame["tappet_disp_mm"].abs().max()
    assert 0.02 < travel <= 0.13
    assert travel < 0.1 * res.frame["kinematic_valve_lift_mm"].max()
