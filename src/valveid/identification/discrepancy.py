"""A model discrepancy in cam angle: a Matern-3/2 Gaussian process plus white noise, per record
and channel, by a Kalman filter.

A record's residuals ``r`` (data minus model at the record's cam angles, in angle order) are
taken as

    r = d + e,   d ~ GP(0, lam sigma^2 k(angle; ell)),   e ~ N(0, sigma^2 I)

with ``k`` the Matern-3/2 correlation ``(1 + sqrt(3) |x| / ell) exp(-sqrt(3) |x| / ell)``: a
smooth misfit of variance ``lam`` relative to the noise and of correlation length ``ell``
(cam degrees) that the model cannot represent (Kennedy and O'Hagan 2001), on top of the sensor's
white noise. ``lam = 0`` is white noise. The Matern-3/2 process is the output of a two-state
linear stochastic differential equation (Hartikainen and Sarkka 2010), so the exact Gaussian
likelihood of ``n`` residuals costs O(n) through a Kalman filter instead of O(n^3) through a
dense covariance, at any spacing of the angles. The filter runs with ``sigma = 1``; its
standardised innovations are the whitened residuals (``L^-1 r`` for the Cholesky factor ``L`` of
the covariance), and ``sigma`` follows in closed form: profiled, ``sigma^2 = Q / n``, or
integrated out under the Jeffreys prior, which gives the same dependence on the residuals,
``-(n/2) log Q - (1/2) sum log S`` (``Q`` the sum of squared standardised innovations, ``S`` the
innovation variances).

The hyperparameters ``lam`` and ``ell`` of each record and channel are estimated by maximising
that marginal likelihood (type-II maximum likelihood, :func:`fit_hyperparameters`) at the
least-squares optimum and then held fixed, as Kennedy and O'Hagan do; docs/statistics.md says
why this discrepancy and not another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.optimize import minimize as scipy_minimize

#: The box of the hyperparameters searched by :func:`fit_hyperparameters`: the discrepancy's
#: variance relative to the noise, and its correlation length in cam degrees.
LAM_BOUNDS = (1e-6, 1e3)
ELL_BOUNDS_DEG = (0.2, 90.0)


@njit(cache=True)
def _filter(r, x, lam, ell, z):
    """Kalman filter of residuals ``r`` at angles ``x``; standardised innovations into ``z``.

    Returns ``(Q, sum of log S)`` for ``sigma = 1``.
    """
    n = r.size
    q_sum = 0.0
    log_s = 0.0
    if lam <= 0.0:
        for i in range(n):
            z[i] = r[i]
            q_sum += r[i] * r[i]
        return q_sum, 0.0
    k = math.sqrt(3.0) / ell
    p00, p01, p11 = lam, 0.0, lam * k * k  # the stationary covariance of (d, d')
    m0, m1 = 0.0, 0.0
    for i in range(n):
        if i > 0:
            dx = x[i] - x[i - 1]
            e = math.exp(-k * dx)
            a00, a01 = e * (1.0 + k * dx), e * dx
            a10, a11 = -e * k * k * dx, e * (1.0 - k * dx)
            n0 = a00 * m0 + a01 * m1
            n1 = a10 * m0 + a11 * m1
            m0, m1 = n0, n1
            # P = A P A^T + Q, Q = Pinf - A Pinf A^T
            b00 = a00 * p00 + a01 * p01
            b01 = a00 * p01 + a01 * p11
            b10 = a10 * p00 + a11 * p01
            b11 = a10 * p01 + a11 * p11
            c00 = b00 * a00 + b01 * a01
            c01 = b00 * a10 + b01 * a11
            c11 = b10 * a10 + b11 * a11
            i00 = lam * (a00 * a00 + k * k * a01 * a01)
            i01 = lam * (a00 * a10 + k * k * a01 * a11)
            i11 = lam * (a10 * a10 + k * k * a11 * a11)
            p00 = c00 + lam - i00
            p01 = c01 - i01
            p11 = c11 + lam * k * k - i11
        s = p00 + 1.0
        v = r[i] - m0
        z[i] = v / math.sqrt(s)
        q_sum += v * v / s
        log_s += math.log(s)
        g0, g1 = p00 / s, p01 / s
        m0 += g0 * v
        m1 += g1 * v
        p00, p01, p11 = p00 - g0 * p00, p01 - g0 * p01, p11 - g1 * p01
    return q_sum, log_s


@njit(cache=True)
def _filter_rows(r, x, lam, ell, q, log_s, z):
    """:func:`_filter` for each row of ``r`` (residuals of many parameter sets)."""
    for j in range(r.shape[0]):
        q[j], log_s[j] = _filter(r[j], x, lam, ell, z[j])


@dataclass(frozen=True)
class Discrepancy:
    """The discrepancy of one record and channel: relative variance and correlation length.

    Attributes
    ----------
    lam : float
        Variance of the discrepancy over the noise variance (0: white noise).
    ell_deg : float
        Correlation length in cam degrees.
    """

    lam: float = 0.0
    ell_deg: float = 1.0

    def terms(self, residuals: np.ndarray, angle_deg: np.ndarray) -> tuple[np.ndarray, ...]:
        """Whitened residuals, ``Q`` and ``sum log S`` of each row of ``residuals``.

        Parameters
        ----------
        residuals : numpy.ndarray
            ``(n_sets, n)`` or ``(n,)``, in the record's angle order, in units of the noise's
            scale (``sigma = 1`` here).
        angle_deg : numpy.ndarray
            The record's cam angles, increasing.

        Returns
        -------
        z, q, log_s : numpy.ndarray
            Standardised innovations (same shape as ``residuals``), ``Q`` and ``sum log S``
            per row.
        """
        r = np.atleast_2d(np.asarray(residuals, dtype=float))
        x = np.ascontiguousarray(angle_deg, dtype=float)
        if r.shape[1] != x.size:
            raise ValueError(f"{r.shape[1]} residuals for {x.size} angles")
        z = np.empty_like(r)
        q = np.empty(r.shape[0])
        log_s = np.empty(r.shape[0])
        _filter_rows(np.ascontiguousarray(r), x, float(self.lam), float(self.ell_deg), q, log_s, z)
        if np.ndim(residuals) == 1:
            return z[0], q, log_s
        return z, q, log_s

    def log_marginal(self, residuals: np.ndarray, angle_deg: np.ndarray) -> np.ndarray:
        """Log likelihood of each row with the noise scale integrated out (Jeffreys prior), up
        to a constant that depends on ``n`` only: ``-(n/2) log Q - (1/2) sum log S``."""
        _, q, log_s = self.terms(residuals, angle_deg)
        n = np.shape(residuals)[-1]
        with np.errstate(divide="ignore"):
            return -0.5 * n * np.log(q) - 0.5 * log_s

    def profile_sigma(self, residuals: np.ndarray, angle_deg: np.ndarray) -> float:
        """The noise scale's maximum-likelihood value, ``sqrt(Q / n)``, for one residual vector."""
        _, q, _ = self.terms(residuals, angle_deg)
        return float(np.sqrt(q[0] / np.size(residuals)))

    def to_dict(self) -> dict[str, float]:
        """JSON form."""
        return {"lam": float(self.lam), "ell_deg": float(self.ell_deg)}


