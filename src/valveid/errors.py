"""Exceptions raised by valveid.

Every error valveid raises on purpose derives from :class:`ValveidError`, and each subclass
also derives from the builtin it refines, so ``except ValueError`` keeps working. Messages name
the file, row, column, key or parameter at fault and say what was expected.
"""

from __future__ import annotations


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
