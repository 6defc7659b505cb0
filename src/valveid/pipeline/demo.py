"""``valveid demo``: fit, sample and report the bundled synthetic rig dataset."""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
from tqdm import tqdm

from valveid.errors import ConfigError
from valveid.pipeline.steps import build_problem, fit, report, sample
from valveid.valvetrain import Valvetrain

__all__ = ["DEMO_DATASET", "DEMO_FREE", "DEMO_MAX_STEPS", "demo_dataset_dir", "run_demo"]

logger = logging.getLogger(__name__)

DEMO_DATASET = "rig_synthetic_A"
DEMO_FREE = ("alpha", "beta", "c_cam", "c_tappet", "c_valve")
#: MCMC step limit of the demo: the chain stops earlier once converged (steps and wall time of
#: past runs: README.md); ``valveid sample --resume --max-steps N`` continues a chain that hit
#: the limit.
DEMO_MAX_STEPS = 12000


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
    """Fit, sample and report the bundled synthetic rig dataset into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Gets ``fit.json``, ``posterior.h5`` and the report; created if missing.
    quick : bool
        Shrink every budget (a smoke test); the full demo takes a few minutes.
    progress : bool
        Show progress bars on stderr.
    say : callable
        Gets one line of text after each step (default: logged at INFO).

    Returns
    -------
    dict of str to pathlib.Path
        ``fit``, ``posterior``, ``html``, ``pdf`` and ``summary``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = demo_dataset_dir()
    records = sorted(data.glob("rec_*.csv"))[1:]  # 1600, 2400, 3000 camshaft rpm
    if quick:
        records = records[:2]
    nuisance = {"phase": True, "offset": True, "shared": True}
    vt = Valvetrain.default()
    problem = build_problem(records, vt, free=DEMO_FREE, nuisance=nuisance)
    say(f"fitting {len(records)} records from {data} ({', '.join(problem.names)})")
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
        walkers=None,  # 2k + 2 in each of the default ensembles
        max_steps=120 if quick else DEMO_MAX_STEPS,
        check_every=40 if quick else None,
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
        draws=12 if quick else 64,
        sweep_draws=4 if quick else 24,
        rng=1,
        sweep_speeds_cam_rpm=np.array([2500.0, 3500.0]) if quick else None,
        progress=step,
    )
    bar.close()
    say(f"report written to {paths['html']} and {paths['pdf']}")
    return {"fit": fit_path, "posterior": post_path, **paths}
