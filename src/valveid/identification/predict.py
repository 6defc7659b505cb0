"""Posterior-predictive uncertainty: bands over cam angle and distributions of derived quantities.

Every quantity is computed by re-simulating the valve train for posterior draws (batch,
compiled, both cores), at any camshaft speed, measured or not. Bands are quantiles across
draws at each cam angle; "with noise" bands add the estimated measurement noise of the channel
to each draw, which is what a new record would scatter within. Nuisance parameters of the fit
(sensor offsets, phase) describe the old records, not the valve train, and are left out.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from valveid.dynamics.simulate import SimulationResult
from valveid.dynamics.sweep import bisect_no_follow, summarize
from valveid.parameters import REGISTRY

BAND_QUANTITIES = (
    "valve_lift_mm",
    "valve_velocity_m_s",
    "valve_accel_m_s2",
    "tappet_disp_mm",
    "force_cam_N",
    "force_valve_N",
    "force_tappet_N",
    "force_seat_N",
)
NOISY_CHANNELS = ("valve_lift_mm", "tappet_disp_mm", "valve_velocity_m_s")
DERIVED = (
    "peak_valve_lift_mm",
    "seating_velocity_m_s",
    "min_force_cam_lift_N",
    "min_force_cam_N",
    "bounce_count",
    "max_tappet_disp_mm",
    "jump",
)
LEVELS = (0.5, 0.9)


def _quantile_names(level: float) -> tuple[str, str]:
    lo = 100 * (1 - level) / 2
    return f"q{lo:02.0f}", f"q{100 - lo:02.0f}"


def physical_sets(
    names: Sequence[str], draws: np.ndarray, fixed: Mapping[str, float] | None = None
) -> list[dict[str, float]]:
    """Parameter dicts for the forward model: registry names from the draws, plus fixed values."""
    keep = [i for i, n in enumerate(names) if n in REGISTRY]
    base = dict(fixed or {})
    return [{**base, **{names[i]: float(row[i]) for i in keep}} for row in np.atleast_2d(draws)]


@dataclass(frozen=True)
class Prediction:
    """Posterior-predictive results at one camshaft speed.

    Attributes
    ----------
    cam_rpm : float
    bands : pandas.DataFrame
        ``cam_angle_deg`` and, for each quantity, ``<quantity>_median`` and the quantiles of
        each band level (``_q25``/``_q75`` for 50 %, ``_q05``/``_q95`` for 90 %); with-noise
        quantiles of the measured channels as ``<quantity>_noisy_q05`` etc.
    derived : pandas.DataFrame
        One row per draw: peak valve lift, seating velocity, minimum cam force during the lift
        event and over the revolution, bounce count, maximum tappet travel, jump.
    n_failed : int
        Draws whose solve failed (left out of the bands).
    """

    cam_rpm: float
    bands: pd.DataFrame
    derived: pd.DataFrame
    n_failed: int

    def derived_summary(self) -> pd.DataFrame:
        """Median and 90 % interval of each derived quantity."""
        d = self.derived.astype(float)
        return pd.DataFrame(
            {"median": d.median(), "q05": d.quantile(0.05), "q95": d.quantile(0.95)}
        )


def _bands(
    frames: list[pd.DataFrame],
    noise: Mapping[str, float],
    rng: np.random.Generator,
    levels: Sequence[float],
) -> pd.DataFrame:
    out = {"cam_angle_deg": frames[0]["cam_angle_deg"].to_numpy()}
    for q in BAND_QUANTITIES:
        values = np.stack([f[q].to_numpy() for f in frames])
        out[f"{q}_median"] = np.median(values, axis=0)
        noisy = None
        if q in NOISY_CHANNELS and noise.get(q):
            noisy = values + rng.normal(0.0, noise[q], size=values.shape)
        for level in levels:
            lo_name, hi_name = _quantile_names(level)
            lo, hi = (1 - level) / 2, 1 - (1 - level) / 2
            out[f"{q}_{lo_name}"] = np.quantile(values, lo, axis=0)
            out[f"{q}_{hi_name}"] = np.quantile(values, hi, axis=0)
            if noisy is not None:
                out[f"{q}_noisy_{lo_name}"] = np.quantile(noisy, lo, axis=0)
                out[f"{q}_noisy_{hi_name}"] = np.quantile(noisy, hi, axis=0)
    return pd.DataFrame(out)


def predict(
    valvetrain,
    names: Sequence[str],
    draws: np.ndarray,
    cam_rpm: float,
    *,
    fixed: Mapping[str, float] | None = None,
    noise: Mapping[str, float] | None = None,
    step_deg: float = 0.5,
    levels: Sequence[float] = LEVELS,
    rng: int | np.random.Generator | None = None,
) -> Prediction:
    """Bands and derived-quantity distributions at one camshaft speed.

    Parameters
    ----------
    valvetrain : valveid.Valvetrain
    names : sequence of str
        Column names of ``draws`` (registry names; others, e.g. nuisance, are ignored).
    draws : numpy.ndarray
        ``(n, k)`` posterior draws.
    cam_rpm : float
        Camshaft speed, rev/min.
    fixed : mapping, optional
        Registry values held fixed in the fit.
    noise : mapping, optional
        Measurement noise per channel (``valve_lift_mm`` ...) for the with-noise bands.
    rng : int or numpy.random.Generator, optional
        Seed for the noise added to the with-noise bands.
    """
    rng = np.random.default_rng(rng)
    results = simulate_draws(valvetrain, names, draws, cam_rpm, fixed=fixed, step_deg=step_deg)
    good = [r for r in results if r.status in (0, 1)]
    if not good:
        from valveid.errors import SolverError

        raise SolverError(
            f"every posterior draw failed to solve at {cam_rpm} camshaft rpm", "failed"
        )
    derived = pd.DataFrame([{k: summarize(r)[k] for k in DERIVED} for r in good])
    return Prediction(
        float(cam_rpm),
        _bands([r.frame for r in good], noise or {}, rng, levels),
        derived,
        len(results) - len(good),
    )


def simulate_draws(
    valvetrain,
    names: Sequence[str],
    draws: np.ndarray,
    cam_rpm: float,
    *,
    fixed: Mapping[str, float] | None = None,
    step_deg: float = 0.5,
) -> list[SimulationResult]:
    """Full simulation results for each draw (one batch solve)."""
    sets = physical_sets(names, draws, fixed)
    angles = valvetrain.output_angles_rad(None, step_deg)
    return valvetrain.forward_model.solve_results(float(cam_rpm), sets, angle_rad=angles)


def predict_sweep(
    valvetrain,
    names: Sequence[str],
    draws: np.ndarray,
    speeds_cam_rpm: Sequence[float],
    *,
    fixed: Mapping[str, float] | None = None,
    resolution_rpm: float = 10.0,
    progress=None,
) -> tuple[pd.DataFrame, np.ndarray]:
    """Speed sweep over posterior draws and the no-follow speed of each draw.

    Returns
    -------
    table : pandas.DataFrame
        Per speed: probability of jump, quantiles (5/50/95 %) of the minimum cam force during
        the lift event (the no-follow margin), seating
        velocity and peak lift, and the mean bounce count.
    no_follow : numpy.ndarray
        No-follow camshaft speed of each draw (NaN where it follows the cam over the whole
        range), refined by bisection to ``resolution_rpm``.
    """
    speeds = np.asarray(speeds_cam_rpm, dtype=float)
    sets = physical_sets(names, draws, fixed)
    rows, first_jump = [], np.full(len(sets), -1)
    for k, speed in enumerate(speeds):
        res = valvetrain.forward_model.solve_results(
            speed, sets, angle_rad=valvetrain.output_angles_rad(None, 0.25)
        )
        summ = pd.DataFrame([summarize(r) for r in res])
        jump = summ["jump"].to_numpy(bool)
        first_jump[(first_jump < 0) & jump] = k
        q = summ[["min_force_cam_lift_N", "seating_velocity_m_s", "peak_valve_lift_mm"]].quantile(
            [0.05, 0.5, 0.95]
        )
        row = {
            "cam_rpm": speed,
            "engine_rpm": 2 * speed,
            "jump_probability": float(jump.mean()),
            "bounce_count_mean": float(summ["bounce_count"].mean()),
        }
        for col in q.columns:
            for level, tag in zip((0.05, 0.5, 0.95), ("q05", "median", "q95"), strict=True):
                row[f"{col}_{tag}"] = float(q.loc[level, col])
        rows.append(row)
        if progress is not None:
            progress(row)
    return pd.DataFrame(rows), no_follow_by_bisection(
        valvetrain, sets, speeds, first_jump, resolution_rpm
    )


def no_follow_by_bisection(
    valvetrain,
    sets: Sequence[Mapping[str, float]],
    speeds: np.ndarray,
    first_jump: np.ndarray,
    resolution_rpm: float,
) -> np.ndarray:
    """No-follow camshaft speed of each parameter set, from the grid index of its first jump.

    ``first_jump[i]`` is the index into ``speeds`` of the first speed where set ``i`` jumps,
    or -1 if it never does (NaN then); between that speed and the one below, the speed is
    bisected to ``resolution_rpm``. A set that jumps already at ``speeds[0]`` gets that speed.
    """
    no_follow = np.full(len(sets), np.nan)
    for i, k in enumerate(first_jump):
        if k <= 0:
            no_follow[i] = speeds[0] if k == 0 else np.nan
            continue
        params = sets[i]
        no_follow[i] = bisect_no_follow(
            lambda s, p=params: bool(valvetrain.simulate(s, params=p, step_deg=0.25).events.jump),
            speeds[k - 1],
            speeds[k],
            resolution_rpm,
        )[1]
    return no_follow
