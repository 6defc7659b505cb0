"""Bayesian sampling with emcee until the chain has converged, resumable exactly.

The sampler knows nothing of files beyond :mod:`valveid.identification.checkpoint`, which
writes every step as it is taken. A run has three parts, each a function:

* :func:`start_chain` places the walkers of a new chain: ``ensembles`` independent ensembles
  (:mod:`valveid.identification.moves`), each drawn from a wide, overdispersed spread around
  its own centre (distinct multistart end points, or the least-squares estimate) where the
  log posterior is finite, seeds emcee's generator and creates the checkpoint;
* :func:`reopen_chain` continues a chain from its checkpoint: its last finished step and the
  random state stored with it, so the resumed chain is bit for bit the chain an uninterrupted
  run would have made;
* :func:`run_until_converged` takes steps until the chain has converged
  (:func:`valveid.identification.diagnostics.convergence`: rank-normalised split R-hat across
  the ensembles, bulk and tail effective sample sizes and the Monte Carlo standard error of
  every reported quantile) or reaches ``max_steps``.

:func:`run_mcmc` does the three in one call. The proposal moves are differential evolution by
default (:data:`~valveid.identification.moves.MOVES`). A target is anything with names, a box
and a batched log posterior (:mod:`valveid.identification.target`, which also places the
first walkers); walkers move in the coordinates of its
:mod:`~valveid.identification.scales` (the log of a log-scale parameter). The outcome is a
:class:`~valveid.identification.results.SamplingResult`.

Resuming and crash safety
-------------------------
The checkpoint is complete between steps and snapshotted at every convergence check (see
:mod:`valveid.identification.checkpoint`); :func:`reopen_chain` uses the snapshot when a kill
in the middle of a write left the main file unreadable (losing at most ``check_every``
steps, with a warning). Convergence is checked only when the iteration is a multiple of
``check_every`` (counted from the start of the chain), and the verdict depends on the stored
chain alone, so a resumed run makes the same decisions at the same iterations as an
uninterrupted one. The acceptance counts are recounted
from the chain first, so a step that a kill interrupted and the resume redid is not counted
twice. Counters (evaluations, failures, wall time) are saved at each check, so a kill loses
the counts since the last check, never steps. A target that adapts to its walkers (``adapt``:
:meth:`valveid.identification.problem.Problem.adapt` refits its start states) sees them at
every check; a resumed chain shows it the walkers of its last check before its next step.
"""

from __future__ import annotations

import logging
import os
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
from valveid.identification.moves import moves as ensemble_moves
from valveid.identification.results import SamplingResult
from valveid.identification.scales import Coordinates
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
from valveid.io.file_checks import check_free_space
from valveid.io.file_lock import exclusive

__all__ = [
    "Chain",
    "default_walkers",
    "reopen_chain",
    "run_mcmc",
    "run_until_converged",
    "start_chain",
]

logger = logging.getLogger(__name__)


def _check_counts(k: int, walkers: int, ensembles: int, check_every: int) -> None:
    if isinstance(ensembles, bool) or not isinstance(ensembles, int | np.integer) or ensembles < 2:
        raise ConfigError(
            f"ensembles must be an integer >= 2 (the stopping rule's R-hat compares independent "
            f"ensembles), got {ensembles!r}"
        )
    if walkers < 2 * k or walkers % 2:
        raise ConfigError(
            f"walkers (of each ensemble) must be even and at least 2k = {2 * k}, got {walkers}"
        )
    if check_every < 1:
        raise ConfigError(f"check_every must be >= 1, got {check_every}")


def default_walkers(k: int) -> int:
    """Walkers of each ensemble when none are given: ``2 k + 2``, the fewest for which the
    differences of half an ensemble (the differential-evolution proposals) span all ``k``
    directions."""
    return 2 * int(k) + 2


def _same_random_state(a: Any, b: Any) -> bool:
    return (
        str(a[0]) == str(b[0])
        and np.array_equal(np.asarray(a[1]), np.asarray(b[1]))
        and all(float(x) == float(y) for x, y in zip(a[2:], b[2:], strict=True))
    )


