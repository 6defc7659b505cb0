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

from valveid.identification.identifiability import WEAK
from valveid.identification.predict import DRIVER_RHO, NoFollow
from valveid.identification.report_data import NoFollowMargin
from valveid.reporting.verdict import _drivers_text


def brackets(speed: np.ndarray, last: float = 4200.0) -> NoFollow:
    """Brackets 10 rev/min wide around ``speed``; ``+inf``: follows over the whole sweep."""
    above = np.isinf(speed)
    lower = np.where(above, last, speed - 5.0)
    return NoFollow(lower, np.where(above, np.inf, speed + 5.0), (1000.0, last), 10.0)


def test_rank_correlations_are_spearmans_with_censored_draws_at_the_ends():
    """Known answers: a column rising with the speed +1, one falling -1, an independent one near
    0; draws above the sweep (+inf) rank at the top; a constant column, a name outside the
    registry (a nuisance term) and speeds without spread are left out."""
    rng = np.random.default_rng(5)
    speed = rng.uniform(3300.0, 3500.0, 400)
    speed[:20] = np.inf  # follow over the whole sweep
    rising = np.where(np.isinf(speed), 5000.0, speed) / 1000.0
    draws = np.column_stack([rising, -rising, rng.normal(size=400), np.full(400, 0.65), rising])
    names = ["c_cam", "c_valve", "c_tappet", "alpha", "phase_shared"]
    rho = brackets(speed).rank_correlations(names, draws)
    assert rho["c_cam"] == pytest.approx(1.0) and rho["c_valve"] == pytest.approx(-1.0)
    assert abs(rho["c_tappet"]) < 3.0 / np.sqrt(399)  # three standard errors of none
    assert set(rho) == {"c_cam", "c_valve", "c_tappet"}
    assert brackets(np.full(400, np.inf)).rank_correlations(names[:1], draws[:, :1]) == {}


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


def test_predict_sweep_names_what_the_no_follow_speed_follows(demo, monkeypatch, capsys, tmp_path):
    """``valveid predict --sweep`` prints the verdict's sentence under the interval, from its
    own draws and the fit's identifiability verdicts (the sweep stood in for by speeds that
    rise with c_valve's draws, so the known answer is +1), and nothing where no parameter's
    correlation reaches the threshold."""
    from valveid import cli
    from valveid.identification import predict
    from valveid.identification.posterior import Posterior

    post = Posterior.load(demo["posterior"])
    column = post.names.index("c_valve")
    follows = {"c_valve": True}

    def sweep(valvetrain, names, draws, speeds, *, fixed=None):
        speed = 3000.0 + draws[:, column] if follows["c_valve"] else np.full(len(draws), 3400.0)
        return pd.DataFrame({"cam_rpm": speeds}), brackets(speed)

    monkeypatch.setattr(predict, "predict_sweep", sweep)
    argv = ["predict", str(demo["posterior"]), "--sweep", "2000:3000:500", "--draws", "150"]
    assert cli.main([*argv, "-o", str(tmp_path / "a.csv")]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    weak = post.fit_result().verdicts["c_valve"] in WEAK
    assert lines[-1].startswith("It follows c_valve (rank correlation +1.00)")
    assert ("the records hardly constrain c_valve" in lines[-1]) == weak
    follows["c_valve"] = False
    assert cli.main([*argv, "-o", str(tmp_path / "b.csv")]) == 0
    out = capsys.readouterr().out
    assert "no-follow camshaft speed" in out and "It follows" not in out
