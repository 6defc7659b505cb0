"""JSON in and out, the one place for both: valid JSON numbers out, bounded documents in.

:func:`dumps` writes standard JSON (RFC 8259): a NaN or infinite number, which Python's
:mod:`json` would print as the invalid ``NaN`` / ``Infinity``, becomes ``null``, and numpy
scalars and arrays become numbers and lists. :func:`read_json` reads a JSON input file through
:func:`valveid.io.file_checks.read_input_bytes` (a regular file within its size limit) and
refuses documents nested deeper than :data:`MAX_JSON_DEPTH`, naming the file.

Examples
--------
>>> dumps({"ess": float("nan"), "tau": [1.5, float("inf")]})
'{"ess": null, "tau": [1.5, null]}'
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from valveid.errors import InputFileError
from valveid.io.file_checks import read_input_bytes
from valveid.limits import MAX_JSON_DEPTH

__all__ = ["MAX_JSON_DEPTH", "dumps", "finite_or_none", "loads", "read_json"]


def finite_or_none(value: Any) -> Any:
    """``value`` with every NaN or infinite float (also inside lists and dicts) as ``None``,
    numpy scalars and arrays as Python numbers and lists, tuples as lists."""
    if isinstance(value, np.ndarray):
        return finite_or_none(value.tolist())
    if isinstance(value, np.generic):
        return finite_or_none(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_none(v) for v in value]
    return value


def dumps(value: Any, *, indent: int | None = None) -> str:
    """``value`` as standard JSON: non-finite numbers as ``null`` (see :func:`finite_or_none`).

    Raises
    ------
    TypeError
        For a value that is not JSON data (a programming error, not bad input).
    """
    return json.dumps(finite_or_none(value), indent=indent, allow_nan=False)


def _depth(text: str) -> int:
    """The deepest nesting of ``[``/``{`` outside strings."""
    depth = deepest = 0
    in_string = escaped = False
    for char in text:
        if in_string:
            if escaped:
                escaped = False
            elif char == "\\":
                escaped = True
            elif char == '"':
                in_string = False
        elif char == '"':
            in_string = True
        elif char in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif char in "]}":
            depth -= 1
    return deepest


def _constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


def loads(text: str, where: str, what: str, *, constants: bool = False) -> Any:
    """Parse JSON text of an input, refusing deep nesting and (unless ``constants``, for text
    that older versions wrote with them) ``NaN``/``Infinity``.

    Parameters
    ----------
    text : str
        The document.
    where : str
        The file (or ``path:key``) named in errors.
    what : str
        What the document is, for messages (``"fit result"``).

    Raises
    ------
    InputFileError
        Not JSON, a non-standard constant, or nested deeper than :data:`MAX_JSON_DEPTH`. The
        message says where the parse failed, not what the file holds.
    """
    if _depth(text) > MAX_JSON_DEPTH:
        raise InputFileError(
            where, f"nested deeper than {MAX_JSON_DEPTH} levels; expected a {what} (JSON)"
        )
    try:
        return json.loads(text) if constants else json.loads(text, parse_constant=_constant)
    except json.JSONDecodeError as exc:
        raise InputFileError(
            where,
            f"not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno}); "
            f"expected a {what}",
        ) from None
    except (ValueError, RecursionError) as exc:
        raise InputFileError(where, f"not valid JSON ({exc}); expected a {what}") from None


def read_json(path: str | os.PathLike[str], what: str, max_bytes: int) -> Any:
    """Read a JSON input file (UTF-8, a BOM accepted).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    what : str
        What it is, for messages.
    max_bytes : int
        Its size limit (:data:`valveid.io.file_checks.LIMITS`).

    Raises
    ------
    MissingFileError, InputFileError
        Missing, not a regular file, too large, not UTF-8 or not valid JSON.
    """
    raw = read_input_bytes(path, what, max_bytes)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputFileError(
            str(path),
            f"not a UTF-8 text file (undecodable byte at offset {exc.start}); "
            f"expected a {what} (JSON)",
        ) from None
    return loads(text, str(path), what)
