"""The tutorial notebook runs (small budgets) and its paired .ipynb matches the script."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "notebooks" / "tutorial.py"
NOTEBOOK = ROOT / "notebooks" / "tutorial.ipynb"


def test_notebook_is_paired_with_the_script():
    jupytext = pytest.importorskip("jupytext")
    script = [c.source for c in jupytext.read(SCRIPT).cells]
    notebook = [c.source for c in jupytext.read(NOTEBOOK).cells]
    assert script == notebook, "run `jupytext --sync notebooks/tutorial.py`"


def test_tutorial_runs_end_to_end():
    env = {**os.environ, "VALVEID_TUTORIAL_QUICK": "1", "MPLBACKEND": "Agg"}
    done = subprocess.run(
        [sys.executable, str(SCRIPT)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "report:" in done.stdout
    assert "camshaft rpm" in done.stdout and "noise estimate" in done.stdout
