"""Checks of the files valveid reads and writes: the one place every reader and command uses.

An input must be a regular file (not a directory, FIFO, socket or device, which would block or
never end) of at most a stated size (:data:`LIMITS`, from :mod:`valveid.limits`), checked
before it is opened for reading; :func:`read_input_bytes` opens it without blocking and reads
no more than the limit. An output must not be one of the command's inputs, nor another of its
outputs (:func:`check_outputs`): paths are resolved and, where the files exist, compared by
device and inode, so a symbolic or hard link to an input is caught as well.

Examples
--------
>>> import pathlib, tempfile
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> (folder / "lift.csv").write_text("cam_angle_deg,cam_lift_mm\\n")
26
>>> try:
...     check_outputs([(folder / "lift.csv", "kinematics CSV")], [(folder / "lift.csv", "cam")])
... except ValueError as exc:
...     print(str(exc).split(": ", 1)[1])
the kinematics CSV would overwrite the cam (the same file); choose another output file
"""

from __future__ import annotations

import contextlib
import os
import stat
from collections.abc import Iterable
from pathlib import Path

from valveid.errors import InputFileError, MissingFileError, OutputFileError
from valveid.limits import (
    MAX_FIT_BYTES,
    MAX_LIFT_TABLE_BYTES,
    MAX_POSTERIOR_BYTES,
    MAX_RECORD_BYTES,
    MAX_RIG_FILE_BYTES,
    MAX_TOML_BYTES,
    GiB,
    MiB,
)

__all__ = [
    "LIMITS",
    "MAX_FIT_BYTES",
    "MAX_LIFT_TABLE_BYTES",
    "MAX_POSTERIOR_BYTES",
    "MAX_RECORD_BYTES",
    "MAX_RIG_FILE_BYTES",
    "MAX_TOML_BYTES",
    "check_free_space",
    "check_input",
    "check_outputs",
    "format_bytes",
    "read_input_bytes",
    "same_file",
]

#: The size limit of each kind of input file, as the README's guarantees name them.
LIMITS: dict[str, int] = {
    "TOML file": MAX_TOML_BYTES,
    "lift table": MAX_LIFT_TABLE_BYTES,
    "record": MAX_RECORD_BYTES,
    "fit result": MAX_FIT_BYTES,
    "posterior": MAX_POSTERIOR_BYTES,
    "rig file": MAX_RIG_FILE_BYTES,
}

