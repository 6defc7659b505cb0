"""Posterior-predictive uncertainty: bands, derived quantities, sweeps and replicated records.

Every quantity is computed by re-simulating the valve train for posterior draws in one batched
solve per camshaft speed (:meth:`ForwardModel.solve_results
<valveid.dynamics.simulate.ForwardModel.solve_results>`, or :meth:`Problem.predict_batch
<valveid.identification.problem.Problem.predict_batch>` at a record's angles), compiled and in
parallel over draws.

* :func:`predict`: at any camshaft speed, measured or not, bands over cam angle (quantiles
  across draws at each angle) and the distribution of derived quantities. The model bands
  are the valve train's own motion: nuisance parameters of the fit (sensor offsets, phase)
  describe the old records and are left out. Two bands of the measured channels add what a
  record scatters by (:func:`record_scatter`, one draw of each per posterior draw):
  ``noisy`` adds measurement noise whose sigma is itself drawn from its posterior given that
  draw (so the band carries the sigma's uncertainty), ``record`` adds on top a new probe
  mounting: an offset and a cam-angle phase drawn from zero-mean normals whose variances are
  the mean squares of the fitted records' offsets and phases in that draw.
* :func:`predict_sweep`: over a speed grid, the jump probability and margins, and each draw's
  no-follow speed as a bracket (:class:`NoFollow`): censored, not forced into the sweep.
* :func:`replicate_records` and :func:`replicate_walkers`: replicated records (model with the
  record's own nuisance terms, plus measurement noise) at the measured angles, the posterior
  predictive of the data that an ArviZ export carries.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from scipy import stats

from valveid import defaults, seeding
from valveid.dynamics.simulate import SimulationResult
from valveid.dynamics.sweep import bisect_brackets, summarize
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
        each band level (``_q25``/``_q75`` for 50 %, ``_q05``/``_q95`` for 90 %); for the
        measured channels also ``<quantity>_noisy_q05`` etc. (with measurement noise) and
        ``<quantity>_record_q05`` etc. (a new record: noise and a new probe mounting).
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


@dataclass(frozen=True)
class RecordScatter:
    """What a record at one speed scatters by around the model, one draw per posterior draw.

    Attributes
    ----------
    sigma : dict of str to numpy.ndarray
        Channel -> ``(n,)`` noise sigma of each draw (drawn from its posterior given the draw's
        theta: :meth:`NoiseModel.sample_sigma
        <valveid.identification.likelihood.NoiseModel.sample_sigma>`).
    kind : str
        ``"white"`` or ``"student_t"``: the distribution of the errors.
    nu : float
        Student-t degrees of freedom.
    offset : dict of str to numpy.ndarray
        Channel -> ``(n,)`` offset of a new probe mounting (drawn; 0 where the fit had none).
    phase_deg : numpy.ndarray
        ``(n,)`` cam-angle phase of a new mounting, degrees (drawn; 0 where the fit had none).
    """

    sigma: dict[str, np.ndarray]
    kind: str
    nu: float
    offset: dict[str, np.ndarray]
    phase_deg: np.ndarray

    def rows(self, keep: np.ndarray) -> RecordScatter:
        """The draws ``keep`` only (those whose solve succeeded)."""
        return RecordScatter(
            {c: v[keep] for c, v in self.sigma.items()},
            self.kind,
            self.nu,
            {c: v[keep] for c, v in self.offset.items()},
            self.phase_deg[keep],
        )

    def errors(self, channel: str, size: int, rng: np.random.Generator) -> np.ndarray:
        """Measurement errors of ``channel``, ``(n, size)``."""
        scale = self.sigma[channel][:, None]
        if self.kind == "white":
            return scale * rng.standard_normal((scale.shape[0], size))
        return scale * rng.standard_t(self.nu, size=(scale.shape[0], size))


def posterior_sigmas(problem: Problem, draws: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Every noise group's sigma for each draw, drawn from its posterior given that draw's
    theta (the raw residuals at the records, one batched solve per measured speed); the
    plug-in sigma where the draw's solve failed. ``(n, groups)``."""
    draws = np.atleast_2d(np.asarray(draws, dtype=float))
    noise = problem.noise
    raw = problem.raw_residuals_batch(draws)
    plug_in = np.broadcast_to(noise.sigma, (draws.shape[0], len(noise.groups)))
    sigma_all = noise.sample_sigma(np.nan_to_num(raw), rng)
    return np.where(np.all(np.isfinite(raw), axis=1)[:, None], sigma_all, plug_in)


