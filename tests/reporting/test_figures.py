"""Figure functions draw on axes they are given (``ax=``) and refuse the wrong number of axes."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from valveid.identification.predict import BAND_QUANTITIES  # noqa: E402
from valveid.reporting import figures  # noqa: E402

ANGLE = np.arange(-180.0, 180.0, 10.0)


def _bands() -> pd.DataFrame:
    out = {"cam_angle_deg": ANGLE}
    for q in BAND_QUANTITIES:
        base = np.sin(np.radians(ANGLE))
        for tag, shift in (
            ("median", 0.0),
            ("q05", -0.2),
            ("q25", -0.1),
            ("q75", 0.1),
            ("q95", 0.2),
        ):
            out[f"{q}_{tag}"] = base + shift
    return pd.DataFrame(out)


def _sweep() -> pd.DataFrame:
    speeds = np.array([2000.0, 3000.0])
    out = {"cam_rpm": speeds, "jump_probability": [0.0, 0.5]}
    for tag, v in (("q05", 10.0), ("median", 20.0), ("q95", 30.0)):
        out[f"min_force_cam_lift_N_{tag}"] = [v, v - 10.0]
    return pd.DataFrame(out)


def _derived() -> pd.DataFrame:
    rng = np.random.default_rng(0)
    cols = (
        "peak_valve_lift_mm",
        "seating_velocity_m_s",
        "min_force_cam_lift_N",
        "max_tappet_disp_mm",
    )
    return pd.DataFrame({c: rng.normal(size=20) for c in cols})


def _kinematics() -> pd.DataFrame:
    cols = (
        "rocker_ratio",
        "rocker_ratio_paper",
        "transmission_ratio",
        "kinematic_valve_lift_mm",
        "cam_lift_mm",
        "contact_x_mm",
    )
    return pd.DataFrame({"cam_angle_deg": ANGLE, **{c: np.cos(np.radians(ANGLE)) for c in cols}})


CASES = {
    "record_fit": (
        2,
        lambda ax: figures.record_fit(
            ANGLE, {"valve_lift_mm": ANGLE * 0, "tappet_disp_mm": ANGLE * 0}, _bands(), "t", ax=ax
        ),
    ),
    "residuals": (1, lambda ax: figures.residuals(ANGLE, {"valve_lift_mm": ANGLE * 0}, "t", ax=ax)),
    "correlation": (1, lambda ax: figures.correlation(["a", "b"], np.eye(2), ax=ax)),
    "traces": (2, lambda ax: figures.traces(np.zeros((5, 4, 2)), ["a", "b"], 1, ax=ax)),
    "kinematics": (3, lambda ax: figures.kinematics(_kinematics(), ax=ax)),
    "forces": (4, lambda ax: figures.forces(_bands(), 3000.0, ax=ax)),
    "derived": (
        2,
        lambda ax: figures.derived(
            {2400.0: _derived(), 3000.0: _derived()}, "seating_velocity_m_s", ax=ax
        ),
    ),
    "sweep_margin": (
        2,
        lambda ax: figures.sweep_margin(
            _sweep(),
            np.array([2500.0, np.nan]),
            resolution_rpm=10.0,
            reference_cam_rpm=2000.0,
            ax=ax,
        ),
    ),
}


@pytest.mark.parametrize("name", CASES)
def test_a_figure_draws_on_the_axes_it_is_given(name):
    panels, draw = CASES[name]
    own = draw(None)
    assert len(own.axes) >= panels
    fig, axes = plt.subplots(1, panels + 1, squeeze=False)
    mine = axes[0, 1:]  # leave the first panel of the user's figure alone
    assert draw(mine[0] if panels == 1 else mine) is fig
    assert all(a.has_data() or a.images for a in mine), name
    assert not axes[0, 0].has_data()
    with pytest.raises(ValueError, match=f"{panels} panel"):
        draw(axes[0, : panels + 1])
    plt.close("all")


def test_the_corner_plot_takes_a_figure_of_its_own_layout():
    samples = np.random.default_rng(1).normal(size=(200, 2))
    fig, axes = plt.subplots(2, 2)
    assert figures.corner_plot(samples, ["a", "b"], ax=axes) is fig
    assert axes[1, 0].has_data()
    with pytest.raises(ValueError, match="4 panel"):
        figures.corner_plot(samples, ["a", "b"], ax=axes[0])
    plt.close("all")
