"""Multistart bounded least squares with lmfit, noise estimation and uncertainty.

:func:`minimize` minimises the chi-square of a :class:`~valveid.identification.problem.Problem`
with lmfit's ``least_squares`` method (scipy's trust-region reflective algorithm, bounds
handled natively) from several starts. A Gaussian prior (normal or lognormal: a measured input
of ``[known]``, or one the user gave) adds its standardised deviation as one more residual
(:meth:`Problem.prior_residuals <valveid.identification.problem.Problem.prior_residuals>`), so
the optimum is the posterior mode under the flat priors of the others and the covariance holds
the measurement; flat priors only set the box. The steps:

1. the valve train's own values clipped into the box, then ``starts - 1`` Latin-hypercube
   points in the box (:class:`scipy.stats.qmc.LatinHypercube`, seeded from ``rng``);
2. the Jacobian is supplied (:meth:`Problem.jacobian`): forward differences of 1 % of each box
   width, all perturbed sets solved in one parallel batch per speed. Much smaller steps (scipy's
   default) would differentiate the adaptive solver's step-sequence noise;
3. every record's channel has its own noise sigma (:mod:`valveid.identification.likelihood`).
   Those not given start from a rough guess; after the starts, every sigma is estimated from
   its group's residuals at the best fit (:meth:`NoiseModel.estimate
   <valveid.identification.likelihood.NoiseModel.estimate>`, degrees of freedom shared in
   proportion to the samples), and the fit is repeated under the new weights from the
   :data:`REFITS` end points that are best under them; the sigmas are estimated again at the
   new optimum and the fit repeated from there until no sigma changes by more than
   :data:`NOISE_RTOL` (at most :data:`NOISE_ROUNDS` fits). For Student-t noise the same loop
   updates the robust weights too (iteratively reweighted least squares), also when every
   sigma is given;
4. at the optimum the Jacobian is recomputed with central differences; the covariance of the
   box-scaled parameters is the inverse Fisher information ``inv(Js^T Js)`` (the residuals
   are already divided by their sigmas; Student-t noise weights each sample by its expected
   information ``(nu + 1) / ((nu + 3) sigma^2)``; the Gaussian priors add their rows), giving
   standard errors and correlations; the identifiability diagnostics of
   :mod:`valveid.identification.identifiability` are of the records' information alone. A
   parameter at a bound of its box gets no standard error (the Wald approximation needs an
   interior optimum): the others' covariance is that with it held at the bound, and its
   uncertainty is what the profile (:mod:`valveid.identification.profiles`) says. A
   parameter whose derivative no finite-difference step could give (every perturbed solve
   failed, :meth:`Problem.jacobian`) gets none either, and the result's message names it.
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
from valveid.errors import ConfigError, SolverError
from valveid.identification import identifiability as ident
from valveid.identification import profiles
from valveid.identification.criteria import criteria
from valveid.identification.problem import FAILED_RESIDUAL, Problem
from valveid.identification.results import FitResult
from valveid.identification.start_journal import StartJournal, fit_key

logger = logging.getLogger(__name__)

METHODS = ("least_squares", "leastsq", "nelder", "powell")
REL_STEP = 1e-2
#: Fits after the first noise estimate, at most (each followed by a new estimate).
NOISE_ROUNDS = 5
#: Largest relative change of any sigma between two estimates of a settled noise model.
NOISE_RTOL = 0.01
#: End points re-fitted after the first noise estimate (best first, under the new weights).
REFITS = 3
#: Residual evaluations per re-fit of a profile point, per parameter re-fitted.
PROFILE_NFEV_PER_PARAMETER = 20
#: Relative distance to a bound (of the box width, in the parameter's coordinate) within
#: which an estimate is at the bound.
AT_BOUND = 1e-6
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
        Also compute the profile likelihoods of the registry (physical) parameters and their
        90 and 95 % intervals (:mod:`valveid.identification.profiles`: adaptive steps, each
        point re-fitted to convergence; nuisance terms are judged from the Fisher information
        alone).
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
    iterate = bool(np.any(problem.noise.estimated)) or problem.noise.kind == "student_t"
    if iterate and math.isfinite(best["chi2"]):
        if "raw" not in best:  # a start read back from the journal
            best = {**best, "raw": problem.raw_residuals_batch(best["x"][None, :])[0]}
        final = problem.with_noise(problem.noise.estimate(best["raw"], k))
        # the new weights move the optimum: refit from the best few end points under them
        ends = _objective(final, [r["x"] for r in runs])
        starts_x = [runs[i]["x"] for i in np.argsort(ends)[:REFITS] if np.isfinite(ends[i])]
        for _ in range(NOISE_ROUNDS):
            logger.info(
                "noise %s; refitting from %d end points", final.noise.channel_sigma(), len(starts_x)
            )
            refits = [
                _minimize(final, x, method=method, max_nfev=nfev, rel_step=rel_step)
                for x in starts_x
            ]
            best = min(refits, key=lambda r: r["chi2"]) if refits else best
            # the first weights can hold their optimum far from the noise-weighted one, and the
            # sigmas estimated there with it: estimate again at the new optimum until settled
            again = final.noise.estimate(best["raw"], k)
            change = float(np.max(np.abs(again.sigma / final.noise.sigma - 1.0)))
            final = problem.with_noise(again)
            if change <= NOISE_RTOL:
                break
            starts_x = [best["x"]]
        else:
            logger.warning(
                "the noise estimate did not settle within %d fits (last change %.1f %%)",
                NOISE_ROUNDS,
                100 * change,
            )
    # the objective at every start's end point under the final noise, in one batch
    chi2_ends = _objective(final, [r["x"] for r in runs])
    result = _summarise(
        final,
        best,
        runs,
        x0s,
        chi2_ends,
        rel_step=rel_step,
        profile=profile,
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
        x = vector(p)
        return np.concatenate([problem.residuals(x), problem.prior_residuals(x)[0]])

    kws: dict[str, Any] = {}
    if method == "least_squares":

        def jac(p: lmfit.Parameters) -> np.ndarray:
            x = vector(p)
            jx = np.vstack(
                [problem.jacobian(x, rel_step=rel_step)[1], problem.prior_residuals(x)[1]]
            )
            failed = [problem.names[j] for j in vary if not np.all(np.isfinite(jx[:, j]))]
            if failed:
                raise SolverError(
                    f"no finite-difference step of {', '.join(failed)} could be solved at "
                    f"{problem.values(x)}",
                    "failed",
                )
            if scales.any_log:  # d r / d log x = x d r / d x
                jx = jx * np.where(scales.log, x, 1.0)
            return jx[:, vary]

        kws = {"Dfun": jac, "x_scale": (box[:, 1] - box[:, 0])[vary], **TOLERANCES}
    try:
        out = lmfit.minimize(
            residual, params, method=method, max_nfev=max_nfev, calc_covar=False, **kws
        )
    except SolverError as exc:  # a Jacobian that could not be computed ends this start
        x = vector(params)
        logger.warning("a least-squares run stopped: %s", exc)
        return {
            "x": x,
            "chi2": math.inf,
            "raw": np.full(problem.ndata, np.nan),
            "success": False,
            "message": str(exc),
            "nfev": 0,
            "aborted": True,
        }
    x = vector(out.params)
    chi2 = float(out.chisqr) if out.residual is not None else math.inf
    n = problem.ndata
    failed = out.residual is None or np.all(out.residual[:n] == FAILED_RESIDUAL)
    if not math.isfinite(chi2) or failed:
        chi2 = math.inf
    return {
        "x": x,
        "chi2": chi2,
        "raw": np.full(n, np.nan) if failed else out.residual[:n] * problem.noise.scale(),
        "success": bool(out.success),
        "message": str(out.message),
        "nfev": int(out.nfev),
        "aborted": bool(out.aborted),
    }


def _objective(problem: Problem, xs: Sequence[np.ndarray]) -> np.ndarray:
    """What the runs minimise at each of ``xs``: the chi-square and the Gaussian priors' squared
    deviations (:meth:`Problem.prior_residuals`); ``inf`` where a solve failed."""
    xs = np.asarray(xs, dtype=float)
    prior = [float(np.sum(problem.prior_residuals(x)[0] ** 2)) for x in xs]
    return problem.chi_square(xs) + np.asarray(prior)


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
    method: str,
    seed: int | None,
) -> FitResult:
    names, k = problem.names, problem.k
    x = best["x"]
    res, jac = problem.jacobian(x, rel_step=rel_step, central=True)
    chi2 = float(np.sum(res * res))
    noise = problem.noise
    # the Fisher information's Jacobian: raw residuals times the noise's information factor
    jac_scaled = jac * (noise.scale() * noise.fisher_scale())[:, None] * problem.width
    box, u = problem.scales.box(problem.bounds), problem.scales.to_internal(x)
    at_bound = np.minimum(u - box[:, 0], box[:, 1] - u) <= AT_BOUND * (box[:, 1] - box[:, 0])
    derivative = np.all(np.isfinite(jac), axis=0)
    cols = np.flatnonzero(derivative)
    summary = ident.fisher_summary(jac_scaled[:, cols], [names[j] for j in cols])
    sensitivity = {n_: summary["sensitivity"].get(n_, math.nan) for n_ in names}
    # Wald covariance of the interior parameters, those at a bound held there
    inner = np.flatnonzero(derivative & ~at_bound)
    cov_s = np.full((k, k), np.nan)
    if inner.size:  # the records' information and the Gaussian priors', as a measurement's
        informed = np.vstack([jac_scaled, problem.prior_residuals(x)[1] * problem.width])
        block = informed[:, inner]
        sens = np.linalg.norm(block, axis=0)
        cov_s[np.ix_(inner, inner)] = ident.covariance_scaled(block.T @ block, sens)
    var = np.diag(cov_s)
    stderr = np.sqrt(np.where(var >= 0, var, np.nan)) * problem.width
    with np.errstate(invalid="ignore", divide="ignore"):
        sd = np.sqrt(np.abs(var))
        corr = cov_s / np.outer(sd, sd)
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    curves = None
    if profile:
        nfev = PROFILE_NFEV_PER_PARAMETER * k

        def refit(x0: np.ndarray, j: int) -> tuple[np.ndarray, np.ndarray, bool]:
            r = _minimize(
                problem, x0, method=method, max_nfev=nfev, rel_step=rel_step, fixed_index=j
            )
            return r["x"], r["raw"], bool(r["success"]) and math.isfinite(r["chi2"])

        curves = profiles.profile(problem, x, stderr, refit, names=problem.names_physical)
    verdicts = ident.verdicts(problem, x, stderr, sensitivity, curves, at_bound=at_bound)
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
    success = bool(best["success"]) and math.isfinite(chi2)
    message = best["message"]
    if np.any(at_bound):
        bound = [n_ for n_, b in zip(names, at_bound, strict=True) if b]
        message += f"; at a bound of the box (no standard error): {', '.join(bound)}"
    if not np.all(derivative):
        failed = [n_ for n_, d in zip(names, derivative, strict=True) if not d]
        message += (
            f"; no derivative (every perturbed solve failed, a solver failure): {', '.join(failed)}"
        )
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
        noise=problem.noise.to_dict(),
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
