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
why this discrepancy and not another. :class:`DiscrepancyLikelihood` is the MCMC
log-likelihood of a problem with a discrepancy in every record and channel
(:meth:`Problem.with_likelihood <valveid.identification.problem.Problem.with_likelihood>`);
a problem definition carries it (``"discrepancy"``), so a chain sampled from a fit file uses it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit
from scipy.optimize import minimize as scipy_minimize

from valveid.errors import ConfigError
from valveid.identification.likelihood import NoiseGroup

if TYPE_CHECKING:
    from valveid.identification.problem import Problem

#: The box of the hyperparameters searched by :func:`fit_hyperparameters`: the discrepancy's
#: variance relative to the noise, and its correlation length in cam degrees.
LAM_BOUNDS = (1e-6, 1e3)
ELL_BOUNDS_DEG = (0.2, 90.0)
#: The shortest correlation length searched, in sample spacings of the record: a discrepancy is
#: smooth over several samples; a shorter one would be white noise again and trade its
#: variance with the noise's without changing the likelihood.
ELL_MIN_SPACINGS = 2.0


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
    ``log lam`` and ``log ell`` within :data:`LAM_BOUNDS` and :data:`ELL_BOUNDS_DEG` (``ell``
    at least :data:`ELL_MIN_SPACINGS` median sample spacings), from a coarse grid's best point;
    where no discrepancy improves on white noise (the data look white), ``lam`` is 0.
    """
    r = np.asarray(residuals, dtype=float)
    x = np.asarray(angle_deg, dtype=float)
    n = r.size
    ell_lo = max(ELL_BOUNDS_DEG[0], ELL_MIN_SPACINGS * float(np.median(np.diff(x))))
    white = -0.5 * n * math.log(float(r @ r) / n)

    def negative(p: np.ndarray) -> float:
        d = Discrepancy(math.exp(p[0]), math.exp(p[1]))
        _, q, log_s = d.terms(r, x)
        return 0.5 * n * math.log(q[0] / n) + 0.5 * log_s[0]

    lam_grid = np.log(np.geomspace(1e-3, 10.0, 9))
    ell_grid = np.log(np.geomspace(max(0.5, ell_lo), 40.0, 8))
    start = min(((a, b) for a in lam_grid for b in ell_grid), key=lambda p: negative(np.array(p)))
    bounds = [tuple(np.log(LAM_BOUNDS)), (math.log(ell_lo), math.log(ELL_BOUNDS_DEG[1]))]
    best = scipy_minimize(negative, np.array(start), method="L-BFGS-B", bounds=bounds)
    gain = -float(best.fun) - white
    if not gain > 0.0:
        return HyperparameterFit(Discrepancy(), 0.0, math.sqrt(float(r @ r) / n))
    d = Discrepancy(math.exp(best.x[0]), math.exp(best.x[1]))
    return HyperparameterFit(d, gain, d.profile_sigma(r, x))


@dataclass(frozen=True, eq=False)
class DiscrepancyLikelihood:
    """The MCMC log-likelihood with a discrepancy in every record and channel.

    The :class:`~valveid.identification.likelihood.Likelihood` of
    :meth:`Problem.with_likelihood <valveid.identification.problem.Problem.with_likelihood>`:
    each noise group's residuals are ``d + e`` with the group's :class:`Discrepancy`, its
    hyperparameters held at their type-II maximum-likelihood values. An estimated sigma is
    integrated out under the Jeffreys prior, exactly as the white noise model does, so that
    ``lam = 0`` gives the white model's log-likelihood; a given sigma is used as it is.

    Attributes
    ----------
    groups : tuple of NoiseGroup
        The problem's noise groups (index ranges of the residual vector).
    angles_deg : tuple of numpy.ndarray
        Each group's cam angles, increasing.
    discrepancies : tuple of Discrepancy
        Each group's discrepancy.
    given_sigma : tuple of float or None
        Each group's given sigma; None where it is estimated.
    """

    groups: tuple[NoiseGroup, ...]
    angles_deg: tuple[np.ndarray, ...]
    discrepancies: tuple[Discrepancy, ...]
    given_sigma: tuple[float | None, ...]

    def log_likelihood(self, raw: np.ndarray) -> np.ndarray:
        """``(n_sets, ndata)`` raw residuals -> ``(n_sets,)``; ``-inf`` where a row failed."""
        raw = np.atleast_2d(np.asarray(raw, dtype=float))
        total = np.zeros(raw.shape[0])
        for g, x, d, s in zip(
            self.groups, self.angles_deg, self.discrepancies, self.given_sigma, strict=True
        ):
            r, n = raw[:, g.start : g.stop], g.n
            if s is None:
                jeffreys = math.lgamma(0.5 * n) - math.log(2.0) - 0.5 * n * math.log(math.pi)
                total += jeffreys + d.log_marginal(r, x)
            else:
                _, q, log_s = d.terms(r / s, x)
                total += -0.5 * q - 0.5 * log_s - n * math.log(s) - 0.5 * n * math.log(2 * math.pi)
        return np.where(np.isfinite(total), total, -np.inf)

    def by_group(self) -> dict[tuple[int, str], Discrepancy]:
        """``(record index, channel) -> Discrepancy``."""
        return {
            (g.record, g.channel): d for g, d in zip(self.groups, self.discrepancies, strict=True)
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON form, stored in a problem definition (``"discrepancy"``)."""
        return discrepancy_definition(self.by_group())

    @classmethod
    def of(
        cls, problem: Problem, discrepancies: Mapping[tuple[int, str], Discrepancy]
    ) -> DiscrepancyLikelihood:
        """The term of ``problem``'s noise groups (a group left out gets none: white noise).

        Raises
        ------
        ConfigError
            If the noise is not white, or a record's angles do not increase.
        """
        noise = problem.noise
        if noise.kind != "white":
            raise ConfigError(
                f'a discrepancy needs white noise ([noise] kind = "white"), not {noise.kind}'
            )
        angles, groups = [], problem.noise_groups
        for g in groups:
            x = np.asarray(problem.records[g.record].cam_angle_deg, dtype=float)
            if not np.all(np.diff(x) > 0.0):
                raise ConfigError(f"record {g.record}: a discrepancy needs increasing cam angles")
            angles.append(x)
        return cls(
            tuple(groups),
            tuple(angles),
            tuple(
                discrepancies.get((g.record, g.channel), Discrepancy())
                for g in problem.noise_groups
            ),
            tuple(
                float(s) if given else None
                for s, given in zip(noise.sigma, noise.given, strict=True)
            ),
        )

    @classmethod
    def from_dict(cls, problem: Problem, d: Mapping[str, Any]) -> DiscrepancyLikelihood:
        """Rebuild from :meth:`to_dict` on the problem it was made for.

        Raises
        ------
        ConfigError
            An unknown kind or a malformed row.
        """
        return cls.of(problem, discrepancy_table(d))