@dataclass(frozen=True)
class HyperparameterFit:
    """Result of :func:`fit_hyperparameters` for one record and channel."""

    discrepancy: Discrepancy
    gain: float  # log-likelihood gained over white noise (sigma profiled in both)
    sigma: float  # the noise scale's maximum-likelihood value under the discrepancy


def fit_hyperparameters(residuals: np.ndarray, angle_deg: np.ndarray) -> HyperparameterFit:
    """Type-II maximum likelihood of one record-channel's discrepancy, ``sigma`` profiled.

    The profiled log likelihood ``-(n/2) log(Q/n) - (1/2) sum log S`` is maximised over
    ``log lam`` and ``log ell`` within :data:`LAM_BOUNDS` and :data:`ELL_BOUNDS_DEG`, from a
    coarse grid's best point; where no discrepancy improves on white noise (the data look
    white), ``lam`` is 0.
    """
    r = np.asarray(residuals, dtype=float)
    x = np.asarray(angle_deg, dtype=float)
    n = r.size
    white = -0.5 * n * math.log(float(r @ r) / n)

    def negative(p: np.ndarray) -> float:
        d = Discrepancy(math.exp(p[0]), math.exp(p[1]))
        _, q, log_s = d.terms(r, x)
        return 0.5 * n * math.log(q[0] / n) + 0.5 * log_s[0]

    lam_grid = np.log(np.geomspace(1e-3, 10.0, 9))
    ell_grid = np.log(np.geomspace(0.5, 40.0, 8))
    start = min(((a, b) for a in lam_grid for b in ell_grid), key=lambda p: negative(np.array(p)))
    bounds = [tuple(np.log(LAM_BOUNDS)), tuple(np.log(ELL_BOUNDS_DEG))]
    best = scipy_minimize(negative, np.array(start), method="L-BFGS-B", bounds=bounds)
    gain = -float(best.fun) - white
    if not gain > 0.0:
        return HyperparameterFit(Discrepancy(), 0.0, math.sqrt(float(r @ r) / n))
    d = Discrepancy(math.exp(best.x[0]), math.exp(best.x[1]))
    return HyperparameterFit(d, gain, d.profile_sigma(r, x))
