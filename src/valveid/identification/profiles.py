"""Profile likelihoods and their confidence intervals, with adaptive steps.

The profile of parameter ``j`` is the log-likelihood maximised over every other parameter and
every estimated noise sigma with ``theta_j`` held fixed. Its statistic

    ``D(t) = 2 (l_hat - l_p(t))``,   ``l_p(t) = max over the others of l(theta, sigma)``,

is computed with the sigmas profiled group by group
(:meth:`~valveid.identification.likelihood.NoiseModel.profile_log_likelihood`), and the others
re-fitted to convergence at each point. A Gaussian prior (a measured input's) counts in ``l``
as the measurement it stands for, ``-z**2 / 2`` (:meth:`Problem.prior_residuals
<valveid.identification.problem.Problem.prior_residuals>`), as it does in the fit.

Walk (in the parameter's coordinate, the log of a log-scale parameter, like pyPESTO's
profiler): from the optimum outwards on each side; the first step is half the Wald standard
error (or :data:`FIRST_STEP` of the box when there is none), each next step is chosen so that
a quadratic through the optimum and the last point would raise ``D`` by :data:`TARGET_STEP`,
at most :data:`GROWTH` times the previous step; each point's re-fit starts from the previous
point's optimum. A side ends when ``D`` exceeds the 95 % threshold (the crossing is then
located by interpolation in ``sqrt(D)`` and refined by one more re-fit), at the box bound, or
after :data:`MAX_POINTS` points.

Threshold. With every sigma given, ``D`` is asymptotically chi-square with one degree of
freedom: the 95 % interval is where ``D <= 3.84``. With sigmas estimated, the exact result of
the linear-Gaussian model is an F test, ``(SS_p - SS) / s^2 ~ F(1, n - k)``; in terms of ``D``
(``D = n log(SS_p / SS)`` for one sigma) the threshold is ``n log(1 + F_{1, n-k; level} /
(n - k))``, with ``n`` the samples and ``k`` the fitted parameters plus estimated sigmas
(:func:`threshold`). The thresholds are per parameter (intervals one parameter at a time).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import stats

if TYPE_CHECKING:
    from valveid.identification.problem import Problem

logger = logging.getLogger(__name__)

__all__ = ["LEVELS", "profile", "threshold"]

#: Confidence levels of the reported profile intervals.
LEVELS = (0.9, 0.95)
#: Increase of ``D`` aimed at per step.
TARGET_STEP = 0.75
#: First step as a fraction of the box (in the parameter's coordinate) without a standard error.
FIRST_STEP = 0.02
#: Largest factor between two consecutive steps.
GROWTH = 4.0
#: Smallest step, as a fraction of the box.
MIN_STEP = 1e-4
#: Points per side at most.
MAX_POINTS = 12

Refit = Callable[[np.ndarray, int], tuple[np.ndarray, np.ndarray, bool]]


def threshold(level: float, n: int, k: int, sigma_estimated: bool) -> float:
    """The profile statistic's threshold of a ``level`` interval (see the module docstring).

    Examples
    --------
    >>> round(threshold(0.95, 1000, 5, False), 4)
    3.8415
    >>> round(threshold(0.95, 20, 3, True), 3)  # few samples, sigma estimated: wider
    4.651
    """
    if not sigma_estimated:
        return float(stats.chi2.ppf(level, 1))
    dof = max(n - k, 1)
    return float(n * math.log1p(stats.f.ppf(level, 1, dof) / dof))


def _crossing(u: np.ndarray, d: np.ndarray, t: float) -> float | None:
    """Where a walk (``u`` outwards, ``d`` its statistic) first reaches ``t``: interpolated
    linearly in ``sqrt(D)``, which is linear in ``u`` for a quadratic profile."""
    above = np.flatnonzero(d >= t)
    if above.size == 0:
        return None
    i = int(above[0])
    if i == 0:
        return float(u[0])
    a, b = math.sqrt(max(d[i - 1], 0.0)), math.sqrt(d[i])
    w = (math.sqrt(t) - a) / (b - a) if b > a else 1.0
    return float(u[i - 1] + w * (u[i] - u[i - 1]))


def profile(
    problem: Problem,
    theta: np.ndarray,
    stderr: np.ndarray,
    refit: Refit,
    *,
    names: list[str] | None = None,
) -> dict[str, dict[str, Any]]:
    """Profiles of the parameters ``names`` (default all) around the optimum ``theta``.

    Parameters
    ----------
    problem : Problem
        The fitted problem (its noise model gives the profiled log-likelihood).
    theta : numpy.ndarray
        The optimum.
    stderr : numpy.ndarray
        Wald standard errors at it (NaN where there is none), for the first step.
    refit : callable
        ``refit(x0, j) -> (x, raw, converged)``: re-fit every parameter but ``j`` from ``x0``
        (``x0[j]`` held), returning the optimum, its raw residuals ``(ndata,)`` and whether
        the optimiser converged.
    names : list of str, optional

    Returns
    -------
    dict
        name -> ``{"grid", "statistic", "converged", "threshold", "interval", "reaches"}``:
        the points (values, sorted), ``D`` at each, whether each re-fit converged, the
        threshold per level (``"90"``, ``"95"``), the interval per level (``[lower, upper]``)
        and per level which ends of the box the interval reaches (``"lower"``, ``"upper"``).
    """
    noise = problem.noise
    sigma_estimated = bool(np.any(noise.estimated))
    k = problem.k + int(np.count_nonzero(noise.estimated))
    thresholds = {
        f"{100 * lv:.0f}": threshold(lv, problem.ndata, k, sigma_estimated) for lv in LEVELS
    }
    walker = _Walker(problem, theta, refit, max(thresholds.values()))
    se_u = problem.scales.spread(theta, np.nan_to_num(stderr, nan=np.inf))
    out: dict[str, dict[str, Any]] = {}
    for j, name in enumerate(problem.names):
        if names is not None and name not in names:
            continue
        lo, hi = walker.box[j]
        first = 0.5 * se_u[j] if np.isfinite(se_u[j]) and se_u[j] > 0 else FIRST_STEP * (hi - lo)
        first = float(np.clip(first, MIN_STEP * (hi - lo), 0.25 * (hi - lo)))
        points = [(float(walker.u0[j]), 0.0, True)]
        ends = {}
        for side, limit in ((-1, lo), (1, hi)):
            wu, wd, more = walker.side(j, side, first)
            ends[side] = (wu, wd, limit)
            points.extend(more)
        points.sort()
        intervals, reaches = {}, {}
        for key, t in thresholds.items():
            lo_hi, hit = [], []
            for side in (-1, 1):
                wu, wd, limit = ends[side]
                c = _crossing(wu, np.maximum.accumulate(wd), t)
                if c is None:
                    c = float(wu[-1])
                    if c == limit:
                        hit.append("lower" if side < 0 else "upper")
                lo_hi.append(c)
            intervals[key] = [walker.value(j, lo_hi[0]), walker.value(j, lo_hi[1])]
            reaches[key] = hit
        out[name] = {
            "grid": [walker.value(j, p[0]) for p in points],
            "statistic": [float(p[1]) for p in points],
            "converged": [bool(p[2]) for p in points],
            "threshold": thresholds,
            "interval": intervals,
            "reaches": reaches,
        }
        logger.debug("profile %s: interval %s", name, intervals)
    return out


class _Walker:
    """The walk of one side of one profile (see the module docstring)."""

    def __init__(self, problem: Problem, theta: np.ndarray, refit: Refit, t_stop: float) -> None:
        self.problem, self.refit, self.t_stop = problem, refit, t_stop
        self.scales = problem.scales
        self.box = problem.scales.box(problem.bounds)
        self.theta = np.asarray(theta, dtype=float)
        self.u0 = self.scales.to_internal(self.theta)
        raw0 = problem.raw_residuals_batch(self.theta[None, :])
        self.ell0 = self._objective(self.theta, raw0[0])

    def _objective(self, x: np.ndarray, raw: np.ndarray) -> float:
        """The profiled log likelihood at ``x`` (its raw residuals ``raw``) and the Gaussian
        priors' log kernels (:meth:`Problem.prior_residuals`), which the refits also minimise."""
        z = self.problem.prior_residuals(x)[0]
        ell = float(self.problem.noise.profile_log_likelihood(raw[None, :])[0])
        return ell - 0.5 * float(z @ z)

    def value(self, j: int, uj: float) -> float:
        """The value of parameter ``j`` at coordinate ``uj``."""
        u = self.u0.copy()
        u[j] = uj
        return float(self.scales.to_physical(u)[j])

    def statistic(self, j: int, uj: float, x_start: np.ndarray) -> tuple[float, np.ndarray, bool]:
        """``D`` with parameter ``j`` held at coordinate ``uj``, re-fitted from ``x_start``."""
        u = self.scales.to_internal(x_start)
        u[j] = uj
        x, raw, ok = self.refit(self.scales.to_physical(u), j)
        d = 2.0 * (self.ell0 - self._objective(x, raw))
        return d, x, ok

    def side(
        self, j: int, side: int, first: float
    ) -> tuple[np.ndarray, np.ndarray, list[tuple[float, float, bool]]]:
        """Walk outwards on one side; the coordinates and statistics in walking order, and the
        points (coordinate, statistic, converged)."""
        lo, hi = self.box[j]
        width, limit = hi - lo, lo if side < 0 else hi
        walk_u, walk_d, points = [float(self.u0[j])], [0.0], []
        x_prev, step = self.theta.copy(), first
        for _ in range(MAX_POINTS):
            uj = walk_u[-1] + side * step
            if side * (uj - limit) >= 0:
                uj = float(limit)
            d, x, ok = self.statistic(j, uj, x_prev)
            walk_u.append(uj)
            walk_d.append(d)
            points.append((uj, d, ok))
            if np.isfinite(d):
                x_prev = x
            if d >= self.t_stop or uj == limit or not np.isfinite(d):
                break
            # a quadratic through the optimum and this point: the step adding TARGET_STEP
            dist = abs(uj - self.u0[j])
            want = dist * math.sqrt(1.0 + TARGET_STEP / d) - dist if d > 1e-3 else GROWTH * step
            step = float(np.clip(want, MIN_STEP * width, GROWTH * step))
        wu, wd = np.array(walk_u), np.array(walk_d)
        cross = _crossing(wu, np.maximum.accumulate(wd), self.t_stop)
        if cross is not None and np.all(np.abs(wu - cross) > MIN_STEP * width):
            d, _, ok = self.statistic(j, cross, x_prev)  # refine the crossing: one more re-fit
            points.append((cross, d, ok))
            wu, wd = np.append(wu, cross), np.append(wd, d)
            order = np.argsort(side * wu, kind="stable")
            wu, wd = wu[order], wd[order]
        return wu, wd, points
