"""The user's day, end to end: records -> problem -> least squares -> MCMC -> report data.

These functions are what ``valveid fit``, ``valveid sample`` and ``valveid demo`` call; each
step writes its result to a file (atomically) so that the next step, or a rerun after an
interruption, starts from it.
"""

from __future__ import annotations

import json
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from valveid.errors import ConfigError
from valveid.identification.fit_file import FitConfig
from valveid.identification.least_squares import fit as least_squares_fit
from valveid.identification.mcmc import SamplingResult, run_mcmc
from valveid.identification.problem import Problem
from valveid.identification.results import FitResult
from valveid.io.records import Record, read_record

logger = logging.getLogger(__name__)

DEMO_DATASET = "rig_synthetic_A"
DEMO_FREE = ("alpha", "beta", "c_cam", "c_tappet", "c_valve")
#: MCMC step limit of the demo: the chain stops earlier once converged (5,800 to 8,900 steps in
#: the runs so far, 2.5 to 4 minutes on 2 cores for its 8 parameters);
#: ``valveid sample --resume --max-steps N`` continues a chain that hit the limit.
DEMO_MAX_STEPS = 12000


def build_problem(
    record_paths: Sequence[str | Path],
    valvetrain,
    config: FitConfig | None = None,
    *,
    free: Sequence[str] | None = None,
    nuisance: bool | dict | None = None,
    fixed: dict[str, float] | None = None,
) -> Problem:
    """A problem from record files, a valve train and an identification config.

    Explicit ``free``, ``nuisance`` and ``fixed`` win over the config.
    """
    config = config or FitConfig()
    if not record_paths:
        raise ConfigError("give at least one record file")
    records = [read_record(p) for p in record_paths]
    return Problem(
        records,
        valvetrain,
        free=list(free) if free is not None else config.free,
        fixed={**config.fixed, **(fixed or {})},
        noise=config.noise or None,
        nuisance=config.nuisance if nuisance is None else nuisance,
        priors=config.priors or None,
        bounds=config.bounds or None,
    )


def run_fit(
    problem: Problem,
    out_path: str | Path,
    *,
    starts: int = 8,
    seed: int | None = 0,
    profile: bool = True,
    progress: bool = False,
) -> FitResult:
    """Multistart least squares, written to ``out_path`` as JSON (paths relative to it).

    Finished starts are journalled next to the output (``<out>.starts.jsonl``) so that a rerun
    after an interruption continues; the journal is removed once the result is written.
    """
    journal = Path(f"{out_path}.starts.jsonl")
    result = least_squares_fit(
        problem, starts=starts, seed=seed, profile=profile, progress=progress, journal=journal
    )
    result.to_json(out_path)
    journal.unlink(missing_ok=True)
    return result


