"""Reading a TOML input file with valveid's errors (one place for every TOML reader)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from valveid.errors import InputFileError
from valveid.io.file_checks import MAX_TOML_BYTES, read_input_bytes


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
        If the file does not exist.
    InputFileError
        If it is a directory or not a regular file, larger than
        :data:`~valveid.io.file_checks.MAX_TOML_BYTES`, not UTF-8 text or not valid TOML; the
        message names the file.
    """
    path = Path(path)
    raw = read_input_bytes(path, what, MAX_TOML_BYTES)
    try:
        return tomllib.loads(raw.decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise InputFileError(str(path), f"not a UTF-8 text file; expected a TOML {what}") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputFileError(str(path), f"not valid TOML ({exc})") from None
