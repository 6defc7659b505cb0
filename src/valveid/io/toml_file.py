"""Reading a TOML input file with valveid's errors (one place for every TOML reader)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from valveid.errors import InputFileError, MissingFileError


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """Parse a UTF-8 TOML file (a BOM is accepted).

    Parameters
    ----------
    path : path
        The file.
    what : str
        What the file is, for messages (e.g. ``"valve-train file"``).

    Raises
    ------
    MissingFileError
        If the file does not exist (or is a directory).
    InputFileError
        If it is not UTF-8 text or not valid TOML; the message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(str(path), what)
    try:
        return tomllib.loads(path.read_bytes().decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise InputFileError(str(path), f"not a UTF-8 text file; expected a TOML {what}") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputFileError(str(path), f"not valid TOML ({exc})") from None
