"""Figures for reports: each function takes computed results and returns a matplotlib Figure.

Nothing here computes a model quantity; every input comes from the identification and
prediction layers. Axes carry units, cam angle is in degrees, speeds say camshaft or engine.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

LABELS = {
    "valve_lift_mm": "valve lift [mm]",
    "tappet_disp_mm": "tappet displacement [mm]",
    "valve_velocity_m_s": "valve velocity [m/s]",
    "valve_accel_m_s2": "valve acceleration [m/s²]",
    "force_cam_N": "cam contact force [N]",
    "force_valve_N": "valve contact force [N]",
    "force_tappet_N": "tappet contact force [N]",
    "force_seat_N": "seat force [N]",
}
CAM_ANGLE = "cam angle [deg]"


def _band(ax, x, bands: pd.DataFrame, q: str, color: str, label: str) -> None:
    ax.fill_between(
        x, bands[f"{q}_q05"], bands[f"{q}_q95"], color=color, alpha=0.2, label=f"{label} 90 %"
    )
    ax.fill_between(
        x, bands[f"{q}_q25"], bands[f"{q}_q75"], color=color, alpha=0.4, label=f"{label} 50 %"
    )
    ax.plot(x, bands[f"{q}_median"], color=color, lw=1.2, label=f"{label} median")


def record_fit(
    angle_deg: np.ndarray, measured: Mapping[str, np.ndarray], bands: pd.DataFrame, title: str
) -> Figure:
    """Measured channels with the posterior-predictive model bands (at the record's angles)."""
    channels = list(measured)
    fig, axes = plt.subplots(
        len(channels), 1, figsize=(8, 2.8 * len(channels)), sharex=True, squeeze=False
    )
    for ax, ch in zip(axes[:, 0], channels, strict=True):
        ax.plot(angle_deg, measured[ch], ".", ms=2, color="0.3", label="record")
        _band(ax, bands["cam_angle_deg"], bands, ch, "C0", "model")
        ax.set_ylabel(LABELS.get(ch, ch))
        ax.grid(alpha=0.3)
    axes[0, 0].set_title(title)
    axes[0, 0].legend(fontsize=7, ncol=2, loc="upper right")
    axes[-1, 0].set_xlabel(CAM_ANGLE)
    fig.tight_layout()
    return fig


def residuals(angle_deg: np.ndarray, resid: Mapping[str, np.ndarray], title: str) -> Figure:
    """Residuals (record minus best-fit model) over cam angle, in micrometres."""
    fig, axes = plt.subplots(
        len(resid), 1, figsize=(8, 2.2 * len(resid)), sharex=True, squeeze=False
    )
    for ax, (ch, r) in zip(axes[:, 0], resid.items(), strict=True):
        scale = 1e3 if ch.endswith("_mm") else 1.0
        unit = "µm" if ch.endswith("_mm") else "m/s"
        ax.plot(angle_deg, r * scale, ".", ms=2, color="C3")
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_ylabel(f"{ch.split('_mm')[0].replace('_', ' ')} residual [{unit}]")
        ax.grid(alpha=0.3)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel(CAM_ANGLE)
    fig.tight_layout()
    return fig


def correlation(names: Sequence[str], corr: np.ndarray) -> Figure:
    """Correlation matrix of the least-squares estimate."""
    k = len(names)
    fig, ax = plt.subplots(figsize=(1.0 + 0.8 * k, 0.8 + 0.7 * k))
    im = ax.imshow(np.asarray(corr, dtype=float), vmin=-1, vmax=1, cmap="RdBu_r")
    ax.set_xticks(range(k), names, rotation=45, ha="right")
    ax.set_yticks(range(k), names)
    for i in range(k):
        for j in range(k):
            ax.text(j, i, f"{corr[i][j]:.2f}", ha="center", va="center", fontsize=7)
    fig.colorbar(im, ax=ax, label="correlation coefficient")
    ax.set_title("parameter correlation (least squares)")
    fig.tight_layout()
    return fig


def corner_plot(
    samples: np.ndarray, names: Sequence[str], truths: Sequence[float] | None = None
) -> Figure:
    """Pairwise posterior marginals (the ``corner`` package)."""
    import corner

    fig = corner.corner(
        samples,
        labels=list(names),
        truths=truths,
        quantiles=[0.05, 0.5, 0.95],
        show_titles=True,
        title_fmt=".3g",
        title_kwargs={"fontsize": 8},
    )
    return fig


def traces(chain: np.ndarray, names: Sequence[str], burn_in: int) -> Figure:
    """Walker traces per parameter; the burn-in discarded is shaded."""
    steps, _, k = chain.shape
    fig, axes = plt.subplots(k, 1, figsize=(8, 1.6 * k), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        ax.plot(np.arange(steps), chain[:, :, i], lw=0.4, alpha=0.5, color="C0")
        ax.axvspan(0, burn_in, color="0.85")
        ax.set_ylabel(names[i])
    axes[-1, 0].set_xlabel("MCMC step")
    axes[0, 0].set_title("walker traces (grey: burn-in, discarded)")
    fig.tight_layout()
    return fig


def kinematics(kin: pd.DataFrame) -> Figure:
    """Rocker and transmission ratios, kinematic valve lift and cam contact position over cam
    angle."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    x = kin["cam_angle_deg"]
    axes[0].plot(x, kin["rocker_ratio"], color="C2", label="rocker ratio (geometric)")
    axes[0].plot(x, kin["rocker_ratio_paper"], color="C2", ls=":", label="paper's definition")
    axes[0].plot(x, kin["transmission_ratio"], color="C3", label="transmission (virtual work)")
    axes[0].set_ylabel("ratio [-]")
    axes[0].legend(fontsize=8)
    axes[1].plot(x, kin["kinematic_valve_lift_mm"], color="C0", label="valve (kinematic)")
    axes[1].plot(x, kin["cam_lift_mm"], color="C1", label="cam (flat follower)")
    axes[1].set_ylabel("lift [mm]")
    axes[1].legend(fontsize=8)
    axes[2].plot(x, kin["contact_x_mm"], color="C4")
    axes[2].set_ylabel("cam contact x [mm]")
    axes[2].set_xlabel(CAM_ANGLE)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_title("kinematics (rigid train, fixed pivot)")
    fig.tight_layout()
    return fig


def forces(bands: pd.DataFrame, cam_rpm: float) -> Figure:
    """Contact forces with posterior bands at one camshaft speed."""
    names = ("force_cam_N", "force_valve_N", "force_tappet_N", "force_seat_N")
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 8), sharex=True)
    for ax, q in zip(axes, names, strict=True):
        _band(ax, bands["cam_angle_deg"], bands, q, "C1", "model")
        ax.set_ylabel(LABELS[q])
        ax.grid(alpha=0.3)
    axes[0].set_title(
        f"contact forces at {cam_rpm:.0f} camshaft rpm ({2 * cam_rpm:.0f} engine rpm)"
    )
    axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel(CAM_ANGLE)
    fig.tight_layout()
    return fig


def derived(derived_by_speed: Mapping[float, pd.DataFrame]) -> Figure:
    """Posterior distributions of derived quantities at each speed."""
    cols = (
        "peak_valve_lift_mm",
        "seating_velocity_m_s",
        "min_force_cam_lift_N",
        "max_tappet_disp_mm",
    )
    labels = (
        "peak valve lift [mm]",
        "seating velocity [m/s]",
        "min cam force during lift [N]",
        "max tappet travel [mm]",
    )
    fig, axes = plt.subplots(2, 2, figsize=(9, 6))
    for ax, col, label in zip(axes.ravel(), cols, labels, strict=True):
        for speed, frame in derived_by_speed.items():
            ax.hist(frame[col].astype(float), bins=20, alpha=0.5, label=f"{speed:.0f} camshaft rpm")
        ax.set_xlabel(label)
        ax.set_ylabel("draws")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("derived quantities: posterior-predictive distributions")
    fig.tight_layout()
    return fig


def sweep_margin(table: pd.DataFrame, no_follow: np.ndarray) -> Figure:
    """No-follow margin over speed (min cam force during lift) and the no-follow speed."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 6.5))
    x = table["cam_rpm"]
    ax = axes[0]
    ax.fill_between(
        x,
        table["min_force_cam_lift_N_q05"],
        table["min_force_cam_lift_N_q95"],
        alpha=0.3,
        color="C0",
        label="90 % band",
    )
    ax.plot(x, table["min_force_cam_lift_N_median"], "o-", color="C0", label="median")
    ax.set_xlabel("camshaft speed [rpm]")
    ax.set_ylabel("min cam force during lift [N]")
    ax2 = ax.twinx()
    ax2.plot(x, table["jump_probability"], "s--", color="C3", label="P(jump)")
    ax2.set_ylabel("probability of jump", color="C3")
    ax2.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(alpha=0.3)
    finite = no_follow[np.isfinite(no_follow)]
    if finite.size:
        axes[1].hist(finite, bins=20, color="C3", alpha=0.7)
    axes[1].set_xlabel("no-follow (jump) camshaft speed [rpm]")
    axes[1].set_ylabel("draws")
    axes[1].set_title(f"{finite.size} of {no_follow.size} draws jump within the sweep range")
    fig.tight_layout()
    return fig
