"""Convergence diagnostics for ensemble MCMC chains.

Pure functions of a stored chain, shared by the sampler (:mod:`valveid.identification.mcmc`)
and the reader (:mod:`valveid.identification.posterior`), so both report the same numbers.

A chain has shape ``(steps, walkers, k)``, the layout of emcee's ``get_chain()``.

The recipe follows the emcee documentation ("Autocorrelation analysis & convergence"):

* the integrated autocorrelation time ``tau`` per parameter, averaged over walkers
  (:func:`emcee.autocorr.integrated_time` with ``tol=0``, so a short chain gives an
  estimate, not an error);
* burn-in ``2 * max(tau)`` steps and thinning by ``max(1, int(min(tau) / 2))``;
* effective sample size ``walkers * (steps - burn_in) / tau``;
* the Gelman-Rubin potential scale reduction R-hat between groups of walkers.
"""

from __future__ import annotations

from dataclasses import dataclass

import emcee
import numpy as np

__all__ = [
    "ChainDiagnostics",
    "chain_diagnostics",
    "effective_sample_size",
    "gelman_rubin_rhat",
    "integrated_autocorr_time",
    "is_converged",
]

#: The chain must be longer than this many autocorrelation times to count as converged.
TAU_FACTOR = 50.0
#: The largest relative change of ``tau`` between two checks for a converged chain.
TAU_RTOL = 0.01
#: Number of walker groups for R-hat.
RHAT_GROUPS = 4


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


def effective_sample_size(walkers: int, steps: int, tau: np.ndarray) -> np.ndarray:
    """Effective number of independent samples, ``walkers * steps / tau``.

    Parameters
    ----------
    walkers : int
        Number of walkers.
    steps : int
        Steps per walker that are kept (after burn-in).
    tau : numpy.ndarray
        Integrated autocorrelation time per parameter, in steps.

    Returns
    -------
    numpy.ndarray
        ESS per parameter; ``nan`` where ``tau`` is not finite and positive.

    Examples
    --------
    >>> effective_sample_size(32, 1000, np.array([10.0, 40.0]))
    array([3200.,  800.])
    """
    tau = np.asarray(tau, dtype=float)
    good = np.isfinite(tau) & (tau > 0)
    out = np.full(tau.shape, np.nan)
    out[good] = walkers * max(int(steps), 0) / tau[good]
    return out


def gelman_rubin_rhat(groups: np.ndarray) -> np.ndarray:
    """Gelman-Rubin potential scale reduction factor between groups of samples.

    ``R-hat = sqrt(V / W)`` with ``W`` the mean within-group variance and
    ``V = (n - 1) / n * W + B / n``, ``B / n`` the variance of the group means
    (Gelman and Rubin, 1992, without the degrees-of-freedom correction).

    Parameters
    ----------
    groups : numpy.ndarray
        Samples of shape ``(m, n, k)`` (``m >= 2`` groups of ``n >= 2`` samples of ``k``
        parameters) or ``(m, n)`` for a single parameter.

    Returns
    -------
    numpy.ndarray
        R-hat per parameter, shape ``(k,)`` (a 0-d array for ``(m, n)`` input); near 1 when the
        groups sample the same distribution, above about 1.1 when they do not.

    Raises
    ------
    ValueError
        With fewer than two groups or fewer than two samples per group.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> bool(gelman_rubin_rhat(rng.normal(size=(4, 1000))) < 1.01)
    True
    """
    x = np.asarray(groups, dtype=float)
    scalar = x.ndim == 2
    if scalar:
        x = x[..., np.newaxis]
    if x.ndim != 3 or x.shape[0] < 2 or x.shape[1] < 2:
        raise ValueError(
            "groups must have shape (m, n, k) or (m, n) with m >= 2 groups of n >= 2 samples, "
            f"got {np.shape(groups)}"
        )
    n = x.shape[1]
    means = x.mean(axis=1)
    within = x.var(axis=1, ddof=1).mean(axis=0)
    between_over_n = means.var(axis=0, ddof=1)
    var_hat = (n - 1) / n * within + between_over_n
    with np.errstate(invalid="ignore", divide="ignore"):
        rhat = np.sqrt(var_hat / within)
    return rhat[0] if scalar else rhat


