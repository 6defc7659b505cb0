"""The quick demo, run once for every report test: fit, sample and report the bundled data."""

from __future__ import annotations

import pytest

from valveid.pipeline import run_demo


@pytest.fixture(scope="session")
def demo(tmp_path_factory):
    """The paths that :func:`valveid.pipeline.run_demo` returns, on tiny budgets."""
    return run_demo(tmp_path_factory.mktemp("demo"), quick=True)
