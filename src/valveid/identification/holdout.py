"""Held-out speeds: fit without a speed's records, predict them, and see whether they fall inside
the prediction's band.

A model that is right where it was fitted can still be wrong at a speed it has not seen, which is
what a valve-train model is for (jump, bounce and surge at speeds not measured). For a held-out
camshaft speed, the problem is refitted on the other records (least squares, warm-started from
the fit on all of them), and the held-out records are predicted with the refit's parameters and
shared nuisance terms. The predictive band at each held-out sample is Gaussian: the refit's
parameter covariance carried through the prediction's Jacobian (a Laplace approximation; a
parameter the training records do not determine at all keeps its prior's variance), plus
the noise of the channel as the refit's residuals give it (which holds any discrepancy's
variance too: the residuals are misfit plus noise). The report is the fraction of held-out
samples inside the band at its level (:data:`LEVEL`, 90 %) and the mean log predictive density
per sample, which compares candidate models (:mod:`valveid.pipeline.identify`).

The nuisance terms must be shared by the records (one rig, one probe mounting): a record's own
phase and offsets cannot be known before it is measured.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields

import numpy as np
from scipy import stats

from valveid.errors import ConfigError
from valveid.identification.fit_config import NuisanceSettings
from valveid.identification.least_squares import minimize
from valveid.identification.problem import Problem
from valveid.identification.results import FitResult
from valveid.io.records import Record

LEVEL = 0.9


@dataclass(frozen=True)
class HeldOut:
    """The prediction of one held-out camshaft speed.

    Attributes
    ----------
    cam_rpm : float
    records : list of str
        The held-out records' names.
    level : float
        The band's nominal coverage.
    coverage : float
        Fraction of the held-out samples inside the band, over every channel.
    coverage_by_channel, rms_by_channel : dict
        Per channel; the RMS of the prediction's error, in the channel's unit.
    log_score : float
        Mean log predictive density per held-out sample.
    values : dict
        The refit's free parameters.
    log_density : numpy.ndarray
        The log predictive density of each held-out sample, channel by channel in the order of
        the held-out problem's noise groups (not written to JSON).
    """

    cam_rpm: float
    records: list[str]
    level: float
    coverage: float
    coverage_by_channel: dict[str, float]
    rms_by_channel: dict[str, float]
    log_score: float
    values: dict[str, float]
    log_density: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False, compare=False)

    def to_dict(self) -> dict:
        """JSON form (without the pointwise densities)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "log_density"}


def _record_name(rec: Record, i: int) -> str:
    return rec.path.rsplit("/", 1)[-1] if rec.path else f"record {i}"


def check_nuisance(nuisance: NuisanceSettings) -> None:
    """Refuse nuisance terms with which a held-out speed cannot be predicted.

    Raises
    ------
    ConfigError
        Per-record phase or offsets (``nuisance.shared = false``): a record's own terms cannot
        be known before it is measured.
    """
    if nuisance.enabled and not nuisance.shared:
        raise ConfigError(
            "held-out speeds need nuisance terms shared by the records (nuisance.shared = "
            "true): a record's own phase and offsets cannot be known before it is measured"
        )


def _covariance(fit: FitResult, problem: Problem) -> np.ndarray:
    """The fit's parameter covariance in the order of ``problem.names``.

    A parameter at a bound of its box (no standard error) is held there and moves nothing. One
    the records did not determine (an infinite standard error: no sensitivity, or a null
    direction of the information) keeps its prior's variance, uncorrelated: its posterior is its
    prior, and it may well matter at the speed held out.
    """
    names = problem.names
    order = [fit.names.index(n) for n in names]
    se = np.array([fit.stderr[n] for n in names], dtype=float)
    unknown = np.isinf(se)
    se = np.where(np.isfinite(se), se, 0.0)
    corr = np.asarray(fit.correlation, dtype=float)[np.ix_(order, order)]
    corr = np.where(np.isfinite(corr) & ~unknown[:, None] & ~unknown[None, :], corr, 0.0)
    cov = corr * np.outer(se, se)
    for j in np.flatnonzero(unknown):
        cov[j, j] = problem.priors[names[j]].variance()
    return cov


