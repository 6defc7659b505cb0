"""Bayesian sampling of identified parameters with emcee, checkpointed to HDF5.

:func:`sample` runs emcee's ensemble sampler (differential-evolution moves by default,
:data:`MOVES`) on any *target* that follows the protocol below (the identification
``Problem`` does), writes every step to an HDF5 file as it goes, stops when the chain has
converged by the emcee recipe, and can resume an interrupted run so that the resumed chain is
bit-for-bit the chain an uninterrupted run would have made.

Target protocol
---------------
``names : list[str]``
    Parameter names, ``k`` of them.
``bounds : numpy.ndarray``
    Box of shape ``(k, 2)``; walkers start inside it.
``log_posterior(theta) -> numpy.ndarray``
    ``theta`` of shape ``(n, k)`` (all walkers to evaluate in one call), returns shape ``(n,)``;
    ``-inf`` outside the prior and where a forward solve failed, never ``nan``.
``failures : int`` and ``evaluations : int`` (optional)
    Running counters; if ``failures`` exists, the failed solves during sampling are reported.

Checkpoint file
---------------
One HDF5 file holds

* group ``mcmc``: emcee's :class:`emcee.backends.HDFBackend` layout (``chain``, ``log_prob``,
  ``accepted``; attributes ``iteration`` and ``random_state_0..4``). emcee writes one step per
  call of ``save_step``, *including the state of its random number generator after that
  step*, opening and closing the file each time, so the file on disk is complete and closed
  between steps and every finished step carries what is needed to continue exactly from it;
* group ``valveid``: the parameter names and bounds, the walkers' start positions
  (``initial_coords``), the seed, ``check_every``, the moves, the
  ``definition`` text (a scalar string dataset rather than an attribute, because the fit
  result JSON can exceed HDF5's 64 KiB attribute limit) and the run state at the last
  convergence check (``converged``, ``message``, cumulative ``n_evaluations``,
  ``n_failures`` and ``wall_s``).

Crash safety. A process killed between steps leaves a valid file. A process killed *while*
HDF5 flushes a step (a sub-millisecond window per step) could leave the file unreadable,
because HDF5 has no journal; so after every ``check_every`` steps (and when a run starts) the
file is copied to ``<path>.snapshot`` atomically (write a temporary copy, ``fsync``,
``os.replace``). :func:`sample` with ``resume=True`` and
:meth:`valveid.identification.posterior.Posterior.load` use the main file when it reads
back, else the snapshot (losing at most ``check_every`` steps, with a warning). The snapshot
is removed when a run returns normally. Counters (evaluations, failures, wall time) are saved
at each check, so a kill loses the counts since the last check, never steps.

Resuming. ``resume=True`` reopens the file, takes the last stored step with its random state
(``backend.get_last_sample()``), and continues. Convergence is checked only when the
iteration is a multiple of ``check_every`` (counted from the start of the chain), and the
autocorrelation time of the previous check is recomputed from the stored prefix, so a resumed
run makes the same decisions at the same iterations as an uninterrupted one. The acceptance
counts are recounted from the chain first, so a step that a kill interrupted and the resume
redid is not counted twice.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import emcee
import h5py
import numpy as np
import pandas as pd
from tqdm import tqdm

from valveid.errors import ConfigError, InputFileError, MissingFileError
from valveid.identification import diagnostics as diag
from valveid.io.atomic import atomic_path

__all__ = ["SamplingResult", "SamplingTarget", "checkpoint_iteration", "sample"]

logger = logging.getLogger(__name__)

#: Name of the emcee group in the checkpoint file.
CHAIN_GROUP = "mcmc"
#: Name of valveid's own group in the checkpoint file.
META_GROUP = "valveid"
#: Layout version of the checkpoint file.
FORMAT_VERSION = 1
#: Walkers of a new chain unless told otherwise.
DEFAULT_WALKERS = 32
#: Redraw rounds for walkers that start where the posterior is ``-inf``.
INIT_ROUNDS = 100
#: Seconds to wait for another process that holds a lock on the checkpoint file.
LOCK_WAIT_S = 30.0
#: Proposal moves of a new chain unless told otherwise (one of :data:`MOVES`).
DEFAULT_MOVES = "de"


def _de_moves() -> list[tuple[emcee.moves.Move, float]]:
    return [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]


def _stretch_moves() -> list[tuple[emcee.moves.Move, float]]:
    return [(emcee.moves.StretchMove(), 1.0)]


#: Proposal moves by name. ``"de"``: emcee's differential-evolution move, with one step in
#: five a snooker update (ter Braak and Vrugt 2008): on valveid posteriors (alpha and beta
#: tightly correlated, dampings spread against the box) it gives autocorrelation times about
#: a third of the stretch move's and reaches convergence in about 60 % of the walker-steps
#: (benchmarks/README.md). ``"stretch"``: emcee's affine-invariant stretch move (Goodman and
#: Weare 2010), emcee's own default.
MOVES = {"de": _de_moves, "stretch": _stretch_moves}


@runtime_checkable
class SamplingTarget(Protocol):
    """What :func:`sample` samples: names, a box and a batched log posterior."""

    names: list[str]
    bounds: np.ndarray

    def log_posterior(self, theta: np.ndarray) -> np.ndarray:  # pragma: no cover - protocol
        """Log posterior of each row of ``theta`` (shape ``(n, k)``), ``-inf`` where invalid."""
        ...


@dataclass(frozen=True, eq=False)
class SamplingResult:
    """Outcome of :func:`sample`.

    Attributes
    ----------
    names : tuple of str
        Parameter names, in chain column order.
    path : pathlib.Path
        The HDF5 checkpoint holding the chain (read it with
        :meth:`valveid.identification.posterior.Posterior.load`).
    steps : int
        Steps in the chain (all sessions, when resumed).
    converged : bool
        Whether the emcee convergence rule held at the last check.
    message : str
        What happened, with the numbers behind ``converged`` and what to do if it is false.
    acceptance_fraction : float
        Mean acceptance fraction over walkers (about 0.2-0.5 is healthy).
    acceptance_per_walker : numpy.ndarray
        Acceptance fraction of each walker, shape ``(walkers,)``.
    tau : numpy.ndarray
        Integrated autocorrelation time per parameter, in steps.
    ess : numpy.ndarray
        Effective sample size per parameter after burn-in, ``walkers * (steps - burn_in) / tau``.
    rhat : numpy.ndarray
        Gelman-Rubin R-hat per parameter between 4 groups of walkers after burn-in and
        thinning.
    burn_in : int
        Burn-in in steps, ``int(2 * max(tau))`` (at most half the chain).
    thin : int
        Thinning, ``max(1, int(min(tau) / 2))``.
    n_failures : int or None
        Failed forward solves during this call (from the target's ``failures`` counter);
        ``None`` when the target does not count them.
    n_evaluations : int
        Points at which this call evaluated the log posterior.
    wall_s : float
        Wall time of this call, in seconds.
    seed : int or None
        The seed that reproduces the chain when passed back (``None`` when a
        :class:`numpy.random.Generator` was given).
    moves : str
        The proposal moves, a key of :data:`MOVES`.
    """

    names: tuple[str, ...]
    path: Path
    steps: int
    converged: bool
    message: str
    acceptance_fraction: float
    acceptance_per_walker: np.ndarray = field(repr=False)
    tau: np.ndarray
    ess: np.ndarray
    rhat: np.ndarray
    burn_in: int
    thin: int
    n_failures: int | None
    n_evaluations: int
    wall_s: float
    seed: int | None
    moves: str = DEFAULT_MOVES

    @property
    def success(self) -> bool:
        """Same as :attr:`converged`."""
        return self.converged

    @property
    def walkers(self) -> int:
        """Number of walkers."""
        return int(self.acceptance_per_walker.size)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary of the result."""
        return {
            "names": list(self.names),
            "path": str(self.path),
            "steps": self.steps,
            "walkers": self.walkers,
            "converged": self.converged,
            "message": self.message,
            "acceptance_fraction": self.acceptance_fraction,
            "tau": _floats(self.tau),
            "ess": _floats(self.ess),
            "rhat": _floats(self.rhat),
            "burn_in": self.burn_in,
            "thin": self.thin,
            "n_failures": self.n_failures,
            "n_evaluations": self.n_evaluations,
            "wall_s": self.wall_s,
            "seed": self.seed,
            "moves": self.moves,
        }

    def to_pandas(self) -> pd.DataFrame:
        """Per-parameter diagnostics: columns ``tau``, ``ess``, ``rhat``, indexed by name."""
        return pd.DataFrame(
            {"tau": self.tau, "ess": self.ess, "rhat": self.rhat},
            index=pd.Index(list(self.names), name="parameter"),
        )


def _floats(a: np.ndarray) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in np.asarray(a, dtype=float)]


