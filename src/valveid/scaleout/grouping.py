"""Group a folder of records into fit jobs: by subfolder or by a metadata key.

A record file is a ``.csv``, ``.txt`` or ``.parquet`` file whose name does not start with a
dot (metadata sidecars ``*.meta.toml`` are not records). Groups are returned sorted by name,
each with its files sorted, so the grouping of a folder never depends on the file system's
listing order.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from valveid.errors import ConfigError, MissingFileError

__all__ = ["RECORD_SUFFIXES", "group_records", "safe_name"]

RECORD_SUFFIXES = (".csv", ".txt", ".parquet")
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_name(name: str) -> str:
    """``name`` made safe as a file name: runs of other characters become ``_``."""
    cleaned = _UNSAFE.sub("_", name).strip("._")
    return cleaned or "group"


def _records_under(folder: Path) -> list[Path]:
    return sorted(
        p
        for p in folder.rglob("*")
        if p.is_file()
        and p.suffix.lower() in RECORD_SUFFIXES
        and not any(part.startswith(".") for part in p.relative_to(folder).parts)
    )


def group_records(folder: str | os.PathLike[str], by: str = "subfolder") -> dict[str, list[Path]]:
    """Record files of ``folder`` grouped into one fit job per group.

    Parameters
    ----------
    folder : str or os.PathLike
        The folder to scan (recursively).
    by : str
        ``"subfolder"``: one group per immediate subfolder holding records (named after it);
        record files directly in ``folder`` are an error. ``"metadata:<key>"``: every record
        is read (and so validated) and grouped by the value of its metadata key ``<key>``
        (e.g. ``metadata:cylinder``).

    Returns
    -------
    dict of str to list of pathlib.Path
        Group name to its record files, both sorted. Names are unique after
        :func:`safe_name` (they name the output files).

    Raises
    ------
    MissingFileError
        The folder does not exist.
    ConfigError
        Unknown ``by``, no records, records outside any subfolder, a record without the
        metadata key, or two group names that collide as file names.
    InputFileError
        A record cannot be read (``metadata:`` grouping only).
    """
    root = Path(folder)
    if not root.is_dir():
        raise MissingFileError(str(root), "records folder")
    files = _records_under(root)
    if not files:
        raise ConfigError(f"{root}: no record files ({', '.join(RECORD_SUFFIXES)}) found")
    groups: dict[str, list[Path]] = {}
    if by == "subfolder":
        loose = [p.name for p in files if p.parent == root]
        if loose:
            raise ConfigError(
                f"{root}: record files outside any subfolder ({', '.join(loose)}); "
                "with group-by subfolder put each group's records in its own "
                "subfolder, or group by metadata:<key>"
            )
        for path in files:
            groups.setdefault(path.relative_to(root).parts[0], []).append(path)
    elif by.startswith("metadata:") and by[len("metadata:") :].strip():
        from valveid.io.records import read_record

        key = by[len("metadata:") :].strip()
        for path in files:
            meta = read_record(path).metadata
            if key not in meta:
                known = ", ".join(sorted(meta)) or "none"
                raise ConfigError(f"{path}: no metadata key '{key}' to group by (it has: {known})")
            groups.setdefault(meta[key], []).append(path)
    else:
        raise ConfigError(f"unknown grouping {by!r}; valid: 'subfolder' or 'metadata:<key>'")
    seen: dict[str, str] = {}
    for name in groups:
        other = seen.setdefault(safe_name(name), name)
        if other != name:
            raise ConfigError(
                f"{root}: groups {other!r} and {name!r} both give the output "
                f"name {safe_name(name)!r}; rename one"
            )
    return {name: sorted(groups[name]) for name in sorted(groups)}
