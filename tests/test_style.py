"""The code is formatted and linted by ruff (configured in pyproject.toml), so CI checks it.

The docstring examples are run by pytest itself (``--doctest-modules`` on ``src/valveid``).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PATHS = [
    "src",
    "tests",
    "benchmarks",
    "datasets",
    "docs",
    "tools",
    "notebooks/tutorial.py",
    "README.md",
]


@pytest.mark.parametrize(
    "command", [["format", "--check", "--diff"], ["check"]], ids=["format", "lint"]
)
def test_ruff(command):
    done = subprocess.run(
        [sys.executable, "-m", "ruff", *command, *PATHS],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, f"ruff {' '.join(command)}:\n{done.stdout[-4000:]}{done.stderr}"