# --------------------------------------------------------------------------------------------
# HDF5 storage
# --------------------------------------------------------------------------------------------


def _snapshot_path(path: Path) -> Path:
    return path.with_name(path.name + ".snapshot")


def _is_lock_error(exc: OSError) -> bool:
    return "lock" in str(exc).lower()


class _CheckpointBackend(emcee.backends.HDFBackend):
    """emcee's HDF5 backend, made safe to share the file with readers.

    * ``open`` waits (up to :data:`LOCK_WAIT_S`) while another process holds an HDF5 file lock
      instead of failing mid-run;
    * ``initialized`` lets errors through: emcee's version answers ``False`` on any
      ``OSError``, after which the sampler would *reset* (erase) a perfectly good chain;
    * ``shape`` and ``has_blobs`` are not re-read from the file at every step, and
      ``save_step`` opens the file once per step, not four times.
    """

    def open(self, mode: str = "r") -> h5py.File:
        deadline = time.monotonic() + LOCK_WAIT_S
        while True:
            try:
                return super().open(mode)
            except OSError as exc:
                if not _is_lock_error(exc) or time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    @property
    def initialized(self) -> bool:
        if not os.path.exists(self.filename):
            return False
        with self.open() as f:
            return self.name in f

    # emcee re-reads these from the file several times per step; they never change
    # (valveid never stores blobs), so read them once.
    @property
    def shape(self) -> tuple[int, int]:
        if getattr(self, "_shape", None) is None:
            self._shape = super().shape
        return self._shape

    def reset(self, nwalkers: int, ndim: int) -> None:
        super().reset(nwalkers, ndim)
        self._shape = None

    def has_blobs(self) -> bool:
        return False

    def save_step(self, state: emcee.State, accepted: np.ndarray) -> None:
        """emcee's ``HDFBackend.save_step`` in one open of the file instead of four.

        Same layout and order: the step, the acceptance counts and the random state are
        written before ``iteration`` is advanced, so a reader never counts a step whose data
        are missing.
        """
        if state.blobs is not None:
            raise ValueError("valveid's checkpoint does not store blobs")
        with self.open("a") as f:
            g = f[self.name]
            iteration = int(g.attrs["iteration"])
            g["chain"][iteration, :, :] = state.coords
            g["log_prob"][iteration, :] = state.log_prob
            g["accepted"][:] += accepted
            for i, v in enumerate(state.random_state):
                g.attrs[f"random_state_{i}"] = v
            g.attrs["iteration"] = iteration + 1


