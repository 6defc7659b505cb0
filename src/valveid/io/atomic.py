"""Atomic file writes: a reader sees either the old file or the complete new one, never half.

The data go to a temporary file in the destination's directory (so the final rename stays on
one file system), are flushed and ``fsync``-ed, and the temporary file is then moved onto the
destination with :func:`os.replace`, which is atomic on POSIX and Windows. If anything fails
before the move, the temporary file is deleted and the destination is left untouched. The
temporary file is created inside :func:`~valveid.interrupts.deferred`, so that a Ctrl-C or
SIGTERM arriving while it is being created (the file exists, its name not yet known) is raised
only once its cleanup can find it.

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
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from valveid.interrupts import deferred

__all__ = ["atomic_path", "atomic_write", "atomic_write_bytes", "atomic_write_text"]

_MODES = ("w", "wt", "wb")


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
    handle = None
    try:
        with deferred():
            handle = _temporary(target, mode, encoding)
        with handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        _move_into_place(Path(handle.name), target)
    except BaseException:
        if handle is not None:
            _discard(handle.name)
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
            handle = _temporary(target, "wb", None)
            handle.close()
            temp = Path(handle.name)
        yield temp
        with open(temp, "rb+") as fh:
            os.fsync(fh.fileno())
        _move_into_place(temp, target)
    except BaseException:
        if temp is not None:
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


def _temporary(target: Path, mode: str, encoding: str | None) -> IO[Any]:
    """An open, named temporary file next to ``target`` (kept after closing)."""
    # Closed by the caller; the name must outlive it for os.replace.
    return tempfile.NamedTemporaryFile(  # noqa: SIM115
        mode=mode,
        encoding=None if "b" in mode else encoding,
        dir=target.parent,
        prefix=f".{target.name}.",
        suffix=".tmp",
        delete=False,
    )


def _move_into_place(temp: Path, target: Path) -> None:
    """Give the finished temporary file the target's permissions and rename it onto it."""
    os.chmod(temp, _permissions_for(target))
    os.replace(temp, target)
    _fsync_directory(target.parent)


def _discard(temp: str | os.PathLike[str]) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(temp)


def _permissions_for(target: Path) -> int:
    """Permission bits for the new file: the old file's, or ``0o666`` less the umask.

    ``NamedTemporaryFile`` creates files readable by the owner only, which would otherwise
    leak into the destination.
    """
    try:
        return stat.S_IMODE(target.stat().st_mode)
    except OSError:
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