def record_scatter(
    problem: Problem,
    draws: np.ndarray,
    cam_rpm: float,
    *,
    rng: int | np.random.Generator | None = None,
    sigmas: np.ndarray | None = None,
) -> RecordScatter:
    """Noise and new-mounting terms for posterior draws at a camshaft speed.

    * **Noise**: for each draw, every record's channel sigma is drawn from its posterior given
      that draw's theta (:func:`posterior_sigmas`, or ``sigmas`` when they are drawn already,
      for bands at several speeds). At a measured speed the band takes the sigma of the
      record there; at another speed that of a record chosen at random per draw (a mixture
      over the measured records, whose noise may differ from speed to speed).
    * **New mounting**: a new record has its own probe offsets and encoder phase. Per draw
      they are drawn from zero-mean normals whose variances are the mean squares, over the
      fitted records, of that draw's offsets and phases: a new mounting is as far from zero
      as the mountings seen (with shared nuisance terms, as far as the one seen). Without
      nuisance terms in the fit the records were taken as zeroed, and so is a new one.

    Parameters
    ----------
    problem : Problem
        The fitted problem.
    draws : numpy.ndarray
        ``(n, k)`` posterior draws in ``problem.names`` order.
    cam_rpm : float
    rng : int, numpy.random.Generator or None
    sigmas : numpy.ndarray, optional
        ``(n, groups)`` from :func:`posterior_sigmas` for these draws.

    Returns
    -------
    RecordScatter
    """
    rng, _ = seeding.generator(rng)
    draws = np.atleast_2d(np.asarray(draws, dtype=float))
    n = draws.shape[0]
    noise = problem.noise
    sigma_all = posterior_sigmas(problem, draws, rng) if sigmas is None else sigmas
    sigma: dict[str, np.ndarray] = {}
    for c in problem.channels:
        groups = [i for i, g in enumerate(noise.groups) if g.channel == c]
        here = [
            i
            for i in groups
            if float(problem.records[noise.groups[i].record].cam_rpm) == float(cam_rpm)
        ]
        pick = rng.choice(np.array(here or groups), size=n)
        sigma[c] = sigma_all[np.arange(n), pick]
    columns: dict[str, set[int]] = {}
    for i in range(len(problem.records)):
        for key, col in problem.nuisance_columns(i).items():
            columns.setdefault(key, set()).add(col)

    def mounting(key: str) -> np.ndarray:
        cols = sorted(columns.get(key, ()))
        if not cols:
            return np.zeros(n)
        rms = np.sqrt(np.mean(draws[:, cols] ** 2, axis=1))
        return rms * rng.standard_normal(n)

    offset = {c: mounting(c) for c in problem.channels}
    return RecordScatter(sigma, noise.kind, noise.nu, offset, mounting("phase"))


def _shifted(angle_deg: np.ndarray, values: np.ndarray, phase_deg: np.ndarray) -> np.ndarray:
    """Each row of ``values`` (one revolution at ``angle_deg``) at ``angle + phase``."""
    return np.stack(
        [
            np.interp(angle_deg + p, angle_deg, v, period=360.0)
            for v, p in zip(values, phase_deg, strict=True)
        ]
    )