@dataclass(frozen=True)
class _Stored:
    """What a readable checkpoint file holds, besides the chain."""

    iteration: int
    walkers: int
    ndim: int
    names: tuple[str, ...]
    bounds: np.ndarray
    seed: int | None
    check_every: int
    moves: str
    definition: str | None
    attrs: dict[str, Any]


def _read_stored(path: Path) -> _Stored:
    """Read and check a checkpoint file without locking it; raise if anything is off."""
    with h5py.File(path, "r", locking=False) as f:
        if CHAIN_GROUP not in f or META_GROUP not in f:
            raise InputFileError(
                str(path),
                f"not a valveid MCMC checkpoint (needs groups {CHAIN_GROUP!r} and "
                f"{META_GROUP!r}, found {sorted(f)})",
            )
        g = f[CHAIN_GROUP]
        meta = f[META_GROUP]
        it = int(g.attrs["iteration"])
        walkers, ndim = int(g.attrs["nwalkers"]), int(g.attrs["ndim"])
        chain, log_prob = g["chain"], g["log_prob"]
        if chain.shape[0] < it or log_prob.shape[0] < it or chain.shape[1:] != (walkers, ndim):
            raise InputFileError(str(path), f"chain of shape {chain.shape} cannot hold {it} steps")
        if it > 0:
            last = np.asarray(chain[it - 1])
            last_lp = np.asarray(log_prob[it - 1])
            if not (np.all(np.isfinite(last)) and np.all(np.isfinite(last_lp))):
                raise InputFileError(str(path), f"step {it} is not finite (partial write?)")
            n_state = sum(1 for key in g.attrs if key.startswith("random_state_"))
            if n_state != 5:
                raise InputFileError(str(path), "the random state of the last step is missing")
        names = tuple(json.loads(meta.attrs["names"]))
        if len(names) != ndim:
            raise InputFileError(str(path), f"{len(names)} names for {ndim} parameters")
        seed = int(meta.attrs["seed"]) if "seed" in meta.attrs else None
        definition = meta["definition"][()].decode() if "definition" in meta else None
        attrs = {key: _plain(v) for key, v in meta.attrs.items()}
        return _Stored(
            iteration=it,
            walkers=walkers,
            ndim=ndim,
            names=names,
            bounds=np.asarray(meta["bounds"][...], dtype=float),
            seed=seed,
            check_every=int(meta.attrs["check_every"]),
            moves=str(_plain(meta.attrs.get("moves", "stretch"))),  # files before moves: stretch
            definition=definition,
            attrs=attrs,
        )


