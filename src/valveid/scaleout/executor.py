"""One executor interface over a serial loop, a local process pool and Dask.

:func:`make_executor` returns an :class:`Executor`, a context manager with the
``concurrent.futures`` methods ``submit`` (returns a future with ``result()``) and ``map``
(results in the order of the inputs). Three kinds:

``"serial"``
    Runs each call at once in this process (debugging, and the reference the others must
    reproduce exactly).
``"process"``
    A :class:`concurrent.futures.ProcessPoolExecutor` of ``workers`` processes (default: the
    CPU count), started with the ``spawn`` method: workers import valveid afresh instead of
    inheriting a forked copy of numba's thread pool, which is not fork-safe. A script that
    makes one must guard its top level with ``if __name__ == "__main__":`` (as for any
    spawned pool), or the workers die at start-up with ``BrokenProcessPool``.
``"dask"``
    A :class:`dask.distributed.Client`: connected to ``scheduler`` (``"tcp://host:8786"``)
    when given, else to a :class:`dask.distributed.LocalCluster` of ``workers`` single-threaded
    worker processes started for the ``with`` block and closed after it. Dask is imported only
    here; without it a :class:`~valveid.errors.ConfigError` says ``pip install valveid[dask]``.

Numba threads. The compiled batch solver runs its parameter sets in parallel on numba's
threads (by default one per core). Several worker processes on one machine would each start
that many threads and oversubscribe the cores, so every call run by a ``"process"`` or
``"dask"`` executor first sets ``numba.set_num_threads(numba_threads)`` (default 1) in the
thread that runs it. The sets of a batch are independent, so the thread count changes speed
only, never a result.

Signals. Ctrl-C and SIGTERM go to a whole process group (a terminal, ``timeout``, a
supervisor: often the process, then its group, back to back), but only the process that
made a ``"process"`` pool decides how its work stops. Its workers start with SIGINT, SIGTERM
and SIGHUP blocked, then ignore SIGINT and SIGHUP, and act on SIGTERM only inside a job,
where it stops the job at a whole point (:mod:`valveid.interrupts`; once, however many
arrive) and discards the job's unfinished temporary files. When a Ctrl-C or SIGTERM
(a :class:`KeyboardInterrupt`) stops the ``with`` block or the wait in :meth:`Executor.close`,
the pool is aborted rather than waited for: pending jobs are cancelled, the workers are sent
SIGTERM (again every :data:`RESEND_S` seconds) and, if any is still alive after
:data:`STOP_GRACE_S` seconds, killed; further signals during this are dropped. A worker never
outlives the executor, and a second signal never leaves the process waiting on the pool.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import functools
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from valveid.errors import ConfigError
from valveid.interrupts import EXIT_STATUS, absorbed, deferred, handle_signals
from valveid.io.atomic import discard_unfinished

__all__ = ["EXECUTOR_KINDS", "Executor", "make_executor"]

logger = logging.getLogger(__name__)

EXECUTOR_KINDS = ("serial", "process", "dask")
DASK_HINT = "pip install valveid[dask]"

#: Seconds an aborted pool's workers get to stop their jobs before they are killed.
STOP_GRACE_S = 5.0
#: Seconds between two SIGTERMs to a worker that has not stopped yet.
RESEND_S = 0.2
#: Seconds to wait for killed workers and the pool's own thread to end.
REAP_S = 5.0

_STOP_SIGNALS = tuple(EXIT_STATUS)


def limit_numba_threads(threads: int) -> None:
    """Use at most ``threads`` numba threads in the calling thread (and its process default).

    Called in each worker before a job: ``NUMBA_NUM_THREADS`` is set for a process that has not
    imported numba yet (so it never starts the larger pool), and ``numba.set_num_threads``
    limits the calling thread either way.
    """
    if "numba" not in sys.modules:
        os.environ.setdefault("NUMBA_NUM_THREADS", str(threads))
    import numba

    numba.set_num_threads(min(int(threads), numba.config.NUMBA_NUM_THREADS))


def _between_jobs(signum: int, frame: Any) -> None:
    """A pool worker's SIGTERM handler outside a job: nothing to stop (the parent decides)."""


