"""Practical identifiability at a least-squares optimum: Fisher information and profiles.

Every quantity uses parameters scaled to their search box, ``z = (x - lower) / width``, so
that eigenvalues and sensitivities of parameters with different units are comparable.

* **Fisher information** ``F = Js^T Js`` with ``Js`` the Jacobian of the weighted residuals
  ``(model - data) / sigma`` with respect to ``z`` (so ``W = diag(1 / sigma^2)`` is inside).
  Its eigenvalues, condition number and the eigenvector of the smallest eigenvalue (the
  parameter combination the data constrain least) are reported.
* **Sensitivity** of parameter ``j``: the column norm ``||Js[:, j]||``, i.e. by how many noise
  standard deviations (root-sum-square) the records move when the parameter crosses its
  whole box, to first order.
* **Profile likelihood** (optional, costs ``k * points`` small fits): the parameter is fixed
  at each of ``points`` values spread over the box, the others are re-optimised for a few
  iterations, walking outwards from the best fit (each grid point starts from its
  neighbour's solution), and the increase of chi-square over the optimum is returned.

Verdict rules (:func:`verdicts`)
--------------------------------
With ``rse = stderr / max(|value|, 0.1 * width)`` (relative standard error; the floor keeps
parameters whose value is near zero, e.g. offsets, from looking unidentified):

* **"not identifiable"** if any of: the sensitivity is below ``1e-6`` of the largest one;
  ``rse > 1`` (or the standard error is not finite); the profile was computed and its
  delta chi-square stays below 3.84 (the 95 % point of chi-square with 1 degree of freedom)
  on every side of the estimate that the box leaves room for.
* **"poorly identified"** if not the above and any of: ``rse > 0.25``; the estimate is at a
  bound of the box; the profile stays below 3.84 on one side (only a one-sided bound).
* **"identifiable"** otherwise.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from valveid.identification.problem import Problem

logger = logging.getLogger(__name__)

CHI2_95_1DOF = 3.841458820694124
SENSITIVITY_FLOOR = 1e-6
RSE_NOT_IDENTIFIABLE = 1.0
RSE_POOR = 0.25
#: Profile delta chi-square beyond which the farther grid points of that side are not
#: re-optimised (their value is then an upper bound of the profile).
PROFILE_STOP = 100.0


def fisher_summary(jac_scaled: np.ndarray, names: list[str]) -> dict[str, Any]:
    """Fisher information of box-scaled parameters from the weighted-residual Jacobian.

    Parameters
    ----------
    jac_scaled : numpy.ndarray
        ``(ndata, k)`` derivatives of the weighted residuals with respect to the parameters
        divided by their box widths.
    names : list of str

    Returns
    -------
    dict
        ``fisher`` (k x k), ``eigenvalues`` (ascending), ``condition_number`` (``inf`` when
        the smallest eigenvalue is not positive), ``weakest_direction`` (name -> component of
        the smallest eigenvalue's unit eigenvector, largest component positive) and
        ``sensitivity`` (name -> column norm).
    """
    fisher = jac_scaled.T @ jac_scaled
    eig, vec = np.linalg.eigh(fisher)
    lmax = float(eig[-1]) if eig.size else 0.0
    lmin = float(eig[0]) if eig.size else 0.0
    cond = lmax / lmin if lmin > 0.0 else float("inf")
    weak = vec[:, 0]
    weak = weak * np.sign(weak[np.argmax(np.abs(weak))])
    return {
        "fisher": fisher,
        "eigenvalues": [float(e) for e in eig],
        "condition_number": float(cond),
        "weakest_direction": {n: float(v) for n, v in zip(names, weak, strict=True)},
        "sensitivity": {
            n: float(s) for n, s in zip(names, np.linalg.norm(jac_scaled, axis=0), strict=True)
        },
    }


def covariance_scaled(fisher: np.ndarray, sensitivity: np.ndarray) -> np.ndarray:
    """Covariance of the box-scaled parameters, ``inv(F)``.

    Parameters whose sensitivity is below :data:`SENSITIVITY_FLOOR` of the largest get
    ``inf`` variance (and no covariance); the rest of the matrix is inverted alone. If that
    block is still singular its pseudo-inverse is used and the null directions get ``inf``.
    """
    k = fisher.shape[0]
    cov = np.full((k, k), np.nan)
    smax = float(np.max(sensitivity)) if k else 0.0
    keep = np.flatnonzero(sensitivity > SENSITIVITY_FLOOR * smax) if smax > 0 else np.array([], int)
    drop = np.setdiff1d(np.arange(k), keep)
    cov[drop, drop] = np.inf
    if keep.size:
        block = fisher[np.ix_(keep, keep)]
        eig, vec = np.linalg.eigh(block)
        tiny = eig <= 1e-14 * max(float(eig[-1]), 0.0)
        inv_eig = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, eig))
        sub = (vec * inv_eig) @ vec.T
        if np.any(tiny):
            touched = np.any(np.abs(vec[:, tiny]) > 1e-8, axis=1)
            sub[touched, touched] = np.inf
        cov[np.ix_(keep, keep)] = sub
    return cov


def profile_likelihood(
    problem: Problem,
    theta: np.ndarray,
    chi2_best: float,
    refit: Callable[[np.ndarray, int], tuple[np.ndarray, float]],
    *,
    points: int = 7,
    names: list[str] | None = None,
) -> dict[str, dict[str, list[float]]]:
    """Delta chi-square profiles, one per free parameter.

    Parameters
    ----------
    problem : Problem
    theta : numpy.ndarray
        The best fit.
    chi2_best : float
        Its chi-square.
    refit : callable
        ``refit(x0, fixed_index) -> (x, chi2)``: re-optimise all parameters but
        ``fixed_index`` from ``x0`` (a few iterations).
    points : int
        Grid values per parameter, evenly spread over the box (ends included).
    names : list of str, optional
        Parameters to profile; default all.

    Returns
    -------
    dict
        name -> ``{"grid": [...], "delta_chi_square": [...], "reoptimised": [...]}``
        (``inf`` where the solve failed; points not re-optimised carry an upper bound).
    """
    out: dict[str, dict[str, list[float]]] = {}
    for j, name in enumerate(problem.names):
        if names is not None and name not in names:
            continue
        grid = np.linspace(problem.bounds[j, 0], problem.bounds[j, 1], points)
        delta = np.full(points, np.inf)
        # walk outwards from the optimum on each side, each point starting from its
        # neighbour's re-optimised parameters (continuation: few iterations suffice)
        below = [i for i in range(points - 1, -1, -1) if grid[i] <= theta[j]]
        above = [i for i in range(points) if grid[i] > theta[j]]
        refitted = np.zeros(points, dtype=bool)
        for side in (below, above):
            x_prev = np.array(theta, dtype=float)
            for n_done, i in enumerate(side):
                x0 = x_prev.copy()
                x0[j] = grid[i]
                x, chi2 = refit(x0, j)
                delta[i] = chi2 - chi2_best
                refitted[i] = True
                if np.isfinite(chi2):
                    x_prev = x
                if delta[i] > PROFILE_STOP and n_done + 1 < len(side):
                    # far beyond 3.84 already: the rest of this side only gets an upper
                    # bound (the others held at this point's optimum), in one batch
                    rest = side[n_done + 1 :]
                    xs = np.repeat(x_prev[None, :], len(rest), axis=0)
                    xs[:, j] = grid[rest]
                    delta[rest] = problem.chi_square(xs) - chi2_best
                    break
        out[name] = {
            "grid": [float(g) for g in grid],
            "delta_chi_square": [float(d) for d in delta],
            "reoptimised": [bool(r) for r in refitted],
        }
        logger.debug("profile %s: %s", name, np.round(delta, 2))
    return out


def _profile_sides(profile: dict[str, list[float]], value: float, width: float) -> tuple[int, int]:
    """Number of box sides with room beyond the estimate, and how many of them are flat."""
    grid = np.asarray(profile["grid"])
    delta = np.asarray(profile["delta_chi_square"])
    tol = 1e-6 * width
    sides = flat = 0
    for mask in (grid < value - tol, grid > value + tol):
        if np.any(mask):
            sides += 1
            flat += int(np.nanmax(delta[mask]) < CHI2_95_1DOF)
    return sides, flat


def verdicts(
    problem: Problem,
    theta: np.ndarray,
    stderr: np.ndarray,
    sensitivity: dict[str, float],
    profiles: dict[str, dict[str, list[float]]] | None = None,
) -> dict[str, dict[str, Any]]:
    """Verdict per parameter by the rules of the module docstring.

    Returns
    -------
    dict
        name -> ``{"verdict", "reasons", "sensitivity", "relative_sensitivity",
        "relative_stderr", "profile"}`` (``profile`` is None when not computed).
    """
    sens = np.array([sensitivity[n] for n in problem.names])
    smax = float(np.max(sens)) if sens.size else 0.0
    out: dict[str, dict[str, Any]] = {}
    for j, name in enumerate(problem.names):
        width = float(problem.width[j])
        rel_sens = float(sens[j] / smax) if smax > 0 else 0.0
        se = float(stderr[j])
        rse = se / max(abs(float(theta[j])), 0.1 * width) if np.isfinite(se) else float("inf")
        bad: list[str] = []
        poor: list[str] = []
        if rel_sens < SENSITIVITY_FLOOR:
            bad.append(f"sensitivity {rel_sens:.1e} of the largest (< {SENSITIVITY_FLOOR:g})")
        if rse > RSE_NOT_IDENTIFIABLE:
            bad.append(f"relative standard error {rse:.3g} > {RSE_NOT_IDENTIFIABLE:g}")
        elif rse > RSE_POOR:
            poor.append(f"relative standard error {rse:.3g} > {RSE_POOR:g}")
        lo, hi = problem.bounds[j]
        if min(float(theta[j]) - lo, hi - float(theta[j])) <= 1e-6 * width:
            poor.append("estimate at a bound of the box (the box, not the data, limits it)")
        prof = profiles.get(name) if profiles else None
        if prof is not None:
            sides, flat = _profile_sides(prof, float(theta[j]), width)
            if sides and flat == sides:
                bad.append("profile delta chi-square < 3.84 over the whole box")
            elif flat:
                poor.append("profile delta chi-square < 3.84 on one side (one-sided bound)")
        verdict = "not identifiable" if bad else "poorly identified" if poor else "identifiable"
        out[name] = {
            "verdict": verdict,
            "reasons": bad + poor,
            "sensitivity": float(sens[j]),
            "relative_sensitivity": rel_sens,
            "relative_stderr": rse,
            "profile": prof,
        }
    return out
