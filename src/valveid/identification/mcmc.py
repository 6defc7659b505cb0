"""Bayesian sampling with emcee until the chain has converged, resumable exactly.

The sampler knows nothing of files beyond :mod:`valveid.identification.checkpoint`, which
writes every step as it is taken. A run has three parts, each a function:

* :func:`start_chain` places the walkers of a new chain around a start point (the
  least-squares estimate) where the log posterior is finite, seeds emcee's generator and
  creates the checkpoint;
* :func:`reopen_chain` continues a chain from its checkpoint: its last finished step and the
  random state stored with it, so the resumed chain is bit for bit the chain an uninterrupted
  run would have made;
* :func:`run_until_converged` takes steps until the chain has converged by the emcee recipe
  (:func:`valveid.identification.diagnostics.is_converged`) or reaches ``max_steps``.

:func:`run_mcmc` does the three in one call. The proposal moves are differential evolution by
default (:data:`MOVES`). A target is anything with names, a box and a batched log posterior
(:mod:`valveid.identification.target`, which also places the first walkers); walkers move in
the coordinates of its :mod:`~valveid.identification.scales` (the log of a log-scale
parameter). The outcome is a :class:`~valveid.identification.results.SamplingResult`.

Resuming and crash safety
-------------------------
The checkpoint is complete between steps and snapshotted at every convergence check (see
:mod:`valveid.identification.checkpoint`); :func:`reopen_chain` uses the snapshot when a kill
in the middle of a write left the main file unreadable (losing at most ``check_every``
steps, with a warning). Convergence is checked only when the iteration is a multiple of
``check_every`` (counted from the start of the chain), and the autocorrelation time of the
previous check is recomputed from the stored prefix, so a resumed run makes the same
decisions at the same iterations as an uninterrupted one. The acceptance counts are recounted
from the chain first, so a step that a kill interrupted and the resume redid is not counted
twice. Counters (evaluations, failures, wall time) are saved at each check, so a kill loses
the counts since the last check, never steps.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import emcee
import numpy as np
from tqdm import tqdm

from valveid import defaults, seeding
from valveid.errors import ConfigError, InputFileError
from valveid.identification import checkpoint
from valveid.identification import diagnostics as diag
from valveid.identification.results import SamplingResult
from valveid.identification.scales import Scales
from valveid.identification.target import (
    LogDensity,
    SamplingTarget,
    check_start,
    check_target,
    failures,
    initial_walkers,
    target_scales,
)
from valveid.interrupts import deferred_each

__all__ = [
    "Chain",
    "reopen_chain",
    "run_mcmc",
    "run_until_converged",
    "start_chain",
]

logger = logging.getLogger(__name__)


def _de_moves() -> list[tuple[emcee.moves.Move, float]]:
    return [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]


def _stretch_moves() -> list[tuple[emcee.moves.Move, float]]:
    return [(emcee.moves.StretchMove(), 1.0)]


#: Proposal moves by name (:data:`valveid.defaults.MOVE_NAMES`). ``"de"``: emcee's
#: differential-evolution move, with one step in five a snooker update (ter Braak and Vrugt
#: 2008), which samples valveid posteriors (alpha and beta tightly correlated, dampings spread
#: against the box) in fewer walker-steps than the stretch move (benchmarks/README.md).
#: ``"stretch"``: emcee's affine-invariant stretch move (Goodman and Weare 2010), emcee's own
#: default.
MOVES = dict(zip(defaults.MOVE_NAMES, (_de_moves, _stretch_moves), strict=True))


def _check_counts(k: int, walkers: int, check_every: int) -> None:
    if walkers < 2 * k or walkers % 2:
        raise ConfigError(f"walkers must be even and at least 2k = {2 * k}, got {walkers}")
    if check_every < 1:
        raise ConfigError(f"check_every must be >= 1, got {check_every}")


def _same_random_state(a: Any, b: Any) -> bool:
    return (
        str(a[0]) == str(b[0])
        and np.array_equal(np.asarray(a[1]), np.asarray(b[1]))
        and all(float(x) == float(y) for x, y in zip(a[2:], b[2:], strict=True))
    )


def _verdict(
    iteration: int, tau: np.ndarray, tau_previous: np.ndarray | None, max_steps: int
) -> tuple[bool, str]:
    converged = diag.is_converged(iteration, tau, tau_previous)
    tau_max = float(np.max(tau)) if np.all(np.isfinite(tau)) else math.nan
    if tau_previous is not None and np.all(np.isfinite(tau)) and np.all(tau > 0):
        change = float(np.max(np.abs(tau - tau_previous) / tau))
    else:
        change = math.nan
    facts = (
        f"{iteration} steps = {iteration / tau_max:.1f} x max tau ({tau_max:.1f}), need "
        f"> {diag.TAU_FACTOR:g}; tau changed by {100 * change:.2f} % since the last check, "
        f"need < {100 * diag.TAU_RTOL:g} %"
    )
    if converged:
        return True, f"converged after {iteration} steps: {facts}"
    return False, (
        f"did not converge within max_steps={max_steps}: {facts}; run again with "
        "resume=True and a larger max_steps"
    )


@dataclass(eq=False)
class Chain:
    """A chain ready to take steps: emcee's sampler on its checkpoint and its current state.

    Made by :func:`start_chain` or :func:`reopen_chain`, run by :func:`run_until_converged`.

    Attributes
    ----------
    path : pathlib.Path
        The checkpoint.
    names : list of str
    scales : Scales
        The coordinates the walkers move in.
    sampler : emcee.EnsembleSampler
        On a :class:`~valveid.identification.checkpoint.ChainBackend` of ``path``.
    state : emcee.State
        The walkers now (the start positions, or the last stored step).
    check_every : int
    moves : str
    seed : int or None
    fresh : bool
        Whether the chain has no step yet (emcee then checks the start positions).
    """

    target: Any = field(repr=False)
    path: Path
    names: list[str]
    scales: Scales
    sampler: emcee.EnsembleSampler = field(repr=False)
    state: emcee.State = field(repr=False)
    check_every: int
    moves: str
    seed: int | None
    fresh: bool
    log_density: LogDensity = field(repr=False)
    before: checkpoint.RunState = field(repr=False)
    failures0: int | None = field(repr=False)
    t0: float = field(repr=False)

    @property
    def iteration(self) -> int:
        """Steps in the chain."""
        return int(self.sampler.iteration)

    def totals(self) -> checkpoint.RunState:
        """The run state over all sessions (counters of earlier sessions plus this one's)."""
        fail = failures(self.target)
        before = self.before
        n_fail = (
            None
            if (fail is None or self.failures0 is None or before.n_failures is None)
            else before.n_failures + fail - self.failures0
        )
        return replace(
            before,
            n_evaluations=before.n_evaluations + self.log_density.evaluations,
            n_failures=n_fail,
            wall_s=before.wall_s + time.perf_counter() - self.t0,
        )


def _moves(name: str) -> list[tuple[emcee.moves.Move, float]]:
    """Fresh emcee moves for a name of :data:`MOVES`."""
    if name not in MOVES:
        raise ConfigError(f"unknown moves {name!r}; valid: {', '.join(MOVES)}")
    return MOVES[name]()


def start_chain(
    target: SamplingTarget,
    *,
    path: str | Path,
    start: np.ndarray,
    scale: np.ndarray,
    walkers: int = defaults.WALKERS,
    check_every: int = defaults.CHECK_EVERY,
    moves: str = defaults.MOVES,
    rng: int | np.random.Generator | None = None,
    overwrite: bool = False,
    definition: str | None = None,
) -> Chain:
    """A new chain: walkers placed around ``start``, the checkpoint created at ``path``.

    Parameters
    ----------
    target : SamplingTarget
        See the module docstring.
    path : str or pathlib.Path
        The checkpoint to create.
    start : numpy.ndarray
        Centre of the initial walkers, shape ``(k,)`` (the least-squares estimate), inside the
        bounds.
    scale : numpy.ndarray
        Spread of the initial walkers, shape ``(k,)`` (e.g. the least-squares standard
        errors): walkers start at ``start + scale * N(0, 1)`` (in the target's coordinates),
        reflected into the box and redrawn where the log posterior is ``-inf``.
    walkers : int
        Even and at least ``2 k``.
    check_every : int
        Steps between convergence checks (and snapshots).
    moves : str
        Proposal moves, a key of :data:`MOVES`.
    rng : int, numpy.random.Generator or None
        Seeds the initial walkers and emcee's generator; the same seed gives the same chain.
        ``None`` draws a fresh seed, recorded with the chain.
    overwrite : bool
        Replace an existing chain at ``path`` (otherwise that is an error, so hours of
        sampling are not lost by a repeated command).
    definition : str, optional
        Opaque text stored with the chain so a later process can rebuild the problem (the fit
        result JSON).

    Returns
    -------
    Chain

    Raises
    ------
    ConfigError
        For invalid options, a target that does not follow the protocol, walkers that cannot
        be placed where the posterior is finite, or an existing chain without ``overwrite``.
    """
    t0 = time.perf_counter()
    names, bounds = check_target(target)
    k = len(names)
    path = Path(path)
    snap = checkpoint.snapshot_path(path)
    if (path.exists() or snap.exists()) and not overwrite:
        raise ConfigError(
            f"{path} already exists; pass resume=True to continue that chain or "
            "overwrite=True to replace it"
        )
    scales = target_scales(target, names, bounds)
    walkers = int(walkers)
    proposal = _moves(moves)
    _check_counts(k, walkers, check_every)
    start, scale = check_start(names, bounds, start, scale)
    generator, seed = seeding.generator(rng, record_fresh=True)
    fn = LogDensity(target, k, scales)
    failures0 = failures(target)
    coords, lp = initial_walkers(
        fn,
        scales.to_internal(start),
        scales.spread(start, scale),
        scales.box(bounds),
        walkers,
        generator,
    )
    for p in (path, snap):  # now the chain can start
        p.unlink(missing_ok=True)
    emcee_state = np.random.RandomState(
        int(generator.integers(0, 2**32, dtype=np.uint64))
    ).get_state()
    backend = checkpoint.ChainBackend(path)
    sampler = emcee.EnsembleSampler(walkers, k, fn, vectorize=True, backend=backend, moves=proposal)
    sampler.random_state = emcee_state  # emcee's setter swallows errors: verify
    if not _same_random_state(sampler.random_state, emcee_state):
        raise RuntimeError("could not seed emcee's random number generator")
    with backend.open("a") as f:
        checkpoint.write_header(
            f,
            names=names,
            bounds=bounds,
            scales=scales,
            seed=seed,
            check_every=check_every,
            moves=moves,
            definition=definition,
            initial_coords=coords,
        )
    return Chain(
        target=target,
        path=path,
        names=names,
        scales=scales,
        sampler=sampler,
        state=emcee.State(coords, log_prob=lp, random_state=emcee_state),
        check_every=int(check_every),
        moves=moves,
        seed=seed,
        fresh=True,
        log_density=fn,
        before=checkpoint.RunState(n_failures=None if failures0 is None else 0),
        failures0=failures0,
        t0=t0,
    )


def reopen_chain(
    target: SamplingTarget,
    *,
    path: str | Path,
    walkers: int | None = None,
    moves: str | None = None,
    definition: str | None = None,
) -> Chain:
    """A chain continued from its checkpoint at its last finished step, exactly.

    Parameters
    ----------
    target : SamplingTarget
        The target the chain was sampled from (same names and scales).
    path : str or pathlib.Path
        The checkpoint; if it is unreadable, its snapshot replaces it (with a warning).
    walkers, moves : optional
        If given, they must equal the stored ones.
    definition : str, optional
        Must match the stored text, if any; stored if the file has none.

    Returns
    -------
    Chain

    Raises
    ------
    ConfigError
        If the file does not match the target or the options, or holds no finished step.
    MissingFileError, InputFileError
        If there is no checkpoint, or neither it nor its snapshot can be read.
    """
    t0 = time.perf_counter()
    names, bounds = check_target(target)
    k = len(names)
    path = Path(path)
    stored = checkpoint.read_header(path)
    if stored.fallback is not None:
        logger.warning(
            "%s is unreadable (%s); resuming from the snapshot %s of the last check",
            path,
            stored.fallback,
            stored.path,
        )
        checkpoint.restore_snapshot(path)
    if list(stored.names) != names:
        raise ConfigError(f"{path} holds a chain of {list(stored.names)}, the target has {names}")
    scales = target_scales(target, names, bounds)
    if scales != stored.scales:
        raise ConfigError(
            f"{path} was sampled with scales {list(stored.scales.kinds)}, the target has "
            f"{list(scales.kinds)}"
        )
    if walkers is not None and stored.walkers != walkers:
        raise ConfigError(f"{path} was sampled with walkers={stored.walkers}, not {walkers}")
    if moves is not None and moves != stored.moves:
        raise ConfigError(f"{path} was sampled with moves={stored.moves!r}, not {moves!r}")
    _check_counts(k, stored.walkers, stored.check_every)
    if stored.definition is not None and definition is not None:
        if stored.definition != definition:
            raise ConfigError(
                f"definition differs from the one stored in {path}; resume with the same "
                "fit result, or start a new chain"
            )
    if stored.iteration == 0:
        raise ConfigError(f"{path} holds no finished step; start again without resume")
    fn = LogDensity(target, k, scales)
    failures0 = failures(target)
    backend = checkpoint.ChainBackend(path)
    with backend.open("a") as f:
        if definition is not None and stored.definition is None:
            checkpoint.write_definition(f, definition)
        checkpoint.recount_accepted(f, stored.iteration)
    sampler = emcee.EnsembleSampler(
        stored.walkers, k, fn, vectorize=True, backend=backend, moves=_moves(stored.moves)
    )  # restores emcee's generator from the last stored step
    if sampler.iteration != stored.iteration:
        raise InputFileError(str(path), "the chain changed while it was being reopened")
    state = backend.get_last_sample()
    if not _same_random_state(sampler.random_state, state.random_state):
        raise InputFileError(str(path), "could not restore the stored random state")
    logger.info("resuming %s at step %d", path, stored.iteration)
    return Chain(
        target=target,
        path=path,
        names=names,
        scales=scales,
        sampler=sampler,
        state=state,
        check_every=stored.check_every,
        moves=stored.moves,
        seed=stored.seed,
        fresh=False,
        log_density=fn,
        before=stored.run,
        failures0=failures0,
        t0=t0,
    )


def run_until_converged(
    chain: Chain, *, max_steps: int = defaults.MAX_STEPS, progress: bool = False
) -> SamplingResult:
    """Take steps until the chain has converged or holds ``max_steps`` steps.

    Convergence is checked, and the checkpoint snapshotted, every ``chain.check_every`` steps
    (counted from the start of the chain). The snapshot is removed and the file compacted
    when the call returns.

    Parameters
    ----------
    chain : Chain
        From :func:`start_chain` or :func:`reopen_chain`.
    max_steps : int
        Total steps of the chain (counting steps of earlier sessions).
    progress : bool
        Show a tqdm progress bar on stderr.

    Returns
    -------
    SamplingResult
    """
    if isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer) or max_steps < 1:
        raise ConfigError(f"max_steps must be >= 1, got {max_steps!r}")
    sampler, check_every, path = chain.sampler, chain.check_every, chain.path
    it = chain.iteration
    tau: np.ndarray | None = None
    tau_previous: np.ndarray | None = None
    converged = False
    message = ""
    if it > 0:
        stored = sampler.get_chain()
        boundary = (it // check_every) * check_every
        if boundary == it:
            tau = diag.integrated_autocorr_time(stored)
            before = it - check_every
            tau_previous = diag.integrated_autocorr_time(stored[:before]) if before > 0 else None
            converged, message = _verdict(it, tau, tau_previous, max_steps)
            tau_previous = tau
        elif boundary > 0:
            tau_previous = diag.integrated_autocorr_time(stored[:boundary])
    checkpoint.write_snapshot(path)

    with tqdm(
        total=max_steps,
        initial=min(it, max_steps),
        file=sys.stderr,
        disable=not progress,
        desc="MCMC",
        unit="step",
        dynamic_ncols=True,
    ) as bar:
        while not converged and it < max_steps:
            n = min(check_every - it % check_every, max_steps - it)
            steps = sampler.sample(
                chain.state, iterations=n, progress=False, skip_initial_state_check=not chain.fresh
            )
            for now in deferred_each(steps):  # Ctrl-C stops between two stored steps
                chain.state = now
                bar.update(1)
            chain.fresh = False
            it = sampler.iteration
            # = sampler.get_autocorr_time(tol=0); the same function recomputes tau_previous
            # from the stored prefix on resume, so both paths decide identically
            tau = diag.integrated_autocorr_time(sampler.get_chain())
            converged, message = _verdict(it, tau, tau_previous, max_steps)
            if it % check_every == 0:
                tau_previous = tau
            else:
                converged = False  # only checks at multiples of check_every decide
                message = _verdict(it, tau, None, max_steps)[1]
            bar.set_postfix_str(f"max tau {np.max(tau):.1f}")
            logger.info("step %d: tau=%s; %s", it, np.round(tau, 2).tolist(), message)
            with chain.sampler.backend.open("a") as f:
                checkpoint.write_run_state(
                    f, replace(chain.totals(), converged=converged, message=message)
                )
            checkpoint.write_snapshot(path)

    if not message:  # nothing left to sample (max_steps reached before this call)
        tau = diag.integrated_autocorr_time(sampler.get_chain())
        converged = False
        message = _verdict(it, tau, None, max_steps)[1]
    checkpoint.snapshot_path(path).unlink(missing_ok=True)
    checkpoint.compact(path)

    d = diag.chain_diagnostics(sampler.get_chain())
    acc = np.asarray(sampler.acceptance_fraction, dtype=float)
    fail_now = failures(chain.target)
    return SamplingResult(
        names=tuple(chain.names),
        path=path,
        steps=int(it),
        converged=bool(converged),
        message=message,
        acceptance_fraction=float(np.mean(acc)),
        acceptance_per_walker=acc,
        tau=d.tau,
        ess=d.ess,
        rhat=d.rhat,
        burn_in=d.burn_in,
        thin=d.thin,
        n_failures=(
            None if (fail_now is None or chain.failures0 is None) else fail_now - chain.failures0
        ),
        n_evaluations=chain.log_density.evaluations,
        wall_s=time.perf_counter() - chain.t0,
        seed=chain.seed,
        moves=chain.moves,
    )


def run_mcmc(
    target: SamplingTarget,
    start: np.ndarray | None = None,
    scale: np.ndarray | None = None,
    *,
    path: str | Path,
    walkers: int | None = None,
    max_steps: int = defaults.MAX_STEPS,
    check_every: int = defaults.CHECK_EVERY,
    moves: str | None = None,
    rng: int | np.random.Generator | None = None,
    resume: bool = False,
    overwrite: bool = False,
    definition: str | None = None,
    progress: bool = False,
) -> SamplingResult:
    """Sample a posterior with emcee until converged, checkpointing every step to HDF5.

    :func:`start_chain` (or, with ``resume``, :func:`reopen_chain`), then
    :func:`run_until_converged`.

    Parameters
    ----------
    target : SamplingTarget
        Object with ``names``, ``bounds`` ``(k, 2)`` and a batched ``log_posterior`` (see the
        module docstring).
    start, scale : numpy.ndarray, optional
        Centre and spread of the initial walkers (:func:`start_chain`); needed for a new chain,
        ignored when resuming.
    path : str or pathlib.Path
        HDF5 checkpoint file, written at every step.
    walkers : int, optional
        Number of walkers; default :data:`valveid.defaults.WALKERS` for a new chain, the
        stored number when resuming (a different number is an error).
    max_steps : int
        Total steps of the chain (counting steps of earlier sessions when resuming).
    check_every : int
        Steps between convergence checks (and snapshots). When resuming, the stored value is
        used.
    moves : str, optional
        Proposal moves, a key of :data:`MOVES`; default :data:`valveid.defaults.MOVES` for a
        new chain, the stored moves when resuming (different moves are an error).
    rng : int, numpy.random.Generator or None
        Seeds a new chain (:func:`start_chain`). Ignored when resuming: the stored generator
        state continues.
    resume : bool
        Continue the chain in ``path`` from its last finished step.
    overwrite : bool
        Replace an existing chain at ``path`` when not resuming.
    definition : str, optional
        Opaque text stored with the chain (the fit result JSON); when resuming it must match
        the stored text, if any.
    progress : bool
        Show a tqdm progress bar on stderr.

    Returns
    -------
    SamplingResult

    Raises
    ------
    ConfigError
        For invalid options, a target that does not follow the protocol, walkers that cannot
        be placed where the posterior is finite, an existing chain without ``resume`` or
        ``overwrite``, or a resumed file that does not match the target.
    InputFileError
        When resuming from a file (and snapshot) that cannot be read.
    ValueError
        If ``log_posterior`` returns ``nan`` or a wrongly shaped array.

    Examples
    --------
    >>> class Normal:
    ...     names = ["x", "y"]
    ...     bounds = np.array([[-10.0, 10.0], [-10.0, 10.0]])
    ...     def log_posterior(self, theta):
    ...         return -0.5 * np.sum(theta**2, axis=1)
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     res = run_mcmc(Normal(), np.zeros(2), np.ones(2), path=f"{d}/c.h5", walkers=8,
    ...                    max_steps=100, check_every=50, rng=1)
    >>> res.steps, res.converged
    (100, False)
    """
    if isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer) or max_steps < 1:
        raise ConfigError(f"max_steps must be >= 1, got {max_steps!r}")
    if resume:
        chain = reopen_chain(target, path=path, walkers=walkers, moves=moves, definition=definition)
    else:
        if start is None or scale is None:
            raise ConfigError("start and scale are needed to start a new chain")
        chain = start_chain(
            target,
            path=path,
            start=start,
            scale=scale,
            walkers=defaults.WALKERS if walkers is None else walkers,
            check_every=check_every,
            moves=defaults.MOVES if moves is None else moves,
            rng=rng,
            overwrite=overwrite,
            definition=definition,
        )
    return run_until_converged(chain, max_steps=max_steps, progress=progress)
