"""``valveid demo``: fit, sample and report the bundled synthetic rig dataset.

The demo writes into a folder of its own, ``./valveid-demo/`` by default: a copy of the
records it fits (``records/``, so that the folder is whole when moved), ``fit.json``,
``posterior.h5`` and the report. It never writes inside the installed package, and it refuses
a folder that holds files of something else. The published example, ``reports/demo/`` in the
source tree, is this folder made by ``valveid demo -o reports/demo`` from the repository root.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
from tqdm import tqdm

from valveid import datasets, defaults
from valveid.errors import ConfigError
from valveid.io.atomic import atomic_write_bytes
from valveid.pipeline.steps import build_problem, fit, report, sample
from valveid.valvetrain import Valvetrain

__all__ = [
    "DEMO_DATASET",
    "DEMO_FREE",
    "DEMO_MAX_STEPS",
    "DEMO_OUTPUT",
    "check_demo_folder",
    "demo_dataset_dir",
    "run_demo",
]

logger = logging.getLogger(__name__)

DEMO_DATASET = "rig_synthetic_A"
DEMO_FREE = ("alpha", "beta", "c_cam", "c_tappet", "c_valve")
#: MCMC step limit of the demo: the chain stops earlier once converged (steps and wall time of
#: past runs: README.md); ``valveid sample --resume --max-steps N`` continues a chain that hit
#: the limit.
DEMO_MAX_STEPS = 12000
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
    """Fit, sample and report the bundled synthetic rig dataset into ``out_dir``.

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
    nuisance = {"phase": True, "offset": True, "shared": True}
    vt = Valvetrain.default()
    problem = build_problem(records, vt, free=DEMO_FREE, nuisance=nuisance)
    say(f"fitting {len(records)} records of {DEMO_DATASET} ({', '.join(problem.names)})")
    fit_path = out / "fit.json"
    result = fit(
        records,
        valvetrain=vt,
        free=DEMO_FREE,
        nuisance=nuisance,
        starts=2 if quick else 4,
        rng=1,
        profile=not quick,
        output=fit_path,
        progress=progress,
    )
    say(f"least squares: {result.message}; chi-square {result.chi_square:.4g}")
    post_path = out / "posterior.h5"
    res = sample(
        fit_path,
        post_path,
        walkers=2 * problem.k + 2,
        max_steps=120 if quick else DEMO_MAX_STEPS,
        check_every=40 if quick else 100,
        rng=1,
        overwrite=True,
        progress=progress,
    )
    say(f"MCMC: {res.message}")
    bar = tqdm(
        total=len(problem.speeds) + 1,
        desc="report",
        unit="step",
        file=sys.stderr,
        disable=not progress,
        leave=False,
    )

    def step(text: str) -> None:
        bar.update(1)
        bar.set_postfix_str(text, refresh=False)
        say(text)

    paths = report(
        post_path,
        out,
        draws=12 if quick else defaults.REPORT_DRAWS,
        sweep_draws=4 if quick else defaults.REPORT_SWEEP_DRAWS,
        rng=1,
        sweep_speeds_cam_rpm=np.array([2500.0, 3500.0]) if quick else None,
        progress=step,
    )
    bar.close()
    say(f"report written to {paths['html']} and {paths['pdf']}")
    return {"fit": fit_path, "posterior": post_path, **paths}
