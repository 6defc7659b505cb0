"""Read a sampled posterior back from its HDF5 checkpoint.

:meth:`Posterior.load` opens the file written by :func:`valveid.identification.mcmc.sample`
(without locking it, so it is safe while a sampler is still writing; the snapshot from the
last check is used if the main file is mid-write or damaged), discards burn-in, thins, and
gives the flat samples, their log posterior, the stored ``definition`` text (the fit result
JSON, from which the problem can be rebuilt) and the diagnostics. :meth:`Posterior.summary`
gives quantiles per parameter; :meth:`Posterior.draws` gives parameter sets for
posterior-predictive simulation.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import h5py
import numpy as np
import pandas as pd

from valveid.errors import ConfigError, InputFileError
from valveid.identification import diagnostics as diag
from valveid.identification.mcmc import CHAIN_GROUP, _locate, _Stored

if TYPE_CHECKING:
    from valveid.identification.problem import Problem
    from valveid.identification.results import FitResult

__all__ = ["Posterior", "read_chain"]

logger = logging.getLogger(__name__)

#: Quantiles reported by :meth:`Posterior.summary`, keyed by their name there.
QUANTILES = {"q025": 0.025, "q05": 0.05, "median": 0.5, "q95": 0.95, "q975": 0.975}


@dataclass(frozen=True, eq=False)
class Posterior:
    """Posterior samples after burn-in and thinning, with their diagnostics.

    Attributes
    ----------
    names : tuple of str
        Parameter names, the columns of :attr:`samples`.
    samples : numpy.ndarray
        Flat samples, shape ``(m, k)``: steps after burn-in, thinned, all walkers.
    log_prob : numpy.ndarray
        Log posterior of each sample, shape ``(m,)``.
    definition : str or None
        The text stored with the chain (the fit result JSON).
    path : pathlib.Path
        The file the samples were read from.
    steps : int
        Steps in the chain.
    walkers : int
        Number of walkers.
    burn_in, thin : int
        Steps discarded and the thinning applied.
    tau, ess, rhat : numpy.ndarray
        Per-parameter autocorrelation time, effective sample size and R-hat
        (see :func:`valveid.identification.diagnostics.chain_diagnostics`).
    acceptance_fraction : float
        Mean acceptance fraction over walkers.
    converged : bool
        Whether the sampler's last check found the chain converged.
    message : str
        The sampler's last message.
    bounds : numpy.ndarray
        The sampling box, shape ``(k, 2)``.
    seed : int or None
        The seed of the chain.
    run : dict
        Cumulative counters over all sessions: ``n_evaluations``, ``n_failures`` (``None`` when
        not counted) and ``wall_s``.
    """

    names: tuple[str, ...]
    samples: np.ndarray = field(repr=False)
    log_prob: np.ndarray = field(repr=False)
    definition: str | None = field(repr=False)
    path: Path
    steps: int
    walkers: int
    burn_in: int
    thin: int
    tau: np.ndarray
    ess: np.ndarray
    rhat: np.ndarray
    acceptance_fraction: float
    converged: bool
    message: str
    bounds: np.ndarray = field(repr=False)
    seed: int | None = None
    run: dict[str, Any] = field(default_factory=dict, repr=False)

    @classmethod
    def load(
        cls, path: str | Path, *, burn_in: int | None = None, thin: int | None = None
    ) -> Posterior:
        """Load the posterior from an MCMC checkpoint.

        Parameters
        ----------
        path : str or pathlib.Path
            The HDF5 file written by :func:`valveid.identification.mcmc.sample`.
        burn_in : int, optional
            Steps to discard; by default ``int(2 * max(tau))`` (at most half the chain).
        thin : int, optional
            Keep every ``thin``-th step; by default ``max(1, int(min(tau) / 2))``.

        Returns
        -------
        Posterior

        Raises
        ------
        InputFileError
            If the file (and its snapshot) cannot be read, or holds no steps.
        ConfigError
            If ``burn_in`` or ``thin`` are out of range.
        """
        path = Path(path)
        last: Exception | None = None
        for _ in range(5):  # a writer in another process may be mid-step: try again
            used, stored, damage = _locate(path, tries=10)
            if damage is not None:
                logger.info("%s is unreadable (%s); reading the snapshot %s", path, damage, used)
            try:
                return cls._read(used, stored, burn_in, thin)
            except (OSError, KeyError) as exc:
                last = exc
                time.sleep(0.02)
        raise InputFileError(str(path), f"cannot read the chain: {last}") from last

    @classmethod
    def _read(cls, path: Path, stored: _Stored, burn_in: int | None, thin: int | None) -> Posterior:
        if stored.iteration == 0:
            raise InputFileError(str(path), "the chain holds no finished step yet")
        with h5py.File(path, "r", locking=False) as f:
            g = f[CHAIN_GROUP]
            chain = np.asarray(g["chain"][: stored.iteration], dtype=float)
            log_prob = np.asarray(g["log_prob"][: stored.iteration], dtype=float)
            accepted = np.asarray(g["accepted"][...], dtype=float)
        d = diag.chain_diagnostics(chain)
        burn = d.burn_in if burn_in is None else int(burn_in)
        step = d.thin if thin is None else int(thin)
        if not 0 <= burn < stored.iteration or step < 1:
            raise ConfigError(
                f"need 0 <= burn_in < {stored.iteration} steps and thin >= 1, got "
                f"burn_in={burn}, thin={step}"
            )
        kept = chain[burn::step]
        ess = (
            d.ess
            if burn_in is None
            else diag.effective_sample_size(stored.walkers, stored.iteration - burn, d.tau)
        )
        attrs = stored.attrs
        n_fail = int(attrs.get("n_failures", -1))
        return cls(
            names=stored.names,
            samples=kept.reshape(-1, stored.ndim),
            log_prob=log_prob[burn::step].reshape(-1),
            definition=stored.definition,
            path=path,
            steps=stored.iteration,
            walkers=stored.walkers,
            burn_in=burn,
            thin=step,
            tau=d.tau,
            ess=ess,
            rhat=d.rhat,
            acceptance_fraction=float(np.mean(accepted / stored.iteration)),
            converged=bool(attrs.get("converged", False)),
            message=str(attrs.get("message", "")),
            bounds=stored.bounds,
            seed=stored.seed,
            run={
                "n_evaluations": int(attrs.get("n_evaluations", 0)),
                "n_failures": None if n_fail < 0 else n_fail,
                "wall_s": float(attrs.get("wall_s", 0.0)),
            },
        )

    def summary(self) -> dict[str, Any]:
        """Per-parameter quantiles and diagnostics, ready for JSON.

        Returns
        -------
        dict
            ``parameters`` maps each name to ``median``, ``q025``, ``q05``, ``q95``, ``q975``,
            ``mean``, ``std``, ``ess`` and ``rhat``; besides it ``converged``, ``message``,
            ``acceptance``, ``tau`` (by name), ``steps``, ``walkers``, ``burn_in``, ``thin``,
            ``samples`` (how many) and the cumulative ``n_evaluations``, ``n_failures`` and
            ``wall_s``.
        """
        q = np.quantile(self.samples, list(QUANTILES.values()), axis=0)
        mean = self.samples.mean(axis=0)
        std = (
            self.samples.std(axis=0, ddof=1)
            if len(self.samples) > 1
            else np.full(len(self.names), np.nan)
        )
        parameters = {}
        for j, name in enumerate(self.names):
            entry = {key: float(q[i, j]) for i, key in enumerate(QUANTILES)}
            entry.update(
                mean=float(mean[j]),
                std=_num(std[j]),
                ess=_num(self.ess[j]),
                rhat=_num(self.rhat[j]),
            )
            parameters[name] = entry
        return {
            "parameters": parameters,
            "converged": self.converged,
            "message": self.message,
            "acceptance": self.acceptance_fraction,
            "tau": {n: _num(t) for n, t in zip(self.names, self.tau, strict=True)},
            "steps": self.steps,
            "walkers": self.walkers,
            "burn_in": self.burn_in,
            "thin": self.thin,
            "samples": int(len(self.samples)),
            **self.run,
        }

    def summary_frame(self) -> pd.DataFrame:
        """:meth:`summary`'s ``parameters`` as a table, one row per parameter."""
        frame = pd.DataFrame.from_dict(self.summary()["parameters"], orient="index")
        frame.index.name = "parameter"
        return frame

    def to_pandas(self) -> pd.DataFrame:
        """The samples as a table: one column per parameter, plus ``log_prob``."""
        frame = pd.DataFrame(self.samples, columns=list(self.names))
        frame["log_prob"] = self.log_prob
        return frame

    def fit_result(self) -> FitResult:
        """The fit result stored with the chain (what ``valveid sample`` started from).

        Raises
        ------
        ConfigError
            If the file holds no fit result (a chain sampled from a bare target).
        """
        from valveid.identification.results import FitResult

        if self.definition is None:
            raise ConfigError(f"{self.path}: holds no fit result to rebuild the problem from")
        return FitResult.from_dict(json.loads(self.definition))

    def problem(self) -> Problem:
        """The fitted problem, its record paths resolved against this file's folder."""
        return self.fit_result().problem(Path(self.path).resolve().parent)

    def draws(
        self, n: int, seed: int | np.random.Generator | None = None, *, replace: bool = False
    ) -> np.ndarray:
        """Random posterior samples for posterior-predictive simulation.

        Parameters
        ----------
        n : int
            Number of parameter sets.
        seed : int, numpy.random.Generator or None
            Seed of the selection; the same seed gives the same draws.
        replace : bool, default False
            Draw with replacement (needed when ``n`` exceeds the number of samples).

        Returns
        -------
        numpy.ndarray
            Shape ``(n, k)``, columns in :attr:`names` order.

        Raises
        ------
        ConfigError
            If ``n < 0``, or ``n`` exceeds the samples and ``replace`` is false.
        """
        m = len(self.samples)
        if n < 0 or (n > m and not replace):
            raise ConfigError(
                f"cannot draw {n} of {m} posterior samples without replacement; pass "
                "replace=True or sample a longer chain"
            )
        rng = np.random.default_rng(seed)
        return self.samples[rng.choice(m, size=n, replace=replace)].copy()


def read_chain(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """The whole stored chain, burn-in included, without locking the file.

    Safe while a sampler in another process writes the file (an emcee ``HDFBackend`` opened
    for reading takes an HDF5 lock the writer must wait for); uses the snapshot from the last
    check if the main file stays unreadable.

    Parameters
    ----------
    path : str or pathlib.Path
        The HDF5 checkpoint.

    Returns
    -------
    chain : numpy.ndarray
        Shape ``(steps, walkers, k)``.
    log_prob : numpy.ndarray
        Shape ``(steps, walkers)``.
    """
    path = Path(path)
    last: Exception | None = None
    for _ in range(5):
        used, stored, _ = _locate(path, tries=10)
        try:
            with h5py.File(used, "r", locking=False) as f:
                g = f[CHAIN_GROUP]
                n = stored.iteration
                return np.asarray(g["chain"][:n], dtype=float), np.asarray(
                    g["log_prob"][:n], dtype=float
                )
        except (OSError, KeyError) as exc:
            last = exc
            time.sleep(0.02)
    raise InputFileError(str(path), f"cannot read the chain: {last}") from last


def _num(v: float) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None