def _verdict(chain: Chain, max_steps: int) -> tuple[bool, str]:
    """The stopping rule on the chain so far, and the message saying why."""
    d = chain.diagnostics()
    converged, facts = diag.convergence(d, chain.names)
    if converged:
        return True, f"converged after {d.steps} steps: {facts}"
    return False, (
        f"not converged after {d.steps} steps (max_steps={max_steps}): {facts}; run again "
        "with resume=True and a larger max_steps (valveid sample --resume --max-steps)"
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
    coordinates : Coordinates
        The coordinates the walkers move in.
    ensembles : int
        Independent ensembles (consecutive blocks of walkers).
    sampler : emcee.EnsembleSampler
        On a :class:`~valveid.identification.checkpoint.ChainBackend` of ``path``.
    state : emcee.State
        The walkers now (the start positions, or the last stored step).
    check_every : int
    moves : str
    seed : int or None
    burn_fraction : float
        Fraction of the chain the stopping rule discards (stored with the chain).
    fresh : bool
        Whether the chain has no step yet (emcee then checks the start positions).
    """

    target: Any = field(repr=False)
    path: Path
    names: list[str]
    coordinates: Coordinates
    ensembles: int
    sampler: emcee.EnsembleSampler = field(repr=False)
    state: emcee.State = field(repr=False)
    check_every: int
    moves: str
    seed: int | None
    burn_fraction: float
    fresh: bool
    log_density: LogDensity = field(repr=False)
    before: checkpoint.RunState = field(repr=False)
    failures0: int | None = field(repr=False)
    t0: float = field(repr=False)

    @property
    def iteration(self) -> int:
        """Steps in the chain."""
        return int(self.sampler.iteration)

    def diagnostics(self) -> diag.ChainDiagnostics:
        """The stopping rule's diagnostics of the chain so far (its stored burn-in)."""
        values = self.coordinates.to_physical(self.sampler.get_chain())
        return diag.chain_diagnostics(
            values, self.ensembles, burn=diag.burn_in(len(values), self.burn_fraction)
        )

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


def start_chain(
    target: SamplingTarget,
    *,
    path: str | Path,
    start: np.ndarray,
    scale: np.ndarray,
    walkers: int | None = defaults.WALKERS,
    ensembles: int = defaults.ENSEMBLES,
    check_every: int = defaults.CHECK_EVERY,
    moves: str = defaults.MOVES,
    unbounded: bool = False,
    rng: int | np.random.Generator | None = None,
    overwrite: bool = False,
    definition: str | None = None,
) -> Chain:
    """A new chain: ``ensembles`` ensembles of walkers placed, the checkpoint created at ``path``.

    Parameters
    ----------
    target : SamplingTarget
        See the module docstring.
    path : str or pathlib.Path
        The checkpoint to create.
    start : numpy.ndarray
        Centre of the first walkers, inside the bounds: ``(k,)`` for every ensemble (the
        least-squares estimate) or ``(ensembles, k)``, one per ensemble (distinct multistart
        end points).
    scale : numpy.ndarray
        Spread of the first walkers (of the values): ``(k,)`` standard deviations or a
        ``(k, k)`` covariance. Walkers start at ``centre + N(0, spread)`` in the target's
        coordinates (the spread mapped to them to first order), reflected into the box and
        redrawn where the log posterior is ``-inf``. Make it wider than the posterior
        (overdispersed), so that the ensembles' agreement means something.
    walkers : int, optional
        Walkers of each ensemble, even and at least ``2 k``; default :func:`default_walkers`.
    ensembles : int
        Independent ensembles; R-hat needs at least 2.
    check_every : int
        Steps between convergence checks (and snapshots).
    moves : str
        Proposal moves, a key of :data:`~valveid.identification.moves.MOVES`.
    unbounded : bool
        Walkers move on each parameter's box mapped onto the real line
        (:class:`~valveid.identification.scales.Coordinates`); ``False``: on the box itself,
        proposals outside it rejected.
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
            f"{path} already exists; pass resume=True (valveid sample --resume) to continue "
            "that chain or overwrite=True (--overwrite) to replace it"
        )
    scales = target_scales(target, names, bounds)
    walkers = default_walkers(k) if walkers is None else int(walkers)
    proposal = ensemble_moves(moves, ensembles)
    _check_counts(k, walkers, ensembles, check_every)
    centres, cov = check_start(names, bounds, start, scale, int(ensembles))
    generator, seed = seeding.generator(rng, record_fresh=True)
    coordinates = Coordinates(scales, scales.box(bounds), bool(unbounded))
    fn = LogDensity(target, k, coordinates)
    failures0 = failures(target)
    coords, lp = initial_walkers(fn, centres, cov, walkers, generator)
    for p in (path, snap):  # now the chain can start
        p.unlink(missing_ok=True)
    emcee_state = np.random.RandomState(
        int(generator.integers(0, 2**32, dtype=np.uint64))
    ).get_state()
    backend = checkpoint.ChainBackend(path)
    sampler = emcee.EnsembleSampler(
        walkers * ensembles, k, fn, vectorize=True, backend=backend, moves=proposal
    )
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
            ensembles=int(ensembles),
            unbounded=coordinates.unbounded,
            burn_fraction=diag.BURN_FRACTION,
            definition=definition,
            initial_coords=coords,
        )
    return Chain(
        target=target,
        path=path,
        names=names,
        coordinates=coordinates,
        ensembles=int(ensembles),
        sampler=sampler,
        state=emcee.State(coords, log_prob=lp, random_state=emcee_state),
        check_every=int(check_every),
        moves=moves,
        seed=seed,
        burn_fraction=diag.BURN_FRACTION,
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
    ensembles: int | None = None,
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
    walkers, ensembles, moves : optional
        If given, they must equal the stored ones (walkers: of each ensemble).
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
    per_ensemble = stored.walkers // stored.ensembles
    if walkers is not None and per_ensemble != walkers:
        raise ConfigError(
            f"{path} was sampled with walkers={per_ensemble} (per ensemble), not {walkers}"
        )
    if ensembles is not None and stored.ensembles != ensembles:
        raise ConfigError(f"{path} was sampled with ensembles={stored.ensembles}, not {ensembles}")
    if moves is not None and moves != stored.moves:
        raise ConfigError(f"{path} was sampled with moves={stored.moves!r}, not {moves!r}")
    _check_counts(k, per_ensemble, stored.ensembles, stored.check_every)
    if stored.definition is not None and definition is not None:
        if stored.definition != definition:
            raise ConfigError(
                f"definition differs from the one stored in {path}; resume with the same "
                "fit result, or start a new chain"
            )
    if stored.iteration == 0:
        raise ConfigError(f"{path} holds no finished step; start again without resume")
    fn = LogDensity(target, k, stored.coordinates)
    failures0 = failures(target)
    backend = checkpoint.ChainBackend(path)
    with backend.open("a") as f:
        if definition is not None and stored.definition is None:
            checkpoint.write_definition(f, definition)
        checkpoint.recount_accepted(f, stored.iteration)
    sampler = emcee.EnsembleSampler(
        stored.walkers,
        k,
        fn,
        vectorize=True,
        backend=backend,
        moves=ensemble_moves(stored.moves, stored.ensembles),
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
        coordinates=stored.coordinates,
        ensembles=stored.ensembles,
        sampler=sampler,
        state=state,
        check_every=stored.check_every,
        moves=stored.moves,
        seed=stored.seed,
        burn_fraction=stored.burn_fraction,
        fresh=False,
        log_density=fn,
        before=stored.run,
        failures0=failures0,
        t0=t0,
    )


def _adapt(chain: Chain, iteration: int) -> None:
    """Let a target that adapts (``adapt(theta)``, optional in the target protocol) see its
    walkers at a convergence check ``iteration`` (their values after that step). Called at
    every check and, for a resumed chain, at its last check, so the target is what an
    uninterrupted run made of it."""
    adapt = getattr(chain.target, "adapt", None)
    if adapt is None or iteration < 1:
        return
    coords = chain.sampler.get_chain(discard=iteration - 1, thin=1)[0]
    adapt(chain.coordinates.to_physical(coords))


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
    names, ensembles = chain.names, chain.ensembles
    it = chain.iteration
    converged = False
    message = ""
    if it > 0 and it % check_every == 0:  # a chain stopped at a check: the same verdict
        converged, message = _verdict(chain, max_steps)
    if not converged and it < max_steps:  # a resumed chain: as after its last check
        _adapt(chain, (it // check_every) * check_every)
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
            converged, message = _verdict(chain, max_steps)
            if it % check_every:
                converged = False  # only checks at multiples of check_every decide
            bar.set_postfix_str(message.split(": ", 1)[-1][:60])
            logger.info("step %d: %s", it, message)
            if it % check_every == 0 and not converged and it < max_steps:
                _adapt(chain, it)
            with chain.sampler.backend.open("a") as f:
                checkpoint.write_run_state(
                    f, replace(chain.totals(), converged=converged, message=message)
                )
            checkpoint.write_snapshot(path)

    if not message:  # nothing left to sample (max_steps reached before this call)
        message = _verdict(chain, max_steps)[1]
    checkpoint.snapshot_path(path).unlink(missing_ok=True)
    checkpoint.compact(path)

    d = chain.diagnostics()
    acc = np.asarray(sampler.acceptance_fraction, dtype=float)
    fail_now = failures(chain.target)
    return SamplingResult(
        names=tuple(names),
        path=path,
        steps=int(it),
        converged=bool(converged),
        message=message,
        acceptance_fraction=float(np.mean(acc)),
        acceptance_per_walker=acc,
        ensembles=ensembles,
        tau=d.tau,
        ess_bulk=d.ess_bulk,
        ess_tail=d.ess_tail,
        rhat=d.rhat,
        mcse={name: v.copy() for name, v in d.mcse.items()},
        burn_in=d.burn_in,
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
    ensembles: int | None = None,
    max_steps: int = defaults.MAX_STEPS,
    check_every: int = defaults.CHECK_EVERY,
    moves: str | None = None,
    unbounded: bool = False,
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
        Centres and spread of the initial walkers (:func:`start_chain`); needed for a new
        chain, ignored when resuming.
    path : str or pathlib.Path
        HDF5 checkpoint file, written at every step.
    walkers : int, optional
        Walkers of each ensemble; default :func:`default_walkers` for a new chain, the stored
        number when resuming (a different number is an error).
    ensembles : int, optional
        Independent ensembles; default :data:`valveid.defaults.ENSEMBLES` for a new chain, the
        stored number when resuming.
    max_steps : int
        Total steps of the chain (counting steps of earlier sessions when resuming).
    check_every : int
        Steps between convergence checks (and snapshots). When resuming, the stored value is
        used.
    moves : str, optional
        Proposal moves, a key of :data:`~valveid.identification.moves.MOVES`; default
        :data:`valveid.defaults.MOVES` for a new chain, the stored moves when resuming
        (different moves are an error).
    unbounded : bool
        Walkers of a new chain move on the boxes mapped onto the real line
        (:func:`start_chain`); a resumed chain keeps its stored coordinates.
    rng : int, numpy.random.Generator or None
        Seeds a new chain (:func:`start_chain`). Ignored when resuming: the stored generator
        state continues.
    resume : bool
        Continue the chain in ``path`` from its last finished step.
    overwrite : bool
        Replace an existing chain at ``path`` (not with ``resume``).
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
        ``overwrite``, both of them, or a resumed file that does not match the target.
    InputFileError
        When resuming from a file (and snapshot) that cannot be read, or when another
        process is sampling into ``path`` (:func:`valveid.io.file_lock.exclusive`: the lock
        is held for the whole run, and a killed process leaves none behind).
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
    ...     res = run_mcmc(Normal(), np.zeros(2), 3 * np.ones(2), path=f"{d}/c.h5", walkers=8,
    ...                    ensembles=4, max_steps=2000, check_every=100, rng=1)
    >>> res.converged, bool(np.all(res.rhat < 1.01)), bool(np.all(res.ess_bulk >= 400))
    (True, True, True)
    """
    if isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer) or max_steps < 1:
        raise ConfigError(f"max_steps must be >= 1, got {max_steps!r}")
    if resume and overwrite:
        raise ConfigError(
            "resume (--resume) continues the chain and overwrite (--overwrite) replaces it: "
            "give one of them"
        )
    with exclusive(path, "MCMC chain"):  # one sampler per chain; a kill leaves no lock
        existing = os.path.getsize(path) if os.path.isfile(path) else 0
        check_free_space(path, 2 * existing + checkpoint.STEP_ROOM_BYTES, "MCMC chain")
        if resume:
            chain = reopen_chain(
                target,
                path=path,
                walkers=walkers,
                ensembles=ensembles,
                moves=moves,
                definition=definition,
            )
        else:
            if start is None or scale is None:
                raise ConfigError("start and scale are needed to start a new chain")
            chain = start_chain(
                target,
                path=path,
                start=start,
                scale=scale,
                walkers=walkers,
                ensembles=defaults.ENSEMBLES if ensembles is None else ensembles,
                check_every=check_every,
                moves=defaults.MOVES if moves is None else moves,
                unbounded=unbounded,
                rng=rng,
                overwrite=overwrite,
                definition=definition,
            )
        return run_until_converged(chain, max_steps=max_steps, progress=progress)
