"""The MCMC checkpoint: one HDF5 file holding a chain as it is sampled, and its reader.

This module is the only one that knows the file's layout. The sampler
(:mod:`valveid.identification.mcmc`) writes through :class:`ChainBackend` and the functions
under "Writing"; every reader (:class:`~valveid.identification.posterior.Posterior`, the
report, ``valveid summary``, the kill/resume tests) goes through :func:`read`,
:func:`read_chain` or :func:`iteration`.

Layout
------
* group ``mcmc``: emcee's :class:`emcee.backends.HDFBackend` layout (``chain``, ``log_prob``,
  ``accepted``; attributes ``iteration`` and ``random_state_0..4``). One step is written per
  call of :meth:`ChainBackend.save_step`, *including the state of the random number
  generator after that step*, opening and closing the file each time, so the file on disk is
  complete and closed between steps and every finished step carries what is needed to
  continue exactly from it. The chain holds the walkers' coordinates
  (:class:`~valveid.identification.scales.Coordinates`: the values themselves, or their log
  for log-scale parameters, mapped from the box onto the real line when ``unbounded``), and
  ``log_prob`` the log density of those coordinates;
* group ``valveid``: the parameter names, bounds (of the values) and ``scales``, the walkers'
  start positions (``initial_coords``), the seed, ``check_every``, the moves, the number of
  independent ``ensembles`` (consecutive blocks of walkers; 1 in files before them),
  ``unbounded`` (false in files before it), ``burn_fraction`` (the stopping rule's burn-in;
  :data:`~valveid.identification.diagnostics.LEGACY_BURN_FRACTION` in files before it), the
  ``definition`` text (a scalar string dataset rather than an attribute, because the fit
  result JSON can exceed HDF5's 64 KiB attribute limit) and the run state at the last
  convergence check (:class:`RunState`: ``converged``, ``message``, cumulative
  ``n_evaluations``, ``n_failures`` and ``wall_s``).

Crash safety
------------
A process killed between steps leaves a valid file. A process killed *while* HDF5 flushes a
step could leave the file unreadable, because HDF5 has no journal; so the sampler copies the
file to ``<path>.snapshot`` atomically (:func:`write_snapshot`) when a run starts and after
every convergence check. Readers use the main file when it reads back, else the snapshot
(losing at most ``check_every`` steps). Files are read without an HDF5 lock, so reading never
blocks a sampler that is writing; a read that meets a step being written is retried.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import emcee
import h5py
import numpy as np

from valveid.errors import InputFileError, MissingFileError
from valveid.identification.checkpoint_layout import check_layout, stored_names
from valveid.identification.diagnostics import LEGACY_BURN_FRACTION
from valveid.identification.scales import Coordinates, Scales
from valveid.io.atomic import atomic_path
from valveid.io.file_checks import MAX_POSTERIOR_BYTES, check_free_space, check_input

__all__ = [
    "ChainBackend",
    "ChainHeader",
    "RunState",
    "StoredChain",
    "compact",
    "iteration",
    "read",
    "read_chain",
    "read_header",
    "recount_accepted",
    "restore_snapshot",
    "snapshot_path",
    "write_definition",
    "write_header",
    "write_run_state",
    "write_snapshot",
]

#: Name of the emcee group in the checkpoint file.
CHAIN_GROUP = "mcmc"
#: Name of valveid's own group in the checkpoint file.
META_GROUP = "valveid"
#: Layout version of the checkpoint file.
FORMAT_VERSION = 1
#: Seconds to wait for another process that holds a lock on the checkpoint file.
LOCK_WAIT_S = 30.0
#: Room a step needs beyond its walkers' coordinates: the log densities, the acceptance counts,
#: the random state's attributes (which HDF5 appends rather than rewrites) and metadata.
STEP_ROOM_BYTES = 64 * 1024
#: Seconds between two tries to read a file that a sampler is writing.
RETRY_S = 0.02
#: Tries of the main file before :func:`read` falls back to the snapshot.
READ_TRIES = 50

_T = TypeVar("_T")


def snapshot_path(path: str | os.PathLike[str]) -> Path:
    """The snapshot of the checkpoint ``path``: ``<path>.snapshot``."""
    path = Path(path)
    return path.with_name(path.name + ".snapshot")


# --------------------------------------------------------------------------------------------
# What a file holds
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunState:
    """Counters and verdict of a chain at its last convergence check (all sessions).

    Attributes
    ----------
    converged : bool
    message : str
    n_evaluations : int
        Points at which the log posterior was evaluated.
    n_failures : int or None
        Failed forward solves; ``None`` when the target does not count them.
    wall_s : float
        Seconds spent sampling.
    """

    converged: bool = False
    message: str = "sampling started"
    n_evaluations: int = 0
    n_failures: int | None = None
    wall_s: float = 0.0


@dataclass(frozen=True)
class ChainHeader:
    """What a readable checkpoint holds besides the chain itself.

    Attributes
    ----------
    path : pathlib.Path
        The file read: the checkpoint, or its snapshot when the checkpoint is unreadable.
    fallback : str or None
        Why the checkpoint itself could not be read, when ``path`` is the snapshot.
    iteration : int
        Finished steps.
    walkers, ndim : int
        Walkers in all (of every ensemble) and parameters.
    ensembles : int
        Independent ensembles, consecutive blocks of ``walkers // ensembles`` walkers.
    names : tuple of str
    bounds : numpy.ndarray
        Box of the values, ``(ndim, 2)``.
    scales : Scales
        Scale of each parameter.
    unbounded : bool
        Whether the boxes are mapped onto the real line (:attr:`coordinates`).
    seed : int or None
    check_every : int
    moves : str
    burn_fraction : float
        Fraction of the chain its stopping rule discards
        (:data:`~valveid.identification.diagnostics.LEGACY_BURN_FRACTION` for files before it
        was stored).
    definition : str or None
        The text stored with the chain (the fit result JSON).
    run : RunState
    """

    path: Path
    fallback: str | None
    iteration: int
    walkers: int
    ndim: int
    ensembles: int
    names: tuple[str, ...]
    bounds: np.ndarray = field(repr=False)
    scales: Scales
    unbounded: bool
    seed: int | None
    check_every: int
    moves: str
    burn_fraction: float
    definition: str | None = field(repr=False)
    run: RunState

    @property
    def coordinates(self) -> Coordinates:
        """The coordinates the chain holds."""
        return Coordinates(self.scales, self.scales.box(self.bounds), self.unbounded)


@dataclass(frozen=True)
class StoredChain:
    """A whole stored chain, read in one open of the file.

    Attributes
    ----------
    header : ChainHeader
    coords : numpy.ndarray
        The walkers' coordinates, ``(iteration, walkers, ndim)``, as the sampler moved them.
    log_prob : numpy.ndarray
        Log density of the coordinates, ``(iteration, walkers)``.
    accepted : numpy.ndarray
        Accepted proposals per walker.
    """

    header: ChainHeader
    coords: np.ndarray = field(repr=False)
    log_prob: np.ndarray = field(repr=False)
    accepted: np.ndarray = field(repr=False)

    @property
    def values(self) -> np.ndarray:
        """The chain in parameter values, ``(iteration, walkers, ndim)``."""
        return self.header.coordinates.to_physical(self.coords)

    @property
    def log_posterior(self) -> np.ndarray:
        """The target's log posterior of each stored point (the coordinates' log density less
        the log-scale Jacobian), ``(iteration, walkers)``."""
        coordinates = self.header.coordinates
        if coordinates.identity:
            return self.log_prob
        flat = self.coords.reshape(-1, self.coords.shape[-1])
        return self.log_prob - coordinates.log_jacobian(flat).reshape(self.log_prob.shape)


_WRITTEN_BY = "valveid sample and valveid identify write the posterior, POSTERIOR.h5"


def _plain(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _header(f: h5py.File, path: Path, fallback: str | None) -> ChainHeader:
    """Read and check the header of an open checkpoint; raise if anything is off."""
    if CHAIN_GROUP not in f or META_GROUP not in f:
        raise InputFileError(
            str(path),
            f"not a valveid MCMC checkpoint (needs groups {CHAIN_GROUP!r} and "
            f"{META_GROUP!r}, found {sorted(f)}; {_WRITTEN_BY})",
        )
    check_layout(f, path, CHAIN_GROUP, META_GROUP)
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
    names = stored_names(path, meta.attrs, "names", ndim)
    scales = (
        Scales(tuple(json.loads(meta.attrs["scales"])))
        if "scales" in meta.attrs
        else Scales.linear(ndim)  # files before scales: every parameter linear
    )
    attrs = {key: _plain(v) for key, v in meta.attrs.items()}
    if walkers % int(attrs.get("ensembles", 1)):
        raise InputFileError(str(path), f"{walkers} walkers do not split into the ensembles")
    n_fail = int(attrs.get("n_failures", -1))
    return ChainHeader(
        path=path,
        fallback=fallback,
        iteration=it,
        walkers=walkers,
        ndim=ndim,
        ensembles=int(attrs.get("ensembles", 1)),  # files before ensembles: one
        names=names,
        bounds=np.asarray(meta["bounds"][...], dtype=float),
        scales=scales,
        unbounded=bool(attrs.get("unbounded", False)),  # files before it: the box itself
        seed=int(meta.attrs["seed"]) if "seed" in meta.attrs else None,
        check_every=int(meta.attrs["check_every"]),
        moves=str(attrs.get("moves", "stretch")),  # files before moves: stretch
        burn_fraction=float(attrs.get("burn_fraction", LEGACY_BURN_FRACTION)),
        definition=meta["definition"][()].decode() if "definition" in meta else None,
        run=RunState(
            converged=bool(attrs.get("converged", False)),
            message=str(attrs.get("message", "")),
            n_evaluations=int(attrs.get("n_evaluations", 0)),
            n_failures=None if n_fail < 0 else n_fail,
            wall_s=float(attrs.get("wall_s", 0.0)),
        ),
    )


def _stored(f: h5py.File, path: Path, fallback: str | None) -> StoredChain:
    header = _header(f, path, fallback)
    g, n = f[CHAIN_GROUP], header.iteration
    coords = np.asarray(g["chain"][:n], dtype=float)
    log_prob = np.asarray(g["log_prob"][:n], dtype=float)
    bad = ~np.isfinite(coords).all(axis=2) | np.isnan(log_prob)
    if bad.any():
        step, walker = (int(v) for v in np.argwhere(bad)[0])
        raise InputFileError(
            str(path),
            f"the chain is not finite at step {step + 1}, walker {walker + 1} "
            f"({int(bad.sum())} points in all); the file is damaged",
        )
    return StoredChain(header, coords, log_prob, np.asarray(g["accepted"][...], dtype=float))


def _with_fallback(
    path: str | os.PathLike[str],
    read_open: Callable[[h5py.File, Path, str | None], _T],
    tries: int,
) -> _T:
    """``read_open`` on the checkpoint (``tries`` times, a writer may be mid-step), else on
    its snapshot; the one retry loop of every reader."""
    path = Path(path)
    snap = snapshot_path(path)
    if not path.exists() and not snap.exists():
        raise MissingFileError(str(path), "MCMC checkpoint")
    for file in (path, snap):
        if file.exists():  # a FIFO or device would hang the HDF5 open
            check_input(file, "posterior (MCMC checkpoint)", MAX_POSTERIOR_BYTES)
    main_error: Exception | None = None
    for attempt in range(max(1, tries)):
        if attempt:
            time.sleep(RETRY_S)
        try:
            with h5py.File(path, "r", locking=False) as f:
                return read_open(f, path, None)
        except (OSError, KeyError, ValueError) as exc:
            main_error = exc
    if not snap.exists():
        if isinstance(main_error, InputFileError):
            raise main_error
        if path.is_file() and not h5py.is_hdf5(path):
            raise InputFileError(
                str(path),
                f"unreadable as a posterior: it is not an HDF5 file ({_WRITTEN_BY}; a fit result "
                "such as fit.json is not one)",
            ) from main_error
        raise InputFileError(
            str(path), f"checkpoint is unreadable ({main_error}) and it has no snapshot"
        ) from main_error
    try:
        with h5py.File(snap, "r", locking=False) as f:
            return read_open(f, snap, str(main_error))
    except (OSError, KeyError, ValueError) as exc:
        raise InputFileError(
            str(path),
            f"checkpoint is unreadable ({main_error}) and so is its snapshot {snap} ({exc}); "
            "start again without resume",
        ) from main_error


def read_header(path: str | os.PathLike[str], *, tries: int = 1) -> ChainHeader:
    """The header of a checkpoint, or of its snapshot when the checkpoint is unreadable.

    Parameters
    ----------
    path : str or os.PathLike
        The checkpoint.
    tries : int, default 1
        Tries of the checkpoint itself, :data:`RETRY_S` apart, before the snapshot.

    Returns
    -------
    ChainHeader
        Its ``path`` is the file read; ``fallback`` says why when that is the snapshot.

    Raises
    ------
    MissingFileError
        If neither file exists.
    InputFileError
        If neither reads back.
    """
    return _with_fallback(path, _header, tries)


def read(path: str | os.PathLike[str], *, tries: int = READ_TRIES) -> StoredChain:
    """The whole stored chain with its header, from one consistent open of the file.

    Safe while a sampler in another process writes the file; uses the snapshot of the last
    check if the checkpoint stays unreadable for ``tries`` tries.

    Raises
    ------
    MissingFileError
        If neither the checkpoint nor its snapshot exists.
    InputFileError
        If neither reads back.
    """
    return _with_fallback(path, _stored, tries)


def read_chain(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """The whole stored chain in parameter values, burn-in included (see :func:`read`).

    Parameters
    ----------
    path : str or os.PathLike
        The checkpoint.

    Returns
    -------
    chain : numpy.ndarray
        Shape ``(steps, walkers, k)``.
    log_prob : numpy.ndarray
        The target's log posterior, shape ``(steps, walkers)``.
    """
    stored = read(path)
    return stored.values, stored.log_posterior


def iteration(path: str | os.PathLike[str]) -> int:
    """Number of finished steps in a checkpoint (read without locking it).

    Safe to call while another process samples into the file (it never blocks the writer);
    falls back to the snapshot written at the last check when the main file stays unreadable.

    Raises
    ------
    MissingFileError
        If there is no checkpoint at ``path``.
    InputFileError
        If neither the file nor its snapshot can be read.
    """
    return read_header(path, tries=10).iteration


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _is_lock_error(exc: OSError) -> bool:
    return "lock" in str(exc).lower()


class ChainBackend(emcee.backends.HDFBackend):
    """emcee's HDF5 backend, made safe to share the file with readers.

    * ``open`` waits (up to :data:`LOCK_WAIT_S`) while another process holds an HDF5 file lock
      instead of failing mid-run;
    * ``initialized`` lets errors through: emcee's version answers ``False`` on any
      ``OSError``, after which the sampler would *reset* (erase) a perfectly good chain;
    * ``shape`` and ``has_blobs`` are not re-read from the file at every step, and
      ``save_step`` opens the file once per step, not four times.

    Parameters
    ----------
    path : str or os.PathLike
        The checkpoint.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__(str(path), name=CHAIN_GROUP)

    def open(self, mode: str = "r") -> h5py.File:
        """Open the file, waiting while another process holds its lock."""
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
        """Whether the file holds the chain group (errors other than a missing file raise)."""
        if not os.path.exists(self.filename):
            return False
        with self.open() as f:
            return self.name in f

    # emcee re-reads these from the file several times per step; they never change
    # (valveid never stores blobs), so read them once.
    @property
    def shape(self) -> tuple[int, int]:
        """``(walkers, ndim)``, read once."""
        if getattr(self, "_shape", None) is None:
            self._shape = super().shape
        return self._shape

    def reset(self, nwalkers: int, ndim: int) -> None:
        """Start an empty chain of ``nwalkers`` walkers in ``ndim`` dimensions."""
        super().reset(nwalkers, ndim)
        self._shape = None

    def has_blobs(self) -> bool:
        """valveid stores no blobs."""
        return False

    def save_step(self, state: emcee.State, accepted: np.ndarray) -> None:
        """emcee's ``HDFBackend.save_step`` in one open of the file instead of four.

        Same layout and order: the step, the acceptance counts and the random state are
        written before ``iteration`` is advanced, so a reader never counts a step whose data
        are missing.
        """
        if state.blobs is not None:
            raise ValueError("valveid's checkpoint does not store blobs")
        # HDF5 fails half-way through a write (and can crash the process) on a full disk:
        # stop before it, with the chain whole up to the step before
        check_free_space(self.filename, STEP_ROOM_BYTES + state.coords.nbytes * 2, "MCMC step")
        with self.open("a") as f:
            g = f[self.name]
            it = int(g.attrs["iteration"])
            g["chain"][it, :, :] = state.coords
            g["log_prob"][it, :] = state.log_prob
            g["accepted"][:] += accepted
            for i, v in enumerate(state.random_state):
                g.attrs[f"random_state_{i}"] = v
            g.attrs["iteration"] = it + 1


