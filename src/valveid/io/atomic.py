"""Atomic file writes: a reader sees either the old file or the complete new one, never half.

The data go to a temporary file in the destination's directory (so the final rename stays on
one file system), are flushed and ``fsync``-ed, and the temporary file is then moved onto the
destination with :func:`os.replace`, which is atomic on POSIX and Windows. If anything fails
before the move, the temporary file is deleted and the destination is left untouched. The
temporary file is created inside :func:`~valveid.interrupts.deferred`, so that a Ctrl-C or
SIGTERM arriving while it is being created (the file exists, its name not yet known) is raised
only once its cleanup can find it. A signal that lands where no cleanup runs any more (inside
the cleanup after another error) leaves the file to :func:`discard_unfinished`, which the
command line calls as it exits.

Examples
--------
>>> import pathlib, tempfile
>>> target = pathlib.Path(tempfile.mkdtemp()) / "note.txt"
>>> with atomic_write(target) as f:
...     _ = f.write("complete or nothing\\n")
>>> target.read_text()
'complete or nothing\\n'
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from valveid.interrupts import deferred

__all__ = [
    "atomic_path",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "discard_unfinished",
]

_MODES = ("w", "wt", "wb")

# Temporary files that are neither moved into place nor deleted yet, with the thread (its
# ``threading.get_ident``) whose write made them.
_unfinished: dict[Path, int] = {}


@contextlib.contextmanager
def atomic_write(
    path: str | os.PathLike[str], *, mode: str = "w", encoding: str | None = "utf-8"
) -> Iterator[IO[Any]]:
    """Open a temporary file that replaces ``path`` when the ``with`` block succeeds.

    Parameters
    ----------
    path : str or os.PathLike
        Destination file. Its directory must exist. An existing file keeps its permission
        bits; a new one gets the usual ``0o666`` less the process umask.
    mode : {"w", "wt", "wb"}
        Text (``"w"``, ``"wt"``) or binary (``"wb"``) writing.
    encoding : str or None
        Text encoding; ignored in binary mode.

    Yields
    ------
    file object
        The open temporary file; write to it as to the destination.

    Raises
    ------
    ValueError
        If ``mode`` is not a write mode listed above.
    OSError
        If the temporary file cannot be created or moved onto ``path`` (for example when the
        directory does not exist or ``path`` is a directory).
    """
    if mode not in _MODES:
        raise ValueError(f"atomic_write: mode {mode!r} is not supported; expected one of {_MODES}")
    target = Path(path)
    temp = None
    try:
        with deferred():
            fd, temp = _temporary(target)
            handle = _open(fd, mode, encoding)
        with handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        _move_into_place(temp, target)
    except BaseException:
        _discard(temp)
        raise


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary file name that replaces ``path`` when the ``with`` block succeeds.

    For writers that take a file name rather than an open file (h5py, netCDF, a file copy):
    they write the temporary file, which is then ``fsync``-ed and moved onto ``path`` as
    :func:`atomic_write` does. The temporary file exists (empty) when the block starts.

    Parameters
    ----------
    path : str or os.PathLike
        Destination file; its directory must exist.

    Yields
    ------
    pathlib.Path
        The temporary file to write, in the destination's directory.

    Raises
    ------
    OSError
        If the temporary file cannot be created or moved onto ``path``.

    Examples
    --------
    >>> import pathlib, shutil, tempfile
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> (folder / "a.txt").write_text("copied whole")
    12
    >>> with atomic_path(folder / "b.txt") as temp:
    ...     _ = shutil.copyfile(folder / "a.txt", temp)
    >>> (folder / "b.txt").read_text()
    'copied whole'
    """
    target = Path(path)
    temp = None
    try:
        with deferred():
            fd, temp = _temporary(target)
            os.close(fd)
        yield temp
        with open(temp, "rb+") as fh:
            os.fsync(fh.fileno())
        _move_into_place(temp, target)
    except BaseException:
        _discard(temp)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write`).

    Parameters
    ----------
    path : str or os.PathLike
        Destination file.
    text : str
        The complete new contents. Newlines are written as given (``"\\n"`` on POSIX).
    encoding : str
        Text encoding.
    """
    with atomic_write(path, mode="w", encoding=encoding) as handle:
        handle.write(text)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`).

    Parameters
    ----------
    path : str or os.PathLike
        Destination file.
    data : bytes
        The complete new contents.
    """
    with atomic_write(path, mode="wb") as handle:
        handle.write(data)


def _temporary(target: Path) -> tuple[int, Path]:
    """A new, empty temporary file next to ``target``: its descriptor and its path.

    Called inside :func:`~valveid.interrupts.deferred`, so that the file is known to
    :func:`discard_unfinished` from the moment it exists.
    """
    fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    _unfinished[Path(name)] = threading.get_ident()
    return fd, Path(name)


def _open(fd: int, mode: str, encoding: str | None) -> IO[Any]:
    """The file object of descriptor ``fd``; the descriptor is closed if that fails."""
    try:
        return os.fdopen(fd, mode, encoding=None if "b" in mode else encoding)
    except BaseException:
        os.close(fd)
        raise


def _move_into_place(temp: Path, target: Path) -> None:
    """Give the finished temporary file the target's permissions and rename it onto it."""
    os.chmod(temp, _permissions_for(target))
    os.replace(temp, target)
    _unfinished.pop(temp, None)
    _fsync_directory(target.parent)


def _discard(temp: Path | None) -> None:
    """Delete the temporary file, if there is one; a signal waits until it is gone."""
    if temp is None:
        return
    with deferred():
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temp)
        _unfinished.pop(temp, None)


def discard_unfinished() -> None:
    """Delete every temporary file that a write of the calling thread has left behind.

    A signal can land between any two steps of a write, also in the cleanup after another
    error, before the cleanup has started. The command line calls this as it exits, and a
    worker process after each job, so that no temporary file outlives the command or the job,
    however it was stopped. Call it only where no write of the calling thread is in progress;
    the writes of other threads are left alone.
    """
    me = threading.get_ident()
    for temp in [t for t, thread in list(_unfinished.items()) if thread == me]:
        _discard(temp)


def _permissions_for(target: Path) -> int:
    """Permission bits for the new file: the old file's, or ``0o666`` less the umask.

    :func:`tempfile.mkstemp` creates files readable by the owner only, which would otherwise
    leak into the destination.
    """
    try:
        return stat.S_IMODE(target.stat().st_mode)
    except OSError:
        with deferred():  # a signal in between would leave the process's umask at 0
            umask = os.umask(0)
            os.umask(umask)
        return 0o666 & ~umask


def _fsync_directory(directory: Path) -> None:
    """Flush the directory entry of the rename to disk, where the platform allows it."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):
            os.fsync(fd)
    finally:
        os.close(fd)
