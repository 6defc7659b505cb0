"""Read a sampled posterior back from its HDF5 checkpoint.

:meth:`Posterior.load` reads the checkpoint written by the sampler
(:func:`valveid.identification.checkpoint.read`: safe while a sampler is still writing; the
snapshot from the last check is used if the main file is mid-write or damaged), discards
burn-in (:func:`~valveid.identification.diagnostics.burn_in`), and gives the flat samples,
their log posterior, the stored ``definition`` text (the fit result JSON, from which the
problem can be rebuilt) and the diagnostics of
:func:`~valveid.identification.diagnostics.chain_diagnostics` (R-hat across the ensembles,
bulk and tail ESS, the Monte Carlo standard error of every quantile, emcee's ``tau``).
:meth:`Posterior.summary` gives a table of quantiles per parameter, with the profile-likelihood
intervals of the fit beside them and a flag where the box limits the posterior
(:meth:`Posterior.to_dict` the same with the chain's facts, for JSON); :meth:`Posterior.draws`
gives parameter sets for posterior-predictive simulation.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from valveid import seeding
from valveid.errors import ConfigError, InputFileError
from valveid.identification import checkpoint
from valveid.identification import diagnostics as diag
from valveid.identification.diagnostics import QUANTILES
from valveid.identification.scales import Scales
from valveid.io.json_file import loads
from valveid.io.schema import Where

if TYPE_CHECKING:
    from valveid.identification.problem import Problem
    from valveid.identification.results import FitResult

__all__ = ["Posterior"]

logger = logging.getLogger(__name__)

#: A posterior quantile this close to a bound (a fraction of the box in the parameter's
#: coordinate) means the box, not the data, limits the posterior there.
NEAR_BOUND = 0.05
#: The quantiles whose nearness to a bound is flagged (the ends of the 95 % interval).
BOUND_QUANTILES = ("q025", "q975")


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
        Walkers of each ensemble.
    ensembles : int
        Independent ensembles.
    burn_in, thin : int
        Steps discarded and the thinning applied (1 unless asked for).
    burn_fraction : float
        The fraction of the chain its stopping rule discards (stored with the chain).
    diagnostics : ChainDiagnostics
        Of the kept steps: ``tau``, ``rhat``, ``ess_bulk``, ``ess_tail``, ``sd``, ``mcse``
        (:func:`valveid.identification.diagnostics.chain_diagnostics`).
    acceptance_fraction : float
        Mean acceptance fraction over walkers.
    converged : bool
        Whether the sampler's last check found the chain converged.
    message : str
        The sampler's last message.
    bounds : numpy.ndarray
        The sampling box, shape ``(k, 2)``.
    scales : Scales
        The coordinate of each parameter (bounds are flagged in it).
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
    ensembles: int
    burn_in: int
    thin: int
    burn_fraction: float
    diagnostics: diag.ChainDiagnostics = field(repr=False)
    acceptance_fraction: float
    converged: bool
    message: str
    bounds: np.ndarray = field(repr=False)
    scales: Scales = field(repr=False)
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
            The HDF5 checkpoint written by :func:`valveid.identification.mcmc.run_mcmc`.
        burn_in : int, optional
            Steps to discard; by default :func:`~valveid.identification.diagnostics.burn_in`
            with the fraction stored with the chain, as the sampler's stopping rule does. The
            diagnostics are of the steps kept.
        thin : int, optional
            Keep every ``thin``-th step of the samples; by default every step (the diagnostics
            use every kept step).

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
        stored = checkpoint.read(path)
        header = stored.header
        if header.fallback is not None:
            logger.info(
                "%s is unreadable (%s); reading the snapshot %s", path, header.fallback, header.path
            )
        if header.iteration == 0:
            raise InputFileError(str(header.path), "the chain holds no finished step yet")
        burn = diag.burn_in(header.iteration, header.burn_fraction)
        burn = burn if burn_in is None else int(burn_in)
        step = 1 if thin is None else int(thin)
        if not 0 <= burn < header.iteration or step < 1:
            raise ConfigError(
                f"need 0 <= burn_in < {header.iteration} steps and thin >= 1, got "
                f"burn_in={burn}, thin={step}"
            )
        values = stored.values
        run = header.run
        return cls(
            names=header.names,
            samples=values[burn::step].reshape(-1, header.ndim),
            log_prob=stored.log_posterior[burn::step].reshape(-1),
            definition=header.definition,
            path=header.path,
            steps=header.iteration,
            walkers=header.walkers // header.ensembles,
            ensembles=header.ensembles,
            burn_in=burn,
            thin=step,
            burn_fraction=header.burn_fraction,
            diagnostics=diag.chain_diagnostics(values, header.ensembles, burn=burn),
            acceptance_fraction=float(np.mean(stored.accepted / header.iteration)),
            converged=run.converged,
            message=run.message,
            bounds=header.bounds,
            scales=header.scales,
            seed=header.seed,
            run={
                "n_evaluations": run.n_evaluations,
                "n_failures": run.n_failures,
                "wall_s": run.wall_s,
            },
        )

    @property
    def chains(self) -> int:
        """Walkers of every ensemble together: the columns of the stored chain."""
        return self.walkers * self.ensembles

    @property
    def tau(self) -> np.ndarray:
        """emcee's integrated autocorrelation time per parameter, in steps."""
        return self.diagnostics.tau

    @property
    def rhat(self) -> np.ndarray:
        """Rank-normalised split R-hat across the ensembles, per parameter."""
        return self.diagnostics.rhat

    @property
    def ess(self) -> np.ndarray:
        """The smaller of the bulk and tail effective sample sizes, per parameter."""
        return self.diagnostics.ess

    def at_bound(self) -> list[str]:
        """Per parameter, where the box limits the posterior: ``"lower"``, ``"upper"``,
        ``"both"`` or ``""`` (the 2.5 or 97.5 % quantile within :data:`NEAR_BOUND` of the box,
        in the parameter's coordinate)."""
        box = self.scales.box(self.bounds)
        q = self.scales.to_internal(np.quantile(self.samples, [0.025, 0.975], axis=0))
        width = box[:, 1] - box[:, 0]
        low = q[0] - box[:, 0] <= NEAR_BOUND * width
        high = box[:, 1] - q[1] <= NEAR_BOUND * width
        return [
            "both" if a and b else "lower" if a else "upper" if b else ""
            for a, b in zip(low, high, strict=True)
        ]

    def profile_intervals(self) -> dict[str, dict[str, list[float]]]:
        """The fit's profile-likelihood intervals by parameter (``"90"``, ``"95"`` ->
        ``[lower, upper]``), for the parameters it profiled; empty without a fit result."""
        if self.definition is None:
            return {}
        document = loads(
            self.definition, f"{self.path}: valveid/definition", "fit result", constants=True
        )
        if not isinstance(document, dict) or "parameters" not in document:
            return {}  # a chain of a bare target: its definition is not a fit result
        out = {}
        for name, item in self.fit_result().identifiability.items():
            prof = item.get("profile") if isinstance(item, dict) else None
            if prof and "interval" in prof:
                out[name] = prof["interval"]
        return out

    def summary(self) -> pd.DataFrame:
        """Per-parameter quantiles and diagnostics, one row per parameter (like ``az.summary``).

        Returns
        -------
        pandas.DataFrame
            Indexed by ``parameter``: the quantiles ``q025``, ``q05``, ``median``, ``q95``,
            ``q975`` (:data:`~valveid.identification.diagnostics.QUANTILES`), ``mean``,
            ``std``; the fit's profile-likelihood intervals beside them, ``profile_q05`` /
            ``profile_q95`` (90 %) and ``profile_q025`` / ``profile_q975`` (95 %); ``bound``
            (:meth:`at_bound`); ``ess_bulk``, ``ess_tail``, ``rhat``, ``tau`` and the Monte
            Carlo standard error of each quantile, ``mcse_<quantile>``. NaN where a value
            cannot be computed.
        """
        q = np.quantile(self.samples, list(QUANTILES.values()), axis=0)
        std = (
            self.samples.std(axis=0, ddof=1)
            if len(self.samples) > 1
            else np.full(len(self.names), np.nan)
        )
        prof = self.profile_intervals()

        def end(level: str, i: int) -> list[float]:
            return [prof[n][level][i] if n in prof else np.nan for n in self.names]

        d = self.diagnostics
        table = pd.DataFrame(
            {
                **{key: q[i] for i, key in enumerate(QUANTILES)},
                "mean": self.samples.mean(axis=0),
                "std": std,
                "profile_q025": end("95", 0),
                "profile_q05": end("90", 0),
                "profile_q95": end("90", 1),
                "profile_q975": end("95", 1),
                "bound": self.at_bound(),
                "ess_bulk": d.ess_bulk,
                "ess_tail": d.ess_tail,
                "rhat": d.rhat,
                "tau": d.tau,
                **{f"mcse_{key}": d.mcse[key] for key in QUANTILES},
            },
            index=pd.Index(list(self.names), name="parameter"),
        )
        return table

    def to_dict(self) -> dict[str, Any]:
        """The summary and the facts of the chain, ready for JSON (``valveid summary --json``).

        Returns
        -------
        dict
            ``parameters`` maps each name to its row of :meth:`summary` (``None`` for NaN);
            besides it ``converged``, ``message``, ``acceptance``, ``steps``, ``walkers`` (of
            each ensemble), ``ensembles``, ``burn_in``, ``thin``, ``samples`` (how many), the
            stopping rule's ``criteria`` and the cumulative ``n_evaluations``, ``n_failures``
            and ``wall_s``.
        """
        parameters = {
            name: {
                key: value if isinstance(value, str) else _num(value) for key, value in row.items()
            }
            for name, row in self.summary().to_dict(orient="index").items()
        }
        return {
            "parameters": parameters,
            "converged": self.converged,
            "message": self.message,
            "acceptance": self.acceptance_fraction,
            "steps": self.steps,
            "walkers": self.walkers,
            "ensembles": self.ensembles,
            "burn_in": self.burn_in,
            "thin": self.thin,
            "samples": int(len(self.samples)),
            "criteria": {
                "rhat_max": diag.RHAT_MAX,
                "ess_min": diag.ESS_MIN,
                "mcse_sd_max": diag.MCSE_SD,
            },
            **self.run,
        }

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
        from valveid.identification.fit_schema import check_fit_document
        from valveid.identification.results import FitResult

        if self.definition is None:
            raise ConfigError(f"{self.path}: holds no fit result to rebuild the problem from")
        where = Where(str(self.path), "posterior", "valveid/definition")
        document = loads(
            self.definition, f"{self.path}: valveid/definition", "fit result", constants=True
        )
        check_fit_document(where, document)
        return FitResult.from_dict(document)

    def input_files(self) -> list[tuple[Path, str]]:
        """This file and the files its problem reads (records, valve train), each with what it
        is (for :func:`valveid.io.file_checks.check_outputs`); the records are not read."""
        files = [(Path(self.path), "posterior")]
        if self.definition is not None:
            files += self.fit_result().input_files(Path(self.path).resolve().parent)
        return files

    def problem(self) -> Problem:
        """The fitted problem, its record paths resolved against this file's folder."""
        return self.fit_result().problem(Path(self.path).resolve().parent)

    def draws(
        self, n: int, *, rng: int | np.random.Generator | None = None, replace: bool = False
    ) -> np.ndarray:
        """Random posterior samples for posterior-predictive simulation.

        Parameters
        ----------
        n : int
            Number of parameter sets.
        rng : int, numpy.random.Generator or None
            Seed (or generator) of the selection; the same seed gives the same draws.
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
        rng, _ = seeding.generator(rng)
        return self.samples[rng.choice(m, size=n, replace=replace)].copy()


def _num(v: float) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None