def write_header(
    f: h5py.File,
    *,
    names: list[str],
    bounds: np.ndarray,
    scales: Scales,
    seed: int | None,
    check_every: int,
    moves: str,
    ensembles: int,
    unbounded: bool,
    burn_fraction: float,
    definition: str | None,
    initial_coords: np.ndarray,
) -> None:
    """Write valveid's group of a new chain into the open checkpoint ``f``."""
    if META_GROUP in f:
        del f[META_GROUP]
    meta = f.create_group(META_GROUP)
    meta.attrs["format_version"] = FORMAT_VERSION
    meta.attrs["names"] = json.dumps(list(names))
    meta.attrs["scales"] = json.dumps(list(scales.kinds))
    meta.attrs["check_every"] = int(check_every)
    meta.attrs["moves"] = moves
    meta.attrs["ensembles"] = int(ensembles)
    meta.attrs["unbounded"] = bool(unbounded)
    meta.attrs["burn_fraction"] = float(burn_fraction)
    if seed is not None:
        meta.attrs["seed"] = int(seed)
    meta.create_dataset("bounds", data=np.asarray(bounds, dtype=float))
    if definition is not None:
        write_definition(f, definition)
    write_run_state(f, RunState())
    meta.create_dataset("initial_coords", data=initial_coords)