def discrepancy_definition(table: Mapping[tuple[int, str], Discrepancy]) -> dict[str, Any]:
    """The ``"discrepancy"`` entry of a problem definition:
    ``(record index, channel) -> Discrepancy`` as JSON (:meth:`DiscrepancyLikelihood.from_dict`
    reads it)."""
    rows = [{"record": i, "channel": c, **d.to_dict()} for (i, c), d in table.items()]
    return {"kind": "gp", "groups": rows}


def discrepancy_table(d: Mapping[str, Any]) -> dict[tuple[int, str], Discrepancy]:
    """``(record index, channel) -> Discrepancy`` from a problem definition's
    ``"discrepancy"`` entry (:func:`discrepancy_definition`).

    Raises
    ------
    ConfigError
        An unknown kind or a malformed row.
    """
    if d.get("kind") != "gp":
        raise ConfigError(f"problem definition: unknown discrepancy kind {d.get('kind')!r}")
    try:
        return {
            (int(row["record"]), str(row["channel"])): Discrepancy(
                float(row["lam"]), float(row["ell_deg"])
            )
            for row in d["groups"]
        }
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"problem definition: malformed discrepancy row ({exc})") from None


def variance_by_channel(table: Mapping[tuple[int, str], Discrepancy]) -> dict[str, float]:
    """Per channel, the discrepancies' mean variance relative to the noise (``lam``)."""
    lams: dict[str, list[float]] = {}
    for (_, channel), d in table.items():
        lams.setdefault(channel, []).append(d.lam)
    return {c: float(np.mean(v)) for c, v in lams.items()}


def fit_discrepancies(
    problem: Problem, theta: Sequence[float]
) -> dict[tuple[int, str], HyperparameterFit]:
    """Type-II maximum likelihood of every record and channel's discrepancy at ``theta`` (the
    least-squares optimum): ``(record index, channel) -> HyperparameterFit``."""
    raw = problem.raw_residuals_batch(np.asarray(theta, dtype=float)[None, :])[0]
    return {
        (g.record, g.channel): fit_hyperparameters(
            raw[g.start : g.stop], problem.records[g.record].cam_angle_deg
        )
        for g in problem.noise_groups
    }