def _plain(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _locate(path: Path, *, tries: int = 1) -> tuple[Path, _Stored, Exception | None]:
    """The main file if it reads back, else its snapshot, with what it holds.

    The main file is tried ``tries`` times, 20 ms apart (a writer in another process may be
    mid-step), before falling back to the snapshot. Returns the file used, its contents and
    the error that ruled out the main file (``None`` when it was used).

    Raises
    ------
    MissingFileError
        If neither file exists.
    InputFileError
        If neither reads back.
    """
    path = Path(path)
    snap = _snapshot_path(path)
    if not path.exists() and not snap.exists():
        raise MissingFileError(str(path), "MCMC checkpoint")
    main_error: Exception | None = None
    for attempt in range(max(1, tries)):
        if attempt:
            time.sleep(0.02)
        try:
            return path, _read_stored(path), None
        except (OSError, KeyError, ValueError) as exc:
            main_error = exc
    try:
        return snap, _read_stored(snap), main_error
    except (OSError, KeyError, ValueError) as exc:
        raise InputFileError(
            str(path),
            f"checkpoint is unreadable ({main_error}) and so is its snapshot {snap} ({exc}); "
            "start again without resume",
        ) from main_error


def checkpoint_iteration(path: str | Path) -> int:
    """Number of finished steps in a checkpoint (read without locking it).

    Safe to call while another process samples into the file (it never blocks the writer);
    falls back to the snapshot written at the last check when the main file stays unreadable
    (damaged by a crash mid-write).

    Parameters
    ----------
    path : str or pathlib.Path
        The HDF5 checkpoint.

    Returns
    -------
    int

    Raises
    ------
    MissingFileError
        If there is no checkpoint at ``path``.
    InputFileError
        If neither the file nor its snapshot can be read.
    """
    return _locate(Path(path), tries=10)[1].iteration


def _write_snapshot(path: Path) -> None:
    with atomic_path(_snapshot_path(path)) as tmp:
        shutil.copyfile(path, tmp)


def _compact(path: Path) -> None:
    """Rewrite a finished checkpoint without the space its per-step rewrites left behind.

    HDF5 does not reuse the space of attributes rewritten at every step (the random state),
    so a chain's file grows at every step beyond its data; a copy of its groups holds the
    same data, bit for bit, in less space. Written to a temporary file and renamed over the
    original (:func:`valveid.io.atomic.atomic_path`).
    """
    with (
        atomic_path(path) as tmp,  # renames after both files below are closed
        h5py.File(path, "r", locking=False) as src,
        h5py.File(tmp, "w") as dst,
    ):
        for name in src:
            src.copy(src[name], dst, name=name)
        for key, value in src.attrs.items():
            dst.attrs[key] = value


def _write_meta(
    f: h5py.File,
    names: list[str],
    bounds: np.ndarray,
    seed: int | None,
    check_every: int,
    moves: str,
    definition: str | None,
) -> None:
    if META_GROUP in f:
        del f[META_GROUP]
    meta = f.create_group(META_GROUP)
    meta.attrs["format_version"] = FORMAT_VERSION
    meta.attrs["names"] = json.dumps(list(names))
    meta.attrs["check_every"] = int(check_every)
    meta.attrs["moves"] = moves
    if seed is not None:
        meta.attrs["seed"] = int(seed)
    meta.create_dataset("bounds", data=np.asarray(bounds, dtype=float))
    if definition is not None:
        _write_definition(meta, definition)
    _write_run_state(meta, converged=False, message="sampling started", totals=(0, None, 0.0))


def _recount_accepted(f: h5py.File, iteration: int) -> None:
    """Recount each walker's accepted proposals from the stored chain before a resume.

    emcee adds a step's acceptances to a running count before it advances ``iteration``; a
    kill between the two makes the resumed run redo that step and count it twice. A proposal
    was accepted exactly when the walker moved (a proposal never equals the current point), so
    the count follows from the chain and the start positions; chains written before the start
    positions were stored keep their count.
    """
    meta, g = f[META_GROUP], f[CHAIN_GROUP]
    if "initial_coords" not in meta:
        return
    chain = g["chain"][:iteration]
    before = np.concatenate([meta["initial_coords"][...][None], chain[:-1]])
    g["accepted"][:] = np.count_nonzero(np.any(chain != before, axis=2), axis=0)


def _write_definition(meta: h5py.Group, definition: str) -> None:
    if "definition" in meta:
        del meta["definition"]
    meta.create_dataset("definition", data=definition.encode(), dtype=h5py.string_dtype())


def _write_run_state(
    meta: h5py.Group, *, converged: bool, message: str, totals: tuple[int, int | None, float]
) -> None:
    n_eval, n_fail, wall = totals
    meta.attrs["converged"] = bool(converged)
    meta.attrs["message"] = message
    meta.attrs["n_evaluations"] = int(n_eval)
    meta.attrs["n_failures"] = -1 if n_fail is None else int(n_fail)
    meta.attrs["wall_s"] = float(wall)


# --------------------------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------------------------


class _Counted:
    """Wrap ``target.log_posterior``: count points, check the shape, refuse ``nan``."""

    def __init__(self, target: Any, k: int) -> None:
        self.target = target
        self.k = k
        self.evaluations = 0

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        lp = np.asarray(self.target.log_posterior(theta), dtype=float)
        self.evaluations += theta.shape[0]
        if lp.shape != (theta.shape[0],):
            raise ValueError(
                f"log_posterior of {theta.shape[0]} points returned shape {lp.shape}, "
                f"expected ({theta.shape[0]},)"
            )
        bad = np.isnan(lp) | (lp == np.inf)
        if np.any(bad):
            raise ValueError(
                f"log_posterior returned {lp[bad][0]} at theta={theta[bad][0].tolist()}; "
                "return -inf for failed solves and points outside the prior"
            )
        return lp


def _failures(target: Any) -> int | None:
    value = getattr(target, "failures", None)
    return None if value is None else int(value)


def _rng(seed: int | np.random.Generator | None) -> tuple[np.random.Generator, int | None]:
    if isinstance(seed, np.random.Generator):
        return seed, None
    if seed is None:
        seed = int(np.random.SeedSequence().entropy % (2**63))
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError(
            f"seed must be a non-negative int, a numpy Generator or None, got {seed!r}"
        )
    return np.random.default_rng(int(seed)), int(seed)


def _into_box(x: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    lo, hi = bounds[:, 0], bounds[:, 1]
    x = np.where(x < lo, 2 * lo - x, x)
    x = np.where(x > hi, 2 * hi - x, x)
    return np.clip(x, lo, hi)


def _initial_walkers(
    fn: _Counted,
    start: np.ndarray,
    scale: np.ndarray,
    bounds: np.ndarray,
    walkers: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    k = start.size
    coords = _into_box(start + scale * rng.standard_normal((walkers, k)), bounds)
    lp = fn(coords)
    for _ in range(INIT_ROUNDS):
        bad = ~np.isfinite(lp)
        if not np.any(bad):
            return coords, lp
        coords[bad] = _into_box(start + scale * rng.standard_normal((int(bad.sum()), k)), bounds)
        lp[bad] = fn(coords[bad])
    bad = ~np.isfinite(lp)
    at_start = float(fn(start[np.newaxis])[0])
    raise ConfigError(
        f"could not place {int(bad.sum())} of {walkers} walkers where the log posterior is "
        f"finite after {INIT_ROUNDS} redraws (log posterior at start: {at_start}); start "
        "from the least-squares estimate and shrink scale, or check the bounds and the prior"
    )


def _check_target(target: Any) -> tuple[list[str], np.ndarray]:
    missing = [a for a in ("names", "bounds", "log_posterior") if not hasattr(target, a)]
    if missing:
        raise ConfigError(
            f"target lacks {missing}; it needs names, bounds (k, 2) and a batched "
            "log_posterior(theta (n, k)) -> (n,)"
        )
    names = [str(n) for n in target.names]
    k = len(names)
    bounds = np.asarray(target.bounds, dtype=float)
    if bounds.shape != (k, 2) or np.any(bounds[:, 0] > bounds[:, 1]):
        raise ConfigError(f"target.bounds must be (k, 2) = ({k}, 2) with lower <= upper")
    return names, bounds


def _check_start(
    names: list[str], bounds: np.ndarray, start: Any, scale: Any
) -> tuple[np.ndarray, np.ndarray]:
    k = len(names)
    if start is None or scale is None:
        raise ConfigError("start and scale are needed to start a new chain")
    start = np.asarray(start, dtype=float).reshape(-1)
    scale = np.asarray(scale, dtype=float).reshape(-1)
    if start.shape != (k,) or scale.shape != (k,):
        raise ConfigError(
            f"start and scale need {k} values for {names}, got {start.size} and {scale.size}"
        )
    if not (np.all(np.isfinite(scale)) and np.all(scale > 0)):
        raise ConfigError(f"scale must be positive and finite, got {scale.tolist()}")
    outside = [n for n, x, (lo, hi) in zip(names, start, bounds, strict=True) if not lo <= x <= hi]
    if outside or not np.all(np.isfinite(start)):
        raise ConfigError(f"start is outside the bounds (or not finite) for {outside or names}")
    return start, scale


def _moves(name: str) -> list[tuple[emcee.moves.Move, float]]:
    """Fresh emcee moves for a name of :data:`MOVES`."""
    if name not in MOVES:
        raise ConfigError(f"unknown moves {name!r}; valid: {', '.join(MOVES)}")
    return MOVES[name]()


def _check_counts(k: int, walkers: int, max_steps: int, check_every: int) -> None:
    if walkers < 2 * k or walkers % 2:
        raise ConfigError(f"walkers must be even and at least 2k = {2 * k}, got {walkers}")
    if max_steps < 1 or check_every < 1:
        raise ConfigError(
            f"max_steps and check_every must be >= 1, got {max_steps} and {check_every}"
        )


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


def sample(
    target: SamplingTarget,
    start: np.ndarray | None,
    scale: np.ndarray | None,
    *,
    path: str | Path,
    walkers: int | None = None,
    max_steps: int = 20000,
    check_every: int = 200,
    moves: str | None = None,
    seed: int | np.random.Generator | None = None,
    resume: bool = False,
    overwrite: bool = False,
    definition: str | None = None,
    progress: bool = False,
) -> SamplingResult:
    """Sample a posterior with emcee until converged, checkpointing every step to HDF5.

    Parameters
    ----------
    target : SamplingTarget
        Object with ``names``, ``bounds`` ``(k, 2)`` and a batched ``log_posterior`` (see the
        module docstring); optionally ``failures`` and ``evaluations`` counters.
    start : numpy.ndarray or None
        Centre of the initial walkers, shape ``(k,)`` (the least-squares estimate), inside the
        bounds. Ignored (may be ``None``) when resuming.
    scale : numpy.ndarray or None
        Spread of the initial walkers, shape ``(k,)`` (e.g. the least-squares standard
        errors): walkers start at ``start + scale * N(0, 1)``, reflected into the box and
        redrawn where the log posterior is ``-inf``. Ignored (may be ``None``) when resuming.
    path : str or pathlib.Path
        HDF5 checkpoint file, written at every step.
    walkers : int, optional
        Number of walkers; even and at least ``2 k``. Default 32 for a new chain, the stored
        number when resuming (a different number is an error).
    max_steps : int, default 20000
        Total steps of the chain (counting steps of earlier sessions when resuming).
    check_every : int, default 200
        Steps between convergence checks (and snapshots). When resuming, the stored value is
        used.
    moves : str, optional
        Proposal moves, a key of :data:`MOVES`; default :data:`DEFAULT_MOVES` for a new chain,
        the stored moves when resuming (different moves are an error).
    seed : int, numpy.random.Generator or None
        Seeds the initial walkers and emcee's generator; the same seed gives the same chain.
        ``None`` draws a fresh seed, reported in the result. Ignored when resuming: the stored
        generator state continues.
    resume : bool, default False
        Continue the chain in ``path`` from its last finished step.
    overwrite : bool, default False
        Replace an existing chain at ``path`` when not resuming (otherwise that is an error,
        so hours of sampling are not lost by a repeated command).
    definition : str, optional
        Opaque text stored with the chain so a later process can rebuild the problem (the fit
        result JSON). When resuming it must match the stored text, if any.
    progress : bool, default False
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
    ...     res = sample(Normal(), np.zeros(2), np.ones(2), path=f"{d}/c.h5", walkers=8,
    ...                  max_steps=100, check_every=50, seed=1)
    >>> res.steps, res.converged
    (100, False)
    """
    t0 = time.perf_counter()
    names, bounds = _check_target(target)
    k = len(names)
    path = Path(path)
    fn = _Counted(target, k)
    failures0 = _failures(target)
    snap = _snapshot_path(path)

    if resume:
        usable, _, damage = _locate(path)
        if damage is not None:
            logger.warning(
                "%s is unreadable (%s); resuming from the snapshot %s of the last check",
                path,
                damage,
                usable,
            )
            shutil.copyfile(usable, path)
        stored = _read_stored(path)
        if list(stored.names) != names:
            raise ConfigError(
                f"{path} holds a chain of {list(stored.names)}, the target has {names}"
            )
        if walkers is not None and stored.walkers != walkers:
            raise ConfigError(f"{path} was sampled with walkers={stored.walkers}, not {walkers}")
        walkers = stored.walkers
        if moves is not None and moves != stored.moves:
            raise ConfigError(f"{path} was sampled with moves={stored.moves!r}, not {moves!r}")
        moves = stored.moves
        _check_counts(k, walkers, max_steps, stored.check_every)
        if stored.definition is not None and definition is not None:
            if stored.definition != definition:
                raise ConfigError(
                    f"definition differs from the one stored in {path}; resume with the same "
                    "fit result, or start a new chain"
                )
        if stored.iteration == 0:
            raise ConfigError(f"{path} holds no finished step; start again without resume")
        check_every = stored.check_every
        seed_used = stored.seed
        totals0 = (
            int(stored.attrs.get("n_evaluations", 0)),
            None
            if int(stored.attrs.get("n_failures", -1)) < 0
            else int(stored.attrs["n_failures"]),
            float(stored.attrs.get("wall_s", 0.0)),
        )
        backend = _CheckpointBackend(str(path), name=CHAIN_GROUP)
        with backend.open("a") as f:
            if definition is not None and stored.definition is None:
                _write_definition(f[META_GROUP], definition)
            _recount_accepted(f, stored.iteration)
        sampler = emcee.EnsembleSampler(
            walkers, k, fn, vectorize=True, backend=backend, moves=_moves(moves)
        )  # restores emcee's generator from the last stored step
        if sampler.iteration != stored.iteration:
            raise InputFileError(str(path), "the chain changed while it was being reopened")
        state = backend.get_last_sample()
        if not _same_random_state(sampler.random_state, state.random_state):
            raise InputFileError(str(path), "could not restore the stored random state")
        logger.info("resuming %s at step %d", path, stored.iteration)
    else:
        if (path.exists() or snap.exists()) and not overwrite:
            raise ConfigError(
                f"{path} already exists; pass resume=True to continue that chain or "
                "overwrite=True to replace it"
            )
        walkers = DEFAULT_WALKERS if walkers is None else int(walkers)
        moves = DEFAULT_MOVES if moves is None else moves
        proposal = _moves(moves)
        _check_counts(k, walkers, max_steps, check_every)
        start, scale = _check_start(names, bounds, start, scale)
        rng, seed_used = _rng(seed)
        coords, lp = _initial_walkers(fn, start, scale, bounds, walkers, rng)
        for p in (path, snap):  # now the chain can start
            p.unlink(missing_ok=True)
        emcee_state = np.random.RandomState(
            int(rng.integers(0, 2**32, dtype=np.uint64))
        ).get_state()
        backend = _CheckpointBackend(str(path), name=CHAIN_GROUP)
        sampler = emcee.EnsembleSampler(
            walkers, k, fn, vectorize=True, backend=backend, moves=proposal
        )
        sampler.random_state = emcee_state  # emcee's setter swallows errors: verify
        if not _same_random_state(sampler.random_state, emcee_state):
            raise RuntimeError("could not seed emcee's random number generator")
        with backend.open("a") as f:
            _write_meta(f, names, bounds, seed_used, check_every, moves, definition)
            f[META_GROUP].create_dataset("initial_coords", data=coords)
        state = emcee.State(coords, log_prob=lp, random_state=emcee_state)
        totals0 = (0, None if failures0 is None else 0, 0.0)

    it = sampler.iteration
    tau: np.ndarray | None = None
    tau_previous: np.ndarray | None = None
    converged = False
    message = ""
    if it > 0:
        chain = sampler.get_chain()
        boundary = (it // check_every) * check_every
        if boundary == it:
            tau = diag.integrated_autocorr_time(chain)
            before = it - check_every
            tau_previous = diag.integrated_autocorr_time(chain[:before]) if before > 0 else None
            converged, message = _verdict(it, tau, tau_previous, max_steps)
            tau_previous = tau
        elif boundary > 0:
            tau_previous = diag.integrated_autocorr_time(chain[:boundary])
    _write_snapshot(path)

    def totals() -> tuple[int, int | None, float]:
        fail = _failures(target)
        n_fail = (
            None
            if (fail is None or failures0 is None or totals0[1] is None)
            else (totals0[1] + fail - failures0)
        )
        return (totals0[0] + fn.evaluations, n_fail, totals0[2] + time.perf_counter() - t0)

    first = not resume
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
            for now in sampler.sample(
                state, iterations=n, progress=False, skip_initial_state_check=not first
            ):
                state = now
                bar.update(1)
            first = False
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
            with backend.open("a") as f:
                _write_run_state(
                    f[META_GROUP], converged=converged, message=message, totals=totals()
                )
            _write_snapshot(path)

    if not message:  # nothing left to sample (max_steps reached before this call)
        tau = diag.integrated_autocorr_time(sampler.get_chain())
        converged = False
        message = _verdict(it, tau, None, max_steps)[1]
    snap.unlink(missing_ok=True)
    _compact(path)

    chain = sampler.get_chain()
    d = diag.chain_diagnostics(chain)
    acc = np.asarray(sampler.acceptance_fraction, dtype=float)
    fail_now = _failures(target)
    return SamplingResult(
        names=tuple(names),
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
        n_failures=None if (fail_now is None or failures0 is None) else fail_now - failures0,
        n_evaluations=fn.evaluations,
        wall_s=time.perf_counter() - t0,
        seed=seed_used,
        moves=moves,
    )