def _bands(
    frames: list[pd.DataFrame],
    scatter: RecordScatter | None,
    rng: np.random.Generator,
    levels: Sequence[float],
) -> pd.DataFrame:
    angle = frames[0]["cam_angle_deg"].to_numpy()
    out = {"cam_angle_deg": angle}
    for q in BAND_QUANTITIES:
        values = np.stack([f[q].to_numpy() for f in frames])
        out[f"{q}_median"] = np.median(values, axis=0)
        extra = {}
        if scatter is not None and q in NOISY_CHANNELS and q in scatter.sigma:
            extra["noisy"] = values + scatter.errors(q, values.shape[1], rng)
            record = _shifted(angle, values, scatter.phase_deg) + scatter.offset[q][:, None]
            extra["record"] = record + scatter.errors(q, values.shape[1], rng)
        for level in levels:
            lo_name, hi_name = _quantile_names(level)
            lo, hi = (1 - level) / 2, 1 - (1 - level) / 2
            out[f"{q}_{lo_name}"] = np.quantile(values, lo, axis=0)
            out[f"{q}_{hi_name}"] = np.quantile(values, hi, axis=0)
            for tag, v in extra.items():
                out[f"{q}_{tag}_{lo_name}"] = np.quantile(v, lo, axis=0)
                out[f"{q}_{tag}_{hi_name}"] = np.quantile(v, hi, axis=0)
    return pd.DataFrame(out)


def _scatter_of(noise: Mapping[str, float] | RecordScatter | None, n: int) -> RecordScatter | None:
    """A plug-in noise table (channel -> sigma) as a scatter without mounting terms."""
    if noise is None or isinstance(noise, RecordScatter):
        return noise
    sigma = {c: np.full(n, float(v)) for c, v in noise.items() if v}
    if not sigma:
        return None
    return RecordScatter(sigma, "white", math.inf, {c: np.zeros(n) for c in sigma}, np.zeros(n))