def start_and_scale(fit: FitResult, problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    """MCMC start (the least-squares optimum) and initial spread (its standard errors, capped
    at 5 % of the box; 0.1 % of the box where a standard error is unavailable)."""
    names = problem.names
    start = np.array([fit.values[n] for n in names], dtype=float)
    width = problem.bounds[:, 1] - problem.bounds[:, 0]
    se = np.array([fit.stderr.get(n, np.nan) for n in names], dtype=float)
    good = np.isfinite(se) & (se > 0)
    scale = np.where(good, np.minimum(np.where(good, se, 0.0), 0.05 * width), 1e-3 * width)
    return start, scale


def sample_from_fit(
    fit: FitResult,
    out_path: str | Path,
    *,
    walkers: int | None = None,
    max_steps: int = 20000,
    check_every: int = 200,
    moves: str | None = None,
    seed: int | None = 0,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = False,
) -> SamplingResult:
    """MCMC from a fit result into an HDF5 checkpoint (resumable).

    The fit result is stored with the chain, its record paths relative to the chain's folder,
    so the posterior file (with the records beside it, as they were) is enough to rebuild the
    problem for predictions and reports, also after the folder moves. The chain samples
    :meth:`Problem.for_sampling` of the fitted problem (warm starts at the optimum).
    """
    fitted = fit.problem(fit.base_dir)
    start, scale = start_and_scale(fit, fitted)
    problem = fitted.for_sampling(start)
    definition: dict[str, Any] = fit.to_dict()
    definition["problem"] = problem.to_dict(Path(out_path).resolve().parent)
    return run_mcmc(
        problem,
        None if resume else start,
        None if resume else scale,
        path=Path(out_path),
        walkers=walkers,
        max_steps=max_steps,
        check_every=check_every,
        moves=moves,
        rng=seed,
        resume=resume,
        overwrite=overwrite,
        definition=json.dumps(definition),
        progress=progress,
    )


def sample_fit(fit_path: str | Path, out_path: str | Path, **options: Any) -> SamplingResult:
    """:func:`sample_from_fit` for a fit result file (``valveid sample FIT.json``)."""
    return sample_from_fit(FitResult.from_json(Path(fit_path).resolve()), out_path, **options)


def fit(
    records: Sequence[str | Path | Record],
    *,
    valvetrain=None,
    config: FitConfig | None = None,
    free: Sequence[str] | None = None,
    nuisance: bool | dict | None = None,
    fixed: dict[str, float] | None = None,
    starts: int = 8,
    seed: int | None = 0,
    profile: bool = True,
    progress: bool = False,
) -> FitResult:
    """Fit records (files or :class:`~valveid.io.records.Record`), like ``valveid fit``.

    Examples
    --------
    >>> result = valveid.fit(["rec_1600.csv", "rec_3000.csv"], free=["alpha", "beta"])
    ... # doctest: +SKIP
    >>> posterior = result.sample("posterior.h5")  # doctest: +SKIP
    """
    from valveid import Valvetrain

    recs = [r if isinstance(r, Record) else read_record(r) for r in records]
    if not recs:
        raise ConfigError("give at least one record")
    config = config or FitConfig()
    problem = Problem(
        recs,
        valvetrain or Valvetrain.default(),
        free=list(free) if free is not None else config.free,
        fixed={**config.fixed, **(fixed or {})},
        noise=config.noise or None,
        nuisance=config.nuisance if nuisance is None else nuisance,
        priors=config.priors or None,
        bounds=config.bounds or None,
    )
    return least_squares_fit(problem, starts=starts, seed=seed, profile=profile, progress=progress)


def demo_dataset_dir() -> Path:
    """The bundled datasets folder of the source tree valveid is installed from."""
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

    ``quick`` shrinks every budget (for tests); the full demo takes a few minutes on 2 cores.
    """
    from valveid import Valvetrain
    from valveid.identification.report_data import build_report_data
    from valveid.reporting.report import write_report

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = demo_dataset_dir()
    records = sorted(data.glob("rec_*.csv"))[1:]  # 1600, 2400, 3000 camshaft rpm
    if quick:
        records = records[:2]
    problem = build_problem(
        records,
        Valvetrain.default(),
        free=DEMO_FREE,
        nuisance={"phase": True, "offset": True, "shared": True},
    )
    say(f"fitting {len(records)} records from {data} ({', '.join(problem.names)})")
    fit_path = out / "fit.json"
    fit = run_fit(
        problem, fit_path, starts=2 if quick else 4, seed=1, profile=not quick, progress=progress
    )
    say(f"least squares: {fit.message}; chi-square {fit.chi_square:.4g}")
    post_path = out / "posterior.h5"
    res = sample_fit(
        fit_path,
        post_path,
        walkers=2 * problem.k + 2,
        max_steps=120 if quick else DEMO_MAX_STEPS,
        check_every=40 if quick else 100,
        seed=1,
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

    report = build_report_data(
        post_path,
        n_draws=12 if quick else 64,
        sweep_draws=4 if quick else 24,
        seed=1,
        sweep_speeds_cam_rpm=np.array([2500.0, 3500.0]) if quick else None,
        progress=step,
    )
    bar.close()
    paths = write_report(report, out)
    say(f"report written to {paths['html']} and {paths['pdf']}")
    return {"fit": fit_path, "posterior": post_path, **paths}
