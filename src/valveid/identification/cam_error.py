"""Cam-profile error terms: which harmonics of a lift error the records ask for.

A lift table is measured or ground with errors of a few micrometres, and a valve's lift
follows them through the rocker ratio while the tappet and the spring feel their
accelerations. The model family carries the error as a Fourier series in cam angle, weighted by
lift over peak lift (:func:`valveid.dynamics.model.cam_error`; the registry's
``cam_error_sin_<k>`` and ``cam_error_cos_<k>``, k = 1 to
:data:`~valveid.parameters.CAM_ERROR_HARMONICS`), whose amplitudes an identification frees as
nuisance parameters.

Twelve harmonics are 24 amplitudes: too many to free blindly. :func:`propose_harmonics` asks
the residuals which harmonics they need, by a forward-stepwise score test on the linearised
model. At the least-squares estimate of a candidate without cam-error terms it takes the
weighted residuals ``r`` and the Jacobian of the free parameters (physical and nuisance) and of
every harmonic's two amplitudes. Each step adds the harmonic whose two columns, after projecting
out those of the free parameters and of the harmonics already added, remove most of ``r``'s
sum of squares, while that drop exceeds the chi-square (2 degrees of freedom) quantile at
:data:`LEVEL` divided by the number of harmonics tried (Bonferroni). Under white noise and a
correct model the drop is chi-square with 2 degrees of freedom, so a proposal on such data is
rare; residuals correlated by another misfit make the test liberal. A proposal is only that:
``valveid identify`` fits the candidate with the proposed terms and compares it with the
others by the same criteria and held-out score (:mod:`valveid.pipeline.identify`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from valveid.identification.problem import Problem
from valveid.parameters import CAM_ERROR_HARMONICS, cam_error_names

__all__ = ["HarmonicStep", "LEVEL", "MAX_PROPOSED", "propose_harmonics"]

#: Family-wise false-proposal rate of the score test under white noise.
LEVEL = 1e-3
#: Harmonics proposed at most (each adds two amplitudes to the candidate).
MAX_PROPOSED = 3


@dataclass(frozen=True)
class HarmonicStep:
    """One step of the forward selection.

    Attributes
    ----------
    harmonic : int
        Per camshaft revolution.
    drop : float
        Drop of the weighted residuals' sum of squares that its two amplitudes give.
    threshold : float
        The drop a harmonic needs to be proposed.
    amplitude_um : float
        Its amplitude ``sqrt(a^2 + b^2)`` in the linearised fit, micrometres.
    """

    harmonic: int
    drop: float
    threshold: float
    amplitude_um: float

    @property
    def proposed(self) -> bool:
        """Whether the drop exceeds the threshold."""
        return self.drop > self.threshold

    def to_dict(self) -> dict[str, float | int | bool]:
        """JSON form."""
        return {
            "harmonic": self.harmonic,
            "drop": self.drop,
            "threshold": self.threshold,
            "amplitude_um": self.amplitude_um,
            "proposed": self.proposed,
        }


def _orthonormal(columns: np.ndarray) -> np.ndarray:
    if columns.shape[1] == 0:
        return columns
    q, rr = np.linalg.qr(columns)
    keep = np.abs(np.diag(rr)) > 1e-10 * np.abs(rr).max()
    return q[:, keep]


def propose_harmonics(
    problem: Problem,
    theta: Sequence[float],
    *,
    harmonics: Sequence[int] | None = None,
    level: float = LEVEL,
    max_proposed: int = MAX_PROPOSED,
) -> list[HarmonicStep]:
    """The forward selection of cam-error harmonics at ``theta`` (see the module docstring).

    Parameters
    ----------
    problem : Problem
        The candidate's problem with the two amplitudes of every harmonic in ``harmonics`` free
        as well, with the fit's noise sigma of each record and channel, so that its weighted
        residuals are in noise units (also where the noise grows with speed). A Gaussian prior
        (a measured input's) enters as one more residual, as in the fit.
    theta : sequence of float
        The candidate's estimate, with zero amplitudes.
    harmonics : sequence of int, optional
        Harmonics tried; default 1 to :data:`~valveid.parameters.CAM_ERROR_HARMONICS`.
    level : float
        Family-wise level of the test.
    max_proposed : int
        Steps at most.

    Returns
    -------
    list of HarmonicStep
        The steps taken: every proposed harmonic, then the first that fell short (if any).
    """
    tried = list(range(1, CAM_ERROR_HARMONICS + 1)) if harmonics is None else list(harmonics)
    r, jac = problem.jacobian(theta)
    z, dz = problem.prior_residuals(theta)  # a measured input's prior, as its measurement
    r, jac = np.concatenate([r, z]), np.vstack([jac, dz])
    columns = {k: [problem.names.index(n) for n in cam_error_names(k)] for k in tried}
    cam = {c for cols in columns.values() for c in cols}
    base = [j for j in range(problem.k) if j not in cam and np.all(np.isfinite(jac[:, j]))]
    usable = [k for k in tried if np.all(np.isfinite(jac[:, columns[k]]))]
    threshold = float(stats.chi2.isf(level / max(len(tried), 1), 2))
    chosen: list[int] = []
    steps: list[HarmonicStep] = []
    while len(chosen) < max_proposed:
        q = _orthonormal(jac[:, base + [c for k in chosen for c in columns[k]]])
        r_perp = r - q @ (q.T @ r)
        best: HarmonicStep | None = None
        for k in usable:
            if k in chosen:
                continue
            jk = jac[:, columns[k]]
            jk_perp = jk - q @ (q.T @ jk)
            coef, *_ = np.linalg.lstsq(jk_perp, r_perp, rcond=None)
            drop = float(np.sum((jk_perp @ coef) ** 2))
            step = HarmonicStep(k, drop, threshold, float(np.hypot(*coef) * 1e6))
            if best is None or step.drop > best.drop:
                best = step
        if best is None:
            break
        steps.append(best)
        if not best.proposed:
            break
        chosen.append(best.harmonic)
    return steps
