"""The JSON a study in ``benchmarks/`` writes: what it is, how it was made, its results."""

from __future__ import annotations

import datetime as dt
import json
import sys
import time
from pathlib import Path
from typing import Any

import valveid
from valveid.io.atomic import atomic_write_text


def write_study(path: Path, study: str, results: dict[str, Any], started: float) -> float:
    """Write ``results`` under a header (the study, the command that ran it, the date, the
    valveid version, SYNTHETIC) atomically to ``path``; return the study's wall time (s) since
    ``started`` (a ``time.perf_counter()`` value)."""
    wall = time.perf_counter() - started
    out = {
        "study": study,
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "valveid_version": valveid.__version__,
        "synthetic": True,
        **results,
        "wall_s": wall,
    }
    atomic_write_text(path, json.dumps(out, indent=2, allow_nan=True) + "\n")
    print(f"wrote {path} ({wall:.0f} s)")
    return wall