_KINDS = (
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def format_bytes(size: int) -> str:
    """A byte count the way the limits are stated: ``16 MiB``, ``64 GiB``, ``812 bytes``.

    Examples
    --------
    >>> format_bytes(16 << 20), format_bytes(3 << 30), format_bytes(1500)
    ('16 MiB', '3 GiB', '1500 bytes')
    """
    for unit, name in ((GiB, "GiB"), (MiB, "MiB")):
        if size >= unit and size % unit == 0:
            return f"{size // unit} {name}"
    return f"{size} bytes"


def _check_stat(path: Path, info: os.stat_result, what: str, max_bytes: int) -> None:
    if stat.S_ISDIR(info.st_mode):
        raise InputFileError(str(path), f"is a directory; expected a {what}")
    if not stat.S_ISREG(info.st_mode):
        kind = next((name for test, name in _KINDS if test(info.st_mode)), "not a regular file")
        raise InputFileError(str(path), f"is {kind}, not a regular file; expected a {what}")
    if info.st_size > max_bytes:
        raise InputFileError(
            str(path),
            f"is {info.st_size} bytes, more than the {format_bytes(max_bytes)} a {what} may have",
        )


def check_input(path: str | os.PathLike[str], what: str, max_bytes: int) -> Path:
    """Check that ``path`` is a regular file of at most ``max_bytes``, before reading it.

    Symbolic links are followed; the file they lead to is checked.

    Parameters
    ----------
    path : str or os.PathLike
        The input file.
    what : str
        What it is, for messages (``"record"``, ``"lift table"``).
    max_bytes : int
        The largest size accepted (one of the limits in :data:`LIMITS`).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    MissingFileError
        If it does not exist.
    InputFileError
        If it is a directory, a FIFO, a device or a socket, is larger than ``max_bytes``, or
        cannot be looked at (permissions).
    """
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise MissingFileError(str(path), what) from None
    except OSError as exc:
        raise InputFileError(str(path), f"cannot be read: {exc.strerror or exc}") from None
    _check_stat(path, info, what, max_bytes)
    return path


def read_input_bytes(path: str | os.PathLike[str], what: str, max_bytes: int) -> bytes:
    """The contents of an input file checked by :func:`check_input`, read without blocking.

    The file is opened non-blocking and checked again on the open descriptor, so a FIFO put in
    its place after the first check cannot hang the read, and no more than ``max_bytes`` are
    read whatever the file claims its size is.

    Parameters
    ----------
    path, what, max_bytes
        As :func:`check_input`.

    Returns
    -------
    bytes

    Raises
    ------
    MissingFileError, InputFileError
        As :func:`check_input`.
    """
    path = check_input(path, what, max_bytes)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise InputFileError(str(path), f"cannot be read: {exc.strerror or exc}") from None
    with contextlib.closing(os.fdopen(fd, "rb")) as handle:
        _check_stat(path, os.fstat(fd), what, max_bytes)
        try:
            data = handle.read(max_bytes + 1)
        except OSError as exc:
            raise InputFileError(str(path), f"cannot be read: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise InputFileError(
            str(path), f"is more than the {format_bytes(max_bytes)} a {what} may have"
        )
    return data


def check_free_space(
    path: str | os.PathLike[str], needed_bytes: int, what: str, *, margin: float = 0.1
) -> None:
    """Refuse to start writing ``path`` when its file system has less room than it needs.

    Some writers (HDF5 under netCDF) crash the process rather than raise when the disk fills
    mid-write; checking first turns that into an error that names the file.

    Parameters
    ----------
    path : str or os.PathLike
        The output file (its folder is checked).
    needed_bytes : int
        The size the output will have, estimated.
    what : str
        What it is, for the message.
    margin : float
        Room asked for beyond the estimate, as a fraction of it (plus 1 MiB).

    Raises
    ------
    OSError
        ``ENOSPC`` naming ``path``, the room needed and the room free.
    """
    import errno
    import shutil

    folder = Path(path).parent if str(Path(path).parent) else Path(".")
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return  # no answer: the writer's own error will tell
    needed = int(needed_bytes * (1.0 + margin)) + MiB
    if free < needed:
        raise OSError(
            errno.ENOSPC,
            f"cannot write the {what}: it needs about {_round_bytes(needed)} and {folder} has "
            f"{_round_bytes(free)} free",
            str(path),
        )


def _round_bytes(size: int) -> str:
    for unit, name in ((GiB, "GiB"), (MiB, "MiB")):
        if size >= unit:
            return f"{size / unit:.1f} {name}"
    return f"{size} bytes"


def display_name(name: str | os.PathLike[str]) -> str:
    r"""A file name or path as text that can be shown and written as UTF-8: bytes of the name
    that were not UTF-8 (Python's surrogate escapes, :func:`os.fsdecode`) become U+FFFD.

    Examples
    --------
    >>> display_name(os.fsdecode(b"rec_\xff.csv")) == "rec_\ufffd.csv"
    True
    """
    text = os.fspath(name)
    try:
        return text.encode("utf-8", "surrogateescape").decode("utf-8", "replace")
    except UnicodeEncodeError:  # a lone surrogate that no file system name gives
        return text.encode("utf-8", "replace").decode("utf-8")


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """Whether two paths name one file: the same inode if both exist, else the same resolved
    path (symbolic links and ``..`` resolved)."""
    with contextlib.suppress(OSError):
        return os.path.samefile(a, b)
    return Path(a).resolve() == Path(b).resolve()


def check_outputs(
    outputs: Iterable[tuple[str | os.PathLike[str] | None, str]],
    inputs: Iterable[tuple[str | os.PathLike[str] | None, str]] = (),
) -> None:
    """Refuse an output file that is one of the inputs or another of the outputs.

    Parameters
    ----------
    outputs : iterable of (path or None, str)
        The files a command will write, each with what it is; ``None`` entries (an output not
        asked for) are skipped.
    inputs : iterable of (path or None, str)
        The files it reads, likewise.

    Raises
    ------
    OutputFileError
        Naming the output file, what it is and the input or output it would replace.
    """
    outs = [(Path(p), what) for p, what in outputs if p is not None]
    ins = [(Path(p), what) for p, what in inputs if p is not None]
    for k, (out, what) in enumerate(outs):
        for source, source_what in ins:
            if same_file(out, source):
                raise OutputFileError(
                    str(out),
                    f"the {what} would overwrite the {source_what} (the same file); choose "
                    "another output file",
                )
        for other, other_what in outs[:k]:
            if same_file(out, other):
                raise OutputFileError(
                    str(out),
                    f"the {what} and the {other_what} are the same file; give each output its "
                    "own file",
                )
