"""Ctrl-C and SIGTERM as one clean stop: the signal waits for the compiled code (base layer).

A :class:`KeyboardInterrupt` raised while numba's compiled solver calls back into Python turns
into a ``SystemError`` with a long traceback, and one raised inside emcee's log-probability
wrapper makes emcee print the traceback itself. :func:`handle_signals` (installed by the
command line) therefore raises at once only outside a :func:`deferred` block; inside one it
notes the signal, and the block raises it when it ends, at a point where the work done so far
is whole (a finished solve, a stored MCMC step). SIGINT raises :class:`KeyboardInterrupt`,
SIGTERM and SIGHUP :class:`~valveid.errors.Terminated`; every ``finally`` and every temporary
file's cleanup runs as for any exception.

Examples
--------
>>> with deferred():
...     pass  # a compiled solve; a signal arriving now is raised when the block ends
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterable, Iterator
from types import FrameType
from typing import TypeVar

from valveid.errors import Terminated

__all__ = ["EXIT_STATUS", "deferred", "deferred_each", "handle_signals"]

_T = TypeVar("_T")

#: Exit status of the command line per signal: 128 + the signal number (130 for Ctrl-C).
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGHUP: 129}

_depth = 0
_pending: int | None = None


def _raise(signum: int) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signum)


def _handler(signum: int, frame: FrameType | None) -> None:
    global _pending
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
def handle_signals() -> Iterator[None]:
    """Install the handler for SIGINT, SIGTERM and SIGHUP for the duration of a command.

    A signal that the parent process set to be ignored (``nohup``, a background job) stays
    ignored. The previous handlers are restored afterwards. Outside the main thread (a job in
    a threaded worker) nothing is installed, and a signal that the main thread's handler noted
    is left for its :func:`deferred` block to raise.
    """
    global _pending
    previous = {}
    for signum in EXIT_STATUS:
        current = signal.getsignal(signum)
        if current is signal.SIG_IGN:
            continue
        with contextlib.suppress(ValueError):  # not the main thread: leave signals alone
            previous[signum] = signal.signal(signum, _handler)
    try:
        yield
    finally:
        if previous:  # only the handler installed here notes signals for this block
            for signum, handler in previous.items():
                signal.signal(signum, handler)
            _pending = None
