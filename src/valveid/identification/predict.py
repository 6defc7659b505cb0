"""Posterior-predictive uncertainty: bands, derived quantities, sweeps and replicated records.

Every quantity is computed by re-simulating the valve train for posterior draws in one batched
solve per camshaft speed (:meth:`ForwardModel.solve_results
<valveid.dynamics.simulate.ForwardModel.solve_results>`, or :meth:`Problem.predict_batch
<valveid.identification.problem.Problem.predict_batch>` at a record's angles), compiled and in
parallel over draws.

* :func:`predict`: at any camshaft speed, measured or not, bands over cam angle (quantiles
  across draws at each angle; "with noise" bands add the estimated measurement noise of the
  channel, which is what a new record would scatter within) and the distribution of derived
  quantities. Nuisance parameters of the fit (sensor offsets, phase) describe the old records,
  not the valve train, and are left out.
* :func:`predict_sweep`: over a speed grid, the jump probability and margins, and each draw's
  no-follow speed.
* :func:`replicate_records` and :func:`replicate_walkers`: replicated records (model with the
  record's own nuisance terms, plus measurement noise) at the measured angles, the posterior
  predictive of the data that an ArviZ export carries.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from valveid import defaults, seeding
from valveid.dynamics.simulate import SimulationResult
from valveid.dynamics.sweep import bisect_no_follow, summarize
from valveid.errors import ConfigError, ParameterError, SolverError
from valveid.parameters import REGISTRY

if TYPE_CHECKING:
    from valveid.identification.posterior import Posterior
    from valveid.identification.problem import Problem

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
    """Parameter dicts for the forward model: registry names from the draws, plus fixed values.

    Raises
    ------
    ParameterError
        If there is no draw (``draws = 0``): nothing to simulate.
    """
    if np.size(draws) == 0:
        raise ParameterError("no posterior draws to simulate (draws = 0); give at least 1")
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

    def to_pandas(self) -> pd.DataFrame:
        """The bands over cam angle (:attr:`bands`), what ``valveid predict`` writes."""
        return self.bands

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
    rng, _ = seeding.generator(rng)
    results = simulate_draws(valvetrain, names, draws, cam_rpm, fixed=fixed, step_deg=step_deg)
    good = [r for r in results if r.status in (0, 1)]
    if not good:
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


def summarize_draws(
    valvetrain, sets: Sequence[Mapping[str, float]], cam_rpm: float
) -> list[dict[str, float]]:
    """:func:`~valveid.dynamics.sweep.summarize` of each parameter set at one camshaft speed,
    from one batched solve."""
    results = valvetrain.forward_model.solve_results(
        float(cam_rpm), sets, angle_rad=valvetrain.output_angles_rad(None, 0.25)
    )
    return [summarize(r) for r in results]


#: Derived quantities whose 5/50/95 % quantiles a sweep table gives per speed.
SWEEP_QUANTITIES = ("min_force_cam_lift_N", "seating_velocity_m_s", "peak_valve_lift_mm")


def sweep_row(cam_rpm: float, summaries: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """One row of a posterior-predictive sweep table from every draw's summary at a speed."""
    summ = pd.DataFrame(list(summaries))
    jump = summ["jump"].to_numpy(bool)
    q = summ[list(SWEEP_QUANTITIES)].quantile([0.05, 0.5, 0.95])
    row = {
        "cam_rpm": cam_rpm,
        "engine_rpm": 2 * cam_rpm,
        "jump_probability": float(jump.mean()),
        "bounce_count_mean": float(summ["bounce_count"].mean()),
    }
    for col in q.columns:
        for level, tag in zip((0.05, 0.5, 0.95), ("q05", "median", "q95"), strict=True):
            row[f"{col}_{tag}"] = float(q.loc[level, col])
    return row


def first_jumps(per_speed: Sequence[Sequence[Mapping[str, float]]]) -> np.ndarray:
    """Per draw, the index of the first speed at which it jumps (-1: none), from the summaries
    of every draw at every speed (``per_speed[k][i]``)."""
    first = np.full(len(per_speed[0]) if per_speed else 0, -1)
    for k, summaries in enumerate(per_speed):
        jump = np.array([bool(s["jump"]) for s in summaries], dtype=bool)
        first[(first < 0) & jump] = k
    return first


