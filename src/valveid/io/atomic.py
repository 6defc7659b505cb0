"""Atomic file writes: a reader sees either the old file or the complete new one, never half.

The data go to a temporary file in the destination's directory (so the final rename stays on
one file system), are flushed and ``fsync``-ed, and the temporary file is then moved onto the
destination with :func:`os.replace`, which is atomic on POSIX and Windows. If anything fails
before the move, the temporary file is deleted and the destination is left untouched.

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

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_text"]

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
    directory = target.parent
    # Closed by the ``with handle`` below; the name must outlive it for os.replace.
    handle = tempfile.NamedTemporaryFile(  # noqa: SIM115
        mode=mode,
        encoding=None if "b" in mode else encoding,
        dir=directory,
        prefix=f".{target.name}.",
        suffix=".tmp",
        delete=False,
    )
    temp_name = handle.name
    try:
        with handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(temp_name, _permissions_for(target))
        os.replace(temp_name, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temp_name)
        raise
    _fsync_directory(directory)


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