def is_converged(iteration: int, tau: np.ndarray, tau_previous: np.ndarray | None) -> bool:
    """The emcee convergence rule: long enough and ``tau`` settled.

    Converged when ``iteration > 50 * max(tau)`` and the largest relative change of ``tau``
    since the previous check is below 1 %.

    Parameters
    ----------
    iteration : int
        Steps in the chain.
    tau : numpy.ndarray
        Autocorrelation times now.
    tau_previous : numpy.ndarray or None
        Autocorrelation times at the previous check; ``None`` before the first check.

    Returns
    -------
    bool
    """
    if tau_previous is None:
        return False
    tau = np.asarray(tau, dtype=float)
    tau_previous = np.asarray(tau_previous, dtype=float)
    if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(tau_previous)) and np.all(tau > 0)):
        return False
    long_enough = iteration > TAU_FACTOR * float(np.max(tau))
    settled = float(np.max(np.abs(tau - tau_previous) / tau)) < TAU_RTOL
    return bool(long_enough and settled)


@dataclass(frozen=True, eq=False)
class ChainDiagnostics:
    """Diagnostics of a whole chain.

    Attributes
    ----------
    steps : int
        Steps in the chain.
    walkers : int
        Number of walkers.
    tau : numpy.ndarray
        Integrated autocorrelation time per parameter, in steps.
    burn_in : int
        Steps discarded at the start, ``int(2 * max(tau))``.
    thin : int
        Thinning of the kept steps, ``max(1, int(min(tau) / 2))``.
    ess : numpy.ndarray
        Effective sample size per parameter after burn-in.
    rhat : numpy.ndarray
        Gelman-Rubin R-hat per parameter between 4 groups of walkers after burn-in and
        thinning; ``nan`` when too few samples remain.
    """

    steps: int
    walkers: int
    tau: np.ndarray
    burn_in: int
    thin: int
    ess: np.ndarray
    rhat: np.ndarray


def burn_in_and_thin(tau: np.ndarray, steps: int) -> tuple[int, int]:
    """Burn-in and thinning from ``tau``: ``int(2 * max(tau))`` and ``max(1, int(min(tau)/2))``.

    With a non-finite ``tau`` nothing is discarded or thinned; the burn-in never removes more
    than half the chain, so a chain that is far too short still yields samples to look at.
    """
    tau = np.asarray(tau, dtype=float)
    if tau.size == 0 or not np.all(np.isfinite(tau)) or np.any(tau <= 0):
        return 0, 1
    burn = min(int(2.0 * float(np.max(tau))), steps // 2)
    thin = max(1, int(0.5 * float(np.min(tau))))
    return burn, thin


def chain_diagnostics(chain: np.ndarray) -> ChainDiagnostics:
    """Autocorrelation time, burn-in, thinning, ESS and R-hat of a chain.

    Parameters
    ----------
    chain : numpy.ndarray
        Samples of shape ``(steps, walkers, k)``.

    Returns
    -------
    ChainDiagnostics
    """
    chain = np.asarray(chain, dtype=float)
    steps, walkers, k = chain.shape
    tau = integrated_autocorr_time(chain)
    burn, thin = burn_in_and_thin(tau, steps)
    ess = effective_sample_size(walkers, steps - burn, tau)
    kept = chain[burn::thin]
    rhat = np.full(k, np.nan)
    if walkers >= RHAT_GROUPS:
        parts = np.array_split(np.arange(walkers), RHAT_GROUPS)
        size = min(len(p) for p in parts) * kept.shape[0]
        if size >= 2:
            groups = np.stack([kept[:, p, :].reshape(-1, k)[:size] for p in parts])
            rhat = gelman_rubin_rhat(groups)
    return ChainDiagnostics(
        steps=steps, walkers=walkers, tau=tau, burn_in=burn, thin=thin, ess=ess, rhat=rhat
    )
