"""Exceptions raised by valveid.

Every error valveid raises on purpose derives from :class:`ValveidError`, and each subclass
also derives from the builtin it refines, so ``except ValueError`` keeps working. Messages name
the file, row, column, key or parameter at fault and say what was expected.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class ValveidError(Exception):
    """Root of all errors raised deliberately by valveid."""


class InputFileError(ValveidError, ValueError):
    """A lift table, record or valve-train file is missing or malformed.

    Parameters
    ----------
    path : str
        The file at fault.
    message : str
        What is wrong and what was expected.
    row : int, optional
        1-based line number in the file, when one row is at fault.
    """

    def __init__(self, path: str, message: str, *, row: int | None = None) -> None:
        self.path = str(path)
        self.row = row
        where = f"{self.path}, line {row}" if row is not None else self.path
        super().__init__(f"{where}: {message}")


class MissingFileError(InputFileError, FileNotFoundError):
    """An input file does not exist."""

    def __init__(self, path: str, what: str = "file") -> None:
        super().__init__(path, f"{what} not found")


class OutputFileError(ValveidError, ValueError):
    """An output file is one of the command's inputs, or another of its outputs.

    Parameters
    ----------
    path : str
        The output file at fault.
    message : str
        What it would overwrite and what to do.
    """

    def __init__(self, path: str, message: str) -> None:
        self.path = str(path)
        super().__init__(f"{self.path}: {message}")


class Terminated(KeyboardInterrupt):
    """The run was stopped by SIGTERM (or SIGHUP); raised by the command line's handler.

    A :class:`KeyboardInterrupt` (not an :class:`Exception`), so no ``except Exception`` on
    the way swallows it, and every ``finally`` and cleanup runs as on Ctrl-C.

    Attributes
    ----------
    signal_number : int
        The signal (``signal.SIGTERM`` or ``signal.SIGHUP``).
    """

    def __init__(self, signal_number: int) -> None:
        self.signal_number = int(signal_number)
        super().__init__(f"interrupted by signal {self.signal_number}")

    def __reduce__(self) -> tuple[type, tuple[int]]:
        """Pickled by its signal number: a pool worker's stopped job returns it to the parent,
        which could not rebuild it from the message."""
        return (Terminated, (self.signal_number,))


class ConfigError(ValveidError, ValueError):
    """A valve-train or identification configuration key is unknown, missing or invalid."""


class ParameterError(ValveidError, ValueError):
    """A parameter name is unknown, or its value is outside its bounds or unphysical."""


class GeometryError(ValveidError, ValueError):
    """The valve-train geometry admits no cam-follower contact, or the cam is not convex."""


class SolverError(ValveidError, RuntimeError):
    """A forward solve failed (step limit, wall-time limit or non-finite state).

    Attributes
    ----------
    status : str
        Short machine-readable reason, e.g. ``"max_steps"`` or ``"nonfinite"``.
    """

    def __init__(self, message: str, status: str = "failed") -> None:
        self.status = status
        super().__init__(message)


def close_matches(name: str, valid: Iterable[str], *, n: int = 1, cutoff: float = 0.6) -> list[str]:
    """The valid names closest to a misspelt one (:func:`difflib.get_close_matches`).

    Parameters
    ----------
    name : str
        What the user wrote.
    valid : iterable of str
        The names that would have been accepted.
    n : int, default 1
        At most this many suggestions, best first.
    cutoff : float, default 0.6
        Similarity (0 to 1) below which a name is not suggested.

    Returns
    -------
    list of str
    """
    return difflib.get_close_matches(str(name), list(valid), n=n, cutoff=cutoff)


def did_you_mean(name: str, valid: Iterable[str], *, n: int = 1, template: str = "{}") -> str:
    """The ``" (did you mean X?)"`` part of an unknown-name message, or ``""`` if none is close.

    Every "unknown key / section / parameter" message of valveid builds its suggestion here;
    the message itself then lists all valid names.

    Parameters
    ----------
    name : str
        The unknown name.
    valid : iterable of str
        The valid names.
    n : int, default 1
        Suggest at most this many names (joined with "or").
    template : str, default "{}"
        How one suggestion is written, e.g. ``"'{}'"`` or ``"[{}]"``.

    Returns
    -------
    str

    Examples
    --------
    >>> did_you_mean("geometri", ["cam", "geometry"])
    ' (did you mean geometry?)'
    >>> did_you_mean("x", ["cam", "geometry"])
    ''
    """
    close = close_matches(name, valid, n=n)
    if not close:
        return ""
    return f" (did you mean {' or '.join(template.format(c) for c in close)}?)"