def hold_out(
    build: Callable[..., object],
    records: Sequence[Record],
    held: Sequence[int],
    full: FitResult,
    *,
    level: float = LEVEL,
    rng: int | np.random.Generator | None = 0,
) -> HeldOut:
    """Refit without the records ``held`` (indices into ``records``) and predict them.

    Parameters
    ----------
    build : callable
        ``build(records, noise=None) -> Problem``: the problem of the fit for other records
        (the same valve train, free names, priors and nuisance settings); ``noise`` fixes the
        channels' noise.
    records : sequence of Record
        All records of the full fit, in its order.
    held : sequence of int
        The held-out records.
    full : FitResult
        The fit on all records: the refit starts from it.
    level : float
        Nominal coverage of the band.
    rng : int or Generator, optional
        For the refit's starts.

    Raises
    ------
    ConfigError
        If nothing is left to fit on, or the nuisance terms are per record.
    """
    held = sorted(set(int(i) for i in held))
    train = [r for i, r in enumerate(records) if i not in held]
    if not train:
        raise ConfigError("holding out every record leaves nothing to fit on")
    problem = build(train)
    # the full fit's sigmas as the first guess of the estimated ones, so that the first solve is
    # weighted as the last; the estimate is still the training records' own
    problem = problem.with_noise(problem.noise.with_guess(full.channel_sigma()))
    check_nuisance(problem.nuisance)
    start = [full.values[n] for n in problem.names]
    refit = minimize(problem, starts=1, rng=rng, start=start)
    test = build([records[i] for i in held], noise=refit.channel_sigma())
    theta = np.array([refit.values[n] for n in test.names])
    cov = _covariance(refit, test)
    _, jac = test.jacobian(theta, central=True)
    preds = test.predict_batch(theta[None, :])
    z = stats.norm.ppf(0.5 + 0.5 * level)
    inside: dict[str, list[np.ndarray]] = {}
    errors: dict[str, list[np.ndarray]] = {}
    log_density = []
    for group, sigma in zip(test.noise_groups, test.noise.sigma, strict=True):
        c = group.channel
        j = jac[group.start : group.stop] * sigma  # the weighted residuals' Jacobian, raw units
        var = np.einsum("ij,jk,ik->i", j, cov, j) + sigma**2
        err = preds[group.record][c][0] - test.records[group.record].channels[c]
        inside.setdefault(c, []).append(np.abs(err) <= z * np.sqrt(var))
        errors.setdefault(c, []).append(err)
        log_density.append(-0.5 * (np.log(2.0 * math.pi * var) + err * err / var))
    flags = np.concatenate([np.concatenate(v) for v in inside.values()])
    pointwise = np.concatenate(log_density)
    return HeldOut(
        cam_rpm=float(records[held[0]].cam_rpm),
        records=[_record_name(records[i], i) for i in held],
        level=float(level),
        coverage=float(flags.mean()),
        coverage_by_channel={c: float(np.concatenate(v).mean()) for c, v in inside.items()},
        rms_by_channel={
            c: float(np.sqrt(np.mean(np.concatenate(v) ** 2))) for c, v in errors.items()
        },
        log_score=float(pointwise.mean()),
        values={n: float(refit.values[n]) for n in refit.names},
        log_density=pointwise,
    )


def speed_groups(records: Sequence[Record]) -> dict[float, list[int]]:
    """Record indices per camshaft speed."""
    groups: dict[float, list[int]] = {}
    for i, rec in enumerate(records):
        groups.setdefault(float(rec.cam_rpm), []).append(i)
    return groups


def leave_one_speed_out(
    build: Callable[..., object],
    records: Sequence[Record],
    full: FitResult,
    *,
    speeds: Sequence[float] | None = None,
    level: float = LEVEL,
    rng: int | np.random.Generator | None = 0,
) -> list[HeldOut]:
    """:func:`hold_out` for each camshaft speed in turn (or the ``speeds`` given).

    Raises
    ------
    ConfigError
        A speed given that no record has, or a single speed in all.
    """
    groups = speed_groups(records)
    if len(groups) < 2:
        raise ConfigError("held-out speeds need records at two camshaft speeds at least")
    chosen = sorted(groups) if speeds is None else [float(s) for s in speeds]
    for s in chosen:
        if s not in groups:
            raise ConfigError(
                f"no record at camshaft speed {s:g} rpm to hold out; the records are at "
                f"{', '.join(f'{g:g}' for g in sorted(groups))}"
            )
    return [
        hold_out(
            build,
            records,
            groups[s],
            full,
            level=level,
            rng=rng,
        )
        for s in chosen
    ]


def score_difference(better: Sequence[HeldOut], other: Sequence[HeldOut]) -> tuple[float, float]:
    """How much better ``better`` predicts the held-out samples than ``other``: the difference of
    their summed log predictive densities and its standard error from the paired pointwise
    differences (``sqrt(n var(d))``), as ``loo_compare`` reports ``elpd_diff`` and ``se_diff``
    (Vehtari, Gelman and Gabry 2017). Both must hold out the same speeds of the same records.

    Raises
    ------
    ValueError
        If the two did not predict the same held-out samples.
    """
    a = np.concatenate([h.log_density for h in better]) if better else np.empty(0)
    b = np.concatenate([h.log_density for h in other]) if other else np.empty(0)
    speeds_a, speeds_b = [h.cam_rpm for h in better], [h.cam_rpm for h in other]
    if a.size == 0 or a.size != b.size or speeds_a != speeds_b:
        raise ValueError("the two candidates did not predict the same held-out samples")
    d = a - b
    return float(d.sum()), float(np.sqrt(d.size * d.var(ddof=1))) if d.size > 1 else 0.0
