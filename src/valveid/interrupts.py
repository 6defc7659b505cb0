"""Ctrl-C and SIGTERM as one clean stop: the signal waits for the compiled code (base layer).

A :class:`KeyboardInterrupt` raised while numba's compiled solver calls back into Python turns
into a ``SystemError`` with a long traceback, and one raised inside emcee's log-probability
wrapper makes emcee print the traceback itself. :func:`handle_signals` (installed by the
command line) therefore raises at once only outside a :func:`deferred` block; inside one it
notes the signal, and the block raises it when it ends, at a point where the work done so far
is whole (a finished solve, a stored MCMC step). SIGINT raises :class:`KeyboardInterrupt`,
SIGTERM and SIGHUP :class:`~valveid.errors.Terminated`; every ``finally`` and every temporary
file's cleanup runs as for any exception.

``handle_signals(once=True)`` (a pool worker's job) raises only the first signal; later ones,
which would land in the cleanup it started, are dropped. :func:`absorbed` drops every signal
for a block (a cleanup that already runs because of one: a second Ctrl-C or SIGTERM neither
breaks it half-way nor starts it again).

Examples
--------
>>> with deferred():
...     pass  # a compiled solve; a signal arriving now is raised when the block ends
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Callable, Iterable, Iterator
from types import FrameType
from typing import Any, TypeVar

from valveid.errors import Terminated

__all__ = ["EXIT_STATUS", "absorbed", "deferred", "deferred_each", "handle_signals"]

_T = TypeVar("_T")

#: Exit status of the command line per signal: 128 + the signal number (130 for Ctrl-C).
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGHUP: 129}

_depth = 0
_pending: int | None = None
_once = False  # handle_signals(once=True): only the first signal counts
_stopping = False  # a signal was raised or noted (with _once: later ones are dropped)


def _raise(signum: int) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signum)


def _handler(signum: int, frame: FrameType | None) -> None:
    global _pending, _stopping
    if _once and _stopping:
        return
    _stopping = True
    if _depth:
        _pending = signum
        return
    _raise(signum)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A block that a signal does not break: it is raised when the (outermost) block ends.

    Blocks nest; only the outermost raises. Without :func:`handle_signals` installed, the
    block changes nothing (Python's own Ctrl-C handling applies).
    """
    global _depth, _pending
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
    if _depth == 0 and _pending is not None:
        signum, _pending = _pending, None
        _raise(signum)


def deferred_each(items: Iterable[_T]) -> Iterator[_T]:
    """Iterate ``items`` with each ``next`` inside :func:`deferred`: a signal stops the loop
    between two items (e.g. between two stored MCMC steps), never inside one."""
    iterator = iter(items)
    while True:
        with deferred():
            try:
                item = next(iterator)
            except StopIteration:
                return
        yield item


@contextlib.contextmanager
def handle_signals(*, once: bool = False) -> Iterator[None]:
    """Install the handler for SIGINT, SIGTERM and SIGHUP for the duration of a command.

    A signal that the parent process set to be ignored (``nohup``, a background job, a pool
    worker's SIGINT) stays ignored. The previous handlers are restored afterwards. Outside the
    main thread (a job in a threaded worker) nothing is installed, and a signal that the main
    thread's handler noted is left for its :func:`deferred` block to raise. With ``once``, only
    the first signal is raised (or noted); the ones after it are dropped until the block ends.
    """
    global _pending, _once, _stopping
    previous = _install(_handler)
    outer = (_once, _stopping)
    if previous:
        _once, _stopping = once, False
    try:
        yield
    finally:
        if previous:  # only the handler installed here notes signals for this block
            _restore(previous)
            _pending = None
            _once, _stopping = outer


def _install(handler: Callable[[int, FrameType | None], None]) -> dict[int, Any]:
    """Install ``handler`` for SIGINT, SIGTERM and SIGHUP; return the handlers it replaced.

    A signal that is ignored (``SIG_IGN``, set by the parent) or whose handler was not set from
    Python (``None``, which could not be restored) is left alone, and so is every signal
    outside the main thread.
    """
    previous = {}
    for signum in EXIT_STATUS:
        current = signal.getsignal(signum)
        if current is signal.SIG_IGN or current is None:
            continue
        with contextlib.suppress(ValueError):  # not the main thread: leave signals alone
            previous[signum] = signal.signal(signum, handler)
    return previous


def _restore(previous: dict[int, Any]) -> None:
    """Put back the handlers :func:`_install` replaced."""
    for signum, handler in previous.items():
        signal.signal(signum, handler)


def _drop(signum: int, frame: FrameType | None) -> None:
    """The handler inside :func:`absorbed`: the signal is dropped."""


@contextlib.contextmanager
def absorbed() -> Iterator[None]:
    """A block that SIGINT, SIGTERM and SIGHUP do not interrupt: they are dropped, not raised.

    For a cleanup that runs because of a signal and must finish (stopping a pool's worker
    processes): a second signal, which supervisors send right after the first (the process,
    then its group), must neither break it half-way nor start it again. Ignored signals stay
    ignored; outside the main thread nothing changes.
    """
    previous = _install(_drop)
    try:
        yield
    finally:
        _restore(previous)
