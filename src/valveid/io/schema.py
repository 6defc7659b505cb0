"""Checks of a parsed artefact's values against what its schema expects, naming the key.

The artefact readers (the fit result, the posterior) describe their layout with these small
functions rather than a JSON-Schema library, because most of what they check runs across keys
(the free parameters must have entries, a correlation matrix must be square in their number)
and every message must name the file and the key path (``fit.json: parameters.alpha.bounds:
expected [lower, upper] ...``). Each function returns the value converted (a float, a list of
str), or raises :class:`~valveid.errors.InputFileError`.

Examples
--------
>>> where = Where("fit.json", "fit result")
>>> number(where.at("aic"), 1.5)
1.5
>>> number(where.at("aic"), "x")
Traceback (most recent call last):
...
valveid.errors.InputFileError: fit.json: aic: expected a number, got a string
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from valveid.errors import InputFileError

__all__ = [
    "Where",
    "boolean",
    "integer",
    "is_number",
    "mapping",
    "names",
    "number",
    "number_list",
    "sequence",
    "text",
]

_KINDS = {
    dict: "an object",
    list: "an array",
    str: "a string",
    bool: "a boolean",
    int: "an integer",
    float: "a number",
    type(None): "null",
    bytes: "bytes",
}


def kind(value: Any) -> str:
    """What a value is, in JSON's words (``an array``, ``a string``, ``null``)."""
    for t, name in _KINDS.items():
        if type(value) is t:
            return name
    return type(value).__name__


def is_number(value: Any) -> bool:
    """Whether a parsed value (TOML, JSON) is a number: an integer or a float, not a boolean
    (Python's ``True`` is an ``int``).

    Examples
    --------
    >>> [is_number(v) for v in (1, 2.5, float("inf"), True, "1", None)]
    [True, True, True, False, False, False]
    """
    return isinstance(value, int | float) and not isinstance(value, bool)


@dataclass(frozen=True)
class Where:
    """A key path inside a file, for messages: ``Where("fit.json", "fit result").at("free")``."""

    path: str
    what: str
    key: str = ""

    def at(self, key: str | int) -> Where:
        """The path one level down (an object key or an array index)."""
        step = f"[{key}]" if isinstance(key, int) else str(key)
        dot = "" if isinstance(key, int) or not self.key else "."
        joined = f"{self.key}{dot}{step}"
        return Where(self.path, self.what, joined)

    def fail(self, message: str) -> InputFileError:
        """The error to raise: file, key and what was expected."""
        prefix = f"{self.key}: " if self.key else ""
        return InputFileError(self.path, f"{prefix}{message}")


def mapping(where: Where, value: Any) -> Mapping[str, Any]:
    """An object (JSON object / HDF5 group of attributes)."""
    if not isinstance(value, Mapping):
        raise where.fail(f"expected an object, got {kind(value)}")
    return value


def sequence(where: Where, value: Any, *, length: int | None = None) -> list[Any]:
    """An array, of ``length`` items when given."""
    if not isinstance(value, list):
        raise where.fail(f"expected an array, got {kind(value)}")
    if length is not None and len(value) != length:
        raise where.fail(f"expected {length} items, got {len(value)}")
    return value


def number(
    where: Where,
    value: Any,
    *,
    nullable: bool = False,
    finite: bool = False,
    positive: bool = False,
) -> float:
    """A number (not a boolean); ``null`` gives NaN when ``nullable``."""
    if value is None and nullable:
        return math.nan
    if not is_number(value):
        null = " or null" if nullable else ""
        raise where.fail(f"expected a number{null}, got {kind(value)}")
    out = float(value)
    if (finite or positive) and not math.isfinite(out):
        raise where.fail(f"expected a finite number, got {out}")
    if positive and not out > 0.0:
        raise where.fail(f"expected a positive number, got {out:g}")
    return out


def number_list(where: Where, value: Any, *, nullable: bool = True) -> list[float]:
    """An array of numbers (``null`` items as NaN when ``nullable``)."""
    return [number(where.at(i), v, nullable=nullable) for i, v in enumerate(sequence(where, value))]


def integer(where: Where, value: Any, *, minimum: int | None = 0, nullable: bool = False) -> Any:
    """An integer (not a boolean), at least ``minimum``; ``None`` passes when ``nullable``."""
    if value is None and nullable:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        raise where.fail(f"expected an integer, got {kind(value)}")
    if minimum is not None and value < minimum:
        raise where.fail(f"expected an integer of at least {minimum}, got {value}")
    return int(value)


def boolean(where: Where, value: Any) -> bool:
    """``true`` or ``false``."""
    if not isinstance(value, bool):
        raise where.fail(f"expected true or false, got {kind(value)}")
    return value


def text(where: Where, value: Any) -> str:
    """A string."""
    if not isinstance(value, str):
        raise where.fail(f"expected a string, got {kind(value)}")
    return value


def names(where: Where, value: Any, *, unique: bool = True) -> list[str]:
    """An array of non-empty strings, each once when ``unique``."""
    items = [text(where.at(i), v) for i, v in enumerate(sequence(where, value))]
    for i, name in enumerate(items):
        if not name.strip():
            raise where.at(i).fail("expected a name, got an empty string")
        if unique and name in items[:i]:
            raise where.fail(f"names {name!r} twice; expected each name once")
    return items