def _init_worker() -> None:
    """A pool worker's start (its initializer): SIGINT and SIGHUP ignored, SIGTERM acted on
    inside a job only (:func:`_run_limited`), then the signals unblocked that the worker was
    started with blocked (see :func:`_blocked`); any that came meanwhile are dropped."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _between_jobs)
    if hasattr(signal, "pthread_sigmask"):  # POSIX
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)


@contextlib.contextmanager
def _blocked() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP blocked in this thread for the block. A worker process
    started in it inherits the mask, so that a signal to the group cannot reach it before
    :func:`_init_worker` (a Ctrl-C would print a traceback, a SIGTERM kill it); one for this
    process is delivered when the block ends."""
    if not hasattr(signal, "pthread_sigmask"):  # not POSIX
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _run_limited(threads: int, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Any:
    """A job as a worker runs it: its numba threads limited, SIGTERM (the parent's request to
    stop) handled as by the command line, once (:mod:`valveid.interrupts`; in a worker's main
    thread), and no temporary file of an interrupted write left behind."""
    limit_numba_threads(threads)
    with handle_signals(once=True):
        try:
            return fn(*args, **kwargs)
        finally:
            discard_unfinished()


class _DoneFuture(cf.Future):
    """A future that already holds its result or exception (the serial executor's)."""

    def __init__(self, fn: Callable[..., Any], args: tuple, kwargs: dict) -> None:
        super().__init__()
        try:
            self.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - delivered by result(), as a pool would
            self.set_exception(exc)


class Executor:
    """A started executor; use it as a context manager (it is closed on exit).

    Attributes
    ----------
    kind : str
        ``"serial"``, ``"process"`` or ``"dask"``.
    workers : int
        Worker processes (1 for serial; the cluster's current count for a remote scheduler).
    address : str or None
        The Dask scheduler address, for ``"dask"``.
    numba_threads : int
        Numba threads per job in a worker.
    """

    def __init__(
        self,
        kind: str,
        workers: int,
        *,
        numba_threads: int = 1,
        pool: Any = None,
        client: Any = None,
        cluster: Any = None,
    ) -> None:
        self.kind = kind
        self.workers = workers
        self.numba_threads = int(numba_threads)
        self._pool = pool
        self._client = client
        self._cluster = cluster
        self.address: str | None = None if client is None else str(client.scheduler.address)
        self._closed = False

    def __repr__(self) -> str:
        where = f", address={self.address!r}" if self.address else ""
        return f"Executor(kind={self.kind!r}, workers={self.workers}{where})"

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _wrap(self, fn: Callable[..., Any], kwargs: dict[str, Any]) -> Callable[..., Any]:
        # keyword arguments travel inside the partial, so none can clash with the pool's own
        # (Dask's submit takes key=, workers=, retries=, ...)
        return functools.partial(_run_limited, self.numba_threads, fn, **kwargs)

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Any:
        """Schedule ``fn(*args, **kwargs)``; return a future (``.result()`` gives the value).

        ``fn`` and its arguments must be picklable (module-level functions, paths and plain
        values) for the process and Dask kinds.
        """
        if self._closed:
            raise ConfigError(f"{self!r} is closed; make a new one with make_executor()")
        if self.kind == "serial":
            return _DoneFuture(fn, args, kwargs)
        if self.kind == "process":
            # the submit may start a worker: it must start with the signals blocked, and a
            # signal for this process must not break the submit half-way (an unknown worker)
            with deferred(), _blocked():
                return self._pool.submit(self._wrap(fn, kwargs), *args)
        # pure=False: every submission runs (Dask would otherwise deduplicate equal calls)
        return self._client.submit(self._wrap(fn, kwargs), *args, pure=False)

    def map(self, fn: Callable[..., Any], *iterables: Iterable[Any]) -> Iterator[Any]:
        """Results of ``fn`` over the zipped iterables, in input order (like ``Executor.map``).

        The iterables must have equal lengths. All calls are submitted at once; the first
        exception is raised when its result is reached.
        """
        futures = [self.submit(fn, *args) for args in zip(*iterables, strict=True)]
        return (f.result() for f in futures)

    def close(self) -> None:
        """Shut the pool or client (and a cluster it started) down; idempotent.

        Pending jobs are cancelled and running ones waited for, unless a Ctrl-C or SIGTERM
        (a :class:`KeyboardInterrupt`) is on its way through the caller or comes during the
        wait: then a process pool's workers are stopped at once (see the module docstring).
        """
        if self._closed:
            return
        self._closed = True
        if self._pool is not None:
            _close_pool(self._pool, abort=isinstance(sys.exc_info()[1], KeyboardInterrupt))
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def _close_pool(pool: cf.ProcessPoolExecutor, *, abort: bool) -> None:
    """Shut ``pool`` down: wait for its running jobs, or with ``abort`` (or a signal during the
    wait) stop its workers (:func:`_stop_workers`) and re-raise that signal's exception."""
    # shutdown() forgets them: kept for the abort
    workers = list((getattr(pool, "_processes", None) or {}).values())
    thread = getattr(pool, "_executor_manager_thread", None)
    if not abort:
        try:
            pool.shutdown(wait=True, cancel_futures=True)
            return
        except KeyboardInterrupt:
            _abort_pool(pool, workers, thread)
            raise
    _abort_pool(pool, workers, thread)


def _abort_pool(
    pool: cf.ProcessPoolExecutor,
    workers: list[multiprocessing.process.BaseProcess],
    thread: threading.Thread | None,
) -> None:
    """Cancel ``pool``'s pending jobs and stop its workers, with further signals dropped."""
    with absorbed():
        pool.shutdown(wait=False, cancel_futures=True)
        _stop_workers(workers)
        if thread is not None and thread is not threading.current_thread():
            thread.join(REAP_S)


def _stop_workers(workers: list[multiprocessing.process.BaseProcess]) -> None:
    """Send each worker SIGTERM (a job stops at a whole point; an idle worker ends on the
    pool's shutdown) until it has ended, every :data:`RESEND_S` s; kill those alive after
    :data:`STOP_GRACE_S` s. Never waits longer than that plus :data:`REAP_S`."""
    alive = {}
    for p in workers:
        with contextlib.suppress(ValueError):  # a closed process object
            alive[p.sentinel] = p
    deadline = time.monotonic() + STOP_GRACE_S
    while alive:
        for p in alive.values():
            with contextlib.suppress(OSError, ValueError, AttributeError):
                p.terminate()
        left = deadline - time.monotonic()
        if left <= 0:
            break
        for ended in multiprocessing.connection.wait(list(alive), timeout=min(RESEND_S, left)):
            alive.pop(ended)
    if alive:
        logger.warning("killing %d worker process(es) that did not stop", len(alive))
        for p in alive.values():
            with contextlib.suppress(OSError, ValueError, AttributeError):
                p.kill()
        multiprocessing.connection.wait(list(alive), timeout=REAP_S)


def _dask() -> Any:
    try:
        import dask.distributed as distributed
    except ImportError as exc:
        raise ConfigError(f"the Dask executor needs dask.distributed: {DASK_HINT}") from exc
    return distributed


def _count(name: str, value: int | None) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{name} must be a whole number >= 1, got {value!r}")
    return value


def make_executor(
    kind: str = "process",
    workers: int | None = None,
    scheduler: str | None = None,
    *,
    numba_threads: int = 1,
    connect_timeout_s: float = 10.0,
    dask_options: dict[str, Any] | None = None,
) -> Executor:
    """Start an executor for :func:`~valveid.scaleout.jobs.fit_many` and friends.

    Parameters
    ----------
    kind : {"process", "dask", "serial"}
        See the module docstring. A ``scheduler`` address implies ``"dask"``.
    workers : int, optional
        Worker processes of a local pool or local Dask cluster; default ``os.cpu_count()``
        (process) or 2 (local Dask). Not allowed with ``scheduler`` (the cluster decides).
    scheduler : str, optional
        Address of a running Dask scheduler, e.g. ``"tcp://10.0.0.5:8786"``. Its workers must
        see the input files under the same paths (a shared file system).
    numba_threads : int, default 1
        Numba threads per job inside a worker (see the module docstring).
    connect_timeout_s : float, default 10
        How long to try to reach ``scheduler``.
    dask_options : dict, optional
        Extra keyword arguments for :class:`dask.distributed.LocalCluster`.

    Returns
    -------
    Executor

    Raises
    ------
    ConfigError
        Unknown kind, a bad worker count, ``workers`` with ``scheduler``, a scheduler that
        cannot be reached, or Dask not installed (with the ``pip install`` hint).

    Examples
    --------
    >>> with make_executor("serial") as ex:
    ...     list(ex.map(abs, [-1, 2, -3]))
    [1, 2, 3]
    """
    if scheduler is not None:
        if kind not in ("dask", "process"):
            raise ConfigError(f"a scheduler address needs kind='dask', got kind={kind!r}")
        kind = "dask"
    if kind not in EXECUTOR_KINDS:
        raise ConfigError(f"unknown executor kind {kind!r}; valid: {', '.join(EXECUTOR_KINDS)}")
    workers = _count("workers", workers)
    numba_threads = _count("numba_threads", numba_threads) or 1
    if kind == "serial":
        return Executor("serial", 1, numba_threads=numba_threads)
    if kind == "process":
        n = workers or os.cpu_count() or 1
        pool = cf.ProcessPoolExecutor(
            max_workers=n,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
        )
        return Executor("process", n, numba_threads=numba_threads, pool=pool)
    distributed = _dask()
    if scheduler is not None:
        if workers is not None:
            raise ConfigError(
                "give either a scheduler address or a number of local Dask "
                "workers, not both (the cluster's workers are its own)"
            )
        try:
            client = distributed.Client(scheduler, timeout=f"{connect_timeout_s}s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError(
                f"cannot reach the Dask scheduler at {scheduler} ({exc}); start "
                "one with `dask scheduler` and workers with `dask worker "
                f"{scheduler}`"
            ) from None
        n = len(client.scheduler_info().get("workers", {}))
        logger.info("connected to %s with %d workers", scheduler, n)
        return Executor("dask", n, numba_threads=numba_threads, client=client)
    n = workers or 2
    options = {
        "n_workers": n,
        "threads_per_worker": 1,
        "processes": True,
        "dashboard_address": None,
        **(dask_options or {}),
    }
    cluster = distributed.LocalCluster(**options)
    try:
        client = distributed.Client(cluster)
    except BaseException:
        cluster.close()
        raise
    return Executor("dask", n, numba_threads=numba_threads, client=client, cluster=cluster)
