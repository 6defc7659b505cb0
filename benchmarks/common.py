"""What every benchmark script writes besides its numbers: the machine, the date, the file."""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def add_out_option(parser: argparse.ArgumentParser, name: str) -> None:
    """``--out FILE.json``, by default ``benchmarks/results/<name>.json``."""
    parser.add_argument(
        "--out",
        type=Path,
        default=ROOT / "benchmarks" / "results" / f"{name}.json",
        help=f"JSON results (default benchmarks/results/{name}.json)",
    )


def machine() -> dict[str, Any]:
    """The platform, CPU count, Python version and the load average at the end of the run."""
    return {
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "load_average_end": list(os.getloadavg()),
    }


def write_results(path: Path, results: dict[str, Any]) -> None:
    """``results`` with the machine, the valveid version and the date, as JSON, atomically."""
    sys.path.insert(0, str(ROOT / "src"))
    import valveid
    from valveid.io.atomic import atomic_write_text

    document = {
        **results,
        "machine": machine(),
        "valveid": valveid.__version__,
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(document, indent=2, default=float) + "\n")