def predict(
    valvetrain,
    names: Sequence[str],
    draws: np.ndarray,
    cam_rpm: float,
    *,
    fixed: Mapping[str, float] | None = None,
    noise: RecordScatter | Mapping[str, float] | None = None,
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
    noise : RecordScatter or mapping, optional
        What a record scatters by, per draw (:func:`record_scatter`), for the ``noisy`` and
        ``record`` bands of the measured channels; a mapping channel -> sigma is a plug-in
        noise without mounting terms. ``None``: model bands only.
    rng : int or numpy.random.Generator, optional
        Seed of the errors added to the ``noisy`` and ``record`` bands.
    """
    rng, _ = seeding.generator(rng)
    results = simulate_draws(valvetrain, names, draws, cam_rpm, fixed=fixed, step_deg=step_deg)
    keep = np.array([r.status in (0, 1) for r in results], dtype=bool)
    good = [r for r, ok in zip(results, keep, strict=True) if ok]
    if not good:
        raise SolverError(
            f"every posterior draw failed to solve at {cam_rpm} camshaft rpm", "failed"
        )
    scatter = _scatter_of(noise, len(results))
    derived = pd.DataFrame([{k: summarize(r)[k] for k in DERIVED} for r in good])
    bands = _bands(
        [r.frame for r in good], None if scatter is None else scatter.rows(keep), rng, levels
    )
    return Prediction(float(cam_rpm), bands, derived, len(results) - len(good))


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


def first_no_follow(per_speed: Sequence[Sequence[Mapping[str, float]]]) -> np.ndarray:
    """Per draw, the index of the first speed at which it does not follow the cam (-1: none;
    :func:`~valveid.dynamics.sweep.follows`), from the summaries of every draw at every speed
    (``per_speed[k][i]``)."""
    first = np.full(len(per_speed[0]) if per_speed else 0, -1)
    for k, summaries in enumerate(per_speed):
        lost = np.array([not s["follows"] for s in summaries], dtype=bool)
        first[(first < 0) & lost] = k
    return first


@dataclass(frozen=True)
class NoFollow:
    """The no-follow camshaft speed of each posterior draw, as a bracket, censored by the sweep.

    Draw ``i`` follows the cam at ``lower[i]`` and does not at ``upper[i]`` (it jumps, or its
    valve does not reseat: :func:`~valveid.dynamics.sweep.follows`), so its no-follow speed is
    in ``(lower[i], upper[i]]``: a bisection bracket no wider than :attr:`resolution_rpm`, or a
    grid interval. A draw that does not follow already at the sweep's first
    speed is left-censored (``lower = -inf``: below the sweep); one that follows over the whole
    sweep is right-censored (``upper = +inf``: above the sweep). No draw is moved to a sweep
    end.

    Quantiles (:meth:`quantile`) are brackets too: since every speed lies in its bracket, the
    ``p`` quantile of the draws' speeds lies between the ``p`` quantile of the lower ends and
    that of the upper ends; a censored end is reported as such, never as a number.

    Attributes
    ----------
    lower, upper : numpy.ndarray
        ``(n_draws,)``.
    sweep_cam_rpm : tuple of float
        The first and last speeds of the sweep.
    resolution_rpm : float
        The bisection's resolution.
    """

    lower: np.ndarray
    upper: np.ndarray
    sweep_cam_rpm: tuple[float, float]
    resolution_rpm: float

    @classmethod
    def concat(cls, parts: Sequence[NoFollow]) -> NoFollow:
        """The draws of several parts (chunks of one posterior's draws), in order."""
        return cls(
            np.concatenate([p.lower for p in parts]),
            np.concatenate([p.upper for p in parts]),
            parts[0].sweep_cam_rpm,
            parts[0].resolution_rpm,
        )

    @property
    def above(self) -> int:
        """Draws that follow over the whole sweep (right-censored)."""
        return int(np.count_nonzero(np.isinf(self.upper)))

    @property
    def below(self) -> int:
        """Draws that jump already at the sweep's first speed (left-censored)."""
        return int(np.count_nonzero(np.isinf(self.lower)))

    @property
    def speed(self) -> np.ndarray:
        """Each draw's no-follow speed, the middle of its bracket; ``+inf`` above the sweep,
        ``-inf`` below it."""
        with np.errstate(invalid="ignore"):
            mid = 0.5 * (self.lower + self.upper)
        return np.where(np.isinf(self.upper), np.inf, np.where(np.isinf(self.lower), -np.inf, mid))

    def quantile(self, p: float) -> tuple[float, float]:
        """The bracket ``(from, to)`` of the ``p`` quantile of the draws' no-follow speeds
        (``-inf`` / ``+inf`` where it lies below / above the sweep)."""
        return (
            float(np.quantile(self.lower, p, method="inverted_cdf")),
            float(np.quantile(self.upper, p, method="inverted_cdf")),
        )

    def summary(self, level: float = 0.9) -> dict[str, Any]:
        """Median and ``level`` interval, each end widened to its whole bracket.

        Returns
        -------
        dict
            ``median`` (the middle of its bracket, ``None`` when censored) and
            ``median_halfwidth``; ``lower`` and ``upper`` of the interval (the lower end of
            the lower quantile's bracket, the upper end of the upper one's; ``None`` when
            below / above the sweep, then ``lower_censored`` / ``upper_censored`` say so);
            ``draws``, ``above``, ``below``, ``sweep_cam_rpm``, ``resolution_rpm``, ``level``.
        """
        tail = (1.0 - level) / 2.0
        m_lo, m_hi = self.quantile(0.5)
        lo, hi = self.quantile(tail)[0], self.quantile(1.0 - tail)[1]
        finite = np.isfinite(m_lo) and np.isfinite(m_hi)
        return {
            "median": 0.5 * (m_lo + m_hi) if finite else None,
            "median_halfwidth": 0.5 * (m_hi - m_lo) if finite else None,
            "lower": lo if np.isfinite(lo) else None,
            "upper": hi if np.isfinite(hi) else None,
            "lower_censored": not np.isfinite(lo),
            "upper_censored": not np.isfinite(hi),
            "level": level,
            "draws": int(self.lower.size),
            "above": self.above,
            "below": self.below,
            "sweep_cam_rpm": list(self.sweep_cam_rpm),
            "resolution_rpm": self.resolution_rpm,
        }

    def rank_correlations(self, names: Sequence[str], draws: np.ndarray) -> dict[str, float]:
        """Per registry parameter among ``names`` (the columns of ``draws``, one row per draw
        in this object's order), the Spearman rank correlation of its draws with the draws'
        no-follow speeds (:attr:`speed`: a censored draw ranks at its end of the sweep); a
        column or speed without spread is left out."""
        speed = self.speed
        out: dict[str, float] = {}
        if np.unique(speed).size < 2:
            return out
        for j, name in enumerate(names):
            column = draws[:, j]
            if name in REGISTRY and np.ptp(column) > 0.0:
                out[name] = float(stats.spearmanr(column, speed).statistic)
        return out

    def text(self, level: float = 0.9) -> str:
        """One line: the median and interval in camshaft rev/min, what is censored, the
        resolution."""
        d = self.summary(level)
        first, last = self.sweep_cam_rpm
        below, above = f"below the sweep (< {first:.0f})", f"above the sweep (> {last:.0f})"
        if d["median"] is not None:
            median = f"median {d['median']:.0f} (+/- {d['median_halfwidth']:.0f})"
        else:
            median = f"median {below if self.quantile(0.5)[1] <= first else above}"
        lo = below if d["lower_censored"] else f"{d['lower']:.0f}"
        hi = above if d["upper_censored"] else f"{d['upper']:.0f}"
        return (
            f"no-follow camshaft speed: {median}, {100 * level:.0f} % interval {lo} to {hi} "
            f"rev/min ({d['draws']} draws: {d['above']} follow over the whole sweep, "
            f"{d['below']} jump at its first speed; bisection resolution "
            f"{self.resolution_rpm:g} rev/min, included in the interval)"
        )


#: A parameter whose draws' rank correlation with the draws' no-follow speeds is at least this
#: in size (and three standard errors of a zero correlation) is named as one that the no-follow
#: interval follows (:func:`drivers`).
DRIVER_RHO = 0.3


def drivers(rank_correlation: Mapping[str, float], n_draws: int) -> list[tuple[str, float]]:
    """The parameters whose rank correlation with the no-follow speed
    (:meth:`NoFollow.rank_correlations`) is at least :data:`DRIVER_RHO` in size and three
    standard errors of a zero correlation from ``n_draws`` draws (``3 / sqrt(n - 1)``), the
    strongest first."""
    threshold = max(DRIVER_RHO, 3.0 / np.sqrt(max(n_draws - 1, 1)))
    found = [(n, r) for n, r in rank_correlation.items() if abs(r) >= threshold]
    return sorted(found, key=lambda item: -abs(item[1]))


def predict_sweep(
    valvetrain,
    names: Sequence[str],
    draws: np.ndarray,
    speeds_cam_rpm: Sequence[float],
    *,
    fixed: Mapping[str, float] | None = None,
    resolution_rpm: float = defaults.RESOLUTION_RPM,
    progress=None,
) -> tuple[pd.DataFrame, NoFollow]:
    """Speed sweep over posterior draws and the no-follow speed of each draw.

    Returns
    -------
    table : pandas.DataFrame
        Per speed: probability of jump, quantiles (5/50/95 %) of the minimum cam force during
        the lift event (the no-follow margin), seating
        velocity and peak lift, and the mean bounce count.
    no_follow : NoFollow
        No-follow camshaft speed of each draw, bisected to ``resolution_rpm`` and censored by
        the sweep's range.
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
        valvetrain, sets, speeds, first_no_follow(per_speed), resolution_rpm
    )


def no_follow_by_bisection(
    valvetrain,
    sets: Sequence[Mapping[str, float]],
    speeds: np.ndarray,
    first_lost: np.ndarray,
    resolution_rpm: float,
) -> NoFollow:
    """No-follow camshaft speed of each parameter set, from the grid index of the first speed
    where it does not follow the cam (:func:`~valveid.dynamics.sweep.follows`).

    ``first_lost[i]`` is the index into ``speeds`` of the first speed where set ``i`` does not
    follow, or -1 if it always does (right-censored); a set that does not follow at
    ``speeds[0]`` is left-censored. Between that speed and the one below, every set is bisected
    to ``resolution_rpm`` (:func:`~valveid.dynamics.sweep.bisect_brackets`: the sets of one
    grid interval are solved together, one batched solve per speed).
    """
    speeds = np.asarray(speeds, dtype=float)
    k = np.asarray(first_lost, dtype=np.int64)
    lower = np.where(k > 0, speeds[np.maximum(k - 1, 0)], np.where(k == 0, -np.inf, speeds[-1]))
    upper = np.where(k >= 0, speeds[np.maximum(k, 0)], np.inf)
    inner = np.flatnonzero(k > 0)

    def lost(speed: float, rows: np.ndarray) -> np.ndarray:
        summaries = summarize_draws(valvetrain, [sets[inner[r]] for r in rows], speed)
        return np.array([not x["follows"] for x in summaries])

    if inner.size:
        lower[inner], upper[inner] = bisect_brackets(
            lost, lower[inner], upper[inner], resolution_rpm
        )
    return NoFollow(lower, upper, (float(speeds[0]), float(speeds[-1])), float(resolution_rpm))


def replicate_records(
    problem: Problem,
    theta: np.ndarray,
    *,
    sigma: np.ndarray | None = None,
    rng: int | np.random.Generator | None = None,
) -> list[dict[str, np.ndarray]]:
    """Replicated records: the model at every record's angles plus measurement noise.

    Parameters
    ----------
    problem : Problem
        The fitted problem (its records give the angles and nuisance terms, its noise model
        the kind of errors).
    theta : numpy.ndarray
        ``(n, k)`` parameter vectors in ``problem.names`` order (nuisance terms included).
    sigma : numpy.ndarray, optional
        ``(n, n_groups)`` noise scale of each row and record's channel
        (``problem.noise_groups``). Default: drawn from its posterior given each row
        (:meth:`NoiseModel.sample_sigma
        <valveid.identification.likelihood.NoiseModel.sample_sigma>`), so the replicated
        records carry the sigmas' uncertainty.
    rng : int, numpy.random.Generator or None
        Seed of the sigmas (drawn first) and the errors, drawn record by record, then row by
        row, then channel by channel, ``m`` values at a time.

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
    models = problem.predict_batch(theta)
    groups = problem.noise_groups
    if sigma is None:
        raw = np.concatenate(
            [
                models[g.record][g.channel] - problem.records[g.record].channels[g.channel]
                for g in groups
            ],
            axis=1,
        )
        sigma = problem.noise.sample_sigma(raw, rng)
    index = {(g.record, g.channel): j for j, g in enumerate(groups)}
    out = []
    for i, model in enumerate(models):
        replicated = {c: v.copy() for c, v in model.items()}
        for row in range(np.shape(theta)[0]):
            for c, values in replicated.items():
                scale = sigma[row, index[(i, c)]]
                values[row] += problem.noise.sample_errors(np.array([scale]), values.shape[1], rng)[
                    0
                ]
        out.append(replicated)
    return out


def replicate_walkers(
    posterior: Posterior, draws: int, *, rng: int | np.random.Generator | None = None
) -> tuple[dict[str, np.ndarray] | None, dict[str, np.ndarray] | None]:
    """Replicated records for the last steps of every walker, in ArviZ's layout.

    The last ``max(1, draws // walkers)`` kept steps of every walker are re-simulated at the
    records' angles with the fit's nuisance terms, and noise of sigmas drawn from their
    posterior is added (:func:`replicate_records`).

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
    problem = posterior.problem()
    walkers, k = posterior.chains, len(posterior.names)
    chain = posterior.samples.reshape(-1, walkers, k)
    steps = max(1, min(chain.shape[0], draws // walkers))
    theta = chain[-steps:].reshape(-1, k)  # step-major: row s * walkers + w
    replicated = replicate_records(problem, theta, rng=rng)
    predictive, observed = {}, {}
    for i, (rec, channels) in enumerate(zip(problem.records, replicated, strict=True)):
        for c, values in rec.channels.items():
            observed[f"{c}_r{i}"] = np.asarray(values)
            predictive[f"{c}_r{i}"] = channels[c].reshape(steps, walkers, -1)
    return predictive, observed
