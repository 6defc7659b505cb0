"""Gaps and continuous spans on small time axes with exact answers."""

from __future__ import annotations

import numpy as np
import pytest

from valveid.io.rig.coverage import channel_gaps, continuous_spans, find_gaps
from valveid.io.rig.rigfile import ChannelData


def channel(name, t, group="g"):
    t = np.asarray(t, dtype=float)
    return ChannelData(name, t, np.zeros_like(t), "", group)


def test_a_missing_block_is_one_gap():
    t = np.arange(1000) * 1e-3
    keep = (t < 0.4) | (t > 0.4495)
    (gap,) = channel_gaps(channel("A", t[keep]))
    assert (gap.start_s, gap.end_s, gap.samples_missing) == (t[399], t[450], 50)
    assert gap.channels == ("channel 'A' (group 'g')",)
    assert gap.length_s == pytest.approx(0.051, abs=1e-12)
    assert "a gap of 51 ms at t = 0.399000 s (50 samples missing)" in gap.describe()


def test_clock_jitter_is_no_gap():
    rng = np.random.default_rng(0)
    t = np.arange(1000) * 1e-3 + rng.uniform(-2e-4, 2e-4, 1000)  # +-20 % timing jitter
    assert not channel_gaps(channel("A", t))


def test_the_tolerance_is_a_fraction_of_the_sample_interval():
    t = np.r_[np.arange(10.0), 10.3 + np.arange(10.0)]  # one step of 1.3 intervals
    assert not channel_gaps(channel("A", t), 0.5)
    assert len(channel_gaps(channel("A", t), 0.2)) == 1


def test_overlapping_gaps_of_two_channels_merge():
    a = channel("A", np.r_[np.arange(0.0, 5.0, 0.1), np.arange(6.0, 10.0, 0.1)], "fast")
    b = channel("B", np.r_[np.arange(0.0, 5.5, 0.5), np.arange(7.0, 10.01, 0.5)], "slow")
    (gap,) = find_gaps([a, b])
    assert gap.start_s == pytest.approx(4.9) and gap.end_s == pytest.approx(7.0)
    assert gap.channels == ("channel 'A' (group 'fast')", "channel 'B' (group 'slow')")


def test_continuous_spans_are_common_to_every_channel():
    a = channel("A", np.arange(0.0, 10.001, 0.01))
    b = channel("B", np.r_[np.arange(0.5, 4.0, 0.02), np.arange(4.5, 9.5, 0.02)])
    spans = continuous_spans([a, b])
    assert len(spans) == 2
    np.testing.assert_allclose(spans[0], (0.5, 3.98), atol=1e-9)
    np.testing.assert_allclose(spans[1], (4.5, 9.48), atol=1e-9)
    assert continuous_spans([a, channel("C", [20.0, 21.0])]) == []
