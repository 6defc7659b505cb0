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
* **Profile likelihood** (optional): :mod:`valveid.identification.profiles` walks each
  physical parameter outwards from the optimum with adaptive steps, re-fitting the others to
  convergence, and gives its 90 and 95 % profile intervals.

Verdict rules (:func:`verdicts`)
--------------------------------
With ``rse = stderr / max(|value|, 0.1 * width)`` (relative standard error; the floor keeps
parameters whose value is near zero, e.g. offsets, from looking unidentified):

* **"not identifiable"** if any of: the sensitivity is below ``1e-6`` of the largest one;
  ``rse > 1`` (or the standard error is not finite) for an estimate inside the box; the
  profile was computed and its 95 % interval spans the whole box (the statistic stays below
  its threshold, :func:`valveid.identification.profiles.threshold`, on both sides).
* **"poorly identified"** if not the above and any of: ``rse > 0.25``; the estimate is at a
  bound of the box (it then has no Wald standard error); the 95 % profile interval reaches
  one end of the box (only a one-sided bound).
* **"undetermined"** when no finite-difference step of the parameter could be solved and no
  profile was computed: a solver failure, which says nothing about the data.
* **"identifiable"** otherwise.
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from valveid.identification.problem import Problem

logger = logging.getLogger(__name__)

SENSITIVITY_FLOOR = 1e-6
RSE_NOT_IDENTIFIABLE = 1.0
RSE_POOR = 0.25
#: The verdicts of a parameter that the records hardly constrain.
WEAK = ("poorly identified", "not identifiable")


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
    weak = vec[:, 0] if eig.size else np.zeros(0)  # no parameter has a derivative
    if weak.size:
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


def verdicts(
    problem: Problem,
    theta: np.ndarray,
    stderr: np.ndarray,
    sensitivity: dict[str, float],
    profiles: dict[str, dict[str, Any]] | None = None,
    *,
    at_bound: np.ndarray | None = None,
) -> dict[str, dict[str, Any]]:
    """Verdict per parameter by the rules of the module docstring.

    Parameters
    ----------
    problem : Problem
    theta : numpy.ndarray
        The estimate.
    stderr : numpy.ndarray
        Wald standard errors (NaN at a bound or without a derivative).
    sensitivity : dict
        name -> column norm of the box-scaled Jacobian (NaN without a derivative).
    profiles : dict, optional
        :func:`valveid.identification.profiles.profile` output.
    at_bound : numpy.ndarray, optional
        ``(k,)`` bool, estimates at a bound of their box.

    Returns
    -------
    dict
        name -> ``{"verdict", "reasons", "sensitivity", "relative_sensitivity",
        "relative_stderr", "profile"}`` (``profile`` is None when not computed).
    """
    sens = np.array([sensitivity[n] for n in problem.names], dtype=float)
    smax = float(np.nanmax(sens)) if np.any(np.isfinite(sens)) else 0.0
    at_bound = np.zeros(problem.k, dtype=bool) if at_bound is None else np.asarray(at_bound)
    out: dict[str, dict[str, Any]] = {}
    for j, name in enumerate(problem.names):
        width = float(problem.width[j])
        rel_sens = float(sens[j] / smax) if smax > 0 and np.isfinite(sens[j]) else math.nan
        se = float(stderr[j])
        rse = se / max(abs(float(theta[j])), 0.1 * width) if np.isfinite(se) else math.inf
        bad: list[str] = []
        poor: list[str] = []
        unknown: list[str] = []
        prof = profiles.get(name) if profiles else None
        if not np.isfinite(sens[j]):
            unknown.append(
                "no derivative: every perturbed solve failed (a solver failure, not a property "
                "of the data)"
            )
        elif rel_sens < SENSITIVITY_FLOOR:
            bad.append(f"sensitivity {rel_sens:.1e} of the largest (< {SENSITIVITY_FLOOR:g})")
        if at_bound[j]:
            poor.append(
                "estimate at a bound of the box (the box, not the data, limits it; no Wald "
                "standard error)"
            )
        elif np.isfinite(sens[j]) and rse > RSE_NOT_IDENTIFIABLE:
            bad.append(f"relative standard error {rse:.3g} > {RSE_NOT_IDENTIFIABLE:g}")
        elif np.isfinite(sens[j]) and rse > RSE_POOR:
            poor.append(f"relative standard error {rse:.3g} > {RSE_POOR:g}")
        if prof is not None:
            reach = prof["reaches"]["95"]
            t = prof["threshold"]["95"]
            if len(reach) == 2:
                bad.append(f"95 % profile interval spans the whole box (statistic < {t:.3g})")
            elif reach:
                poor.append(f"95 % profile interval reaches the {reach[0]} bound (one-sided)")
        if unknown and prof is None:
            verdict = "undetermined"
        else:
            verdict = "not identifiable" if bad else "poorly identified" if poor else "identifiable"
        out[name] = {
            "verdict": verdict,
            "reasons": unknown + bad + poor,
            "sensitivity": float(sens[j]),
            "relative_sensitivity": rel_sens,
            "relative_stderr": rse,
            "profile": prof,
        }
    return out
