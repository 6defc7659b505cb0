"""``valveid demo``: ``valveid identify`` on the bundled synthetic rig dataset.

The demo writes into a folder of its own, ``./valveid-demo/`` by default: a copy of the
records it fits (``records/``, so that the folder is whole when moved), ``fit.json``,
``posterior.h5`` and the report. It never writes inside the installed package, and it refuses
a folder that holds files of something else. The published example, ``reports/demo/`` in the
source tree, is this folder made by ``valveid demo -o reports/demo`` from the repository root.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

from valveid import datasets, defaults
from valveid.errors import ConfigError
from valveid.identification.fit_file import FitConfig, ModelsConfig
from valveid.io.atomic import atomic_write_bytes
from valveid.pipeline.identify import identify

__all__ = [
    "DEMO_DATASET",
    "DEMO_OUTPUT",
    "check_demo_folder",
    "demo_dataset_dir",
    "run_demo",
]

logger = logging.getLogger(__name__)

DEMO_DATASET = "rig_synthetic_A"
#: Default folder of ``valveid demo``, relative to the current directory.
DEMO_OUTPUT = Path(defaults.DEMO_OUTPUT)


def demo_dataset_dir() -> Path:
    """The folder of the demo's records inside the installed package (:mod:`valveid.datasets`)."""
    return datasets.path(DEMO_DATASET)


def check_demo_folder(out: Path) -> None:
    """Refuse a demo folder inside the installed package, or one holding other files than the
    demo's own (their journals, snapshots and cut-short atomic writes included).

    Raises
    ------
    ConfigError
        Naming the folder and what is wrong with it.
    """
    from valveid.reporting.report import MANIFEST, REPORT_FILES

    ours = ("records", "fit.json", "posterior.h5", MANIFEST, *REPORT_FILES)
    package = Path(datasets.__file__).resolve().parents[1]
    where = out.resolve()
    if where == package or package in where.parents:
        raise ConfigError(
            f"demo output {out} is inside the installed valveid package ({package}); "
            "choose a folder of your own with -o"
        )
    if out.is_dir():
        # the demo's own files, their journals and snapshots, and atomic writes cut short
        others = sorted(p.name for p in out.iterdir() if not p.name.lstrip(".").startswith(ours))
        if others:
            raise ConfigError(
                f"demo output {out} holds files the demo did not write ({', '.join(others[:3])}"
                f"{', ...' if len(others) > 3 else ''}); choose an empty or new folder with -o"
            )
    elif out.exists():
        raise ConfigError(f"demo output {out} exists and is not a folder")


def run_demo(
    out_dir: str | Path,
    *,
    quick: bool = False,
    progress: bool = False,
    say: Callable[[str], None] = logger.info,
) -> dict[str, Path]:
    """``valveid identify`` on the bundled synthetic rig dataset, into ``out_dir``.

    The records at 1600, 2400 and 3000 camshaft rpm (two of them with ``quick``, and one
    candidate model), with ``valveid identify``'s defaults: its candidates and its free
    parameters (:data:`valveid.defaults.FREE`).

    Parameters
    ----------
    out_dir : path
        Gets ``records/``, ``fit.json``, ``posterior.h5`` and the report; created if
        missing (:data:`DEMO_OUTPUT` is the command's default).
    quick : bool
        Shrink every budget (a smoke test); the full demo takes a few minutes.
    progress : bool
        Show progress bars on stderr.
    say : callable
        Gets one line of text after each step (default: logged at INFO).

    Returns
    -------
    dict of str to pathlib.Path
        ``fit``, ``posterior``, ``html``, ``pdf``, ``summary`` and ``manifest``.

    Raises
    ------
    ConfigError
        If ``out_dir`` is inside the installed package, or holds files the demo did not write.
    """
    out = Path(out_dir)
    check_demo_folder(out)
    say(f"writing the demo into {out.resolve()}")
    (out / "records").mkdir(parents=True, exist_ok=True)
    bundled = datasets.records(DEMO_DATASET)[1:]  # 1600, 2400, 3000 camshaft rpm
    if quick:
        bundled = bundled[:2]
    records = []
    for source in bundled:
        records.append(out / "records" / source.name)
        atomic_write_bytes(records[-1], source.read_bytes())
    config = FitConfig(models=ModelsConfig(spring_masses=(2,))) if quick else FitConfig()
    say(f"identifying from {len(records)} records of {DEMO_DATASET}")
    return identify(records, out, config=config, rng=1, quick=quick, progress=progress, say=say)
