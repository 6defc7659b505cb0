"""A journal of finished least-squares starts, so an interrupted multistart fit continues.

The journal is a JSON-lines file: a header line with a key that identifies the fit (the
problem's definition, the start points, the method and its limits), then one line per finished
start, appended and flushed to disk as soon as the start ends. A rerun of the same fit reads the
finished starts back and runs only the others; a line cut short by a crash is ignored, and a
journal of a different fit is replaced. :func:`valveid.identification.least_squares.minimize`
uses it when given ``journal=PATH``; ``valveid fit -o FIT.json`` keeps it at
``FIT.json.starts.jsonl`` until the result is written.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np


def fit_key(definition: dict[str, Any], starts: np.ndarray, **options: Any) -> str:
    """A digest of everything that decides a start's outcome."""
    text = json.dumps(
        {"problem": definition, "starts": np.asarray(starts).tolist(), "options": options},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(text.encode()).hexdigest()


def _encode(run: dict[str, Any]) -> dict[str, Any]:
    out = {key: value for key, value in run.items() if key != "raw"}  # recomputed when needed
    out["x"] = [float(v) for v in run["x"]]
    out["chi2"] = run["chi2"] if math.isfinite(run["chi2"]) else None
    return out


def _decode(line: dict[str, Any]) -> dict[str, Any]:
    run = dict(line)
    run["x"] = np.asarray(line["x"], dtype=float)
    run["chi2"] = math.inf if line["chi2"] is None else float(line["chi2"])
    return run


class StartJournal:
    """Finished starts of one fit, kept in ``path``.

    Parameters
    ----------
    path : path or None
        The journal file; ``None`` keeps nothing (every method is then a no-op).
    key : str
        :func:`fit_key` of the fit.
    """

    def __init__(self, path: str | Path | None, key: str) -> None:
        self.path = None if path is None else Path(path)
        self.key = key
        self.done: dict[int, dict[str, Any]] = {}
        if self.path is not None:
            self._load()

    def _load(self) -> None:
        if not self.path.is_file():
            self._start()
            return
        lines = self.path.read_text(encoding="utf-8").splitlines()
        try:
            header = json.loads(lines[0]) if lines else {}
        except json.JSONDecodeError:
            header = {}
        if header.get("key") != self.key:
            self._start()
            return
        for line in lines[1:]:
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                break  # the last line of an interrupted write
            self.done[int(entry["index"])] = _decode(entry["run"])

    def _start(self) -> None:
        with open(self.path, "w", encoding="utf-8") as f:
            f.write(json.dumps({"key": self.key}) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def record(self, index: int, run: dict[str, Any]) -> None:
        """Append a finished start (flushed and synced before returning)."""
        self.done[index] = run
        if self.path is None:
            return
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(json.dumps({"index": index, "run": _encode(run)}) + "\n")
            f.flush()
            os.fsync(f.fileno())
