"""The noise model of the records: one standard deviation per record and channel.

A *group* is one channel of one record: a contiguous block ``[start, stop)`` of the residual
vector that :class:`~valveid.identification.problem.Problem` lays out record by record,
channel by channel. Each group ``g`` has its own noise scale ``sigma_g``, so a record at
3000 camshaft rpm may be noisier than one at 1600 (and a tappet probe than a valve probe).

Two kinds of noise (``kind``):

``"white"``
    Independent Gaussian errors, ``r_i ~ N(0, sigma_g^2)``.
``"student_t"``
    Independent Student-t errors with scale ``sigma_g`` and ``nu`` degrees of freedom
    (:data:`DEFAULT_NU` unless set; ``nu`` is fixed, not estimated), for rig records with
    outliers (a probe spike, an encoder glitch): a sample ten sigma away costs
    ``(nu + 1) / 2 log(1 + 100 / nu)`` (8 for ``nu = 4``) instead of 50 in the log-likelihood.

Each sigma is either *given* (fixed by the user, per channel) or *estimated*. What the two
estimators do with an estimated sigma (docs/statistics.md derives every formula):

* **Least squares** weights group ``g``'s residuals by ``1 / sigma_g`` and iterates
  (:func:`valveid.identification.least_squares.minimize`): fit, re-estimate every sigma from
  its group's residuals (:meth:`NoiseModel.estimate`), refit, until the sigmas settle. For
  Student-t noise the same loop is iteratively reweighted least squares: the weight of a
  sample is ``(nu + 1) / (nu + (r / sigma)^2)`` and the scale its EM update, so the fixed
  point is the Student-t maximum-likelihood estimate.
* **MCMC** integrates every estimated sigma out of the likelihood
  (:meth:`NoiseModel.log_likelihood`) under the Jeffreys prior ``p(sigma) ~ 1 / sigma``. For
  white noise the integral is analytic, ``log L_g = lgamma(n_g / 2) - log 2 - (n_g / 2) log pi
  - (n_g / 2) log SS_g`` with ``SS_g`` the group's sum of squared residuals: the theta
  dependence of pyPESTO's analytic inner (hierarchical) optimum, here as an exact marginal.
  For Student-t noise the integral over ``log sigma`` is done by Laplace's method around its
  maximum (a few Newton steps per group; the integrand is log-concave in ``log sigma``), with
  a relative error of order ``1 / n_g`` in the likelihood.
* **Sigma draws** for predictive bands (:meth:`NoiseModel.draw_sigma`): given theta, white
  noise has ``sigma_g^2 | theta, data ~ SS_g / chi^2_{n_g}`` (scaled inverse chi-square);
  Student-t noise the normal in ``log sigma`` of the Laplace approximation.

The likelihood of a batch is computed from the whole raw residual array ``(n_sets, ndata)``
(model minus data) and the groups' index ranges, by the one method
:meth:`NoiseModel.log_likelihood`; a term that couples groups (a discrepancy model) can wrap
it: see :class:`Likelihood`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.special import gammaln

from valveid.errors import ConfigError
from valveid.io.records import CHANNELS
from valveid.io.schema import is_number

__all__ = [
    "DEFAULT_NU",
    "KINDS",
    "NOISE_GUESS",
    "Likelihood",
    "NoiseGroup",
    "NoiseModel",
]

#: Kinds of noise.
KINDS = ("white", "student_t")
#: Degrees of freedom of Student-t noise unless set (Lange, Little and Taylor 1989 recommend 4
#: for robust regression with an unknown scale).
DEFAULT_NU = 4.0
#: Rough noise guess (channel units) used before the noise is estimated from residuals.
NOISE_GUESS = {"valve_lift_mm": 0.01, "tappet_disp_mm": 0.01, "valve_velocity_m_s": 0.01}
#: Keys of a noise table besides channel names.
NOISE_KEYS = ("kind", "nu")
#: Newton steps for the Student-t scale (each at most :data:`_MAX_LOG_STEP` in log sigma).
_NEWTON_STEPS = 30
_MAX_LOG_STEP = 1.0
_NEWTON_TOL = 1e-10
#: EM iterations of the Student-t scale and weights at fixed residuals (least squares).
_EM_STEPS = 200


@runtime_checkable
class Likelihood(Protocol):
    """What :class:`~valveid.identification.problem.Problem` asks of its likelihood.

    ``log_likelihood(raw)`` gets the raw residuals of a batch, ``raw[s, i] = model - data`` of
    parameter set ``s`` at sample ``i`` (``(n_sets, ndata)``; a row of NaN where a solve
    failed) and returns ``(n_sets,)`` (``-inf`` for a failed row). :class:`NoiseModel` is one;
    a term that couples groups (for instance a linear-Gaussian discrepancy ``r = G c + e``
    marginalised over ``c``) wraps a noise model, reads its :attr:`~NoiseModel.groups` and
    :meth:`~NoiseModel.sample_sigma`, and is set with :meth:`Problem.with_likelihood
    <valveid.identification.problem.Problem.with_likelihood>`.
    """

    def log_likelihood(self, raw: np.ndarray) -> np.ndarray:  # pragma: no cover - protocol
        """Log-likelihood of each row of raw residuals."""
        ...


@dataclass(frozen=True)
class NoiseGroup:
    """One channel of one record: residuals ``[start, stop)`` with their own sigma.

    Attributes
    ----------
    record : int
        Index of the record in the problem.
    channel : str
        Channel name (``valve_lift_mm`` ...).
    start, stop : int
        Index range in the residual vector.
    """

    record: int
    channel: str
    start: int
    stop: int

    @property
    def n(self) -> int:
        """Samples in the group."""
        return self.stop - self.start

    @property
    def label(self) -> str:
        """``<channel>_r<record>``, the group's name in tables."""
        return f"{self.channel}_r{self.record}"