def predict_sweep(
    valvetrain,
    names: Sequence[str],
    draws: np.ndarray,
    speeds_cam_rpm: Sequence[float],
    *,
    fixed: Mapping[str, float] | None = None,
    resolution_rpm: float = defaults.RESOLUTION_RPM,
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
    per_speed, rows = [], []
    for speed in speeds:
        per_speed.append(summarize_draws(valvetrain, sets, speed))
        rows.append(sweep_row(speed, per_speed[-1]))
        if progress is not None:
            progress(rows[-1])
    return pd.DataFrame(rows), no_follow_by_bisection(
        valvetrain, sets, speeds, first_jumps(per_speed), resolution_rpm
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


def replicate_records(
    problem: Problem,
    theta: np.ndarray,
    *,
    noise: Mapping[str, float] | None = None,
    rng: int | np.random.Generator | None = None,
) -> list[dict[str, np.ndarray]]:
    """Replicated records: the model at every record's angles plus measurement noise.

    Parameters
    ----------
    problem : Problem
        The fitted problem (its records give the angles and nuisance terms).
    theta : numpy.ndarray
        ``(n, k)`` parameter vectors in ``problem.names`` order (nuisance terms included).
    noise : mapping, optional
        Noise standard deviation per channel (the fit's ``noise_sigma``); channels left out
        get none.
    rng : int, numpy.random.Generator or None
        Seed of the noise. It is drawn record by record, then row by row, then channel by
        channel, ``m`` values at a time.

    Returns
    -------
    list of dict
        Per record, channel name -> ``(n, m)``.

    Raises
    ------
    SolverError
        If the solve of any row fails.
    """
    rng, _ = seeding.generator(rng)
    sigma = dict(noise or {})
    models = problem.predict_batch(theta)
    out = []
    for model in models:
        replicated = {c: v.copy() for c, v in model.items()}
        for row in range(np.shape(theta)[0]):
            for c, values in replicated.items():
                values[row] += rng.normal(0.0, sigma.get(c, 0.0), values.shape[1])
        out.append(replicated)
    return out


def replicate_walkers(
    posterior: Posterior, draws: int, *, rng: int | np.random.Generator | None = None
) -> tuple[dict[str, np.ndarray] | None, dict[str, np.ndarray] | None]:
    """Replicated records for the last steps of every walker, in ArviZ's layout.

    The last ``max(1, draws // walkers)`` kept steps of every walker are re-simulated at the
    records' angles with the fit's nuisance terms, and the fit's noise is added
    (:func:`replicate_records`).

    Parameters
    ----------
    posterior : Posterior
        With the fit result stored in its file.
    draws : int
        About this many samples; 0 gives ``(None, None)``.
    rng : int, numpy.random.Generator or None
        Seed of the noise.

    Returns
    -------
    predictive : dict or None
        ``"<channel>_r<i>"`` -> ``(steps, walkers, m)`` for record ``i``.
    observed : dict or None
        ``"<channel>_r<i>"`` -> the record's ``(m,)`` measured values.

    Raises
    ------
    ConfigError
        If ``draws`` is negative.
    SolverError
        If a sample's solve fails.
    """
    if draws < 0:
        raise ConfigError(f"draws must be >= 0, got {draws}")
    if draws == 0:
        return None, None
    fit = posterior.fit_result()
    problem = posterior.problem()
    walkers, k = posterior.walkers, len(posterior.names)
    chain = posterior.samples.reshape(-1, walkers, k)
    steps = max(1, min(chain.shape[0], draws // walkers))
    theta = chain[-steps:].reshape(-1, k)  # step-major: row s * walkers + w
    replicated = replicate_records(problem, theta, noise=fit.noise_sigma, rng=rng)
    predictive, observed = {}, {}
    for i, (rec, channels) in enumerate(zip(problem.records, replicated, strict=True)):
        for c, values in rec.channels.items():
            observed[f"{c}_r{i}"] = np.asarray(values)
            predictive[f"{c}_r{i}"] = channels[c].reshape(steps, walkers, -1)
    return predictive, observed
