"""Speed sweeps: how the valve train behaves from idle to beyond its no-follow speed.

The *no-follow speed* is the lowest camshaft speed at which the train no longer follows the
cam (:func:`follows`). Mostly that is the jump: the follower leaves the cam during the lift
event, a cam separation (a gap above the separation threshold, :mod:`valveid.dynamics.events`)
that starts between valve opening and first seating. Separations that start after the valve
has seated are the rebound of the seat impact and are reported as bounce, not jump (Pisano and
Freudenstein 1983 make the same distinction). A valve that does not reseat within the
revolution (a pumped-up lash adjuster holding it open, valve float) or a revolution that does
not settle to a periodic motion does not follow either, whether or not a jump is logged. The
sweep runs the requested grid, then bisects between the last following speed and the first
that does not follow.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from valveid.dynamics.simulate import SimulationResult

SWEEP_COLUMNS = (
    "cam_rpm",
    "engine_rpm",
    "success",
    "follows",
    "revolutions",
    "peak_valve_lift_mm",
    "max_tappet_disp_mm",
    "min_force_cam_N",
    "min_force_cam_lift_N",
    "min_force_tappet_N",
    "min_force_valve_N",
    "separation_cam_deg",
    "separation_tappet_deg",
    "separation_valve_deg",
    "jump",
    "jump_deg",
    "cam_gap_lift_um",
    "seating_velocity_m_s",
    "bounce_count",
    "max_bounce_lift_um",
)


def _extreme(values: np.ndarray, *, largest: bool) -> float:
    """The largest or smallest value, NaN ignored as pandas ignores it; NaN when none is left."""
    values = values[~np.isnan(values)]
    if not values.size:
        return math.nan
    return float(values.max() if largest else values.min())


def follows(result: SimulationResult) -> bool:
    """Whether the train follows the cam in a simulated revolution: it settled to a periodic
    motion (``success``), the valve reseats within the revolution (if it opened), and the
    follower does not jump."""
    e = result.events
    reseats = e.valve_open is None or e.seating_angle_deg is not None
    return bool(result.success) and reseats and not e.jump


def summarize(result: SimulationResult) -> dict[str, float]:
    """One sweep row from a simulation result."""
    f, e = result.frame, result.events
    col = dict(zip(f.columns, f.to_numpy().T, strict=True))  # one float block: no copies
    lift = result.lift_event_mask()
    span = {k: sum(i.span_deg for i in v) for k, v in e.separation.items()}
    return {
        "cam_rpm": result.cam_rpm,
        "engine_rpm": 2.0 * result.cam_rpm,
        "success": result.success,
        "follows": follows(result),
        "revolutions": result.revolutions,
        "peak_valve_lift_mm": _extreme(col["valve_lift_mm"], largest=True),
        "max_tappet_disp_mm": _extreme(np.abs(col["tappet_disp_mm"]), largest=True),
        "min_force_cam_N": _extreme(col["force_cam_N"], largest=False),
        "min_force_cam_lift_N": _extreme(col["force_cam_N"][lift], largest=False),
        "min_force_tappet_N": _extreme(col["force_tappet_N"], largest=False),
        "min_force_valve_N": _extreme(col["force_valve_N"], largest=False),
        "separation_cam_deg": span["cam"],
        "separation_tappet_deg": span["tappet"],
        "separation_valve_deg": span["valve"],
        "jump": bool(e.jump),
        "jump_deg": sum(i.span_deg for i in e.jump),
        "cam_gap_lift_um": e.lift_event_cam_gap_m * 1e6,
        "seating_velocity_m_s": np.nan
        if e.seating_velocity_m_s is None
        else e.seating_velocity_m_s,
        "bounce_count": e.bounce_count,
        "max_bounce_lift_um": e.max_bounce_lift_m * 1e6,
    }


@dataclass(frozen=True)
class SweepResult:
    """A speed sweep.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per simulated speed (:data:`SWEEP_COLUMNS`), sorted by speed, including the
        bisection speeds.
    no_follow_cam_rpm : float or None
        Lowest camshaft speed that does not follow the cam (:func:`follows`), to
        ``resolution_rpm``; None if none in the range.
    last_follow_cam_rpm : float or None
        Highest simulated speed below it that still follows the cam.
    resolution_rpm : float
    """

    table: pd.DataFrame
    no_follow_cam_rpm: float | None
    last_follow_cam_rpm: float | None
    resolution_rpm: float

    def to_pandas(self) -> pd.DataFrame:
        """The per-speed table."""
        return self.table


def bisect_no_follow(
    lost: Callable[[float], bool], follow: float, no_follow: float, resolution_rpm: float
) -> tuple[float, float]:
    """Narrow a bracket of the no-follow speed by bisection.

    Parameters
    ----------
    lost : callable
        ``lost(cam_rpm)``: whether the train does not follow the cam at that camshaft speed
        (:func:`follows` false).
    follow, no_follow : float
        Camshaft speeds (rev/min) known to follow the cam and not to, ``follow < no_follow``.
    resolution_rpm : float
        Stop when the bracket is this narrow.

    Returns
    -------
    tuple of float
        The narrowed ``(follow, no_follow)`` bracket.

    Examples
    --------
    >>> bisect_no_follow(lambda rpm: rpm >= 3210.0, 3000.0, 4000.0, 10.0)
    (3203.125, 3210.9375)
    """
    lo, hi = bisect_brackets(
        lambda speed, rows: np.array([lost(speed)]),
        np.array([follow]),
        np.array([no_follow]),
        resolution_rpm,
    )
    return float(lo[0]), float(hi[0])


def bisect_brackets(
    lost: Callable[[float, np.ndarray], np.ndarray],
    follow: np.ndarray,
    no_follow: np.ndarray,
    resolution_rpm: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Narrow many brackets of no-follow speeds at once (one per parameter set).

    Each round halves every bracket wider than ``resolution_rpm``; the sets whose midpoints
    coincide (brackets from the same grid interval) are asked together, so a batched solver
    does one call per distinct speed.

    Parameters
    ----------
    lost : callable
        ``lost(cam_rpm, rows) -> bool array``: whether the sets ``rows`` do not follow the cam
        at that speed (:func:`follows` false).
    follow, no_follow : numpy.ndarray
        Per set, a speed known to follow and one known not to, ``follow < no_follow``.
    resolution_rpm : float

    Returns
    -------
    tuple of numpy.ndarray
        The narrowed ``(follow, no_follow)`` brackets.
    """
    lo, hi = np.array(follow, dtype=float), np.array(no_follow, dtype=float)
    while True:
        active = np.flatnonzero(hi - lo > resolution_rpm)
        if active.size == 0:
            return lo, hi
        mid = 0.5 * (lo + hi)
        for speed in np.unique(mid[active]):
            rows = active[mid[active] == speed]
            gone = np.asarray(lost(float(speed), rows), dtype=bool)
            hi[rows[gone]] = speed
            lo[rows[~gone]] = speed


