"""One writer per file: an exclusive lock that a killed process cannot leave stuck.

:func:`exclusive` holds ``fcntl.flock`` on a lock file next to the file it guards
(``<path>.lock``, holding the owner's process id). The kernel releases a ``flock`` when its
process ends, however it ends (SIGKILL, a crash, a power cut drops it with the machine), so a
stale lock file never blocks the next run: only a living process holds the lock. The lock
file is removed when the lock is released; a process that locked a lock file that was just
removed retries on the new one, so two writers never hold the lock at once.

Examples
--------
>>> import pathlib, tempfile
>>> target = pathlib.Path(tempfile.mkdtemp()) / "chain.h5"
>>> with exclusive(target, "MCMC chain"):
...     pass  # write the chain; a second writer is refused meanwhile
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from valveid.errors import InputFileError
from valveid.interrupts import deferred

__all__ = ["exclusive", "lock_path"]


def lock_path(path: str | os.PathLike[str]) -> Path:
    """The lock file of ``path``: ``<path>.lock``."""
    path = Path(path)
    return path.with_name(path.name + ".lock")


def _owner(lock: Path) -> str:
    with contextlib.suppress(OSError, ValueError):
        pid = int(lock.read_text().strip() or "0")
        if pid > 0:
            return f" (process {pid})"
    return ""


@contextlib.contextmanager
def exclusive(path: str | os.PathLike[str], what: str) -> Iterator[None]:
    """Hold the only write lock on ``path`` for the duration of the block.

    Parameters
    ----------
    path : str or os.PathLike
        The guarded file (it need not exist yet).
    what : str
        What it is, for the message.

    Raises
    ------
    InputFileError
        If another living process holds the lock: the message names the file and the process.
    """
    lock = lock_path(path)
    fd = None
    try:
        with deferred():  # a signal waits until the lock file is known to be ours to remove
            fd = _acquire(lock, path, what)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        if fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(lock)
            os.close(fd)


def _acquire(lock: Path, path: str | os.PathLike[str], what: str) -> int:
    """Lock ``lock`` (created if missing) and return its descriptor; see :func:`exclusive`."""
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            raise InputFileError(
                str(path),
                f"another valveid process{_owner(lock)} is writing this {what}; wait for it "
                "to finish or stop it (a killed process leaves no lock behind)",
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)  # the lock file was removed by its last owner meanwhile: lock the new one