@dataclass(frozen=True, eq=False)
class NoiseModel:
    """Noise of every record and channel: kind, one sigma per group, given or estimated.

    Build one with :meth:`build`; :class:`~valveid.identification.problem.Problem` does so
    from its records and its ``noise`` argument.

    Attributes
    ----------
    groups : tuple of NoiseGroup
        Contiguous, in order, covering the residual vector.
    sigma : numpy.ndarray
        ``(n_groups,)`` scale of each group (channel units): the given value, or the current
        estimate (a rough guess until least squares estimates it). The MCMC likelihood does not
        use the estimate: it integrates the sigma of every estimated group out.
    given : numpy.ndarray
        ``(n_groups,)`` bool, the sigmas fixed by the user.
    kind : str
        One of :data:`KINDS`.
    nu : float
        Degrees of freedom of Student-t noise (fixed).
    weights : numpy.ndarray or None
        ``(ndata,)`` iteratively reweighted least-squares weights of Student-t noise at the
        last estimate (``None``: all 1).

    Examples
    --------
    >>> groups = [NoiseGroup(0, "valve_lift_mm", 0, 3), NoiseGroup(0, "tappet_disp_mm", 3, 5)]
    >>> noise = NoiseModel.build(groups, {"tappet_disp_mm": 0.001})
    >>> noise.given.tolist(), noise.sigma.tolist()
    ([False, True], [0.01, 0.001])
    >>> raw = np.array([[0.002, -0.001, 0.003, 0.001, -0.001]])
    >>> bool(np.isfinite(noise.log_likelihood(raw))[0])
    True
    """

    groups: tuple[NoiseGroup, ...]
    sigma: np.ndarray = field(repr=False)
    given: np.ndarray = field(repr=False)
    kind: str = "white"
    nu: float = DEFAULT_NU
    weights: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"unknown noise kind {self.kind!r}; valid: {', '.join(KINDS)}")
        if not (math.isfinite(self.nu) and self.nu > 0):
            raise ConfigError(f"noise nu must be a positive number, got {self.nu}")
        if not self.groups:
            raise ConfigError("a noise model needs at least one group")
        at = 0
        for g in self.groups:
            if g.start != at or g.stop <= g.start:
                raise ConfigError("noise groups must be contiguous and non-empty, in order")
            at = g.stop
        sigma = np.asarray(self.sigma, dtype=float)
        given = np.asarray(self.given, dtype=bool)
        if sigma.shape != (len(self.groups),) or given.shape != sigma.shape:
            raise ConfigError(f"need one sigma and one 'given' flag per group ({len(self.groups)})")
        if not (np.all(np.isfinite(sigma)) and np.all(sigma > 0)):
            raise ConfigError(f"noise sigmas must be positive and finite, got {sigma.tolist()}")
        object.__setattr__(self, "sigma", sigma)
        object.__setattr__(self, "given", given)
        object.__setattr__(self, "_starts", np.array([g.start for g in self.groups]))
        object.__setattr__(self, "_n", np.array([g.n for g in self.groups], dtype=float))
        object.__setattr__(
            self, "_index", np.repeat(np.arange(len(self.groups)), self._n.astype(int))
        )

    # ------------------------------------------------------------------ construction
    @classmethod
    def build(
        cls,
        groups: Sequence[NoiseGroup],
        noise: Mapping[str, Any] | NoiseModel | None = None,
    ) -> NoiseModel:
        """A noise model of ``groups`` from a noise table (or a model to check and reuse).

        Parameters
        ----------
        groups : sequence of NoiseGroup
        noise : mapping or NoiseModel, optional
            Channel name -> given sigma (channel units), and optionally ``kind`` (one of
            :data:`KINDS`, default ``"white"``) and ``nu`` (Student-t degrees of freedom,
            default :data:`DEFAULT_NU`): the ``[noise]`` section of an identification config.
            Channels not given are estimated, starting from :data:`NOISE_GUESS`. A
            :class:`NoiseModel` must have the same groups and is returned as it is.

        Raises
        ------
        ConfigError
            Unknown channel, kind or key, a sigma or ``nu`` that is not a positive number, or a
            noise model of other groups.
        """
        groups = tuple(groups)
        if isinstance(noise, NoiseModel):
            if noise.groups != groups:
                raise ConfigError("the noise model was built for other records or channels")
            return noise
        table = dict(noise or {})
        kind = str(table.pop("kind", "white"))
        nu = table.pop("nu", DEFAULT_NU)
        if not is_number(nu):
            raise ConfigError(f"noise nu must be a positive number, got {nu!r}")
        bad = [c for c in table if c not in CHANNELS]
        if bad:
            raise ConfigError(
                f"noise: unknown channel(s) or key(s) {', '.join(bad)}; valid: "
                f"{', '.join((*NOISE_KEYS, *CHANNELS))}"
            )
        for c, value in table.items():
            if not is_number(value):
                raise ConfigError(f"noise sigma for {c} must be a positive number, got {value!r}")
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"noise sigma for {c} must be positive, got {value}")
        sigma = [float(table.get(g.channel, NOISE_GUESS[g.channel])) for g in groups]
        given = [g.channel in table for g in groups]
        return cls(groups, np.array(sigma), np.array(given), kind=kind, nu=float(nu))

    def with_sigma(self, sigma: np.ndarray, weights: np.ndarray | None = None) -> NoiseModel:
        """The same model with other sigmas of the estimated groups (given ones are kept)."""
        sigma = np.where(self.given, self.sigma, np.asarray(sigma, dtype=float))
        return replace(self, sigma=sigma, weights=weights)

    def with_guess(self, sigma: Mapping[str, float]) -> NoiseModel:
        """The same model with its estimated groups' sigmas starting from ``sigma`` (channel ->
        value, e.g. a related fit's estimate) instead of the rough guess; channels not in it and
        given groups are kept."""
        return self.with_sigma(
            np.array(
                [sigma.get(g.channel, s) for g, s in zip(self.groups, self.sigma, strict=True)]
            ),
            self.weights,
        )

    # ------------------------------------------------------------------ layout
    @property
    def ndata(self) -> int:
        """Length of the residual vector."""
        return self.groups[-1].stop

    @property
    def n(self) -> np.ndarray:
        """Samples per group, ``(n_groups,)``."""
        return self._n.copy()

    @property
    def estimated(self) -> np.ndarray:
        """``(n_groups,)`` bool: the groups whose sigma is estimated (not given)."""
        return ~self.given

    def per_sample(self, values: np.ndarray) -> np.ndarray:
        """Spread one value per group (``(..., n_groups)``) to every sample (``(..., ndata)``)."""
        return np.asarray(values)[..., self._index]

    def sum_squares(self, raw: np.ndarray) -> np.ndarray:
        """Sum of squared residuals per group, ``(n_sets, ndata) -> (n_sets, n_groups)``."""
        raw = np.atleast_2d(raw)
        return np.add.reduceat(raw * raw, self._starts, axis=1)

    # ------------------------------------------------------------------ least squares
    def scale(self) -> np.ndarray:
        """What least squares divides each residual by, ``(ndata,)``: ``sigma_g / sqrt(w_i)``."""
        s = self.per_sample(self.sigma)
        return s if self.weights is None else s / np.sqrt(self.weights)

    def fisher_scale(self) -> np.ndarray:
        """``(ndata,)`` factors turning the raw Jacobian into the Fisher information's:
        ``1 / sigma`` (white) or ``sqrt((nu + 1) / (nu + 3)) / sigma`` (Student-t, the expected
        information of its location)."""
        f = 1.0 / self.per_sample(self.sigma)
        if self.kind == "student_t":
            f = f * math.sqrt((self.nu + 1.0) / (self.nu + 3.0))
        return f

    def estimate(self, raw: np.ndarray, k: int) -> NoiseModel:
        """Re-estimate the sigma (and Student-t weights) of every estimated group.

        ``sigma_g^2 = SS_g / (n_g - k n_g / n)``: the ``k`` fitted parameters' degrees of
        freedom shared among the groups in proportion to their samples. For Student-t noise
        ``SS_g`` is the weighted sum ``sum w_i r_i^2`` at the EM fixed point of the scale and
        the weights ``w_i = (nu + 1) / (nu + r_i^2 / sigma_g^2)`` for these residuals.

        Parameters
        ----------
        raw : numpy.ndarray
            ``(ndata,)`` raw residuals at the fit.
        k : int
            Parameters fitted.
        """
        raw = np.asarray(raw, dtype=float).reshape(-1)
        dof = np.maximum(self._n * (1.0 - k / self.ndata), 1.0)
        if self.kind == "white":
            return self.with_sigma(np.sqrt(self.sum_squares(raw)[0] / dof))
        sigma = np.sqrt(self.sum_squares(raw)[0] / dof)  # start: the Gaussian estimate
        r2 = raw * raw
        for _ in range(_EM_STEPS):
            w = (self.nu + 1.0) / (self.nu + r2 / self.per_sample(sigma) ** 2)
            new = np.sqrt(np.add.reduceat(w * r2, self._starts) / dof)
            done = np.all(np.abs(new / sigma - 1.0) < 1e-9)
            sigma = new
            if done:
                break
        sigma = np.where(self.given, self.sigma, sigma)
        w = (self.nu + 1.0) / (self.nu + r2 / self.per_sample(sigma) ** 2)
        return self.with_sigma(sigma, weights=w)

    # ------------------------------------------------------------------ likelihoods
    def log_likelihood(self, raw: np.ndarray) -> np.ndarray:
        """Log-likelihood of each row of raw residuals, the estimated sigmas integrated out.

        Given sigmas enter as they are; every estimated sigma is integrated over its
        Jeffreys prior (analytically for white noise, by Laplace's method for Student-t
        noise; see the module docstring).

        Parameters
        ----------
        raw : numpy.ndarray
            ``(n_sets, ndata)`` model minus data; rows with a NaN (failed solves) get ``-inf``.

        Returns
        -------
        numpy.ndarray
            ``(n_sets,)``.
        """
        return self._log_likelihood(raw, integrate=True)

    def profile_log_likelihood(self, raw: np.ndarray) -> np.ndarray:
        """Log-likelihood of each row with every estimated sigma at its maximum for that row.

        The profile likelihood in theta alone (``sigma_g^2 = SS_g / n_g`` for white noise),
        for likelihood-ratio statistics and information criteria; given sigmas are fixed.
        ``(n_sets, ndata) -> (n_sets,)``, ``-inf`` for rows with a NaN.
        """
        return self._log_likelihood(raw, integrate=False)

    def _log_likelihood(self, raw: np.ndarray, *, integrate: bool) -> np.ndarray:
        raw = np.atleast_2d(np.asarray(raw, dtype=float))
        if raw.shape[1] != self.ndata:
            raise ValueError(f"raw residuals need {self.ndata} columns, got {raw.shape[1]}")
        bad = ~np.all(np.isfinite(raw), axis=1)
        raw = np.where(bad[:, None], 0.0, raw)
        n, est = self._n, self.estimated
        if self.kind == "white":
            ss = self.sum_squares(raw)
            fixed = -0.5 * n * np.log(2 * math.pi * self.sigma**2) - 0.5 * ss / self.sigma**2
            with np.errstate(divide="ignore"):
                log_ss = np.log(ss)
            if integrate:
                free = gammaln(0.5 * n) - math.log(2.0) - 0.5 * n * math.log(math.pi)
                free = free - 0.5 * n * log_ss
            else:
                free = -0.5 * n * (np.log(2 * math.pi / n) + log_ss + 1.0)
            per_group = np.where(est, free, fixed)
        else:
            per_group = self._student_t(raw, integrate=integrate)
        out = per_group.sum(axis=1)
        out[bad | np.isnan(out)] = -np.inf
        return out

    def _t_terms(self, raw: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
        """Per group: ``f(u)``, ``f'(u)``, ``f''(u)`` of the Student-t log-likelihood in
        ``u = log sigma`` (``u`` of shape ``(n_sets, n_groups)``), including ``-n u``."""
        nu = self.nu
        q = raw * raw * self.per_sample(np.exp(-2.0 * u)) / nu
        c = gammaln(0.5 * (nu + 1.0)) - gammaln(0.5 * nu) - 0.5 * math.log(nu * math.pi)
        f = self._n * (c - u) - 0.5 * (nu + 1.0) * np.add.reduceat(
            np.log1p(q), self._starts, axis=1
        )
        d1 = (nu + 1.0) * np.add.reduceat(q / (1.0 + q), self._starts, axis=1) - self._n
        d2 = -2.0 * (nu + 1.0) * np.add.reduceat(q / (1.0 + q) ** 2, self._starts, axis=1)
        return f, d1, d2

    def _t_mode(self, raw: np.ndarray) -> np.ndarray:
        """``log sigma`` maximising each group's Student-t likelihood (Newton, log-concave)."""
        ss = self.sum_squares(raw)
        u = 0.5 * np.log(np.maximum(ss / self._n, 1e-300))
        for _ in range(_NEWTON_STEPS):
            _, d1, d2 = self._t_terms(raw, u)
            step = np.clip(-d1 / np.minimum(d2, -1e-300), -_MAX_LOG_STEP, _MAX_LOG_STEP)
            u = u + step
            if np.all(np.abs(step) < _NEWTON_TOL):
                break
        return u

    def _student_t(self, raw: np.ndarray, *, integrate: bool) -> np.ndarray:
        fixed_u = np.broadcast_to(np.log(self.sigma), (raw.shape[0], len(self.groups)))
        fixed = self._t_terms(raw, fixed_u)[0]
        if not np.any(self.estimated):
            return fixed
        u = self._t_mode(raw)
        f, _, d2 = self._t_terms(raw, u)
        free = f + 0.5 * math.log(2 * math.pi) - 0.5 * np.log(-d2) if integrate else f
        return np.where(self.estimated, free, fixed)

    # ------------------------------------------------------------------ draws
    def sample_sigma(self, raw: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Draws of every group's sigma given each row of raw residuals, ``(n_sets, n_groups)``.

        Given sigmas are returned as they are. An estimated white-noise sigma is drawn from its
        conditional posterior ``sigma_g^2 = SS_g / chi^2_{n_g}``; a Student-t one from the
        normal in ``log sigma`` of the Laplace approximation.
        """
        raw = np.atleast_2d(np.asarray(raw, dtype=float))
        shape = (raw.shape[0], len(self.groups))
        if self.kind == "white":
            draw = np.sqrt(self.sum_squares(raw) / rng.chisquare(self._n, size=shape))
        else:
            u = self._t_mode(raw)
            sd = 1.0 / np.sqrt(-self._t_terms(raw, u)[2])
            draw = np.exp(u + sd * rng.standard_normal(shape))
        return np.where(self.given, self.sigma, draw)

    def sample_errors(self, sigma: np.ndarray, size: int, rng: np.random.Generator) -> np.ndarray:
        """Measurement errors of this kind: ``(n, size)`` for scales ``sigma`` of shape ``(n,)``
        (normal, or Student-t with ``nu`` degrees of freedom, times ``sigma``)."""
        sigma = np.asarray(sigma, dtype=float)[:, None]
        if self.kind == "white":
            return sigma * rng.standard_normal((sigma.shape[0], size))
        return sigma * rng.standard_t(self.nu, size=(sigma.shape[0], size))

    # ------------------------------------------------------------------ serialisation
    def channel_sigma(self) -> dict[str, float]:
        """Per channel, the pooled sigma of its groups, ``sqrt(sum n_g sigma_g^2 / sum n_g)``."""
        out = {}
        for c in dict.fromkeys(g.channel for g in self.groups):
            m = np.array([g.channel == c for g in self.groups])
            out[c] = float(np.sqrt(np.sum(self._n[m] * self.sigma[m] ** 2) / np.sum(self._n[m])))
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON form: ``kind``, ``nu``, the given sigmas by channel and each group's row of
        :meth:`table`."""
        given = {
            g.channel: float(s)
            for g, s, x in zip(self.groups, self.sigma, self.given, strict=True)
            if x
        }
        return {"kind": self.kind, "nu": self.nu, "given": given, "groups": self.table()}

    @staticmethod
    def settings_of(d: Mapping[str, Any]) -> dict[str, Any]:
        """The noise table a stored model was built from (:meth:`build`'s ``noise``): its given
        sigmas, ``kind`` and ``nu``. Also reads the layout before per-record noise
        (``{"sigma": {channel: value}, "given": [channel, ...]}``)."""
        given = d.get("given", {})
        if isinstance(given, list):  # one sigma per channel, before per-record noise
            given = {c: d["sigma"][c] for c in given}
        return {**given, "kind": d.get("kind", "white"), "nu": d.get("nu", DEFAULT_NU)}

    @classmethod
    def from_dict(cls, groups: Sequence[NoiseGroup], d: Mapping[str, Any]) -> NoiseModel:
        """Rebuild a model of ``groups`` from :meth:`to_dict` output (or the layout before
        per-record noise, one sigma per channel).

        Raises
        ------
        ConfigError
            If the stored kind, nu or sigmas are invalid.
        """
        base = cls.build(groups, cls.settings_of(d))
        if "groups" in d:
            stored = {(int(r["record"]), str(r["channel"])): float(r["sigma"]) for r in d["groups"]}
        else:
            stored = {(g.record, g.channel): float(d["sigma"][g.channel]) for g in groups}
        return base.with_sigma(np.array([stored[(g.record, g.channel)] for g in base.groups]))

    def table(self) -> list[dict[str, Any]]:
        """One row per group: ``record``, ``channel``, ``n``, ``sigma``, ``given``."""
        return [
            {
                "record": g.record,
                "channel": g.channel,
                "n": g.n,
                "sigma": float(s),
                "given": bool(gv),
            }
            for g, s, gv in zip(self.groups, self.sigma, self.given, strict=True)
        ]