def sweep(
    valvetrain,
    speeds_cam_rpm: np.ndarray,
    *,
    params: Mapping[str, float] | None = None,
    solver: str = "compiled",
    resolution_rpm: float = 10.0,
    step_deg: float = 0.25,
    progress=None,
) -> SweepResult:
    """Simulate each speed, then refine the no-follow speed by bisection.

    Parameters
    ----------
    valvetrain : valveid.Valvetrain
    speeds_cam_rpm : numpy.ndarray
        Camshaft speeds, increasing.
    params : mapping, optional
        Registry overrides.
    resolution_rpm : float
        Bisection stops when the bracket is this narrow.
    progress : callable, optional
        Called with each finished row (for progress bars).
    """
    rows: list[dict] = []

    def run(speed: float) -> dict:
        row = summarize(
            valvetrain.simulate(float(speed), params=params, solver=solver, step_deg=step_deg)
        )
        rows.append(row)
        if progress is not None:
            progress(row)
        return row

    grid = np.asarray(speeds_cam_rpm, dtype=float)
    follow, no_follow, done = None, None, grid.size
    for k, speed in enumerate(grid):
        row = run(speed)
        if not row["follows"]:
            no_follow, done = speed, k + 1
            break
        follow = speed
    if no_follow is not None and follow is not None:
        follow, no_follow = bisect_no_follow(
            lambda s: not run(s)["follows"], follow, no_follow, resolution_rpm
        )
    for speed in grid[done:]:
        run(speed)
    table = pd.DataFrame(rows, columns=list(SWEEP_COLUMNS)).sort_values("cam_rpm")
    return SweepResult(table.reset_index(drop=True), no_follow, follow, resolution_rpm)
