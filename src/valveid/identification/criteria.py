"""Information criteria that can be compared across models fitted to the same records.

The log likelihood is that of the records themselves, Gaussian with each record and channel's
noise standard deviation at its maximum-likelihood value (``sigma^2 = SS / n``; under a
discrepancy of :mod:`valveid.identification.discrepancy`, ``Q / n``), not a chi-square with the
noise re-estimated from the same residuals, which is ``n`` whatever the model. From it, with
``k`` the parameters estimated (free parameters, nuisance terms, one noise scale per record and
channel, and the hyperparameters of every discrepancy), ``AIC = 2k - 2 log L``,
``AICc = AIC + 2k(k+1)/(n-k-1)`` and ``BIC = k log n - 2 log L``. For nested models the
likelihood-ratio statistic ``2 (log L_big - log L_small)`` is compared with a chi-square of
``k_big - k_small`` degrees of freedom.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from scipy import stats

from valveid.identification.discrepancy import Discrepancy


@dataclass(frozen=True)
class Criteria:
    """Maximised log likelihood and the criteria built on it.

    Attributes
    ----------
    log_likelihood : float
    k : int
        Parameters estimated, noise scales and discrepancy hyperparameters included.
    n : int
        Samples.
    aic, aicc, bic : float
    """

    log_likelihood: float
    k: int
    n: int

    @property
    def aic(self) -> float:
        """Akaike's criterion."""
        return 2.0 * self.k - 2.0 * self.log_likelihood

    @property
    def aicc(self) -> float:
        """AIC with the small-sample correction."""
        return self.aic + 2.0 * self.k * (self.k + 1) / max(self.n - self.k - 1, 1)

    @property
    def bic(self) -> float:
        """Schwarz's criterion."""
        return self.k * math.log(self.n) - 2.0 * self.log_likelihood

    def to_dict(self) -> dict[str, float]:
        """JSON form, the criteria included."""
        return {**asdict(self), "aic": self.aic, "aicc": self.aicc, "bic": self.bic}


def group_log_likelihood(
    residuals: np.ndarray, angle_deg: np.ndarray, discrepancy: Discrepancy | None = None
) -> float:
    """Gaussian log likelihood of one record-channel's residuals, the noise scale at its
    maximum, under white noise or a discrepancy."""
    r = np.asarray(residuals, dtype=float)
    n = r.size
    if discrepancy is None or discrepancy.lam == 0.0:
        q, log_s = float(r @ r), 0.0
    else:
        _, qs, ls = discrepancy.terms(r, angle_deg)
        q, log_s = float(qs[0]), float(ls[0])
    return -0.5 * n * (math.log(2.0 * math.pi * q / n) + 1.0) - 0.5 * log_s


def criteria(
    problem,
    theta: Sequence[float],
    discrepancies: Mapping[tuple[int, str], Discrepancy] | None = None,
) -> Criteria:
    """The criteria of ``problem`` at ``theta``.

    Parameters
    ----------
    problem : valveid.identification.problem.Problem
    theta : sequence of float
        The fit's optimum.
    discrepancies : mapping, optional
        ``(record index, channel) -> Discrepancy`` where the likelihood carries one; each adds
        its two hyperparameters to ``k``, also where ``lam`` was estimated at 0 (they were
        estimated all the same, and a count that followed the estimate would move the
        criteria with the noise).
    """
    discrepancies = discrepancies or {}
    raw = problem.raw_residuals(theta)
    ll, n, groups, hyper = 0.0, 0, 0, 0
    for i, (rec, res) in enumerate(zip(problem.records, raw, strict=True)):
        for c, r in res.items():
            d = discrepancies.get((i, c))
            ll += group_log_likelihood(r, rec.cam_angle_deg, d)
            n += r.size
            groups += 1
            hyper += 2 if d is not None else 0
    return Criteria(float(ll), int(problem.k + groups + hyper), int(n))


def likelihood_ratio(small: Criteria, big: Criteria) -> tuple[float, int, float]:
    """Likelihood-ratio test of a nested ``small`` model against ``big`` on the same records:
    ``(statistic, degrees of freedom, p-value)``."""
    if small.n != big.n:
        raise ValueError("the models were not fitted to the same records")
    dof = big.k - small.k
    if dof <= 0:
        raise ValueError("the bigger model must have more parameters")
    stat = max(0.0, 2.0 * (big.log_likelihood - small.log_likelihood))
    return stat, dof, float(stats.chi2.sf(stat, dof))


SELECTION_COLUMNS = (
    "candidate",
    "k",
    "log_likelihood",
    "aic",
    "bic",
    "delta_bic",
    "held_out_score",
    "held_out_diff",
    "held_out_diff_se",
    "held_out_coverage",
    "adequate",
    "tied",
    "selected",
)


def selection_frame(table: Mapping) -> pd.DataFrame:
    """The model-selection table of ``valveid identify`` (``fit.json``'s
    ``assessment.model_selection``) as a frame, one row per candidate, with the held-out
    coverage as its smallest value over the held-out speeds."""
    rows = []
    for row in table.get("candidates", []):
        cov = row.get("held_out_coverage") or []
        rows.append(
            {
                **{c: row.get(c) for c in SELECTION_COLUMNS},
                "held_out_coverage": min(cov) if cov else math.nan,
            }
        )
    return pd.DataFrame(rows, columns=list(SELECTION_COLUMNS))