def write_definition(f: h5py.File, definition: str) -> None:
    """Store (or replace) the definition text in the open checkpoint ``f``."""
    meta = f[META_GROUP]
    if "definition" in meta:
        del meta["definition"]
    meta.create_dataset("definition", data=definition.encode(), dtype=h5py.string_dtype())


def write_run_state(f: h5py.File, state: RunState) -> None:
    """Store the run state of the last convergence check in the open checkpoint ``f``."""
    meta = f[META_GROUP]
    meta.attrs["converged"] = bool(state.converged)
    meta.attrs["message"] = state.message
    meta.attrs["n_evaluations"] = int(state.n_evaluations)
    meta.attrs["n_failures"] = -1 if state.n_failures is None else int(state.n_failures)
    meta.attrs["wall_s"] = float(state.wall_s)


def recount_accepted(f: h5py.File, iteration: int) -> None:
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


def write_snapshot(path: str | os.PathLike[str]) -> None:
    """Copy the checkpoint to its snapshot, atomically (refused first when the file system has
    no room for the copy)."""
    check_free_space(path, os.path.getsize(path), "MCMC chain's snapshot")
    with atomic_path(snapshot_path(path)) as tmp:
        shutil.copyfile(path, tmp)


def restore_snapshot(path: str | os.PathLike[str]) -> None:
    """Replace an unreadable checkpoint by a copy of its snapshot (before resuming), atomically."""
    with atomic_path(path) as tmp:
        shutil.copyfile(snapshot_path(path), tmp)


def compact(path: str | os.PathLike[str]) -> None:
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
