"""Multistart bounded least squares with lmfit, noise estimation and uncertainty.

:func:`minimize` minimises the chi-square of a :class:`~valveid.identification.problem.Problem`
with lmfit's ``least_squares`` method (scipy's trust-region reflective algorithm, bounds
handled natively) from several starts:

1. the valve train's own values clipped into the box, then ``starts - 1`` Latin-hypercube
   points in the box (:class:`scipy.stats.qmc.LatinHypercube`, seeded from ``rng``);
2. the Jacobian is supplied (:meth:`Problem.jacobian`): forward differences of 1 % of each box
   width, all perturbed sets solved in one parallel batch per speed. Much smaller steps (scipy's
   default) would differentiate the adaptive solver's step-sequence noise;
3. if the noise of some channel was not given, the fit above uses a rough guess
   (0.01 channel units); the noise is then estimated per channel from the residuals at the
   best fit, ``sigma_c^2 = SS_c / (n_c - k n_c / n)`` (the ``k`` degrees of freedom shared in
   proportion to the samples), and the fit is repeated with it, from the :data:`REFITS` end
   points that are best under the new weights; the noise is estimated again at the new
   optimum and the fit repeated from there until the estimate changes by at most
   :data:`NOISE_RTOL` (at most :data:`NOISE_ROUNDS` fits), since the rough first weights can
   hold the first optimum, and the noise estimated there, far from the weighted one;
4. at the optimum the Jacobian is recomputed with central differences; the covariance of the
   box-scaled parameters is ``inv(Js^T Js)`` (no rescaling by the reduced chi-square: the
   residuals are already divided by the given or estimated noise), giving standard errors,
   correlations and the identifiability diagnostics of
   :mod:`valveid.identification.identifiability`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import lmfit
import numpy as np
from scipy.stats import qmc

import valveid
from valveid import defaults, seeding
from valveid.errors import ConfigError
from valveid.identification import identifiability as ident
from valveid.identification.criteria import criteria
from valveid.identification.problem import FAILED_RESIDUAL, Problem
from valveid.identification.results import FitResult
from valveid.identification.start_journal import StartJournal, fit_key

logger = logging.getLogger(__name__)

METHODS = ("least_squares", "leastsq", "nelder", "powell")
REL_STEP = 1e-2
#: End points re-fitted after the noise estimate (best first, under the new weights).
NOISE_ROUNDS = 3
NOISE_RTOL = 0.01
REFITS = 3
#: Residual evaluations per re-fit of a profile point.
PROFILE_NFEV = 15
#: scipy ``least_squares`` tolerances (relative change of cost, step and gradient).
TOLERANCES = {"ftol": 1e-7, "xtol": 1e-7, "gtol": 1e-8}


def minimize(
    problem: Problem,
    *,
    starts: int = defaults.STARTS,
    rng: int | np.random.Generator | None = None,
    method: str = "least_squares",
    progress: bool | Callable[[int, int], None] | None = None,
    profile: bool = False,
    profile_points: int = 7,
    max_nfev: int | None = None,
    rel_step: float = REL_STEP,
    journal: str | os.PathLike[str] | None = None,
    start: Sequence[float] | None = None,
) -> FitResult:
    """Identify the free parameters of ``problem`` by multistart least squares.

    Parameters
    ----------
    problem : Problem
    starts : int
        Number of starts (the first is the valve train's values clipped into the box).
    rng : int, numpy.random.Generator or None
        Seeds the Latin-hypercube starts (normalised by :func:`numpy.random.default_rng`); an
        int is recorded in the result as ``seed``.
    method : str
        lmfit method; ``"least_squares"`` (trust region reflective, default) gets the batched
        Jacobian. Valid: ``least_squares``, ``leastsq``, ``nelder``, ``powell``.
    progress : bool or callable, optional
        ``True`` shows a tqdm bar over the starts; a callable gets ``(done, total)``.
    profile : bool
        Also compute profile likelihoods of the registry (physical) parameters
        (``profile_points`` short re-fits each; nuisance terms are judged from the Fisher
        information alone).
    profile_points : int
    max_nfev : int, optional
        Residual evaluations per start; default ``30 * (k + 1)``.
    rel_step : float
        Finite-difference step as a fraction of each box width.
    journal : path, optional
        Record each finished start here (:mod:`valveid.identification.start_journal`); a
        rerun of the same fit with the same journal skips the starts already done.
    start : sequence of float, optional
        The first start instead of the problem's default point (a warm start from a related
        fit; clipped into the box).

    Returns
    -------
    FitResult

    Raises
    ------
    ConfigError
        Unknown method or ``starts < 1``.
    """
    if method not in METHODS:
        raise ConfigError(f"unknown least-squares method '{method}'; valid: {', '.join(METHODS)}")
    if int(starts) < 1:
        raise ConfigError(f"starts must be at least 1, got {starts}")
    rng, seed = seeding.generator(rng)
    k = problem.k
    nfev = int(max_nfev) if max_nfev is not None else 30 * (k + 1)
    x0s = start_points(problem, int(starts), rng, first=start)
    report = _progress(progress, len(x0s))
    book = StartJournal(
        journal, fit_key(problem.to_dict(), x0s, method=method, nfev=nfev, rel_step=rel_step)
    )
    runs = []
    for i, x0 in enumerate(x0s):
        if i not in book.done:
            book.record(i, _minimize(problem, x0, method=method, max_nfev=nfev, rel_step=rel_step))
        runs.append(book.done[i])
        logger.info(
            "start %d/%d: chi2 %.6g (%s)", i + 1, len(x0s), runs[-1]["chi2"], runs[-1]["message"]
        )
        report(i + 1)
    best = min(runs, key=lambda r: r["chi2"])
    final = problem
    estimate = [c for c in problem.channels if c not in problem.noise.given]
    if estimate and math.isfinite(best["chi2"]):
        sigma = estimate_noise(problem, best["x"])
        final = problem.with_noise(sigma)
        # the new weights move the optimum: refit from the best few end points under them
        ends = final.chi_square(np.array([r["x"] for r in runs]))
        starts_x = [runs[i]["x"] for i in np.argsort(ends)[:REFITS] if np.isfinite(ends[i])]
        for round_ in range(NOISE_ROUNDS):
            logger.info("estimated noise %s; refitting from %d end points", sigma, len(starts_x))
            refits = [
                _minimize(final, x, method=method, max_nfev=nfev, rel_step=rel_step)
                for x in starts_x
            ]
            best = min(refits, key=lambda r: r["chi2"]) if refits else best
            # the first pass's weights can hold its optimum far from the noise-weighted one, and
            # the noise estimated there with it: estimate again at the new optimum until stable
            again = estimate_noise(problem, best["x"])
            stable = all(abs(again[c] / sigma[c] - 1.0) <= NOISE_RTOL for c in sigma)
            if stable or round_ == NOISE_ROUNDS - 1:
                break
            sigma = again
            final = problem.with_noise(sigma)
            starts_x = [best["x"]]
    # chi-square of every start's end point under the final noise, in one batch
    chi2_ends = final.chi_square(np.array([r["x"] for r in runs]))
    result = _summarise(
        final,
        best,
        runs,
        x0s,
        chi2_ends,
        rel_step=rel_step,
        profile=profile,
        profile_points=profile_points,
        method=method,
        seed=seed,
    )
    n_eval = problem.evaluations + (final.evaluations if final is not problem else 0)
    n_fail = problem.failures + (final.failures if final is not problem else 0)
    return dataclasses.replace(result, n_evaluations=n_eval, n_failures=n_fail)


def start_points(
    problem: Problem,
    starts: int,
    rng: np.random.Generator,
    *,
    first: Sequence[float] | None = None,
) -> np.ndarray:
    """``first`` (default: the problem's default point) clipped into the box, then
    Latin-hypercube points scaled into it (uniform in each parameter's coordinate: log-uniform
    on a log scale)."""
    box = problem.scales.box(problem.bounds)
    lo, width = box[:, 0], box[:, 1] - box[:, 0]
    if first is None:
        points = [problem.default_theta()]
    else:
        points = [
            np.clip(np.asarray(first, dtype=float), problem.bounds[:, 0], problem.bounds[:, 1])
        ]
    if starts > 1:
        try:
            sampler = qmc.LatinHypercube(d=problem.k, rng=rng)
        except TypeError:  # scipy < 1.15
            sampler = qmc.LatinHypercube(d=problem.k, seed=rng)
        points.extend(problem.scales.to_physical(lo + width * sampler.random(starts - 1)))
    return np.array(points)


def estimate_noise(problem: Problem, theta: np.ndarray) -> dict[str, float]:
    """Noise sigma per channel from residuals at ``theta`` with a degrees-of-freedom correction."""
    raw = problem.raw_residuals(theta)
    n_total = problem.ndata
    out = {}
    for c in problem.channels:
        r = np.concatenate([rec[c] for rec in raw if c in rec])
        dof = r.size - problem.k * r.size / n_total
        out[c] = float(np.sqrt(np.sum(r * r) / max(dof, 1.0)))
    return out


def _minimize(
    problem: Problem,
    x0: np.ndarray,
    *,
    method: str,
    max_nfev: int,
    rel_step: float,
    fixed_index: int | None = None,
) -> dict[str, Any]:
    """One lmfit minimisation from ``x0`` (optionally with one parameter held fixed).

    lmfit varies each parameter's coordinate (:attr:`Problem.scales`: the log of a log-scale
    parameter) within the box in that coordinate.
    """
    scales = problem.scales
    box = scales.box(problem.bounds)
    u0 = scales.to_internal(np.clip(x0, problem.bounds[:, 0], problem.bounds[:, 1]))
    params = lmfit.Parameters()
    for j in range(problem.k):
        lo, hi = box[j]
        params.add(
            _lmfit_name(j),
            value=float(np.clip(u0[j], lo, hi)),
            min=float(lo),
            max=float(hi),
            vary=j != fixed_index,
        )
    vary = [j for j in range(problem.k) if j != fixed_index]

    def vector(p: lmfit.Parameters) -> np.ndarray:
        return scales.to_physical(np.array([p[_lmfit_name(j)].value for j in range(problem.k)]))

    def residual(p: lmfit.Parameters) -> np.ndarray:
        return problem.residuals(vector(p))

    kws: dict[str, Any] = {}
    if method == "least_squares":

        def jac(p: lmfit.Parameters) -> np.ndarray:
            x = vector(p)
            jx = problem.jacobian(x, rel_step=rel_step)[1]
            if scales.any_log:  # d r / d log x = x d r / d x
                jx = jx * np.where(scales.log, x, 1.0)
            return jx[:, vary]

        kws = {"Dfun": jac, "x_scale": (box[:, 1] - box[:, 0])[vary], **TOLERANCES}
    out = lmfit.minimize(
        residual, params, method=method, max_nfev=max_nfev, calc_covar=False, **kws
    )
    x = vector(out.params)
    chi2 = float(out.chisqr) if out.residual is not None else math.inf
    if not math.isfinite(chi2) or np.all(out.residual == FAILED_RESIDUAL):
        chi2 = math.inf
    return {
        "x": x,
        "chi2": chi2,
        "success": bool(out.success),
        "message": str(out.message),
        "nfev": int(out.nfev),
        "aborted": bool(out.aborted),
    }


def _lmfit_name(j: int) -> str:
    """lmfit parameter names must be identifiers; registry and nuisance names are, but keep
    them short and collision-free."""
    return f"p{j}"


def _progress(
    progress: bool | Callable[[int, int], None] | None, total: int
) -> Callable[[int], None]:
    if progress is None or progress is False:
        return lambda done: None
    if callable(progress):
        return lambda done: progress(done, total)
    from tqdm.auto import tqdm

    bar = tqdm(total=total, desc="least-squares starts", unit="start")

    def report(done: int) -> None:
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    return report


def _summarise(
    problem: Problem,
    best: dict[str, Any],
    runs: list[dict[str, Any]],
    x0s: np.ndarray,
    chi2_ends: np.ndarray,
    *,
    rel_step: float,
    profile: bool,
    profile_points: int,
    method: str,
    seed: int | None,
) -> FitResult:
    names = problem.names
    x = best["x"]
    res, jac = problem.jacobian(x, rel_step=rel_step, central=True)
    chi2 = float(np.sum(res * res))
    jac_scaled = jac * problem.width
    summary = ident.fisher_summary(jac_scaled, names)
    sens = np.array([summary["sensitivity"][n] for n in names])
    cov_s = ident.covariance_scaled(summary["fisher"], sens)
    var = np.diag(cov_s)
    stderr = np.sqrt(np.where(var >= 0, var, np.nan)) * problem.width
    with np.errstate(invalid="ignore", divide="ignore"):
        sd = np.sqrt(np.abs(var))
        corr = cov_s / np.outer(sd, sd)
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    profiles = None
    if profile:

        def refit(x0: np.ndarray, j: int) -> tuple[np.ndarray, float]:
            r = _minimize(
                problem, x0, method=method, max_nfev=PROFILE_NFEV, rel_step=rel_step, fixed_index=j
            )
            return r["x"], r["chi2"]

        profiles = ident.profile_likelihood(
            problem, x, chi2, refit, points=profile_points, names=problem.names_physical
        )
    verdicts = ident.verdicts(problem, x, stderr, summary["sensitivity"], profiles)
    n = problem.ndata
    crit = criteria(problem, x)
    raw = problem.raw_residuals(x)
    record_rms = []
    for i, (rec, r) in enumerate(zip(problem.records, raw, strict=True)):
        name = Path(rec.path).name if rec.path else None
        row: dict[str, Any] = {"record": i, "path": name, "cam_rpm": rec.cam_rpm}
        row.update({c: float(np.sqrt(np.mean(v * v))) for c, v in r.items()})
        record_rms.append(row)
    starts = [
        {
            "start": problem.values(x0),
            "value": problem.values(r["x"]),
            "chi_square": float(c),
            "success": r["success"],
            "message": r["message"],
            "nfev": r["nfev"],
        }
        for x0, r, c in zip(x0s, runs, chi2_ends, strict=True)
    ]
    at_bound = [
        n_
        for n_, v, (lo, hi) in zip(names, x, problem.bounds, strict=True)
        if min(v - lo, hi - v) <= 1e-6 * (hi - lo)
    ]
    success = bool(best["success"]) and math.isfinite(chi2)
    message = best["message"]
    if at_bound:
        message += f"; at a bound of the box: {', '.join(at_bound)}"
    return FitResult(
        names=list(names),
        values=problem.values(x),
        stderr={n_: float(s) for n_, s in zip(names, stderr, strict=True)},
        bounds={
            n_: (float(lo), float(hi)) for n_, (lo, hi) in zip(names, problem.bounds, strict=True)
        },
        correlation=[[float(v) for v in row] for row in corr],
        fisher_eigenvalues=summary["eigenvalues"],
        condition_number=summary["condition_number"],
        noise_sigma=dict(problem.noise.sigma),
        chi_square=chi2,
        ndata=n,
        aic=crit.aic,
        bic=crit.bic,
        record_rms=record_rms,
        starts=starts,
        identifiability=verdicts,
        success=success,
        message=message,
        n_evaluations=0,
        n_failures=0,
        seed=seed,
        problem_definition=problem.to_dict(),
        version=valveid.__version__,
        fisher_weakest_direction=summary["weakest_direction"],
        assessment={"criteria": crit.to_dict()},
    )
