"""What the no-follow interval follows: the rank correlation of each parameter's posterior draws
with the draws' no-follow speeds, and the verdict's word on it.

The no-follow speed is a prediction beyond the measured speeds. Where its spread over the draws
follows a parameter that the records hardly constrain (on rig A the cam and valve dampings), the
interval shows that parameter's prior box as much as the data, and the verdict says so.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from valveid.identification.predict import NoFollow
from valveid.identification.report_data import DRIVER_RHO, NoFollowMargin, rank_correlations
from valveid.reporting.verdict import _drivers_text


def test_rank_correlations_are_spearmans_with_censored_draws_at_the_ends():
    """Known answers: a column rising with the speed +1, one falling -1, an independent one near
    0; draws above the sweep (+inf) rank at the top; a constant column and speeds without
    spread are left out."""
    rng = np.random.default_rng(5)
    speed = rng.uniform(3300.0, 3500.0, 400)
    speed[:20] = np.inf  # follow over the whole sweep
    rising = np.where(np.isinf(speed), 5000.0, speed) / 1000.0
    draws = np.column_stack([rising, -rising, rng.normal(size=400), np.full(400, 0.65)])
    rho = rank_correlations(["a", "b", "c", "d"], draws, speed)
    assert rho["a"] == pytest.approx(1.0) and rho["b"] == pytest.approx(-1.0)
    assert abs(rho["c"]) < 3.0 / np.sqrt(399)  # three standard errors of zero correlation
    assert "d" not in rho
    assert rank_correlations(["a"], draws[:, :1], np.full(400, np.inf)) == {}


def margin(rank_correlation: dict[str, float], draws: int = 200) -> NoFollowMargin:
    lower = np.full(draws, 3400.0)
    follows = NoFollow(lower, lower + 10.0, (1000.0, 4200.0), 10.0)
    return NoFollowMargin(follows, 3000.0, "the highest measured speed", rank_correlation)


TABLE = pd.DataFrame(
    {
        "parameter": ["alpha", "c_cam", "c_valve"],
        "identifiability": ["identifiable", "poorly identified", "not identifiable"],
    }
)


def test_the_verdict_names_what_the_no_follow_speed_follows_and_whether_it_is_constrained():
    """Parameters at or above DRIVER_RHO in size (and three standard errors of none), strongest
    first; the weak ones are said to leave the interval on their prior box; none above: nothing
    is added."""
    text = _drivers_text(margin({"alpha": 0.1, "c_cam": -0.45, "c_valve": 0.8}), TABLE)
    assert text == (
        " It follows c_valve (rank correlation +0.80), c_cam (-0.45); the records hardly"
        " constrain c_valve, c_cam: the interval leans on their prior box."
    )
    text = _drivers_text(margin({"alpha": 0.5, "c_cam": 0.1}), TABLE)
    assert text == " It follows alpha (rank correlation +0.50)."
    assert _drivers_text(margin({"alpha": 0.9 * DRIVER_RHO}), TABLE) == ""
    # from 4 draws a rank correlation of 0.8 is within three standard errors of none
    assert _drivers_text(margin({"c_valve": 0.8}, draws=4), TABLE) == ""
    assert margin({"c_valve": 0.8}).to_dict()["rank_correlation"] == {"c_valve": 0.8}
