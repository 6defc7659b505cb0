"""``valveid demo``: ``valveid identify`` on the bundled synthetic rig dataset."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from valveid.errors import ConfigError
from valveid.identification.fit_file import FitConfig, ModelsConfig
from valveid.pipeline.identify import identify

__all__ = ["DEMO_DATASET", "DEMO_FREE", "demo_dataset_dir", "run_demo"]

logger = logging.getLogger(__name__)

DEMO_DATASET = "rig_synthetic_A"
DEMO_FREE = ("alpha", "beta", "c_cam", "c_tappet", "c_valve")


def demo_dataset_dir() -> Path:
    """The bundled datasets folder of the source tree valveid is installed from.

    Raises
    ------
    ConfigError
        If valveid is not installed from a source tree with ``datasets/``.
    """
    here = Path(__file__).resolve()
    for parent in here.parents:
        candidate = parent / "datasets" / DEMO_DATASET
        if candidate.is_dir():
            return candidate
    raise ConfigError(
        f"the bundled dataset '{DEMO_DATASET}' was not found: valveid demo needs "
        "the repository's datasets/ folder (install with pip install -e .)"
    )


def run_demo(
    out_dir: str | Path,
    *,
    quick: bool = False,
    progress: bool = False,
    say: Callable[[str], None] = logger.info,
) -> dict[str, Path]:
    """``valveid identify`` on the bundled synthetic rig dataset, into ``out_dir``.

    The records at 1600, 2400 and 3000 camshaft rpm (two of them with ``quick``), the default
    candidates and the demo's free parameters (:data:`DEMO_FREE`).

    Parameters
    ----------
    out_dir : path
        Gets ``fit.json``, ``posterior.h5``, ``summary.json`` and the report; created if
        missing.
    quick : bool
        Shrink every budget (a smoke test); the full demo takes a few minutes.
    progress : bool
        Show progress bars on stderr.
    say : callable
        Gets one line of text after each step (default: logged at INFO).

    Returns
    -------
    dict of str to pathlib.Path
        ``fit``, ``posterior``, ``summary``, ``html`` and ``pdf``.
    """
    data = demo_dataset_dir()
    records = sorted(data.glob("rec_*.csv"))[1:]  # 1600, 2400, 3000 camshaft rpm
    if quick:
        records = records[:2]
    config = FitConfig(free=list(DEMO_FREE))
    if quick:
        config = replace(config, models=ModelsConfig(spring_masses=(2,)))
    say(f"identifying from {len(records)} records in {data}")
    return identify(records, out_dir, config=config, rng=1, quick=quick, progress=progress, say=say)
