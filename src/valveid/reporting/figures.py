"""Figures for reports: each function takes computed results and returns a matplotlib Figure.

Nothing here computes a model quantity; every input comes from the identification and
prediction layers. Axes carry units, cam angle is in degrees, speeds say camshaft or engine.

Every function takes ``ax=None``: by default it makes its own figure; given axes (one
:class:`~matplotlib.axes.Axes`, or as many as the figure has panels, in reading order) it
draws on them and returns their figure, so a figure can be one panel of the user's own.

A figure of its own is at most :data:`WIDTH_IN` wide, the width of a printed page's text, so
that a report prints it at its own size; drawn under :data:`REPORT_STYLE` no text in it is
smaller than 8 pt. Text that comes from the inputs (record names, parameter and channel names)
goes through :func:`plain`, so that a ``$`` in a file name is not read as mathtext.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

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
#: Width of a figure of its own, inches: the text width of an A4 page with 16 mm margins.
WIDTH_IN = 6.8
#: Matplotlib settings of the report's figures (``matplotlib.rc_context(REPORT_STYLE)``).
REPORT_STYLE = {
    "font.size": 9.0,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "legend.fontsize": 8.0,
    "figure.titlesize": 10.0,
    "savefig.facecolor": "white",
    "figure.max_open_warning": 0,  # a report holds its figures until its files are written
}

AxesArg = Axes | Sequence[Axes] | np.ndarray | None


def plain(text: str) -> str:
    r"""``text`` shown as it is: its dollar signs escaped, so matplotlib reads no mathtext.

    Examples
    --------
    >>> plain(r"$\frac{$.csv")
    '\\$\\frac{\\$.csv'
    """
    return str(text).replace("$", r"\$")


def _axes(ax: AxesArg, n: int, **subplots: Any) -> tuple[Figure, list[Axes], bool]:
    """The figure and ``n`` axes to draw on: the given ones, or a new figure's.

    Returns the figure, the axes in reading order, and whether the figure is new.

    Raises
    ------
    ValueError
        If ``ax`` holds another number of axes than the figure has panels.
    """
    if ax is None:
        fig, axes = plt.subplots(squeeze=False, **subplots)
        return fig, list(axes.ravel()), True
    axes = list(np.asarray(ax, dtype=object).ravel())
    if len(axes) != n:
        raise ValueError(f"this figure has {n} panel(s); ax holds {len(axes)} axes")
    return axes[0].figure, axes, False


def _band(ax, x, bands: pd.DataFrame, q: str, color: str, label: str) -> None:
    ax.fill_between(
        x, bands[f"{q}_q05"], bands[f"{q}_q95"], color=color, alpha=0.2, label=f"{label} 90 %"
    )
    ax.fill_between(
        x, bands[f"{q}_q25"], bands[f"{q}_q75"], color=color, alpha=0.4, label=f"{label} 50 %"
    )
    ax.plot(x, bands[f"{q}_median"], color=color, lw=1.2, label=f"{label} median")


def record_fit(
    angle_deg: np.ndarray,
    measured: Mapping[str, np.ndarray],
    bands: pd.DataFrame,
    title: str,
    *,
    ax: AxesArg = None,
) -> Figure:
    """Measured channels with the posterior-predictive model bands (at the record's angles).

    One panel per channel.
    """
    channels = list(measured)
    n = len(channels)
    fig, axes, new = _axes(ax, n, nrows=n, ncols=1, figsize=(WIDTH_IN, 2.4 * n), sharex=True)
    for a, ch in zip(axes, channels, strict=True):
        a.plot(angle_deg, measured[ch], ".", ms=2, color="0.3", label="record")
        _band(a, bands["cam_angle_deg"], bands, ch, "C0", "model")
        a.set_ylabel(plain(LABELS.get(ch, ch)))
        a.grid(alpha=0.3)
    axes[0].set_title(plain(title))
    axes[0].legend(ncol=2, loc="upper right")
    axes[-1].set_xlabel(CAM_ANGLE)
    if new:
        fig.tight_layout()
    return fig


def residuals(
    angle_deg: np.ndarray, resid: Mapping[str, np.ndarray], title: str, *, ax: AxesArg = None
) -> Figure:
    """Residuals (record minus best-fit model) over cam angle, in micrometres.

    One panel per channel.
    """
    n = len(resid)
    fig, axes, new = _axes(ax, n, nrows=n, ncols=1, figsize=(WIDTH_IN, 2.0 * n), sharex=True)
    for a, (ch, r) in zip(axes, resid.items(), strict=True):
        scale = 1e3 if ch.endswith("_mm") else 1.0
        unit = "µm" if ch.endswith("_mm") else "m/s"
        a.plot(angle_deg, r * scale, ".", ms=2, color="C3")
        a.axhline(0.0, color="0.5", lw=0.8)
        a.set_ylabel(plain(f"{ch.split('_mm')[0].replace('_', ' ')} residual [{unit}]"))
        a.grid(alpha=0.3)
    axes[0].set_title(plain(title))
    axes[-1].set_xlabel(CAM_ANGLE)
    if new:
        fig.tight_layout()
    return fig


def correlation(names: Sequence[str], corr: np.ndarray, *, ax: AxesArg = None) -> Figure:
    """Correlation matrix of the least-squares estimate (one panel)."""
    k = len(names)
    side = min(WIDTH_IN, 2.4 + 0.55 * k)
    fig, (a,), new = _axes(ax, 1, figsize=(side, side - 0.6))
    im = a.imshow(np.asarray(corr, dtype=float), vmin=-1, vmax=1, cmap="RdBu_r")
    labels = [plain(n) for n in names]
    a.set_xticks(range(k), labels, rotation=45, ha="right")
    a.set_yticks(range(k), labels)
    for i in range(k):
        for j in range(k):
            ink = "white" if abs(corr[i][j]) > 0.6 else "black"
            a.text(j, i, f"{corr[i][j]:.2f}", ha="center", va="center", fontsize=8, color=ink)
    fig.colorbar(im, ax=a, label="correlation coefficient", fraction=0.046, pad=0.04)
    a.set_title("parameter correlation (least squares)")
    if new:
        fig.tight_layout()
    return fig


def corner_plot(
    samples: np.ndarray,
    names: Sequence[str],
    truths: Sequence[float] | None = None,
    *,
    labels: Sequence[str] | None = None,
    ax: AxesArg = None,
) -> Figure:
    """Pairwise posterior marginals (the ``corner`` package), with the 5, 50 and 95 % quantiles
    marked on the diagonal.

    ``labels``: the axis labels (default the names), e.g. with units. ``ax``: the ``k x k``
    axes of a figure that has exactly those (``corner``'s layout). A figure of its own is
    square, at most :data:`WIDTH_IN`, its labels at 9 pt and at most three ticks an axis.
    """
    import corner

    k = len(names)
    fig = None if ax is None else _axes(ax, k * k)[0]
    if fig is not None and len(fig.axes) != k * k:
        raise ValueError(f"the corner plot needs a figure of exactly {k * k} axes")
    if fig is None:
        side = min(WIDTH_IN, 1.6 + 1.1 * k)
        fig = plt.figure(figsize=(side, side))
        fig.subplots(k, k)
        new = True
    else:
        new = False
    fig = corner.corner(
        samples,
        fig=fig,
        labels=[plain(n) for n in (labels or names)],
        truths=truths,
        quantiles=[0.05, 0.5, 0.95],
        max_n_ticks=3,
        label_kwargs={"fontsize": 9},
        labelpad=0.12 if k > 4 else 0.05,
    )
    for a in fig.axes:
        a.tick_params(labelsize=8)
    if new:
        side = 0.16 if k > 4 else 0.12
        fig.subplots_adjust(left=side, bottom=side, right=0.98, top=0.98)
    return fig


def traces(chain: np.ndarray, names: Sequence[str], burn_in: int, *, ax: AxesArg = None) -> Figure:
    """Walker traces per parameter (one panel each); the burn-in discarded is shaded."""
    steps, _, k = chain.shape
    height = min(8.8, 0.9 * k + 0.9)
    fig, axes, new = _axes(ax, k, nrows=k, ncols=1, figsize=(WIDTH_IN, height), sharex=True)
    for i, a in enumerate(axes):
        a.plot(np.arange(steps), chain[:, :, i], lw=0.4, alpha=0.5, color="C0")
        a.axvspan(0, burn_in, color="0.85")
        # the name inside its panel: stacked y labels of narrow panels run into each other
        a.text(
            0.005,
            0.93,
            plain(names[i]),
            transform=a.transAxes,
            va="top",
            ha="left",
            fontsize=8,
            bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.85, "pad": 1.5},
        )
        a.yaxis.set_major_locator(MaxNLocator(3))
    axes[-1].set_xlabel("MCMC step")
    axes[0].set_title("walker traces (grey: burn-in, discarded)")
    if new:
        fig.tight_layout()
    return fig


def kinematics(kin: pd.DataFrame, *, ax: AxesArg = None) -> Figure:
    """Rocker and transmission ratios, kinematic valve lift and cam contact position over cam
    angle (3 panels)."""
    fig, axes, new = _axes(ax, 3, nrows=3, ncols=1, figsize=(WIDTH_IN, 6.6), sharex=True)
    x = kin["cam_angle_deg"]
    axes[0].plot(x, kin["rocker_ratio"], color="C2", label="rocker ratio (geometric)")
    axes[0].plot(x, kin["rocker_ratio_paper"], color="C2", ls=":", label="paper's definition")
    axes[0].plot(x, kin["transmission_ratio"], color="C3", label="transmission (virtual work)")
    axes[0].set_ylabel("ratio [-]")
    axes[0].legend()
    axes[1].plot(x, kin["kinematic_valve_lift_mm"], color="C0", label="valve (kinematic)")
    axes[1].plot(x, kin["cam_lift_mm"], color="C1", label="cam (flat follower)")
    axes[1].set_ylabel("lift [mm]")
    axes[1].legend()
    axes[2].plot(x, kin["contact_x_mm"], color="C4")
    axes[2].set_ylabel("cam contact x [mm]")
    axes[2].set_xlabel(CAM_ANGLE)
    for a in axes:
        a.grid(alpha=0.3)
    axes[0].set_title("kinematics (rigid train, fixed pivot)")
    if new:
        fig.tight_layout()
    return fig


def forces(bands: pd.DataFrame, cam_rpm: float, *, ax: AxesArg = None) -> Figure:
    """Contact forces with posterior bands at one camshaft speed (4 panels)."""
    names = ("force_cam_N", "force_valve_N", "force_tappet_N", "force_seat_N")
    fig, axes, new = _axes(
        ax, len(names), nrows=len(names), ncols=1, figsize=(WIDTH_IN, 7.6), sharex=True
    )
    for a, q in zip(axes, names, strict=True):
        _band(a, bands["cam_angle_deg"], bands, q, "C1", "model")
        a.set_ylabel(LABELS[q])
        a.grid(alpha=0.3)
    axes[0].set_title(
        f"contact forces at {cam_rpm:.0f} camshaft rpm ({2 * cam_rpm:.0f} engine rpm)"
    )
    axes[0].legend(ncol=3)
    axes[-1].set_xlabel(CAM_ANGLE)
    if new:
        fig.tight_layout()
    return fig


#: Labels of the derived quantities (columns of a prediction's derived table).
DERIVED_LABELS = {
    "peak_valve_lift_mm": "peak valve lift [mm]",
    "seating_velocity_m_s": "seating velocity [m/s]",
    "min_force_cam_lift_N": "min cam force during lift [N]",
    "min_force_cam_N": "min cam force [N]",
    "bounce_count": "bounce count",
    "max_tappet_disp_mm": "max tappet travel [mm]",
    "jump": "jump (1: the follower leaves the cam)",
}
#: The derived quantities a report draws per speed (one figure each).
DERIVED_SHOWN = (
    "peak_valve_lift_mm",
    "seating_velocity_m_s",
    "min_force_cam_lift_N",
    "max_tappet_disp_mm",
)


def derived(
    derived_by_speed: Mapping[float, pd.DataFrame], quantity: str, *, ax: AxesArg = None
) -> Figure:
    """Posterior-predictive distribution of one derived quantity: small multiples, one panel
    per camshaft speed, each on its own scale, with the median and the 90 % interval marked.

    ``quantity``: a column of the derived tables, e.g. ``"seating_velocity_m_s"``
    (:data:`DERIVED_LABELS` names the usual ones).
    """
    speeds = list(derived_by_speed)
    n = len(speeds)
    fig, axes, new = _axes(ax, n, nrows=1, ncols=n, figsize=(WIDTH_IN, 2.3))
    label = plain(DERIVED_LABELS.get(quantity, quantity))
    for a, speed in zip(axes, speeds, strict=True):
        values = derived_by_speed[speed][quantity].astype(float).to_numpy()
        values = values[np.isfinite(values)]
        if values.size:
            a.hist(values, bins=20, color="C0", alpha=0.7)
            for q, style in ((0.05, ":"), (0.5, "-"), (0.95, ":")):
                a.axvline(np.quantile(values, q), color="C3", ls=style, lw=1.0)
        a.set_title(f"{speed:.0f} camshaft rpm")
        a.set_xlabel(label)
        a.xaxis.set_major_locator(MaxNLocator(3))
        a.ticklabel_format(axis="x", useOffset=False)  # an offset text would sit on the label
    axes[0].set_ylabel("draws")
    if new:
        fig.tight_layout()
    return fig


def sweep_margin(
    table: pd.DataFrame,
    no_follow: np.ndarray,
    *,
    resolution_rpm: float | None = None,
    reference_cam_rpm: float | None = None,
    reference_label: str = "stated speed",
    ax: AxesArg = None,
) -> Figure:
    """No-follow margin over speed (min cam force during lift) and the no-follow speed
    (2 panels).

    ``no_follow``: each draw's speed, ``+inf`` above the sweep, ``-inf`` below.
    ``resolution_rpm``: the bisection's resolution, the histogram's bin width (default 20 bins).
    ``reference_cam_rpm``: a stated speed, drawn as a dashed line in both panels and named
    ``reference_label`` in the legend.
    """
    fig, axes, new = _axes(ax, 2, nrows=2, ncols=1, figsize=(WIDTH_IN, 6.2))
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
    ax.grid(alpha=0.3)
    finite = no_follow[np.isfinite(no_follow)]
    bins: Any = 20
    if finite.size and resolution_rpm:
        lo = resolution_rpm * np.floor(finite.min() / resolution_rpm - 1)
        bins = np.arange(lo, finite.max() + 2 * resolution_rpm, resolution_rpm)
    if finite.size:
        axes[1].hist(finite, bins=bins, color="C3", alpha=0.7)
    if reference_cam_rpm is not None:
        for a in axes:
            a.axvline(reference_cam_rpm, color="0.3", ls="--", lw=1.0, label=plain(reference_label))
    ax.legend(loc="center left")
    axes[1].set_xlabel("no-follow (jump) camshaft speed [rpm]")
    axes[1].set_ylabel("draws")
    above, below = int(np.sum(no_follow == np.inf)), int(np.sum(no_follow == -np.inf))
    axes[1].set_title(
        f"{finite.size} of {no_follow.size} draws jump within the sweep range "
        f"({above} above it, {below} at or below its first speed)"
    )
    if new:
        fig.tight_layout()
    return fig
