"""Convergence diagnostics of ensemble MCMC chains, and the stopping rule.

Pure functions of a stored chain, shared by the sampler (:mod:`valveid.identification.mcmc`)
and the reader (:mod:`valveid.identification.posterior`), so both report the same numbers.
A chain has shape ``(steps, walkers, k)``, the layout of emcee's ``get_chain()``; its walkers
are ``ensembles`` independent emcee ensembles of equal size, in consecutive blocks
(:func:`valveid.identification.mcmc.start_chain`).

What is computed, on the steps after burn-in (the first :data:`BURN_FRACTION` of the chain,
or the fraction stored with it):

* ``tau``: emcee's integrated autocorrelation time per parameter, averaged over walkers
  (:func:`emcee.autocorr.integrated_time`, ``tol=0``);
* ``rhat``: the rank-normalised split R-hat of Vehtari, Gelman, Simpson, Carpenter and
  Buerkner (2021, *Bayesian Analysis* 16(2)), the larger of its bulk and tail (folded) forms,
  *across the independent ensembles*: each ensemble's draws (its walkers, step by step) are
  one chain, split in half;
* ``ess_bulk`` and ``ess_tail``: the same paper's bulk and tail (5 % and 95 % quantile)
  effective sample sizes, each walker a chain (Geyer's initial monotone sequence on the
  walker-averaged autocorrelation, which is how emcee estimates ``tau`` too);
* ``mcse``: the Monte Carlo standard error of each reported quantile (:data:`QUANTILES`), from
  the quantile's effective sample size and the beta distribution of its rank (the paper's
  section 4.3).

The formulas are those of ArviZ (``arviz.rhat(method="rank")``, ``arviz.ess(method="bulk" |
"tail")``, ``arviz.mcse(method="quantile")``), implemented here on numpy arrays and tested
value for value against ArviZ (``tests/identification/test_diagnostics.py``): ArviZ is an
optional extra, and the sampler computes these at every check.

The stopping rule (:func:`convergence`): every parameter has ``rhat`` below :data:`RHAT_MAX`,
bulk and tail ESS of at least :data:`ESS_MIN`, and every reported quantile a Monte Carlo
standard error below :data:`MCSE_SD` posterior standard deviations.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import emcee
import numpy as np
from scipy import stats

__all__ = [
    "ChainDiagnostics",
    "burn_in",
    "chain_diagnostics",
    "convergence",
    "ess_bulk",
    "ess_quantile",
    "ess_tail",
    "integrated_autocorr_time",
    "mcse_quantile",
    "rank_rhat",
]

#: Quantiles reported for every parameter (``valveid summary``), keyed by their name there.
QUANTILES = {"q025": 0.025, "q05": 0.05, "median": 0.5, "q95": 0.95, "q975": 0.975}
#: Fraction of the chain discarded as burn-in. The walkers start overdispersed; what is kept
#: must show no trace of the start, which the split R-hat across the ensembles tests (a
#: transient left in the kept steps makes their two halves differ). ``docs/statistics.md``
#: gives the evidence for a quarter; the simulation-based calibration is run with it.
BURN_FRACTION = 0.25
#: The burn-in fraction of chains written before the fraction was stored with the chain.
LEGACY_BURN_FRACTION = 0.5
#: Largest rank-normalised split R-hat of a converged chain (Vehtari et al. 2021).
RHAT_MAX = 1.01
#: Smallest bulk and tail effective sample size of a converged chain (Vehtari et al. 2021).
ESS_MIN = 400.0
#: Largest Monte Carlo standard error of a reported quantile, in posterior standard deviations.
MCSE_SD = 0.15
#: Smallest number of kept steps for any diagnostic.
MIN_KEPT = 4


# --------------------------------------------------------------------------------------------
# emcee's autocorrelation time
# --------------------------------------------------------------------------------------------


def integrated_autocorr_time(chain: np.ndarray) -> np.ndarray:
    """Integrated autocorrelation time of each parameter, in steps.

    Parameters
    ----------
    chain : numpy.ndarray
        Samples of shape ``(steps, walkers, k)``.

    Returns
    -------
    numpy.ndarray
        ``tau`` of shape ``(k,)``; ``nan`` where a parameter never moved.

    Raises
    ------
    ValueError
        If ``chain`` is not three-dimensional or has no steps.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> tau = integrated_autocorr_time(rng.normal(size=(2000, 8, 2)))
    >>> bool(np.all(np.abs(tau - 1.0) < 0.2))
    True
    """
    chain = np.asarray(chain, dtype=float)
    if chain.ndim != 3 or chain.shape[0] == 0:
        raise ValueError(
            f"chain must have shape (steps, walkers, k) with steps > 0, got {chain.shape}"
        )
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = emcee.autocorr.integrated_time(chain, tol=0, quiet=True)
    return np.asarray(tau, dtype=float)


# --------------------------------------------------------------------------------------------
# Vehtari et al. (2021), as ArviZ computes them; x has shape (chains, draws)
# --------------------------------------------------------------------------------------------


def _split(x: np.ndarray) -> np.ndarray:
    """Each chain cut into its first and last half (the middle draw of an odd chain dropped)."""
    half = x.shape[1] // 2
    return np.concatenate([x[:, :half], x[:, -half:]], axis=0)


def _z_scale(x: np.ndarray) -> np.ndarray:
    """Rank-normalised values: normal quantiles of the pooled ranks (Blom's offset 3/8)."""
    rank = stats.rankdata(x, method="average").reshape(x.shape)
    return stats.norm.ppf((rank - 0.375) / (x.size + 0.25))


def _rhat(x: np.ndarray) -> float:
    """Gelman-Rubin R-hat of ``(chains, draws)``: ``sqrt(((n - 1) W + B) / (n W))``."""
    n = x.shape[1]
    between = n * np.var(np.mean(x, axis=1), ddof=1)
    within = np.mean(np.var(x, axis=1, ddof=1))
    return float(np.sqrt((between / within + n - 1) / n))


def _autocov(x: np.ndarray) -> np.ndarray:
    """Autocovariance of each chain at every lag (FFT, biased estimator)."""
    n = x.shape[1]
    m = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(x - x.mean(axis=1, keepdims=True), n=m, axis=1)
    return np.fft.irfft(f * np.conjugate(f), n=m, axis=1)[:, :n] / n


def _ess(x: np.ndarray) -> float:
    """Effective sample size of ``(chains, draws)`` by Geyer's initial monotone sequence on the
    chain-averaged autocorrelation (Vehtari et al. 2021, eq. 10; ArviZ's ``_ess``)."""
    x = np.asarray(x, dtype=float)
    if np.max(x) - np.min(x) < np.finfo(float).resolution:
        return float(x.size)
    m, n = x.shape
    acov = _autocov(x)
    mean_var = np.mean(acov[:, 0]) * n / (n - 1.0)
    var_plus = mean_var * (n - 1.0) / n
    if m > 1:
        var_plus += np.var(x.mean(axis=1), ddof=1)
    rho = np.zeros(n)
    rho[0] = 1.0
    even, odd = 1.0, 1.0 - (mean_var - np.mean(acov[:, 1])) / var_plus
    rho[1] = odd
    t = 1
    while t < n - 3 and even + odd > 0.0:
        even = 1.0 - (mean_var - np.mean(acov[:, t + 1])) / var_plus
        odd = 1.0 - (mean_var - np.mean(acov[:, t + 2])) / var_plus
        if even + odd >= 0:
            rho[t + 1], rho[t + 2] = even, odd
        t += 2
    max_t = t - 2
    if even > 0:
        rho[max_t + 1] = even
    t = 1
    while t <= max_t - 2:  # monotone: pair sums may not increase
        if rho[t + 1] + rho[t + 2] > rho[t - 1] + rho[t]:
            rho[t + 1] = rho[t + 2] = (rho[t - 1] + rho[t]) / 2.0
        t += 2
    tau = -1.0 + 2.0 * np.sum(rho[: max_t + 1]) + np.sum(rho[max_t + 1 : max_t + 2])
    tau = max(tau, 1.0 / math.log10(x.size))
    return float(x.size / tau) if np.all(np.isfinite(rho)) else math.nan


def _valid(x: np.ndarray, chains: int) -> bool:
    return x.shape[0] >= chains and x.shape[1] >= MIN_KEPT and bool(np.all(np.isfinite(x)))


def rank_rhat(x: np.ndarray) -> float:
    """Rank-normalised split R-hat, the larger of its bulk and tail (folded) forms.

    Parameters
    ----------
    x : numpy.ndarray
        ``(chains, draws)``, at least 2 chains of 4 draws.

    Returns
    -------
    float
        NaN for too few chains or draws.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> bool(rank_rhat(rng.normal(size=(4, 1000))) < 1.01)
    True
    >>> bool(rank_rhat(rng.normal(size=(4, 1000)) + np.arange(4)[:, None]) > 1.1)
    True
    """
    x = np.asarray(x, dtype=float)
    if not _valid(x, 2):
        return math.nan
    s = _split(x)
    folded = np.abs(s - np.median(s))
    return max(_rhat(_z_scale(s)), _rhat(_z_scale(folded)))


def ess_bulk(x: np.ndarray) -> float:
    """Bulk effective sample size: of the rank-normalised split chains ``(chains, draws)``."""
    x = np.asarray(x, dtype=float)
    return _ess(_z_scale(_split(x))) if _valid(x, 1) else math.nan


def ess_quantile(x: np.ndarray, prob: float) -> float:
    """Effective sample size of the ``prob`` quantile: of the split chains' indicator
    ``x <= quantile``."""
    x = np.asarray(x, dtype=float)
    if not _valid(x, 1):
        return math.nan
    return _ess(_split((x <= np.quantile(x, prob)).astype(float)))


#: The quantiles whose effective sample sizes make the tail ESS.
TAIL = (0.05, 0.95)


def ess_tail(x: np.ndarray, *, quantile_ess: Mapping[float, float] | None = None) -> float:
    """Tail effective sample size: the smaller of the :data:`TAIL` quantiles' ESS (from
    ``quantile_ess``, :func:`ess_quantile` by probability, where already computed)."""
    if quantile_ess is None:
        quantile_ess = {p: ess_quantile(x, p) for p in TAIL}
    return min(quantile_ess[p] for p in TAIL)


def mcse_quantile(x: np.ndarray, prob: float, *, ess: float | None = None) -> float:
    """Monte Carlo standard error of the ``prob`` quantile of ``(chains, draws)``: half the
    distance between the draws whose ranks the beta distribution of the quantile's rank puts
    one standard deviation either side (ArviZ's ``mcse(method="quantile")``); ``ess``, the
    quantile's :func:`ess_quantile` where already computed."""
    x = np.asarray(x, dtype=float)
    if not _valid(x, 1):
        return math.nan
    ess = ess_quantile(x, prob) if ess is None else ess
    with np.errstate(invalid="ignore"):
        ppf = stats.beta.ppf([0.1586553, 0.8413447], ess * prob + 1, ess * (1 - prob) + 1)
    ordered = np.sort(x.ravel())
    at = ppf * ordered.size - 1
    lo = ordered[int(np.floor(np.nanmax((at[0], 0))))]
    hi = ordered[int(np.ceil(np.nanmin((at[1], ordered.size - 1))))]
    return float((hi - lo) / 2)


# --------------------------------------------------------------------------------------------
# A whole chain
# --------------------------------------------------------------------------------------------


def burn_in(steps: int, fraction: float | None = None) -> int:
    """Steps discarded at the start of a chain of ``steps``: ``fraction`` of it (by default
    :data:`BURN_FRACTION`, a new chain's)."""
    return int((BURN_FRACTION if fraction is None else fraction) * steps)


@dataclass(frozen=True, eq=False)
class ChainDiagnostics:
    """Diagnostics of a chain's kept steps.

    Attributes
    ----------
    steps, walkers, ensembles : int
        Steps in the chain, walkers in all, independent ensembles.
    burn_in : int
        Steps discarded.
    tau : numpy.ndarray
        emcee's integrated autocorrelation time per parameter, in steps (``(k,)``).
    rhat : numpy.ndarray
        Rank-normalised split R-hat across the ensembles (NaN with one ensemble).
    ess_bulk, ess_tail : numpy.ndarray
        Bulk and tail effective sample sizes.
    sd : numpy.ndarray
        Posterior standard deviation.
    mcse : dict of str to numpy.ndarray
        Monte Carlo standard error of each quantile of :data:`QUANTILES`, by its name.
    """

    steps: int
    walkers: int
    ensembles: int
    burn_in: int
    tau: np.ndarray
    rhat: np.ndarray
    ess_bulk: np.ndarray
    ess_tail: np.ndarray
    sd: np.ndarray
    mcse: dict[str, np.ndarray]

    @property
    def ess(self) -> np.ndarray:
        """The smaller of the bulk and tail effective sample sizes."""
        return np.fmin(self.ess_bulk, self.ess_tail)


def chain_diagnostics(
    chain: np.ndarray, ensembles: int = 1, *, burn: int | None = None
) -> ChainDiagnostics:
    """Autocorrelation time, R-hat, effective sample sizes and quantile MCSE of a chain.

    Parameters
    ----------
    chain : numpy.ndarray
        Samples of shape ``(steps, walkers, k)``; ``walkers`` divisible by ``ensembles``.
    ensembles : int
        Independent ensembles, in consecutive blocks of walkers.
    burn : int, optional
        Steps to discard; default :func:`burn_in`.

    Returns
    -------
    ChainDiagnostics
    """
    chain = np.asarray(chain, dtype=float)
    steps, walkers, k = chain.shape
    if walkers % ensembles:
        raise ValueError(f"{walkers} walkers do not split into {ensembles} ensembles")
    burn = burn_in(steps) if burn is None else int(burn)
    kept = chain[burn:]
    per_walker = np.moveaxis(kept, 1, 0)  # (walkers, draws, k)
    size = walkers // ensembles
    # each ensemble's draws in step order: (ensembles, draws * size, k)
    per_ensemble = kept.reshape(kept.shape[0], ensembles, size, k).transpose(1, 0, 2, 3)
    per_ensemble = per_ensemble.reshape(ensembles, -1, k)
    nan = np.full(k, math.nan)
    tau = integrated_autocorr_time(kept) if kept.shape[0] else nan.copy()
    rhat, bulk, tail, sd = nan.copy(), nan.copy(), nan.copy(), nan.copy()
    mcse = {name: nan.copy() for name in QUANTILES}
    for j in range(k):
        x = per_walker[:, :, j]
        rhat[j] = rank_rhat(per_ensemble[:, :, j]) if ensembles > 1 else math.nan
        ess_q = {p: ess_quantile(x, p) for p in {*TAIL, *QUANTILES.values()}}
        bulk[j], tail[j] = ess_bulk(x), ess_tail(x, quantile_ess=ess_q)
        sd[j] = float(np.std(x, ddof=1)) if x.size > 1 else math.nan
        for name, p in QUANTILES.items():
            mcse[name][j] = mcse_quantile(x, p, ess=ess_q[p])
    return ChainDiagnostics(
        steps=steps,
        walkers=walkers,
        ensembles=ensembles,
        burn_in=burn,
        tau=tau,
        rhat=rhat,
        ess_bulk=bulk,
        ess_tail=tail,
        sd=sd,
        mcse=mcse,
    )


def convergence(d: ChainDiagnostics, names: list[str]) -> tuple[bool, str]:
    """The stopping rule: R-hat, bulk and tail ESS and quantile MCSE of every parameter.

    Returns
    -------
    converged : bool
    facts : str
        The worst parameter of each criterion with its value and the limit.
    """
    if d.ensembles < 2:
        return False, "R-hat needs at least 2 independent ensembles"
    mcse_rel = np.max(np.stack([m / d.sd for m in d.mcse.values()]), axis=0)
    checks = [
        ("R-hat", d.rhat, RHAT_MAX, True, "{:.4f}"),
        ("bulk ESS", d.ess_bulk, ESS_MIN, False, "{:.0f}"),
        ("tail ESS", d.ess_tail, ESS_MIN, False, "{:.0f}"),
        ("quantile MCSE / sd", mcse_rel, MCSE_SD, True, "{:.3f}"),
    ]
    ok, facts = True, []
    for label, values, limit, below, fmt in checks:
        v = np.where(np.isfinite(values), values, np.inf if below else -np.inf)
        j = int(np.argmax(v) if below else np.argmin(v))
        good = bool(v[j] < limit if below else v[j] >= limit)
        ok &= good
        facts.append(
            f"{label} {fmt.format(values[j])} ({names[j]}), need {'<' if below else '>='} {limit:g}"
        )
    tau_max = float(np.nanmax(d.tau)) if np.any(np.isfinite(d.tau)) else math.nan
    kept = d.steps - d.burn_in
    facts.append(f"{kept} kept steps = {kept / tau_max:.1f} x max tau ({tau_max:.1f})")
    return ok, "; ".join(facts)
