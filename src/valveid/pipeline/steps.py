"""The steps of an identification, each from files to files: fit, sample, report, export.

Every option that the identification config file can also set is ``None`` by default here,
meaning "not given": the value then comes from the config, else from :mod:`valveid.defaults`
(:func:`~valveid.identification.fit_file.resolve`). ``valveid fit``, ``valveid sample`` and
``valveid fit-many`` pass only the options the user typed, so the command line and the Python
API resolve a setting the same way.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from valveid import defaults
from valveid.errors import ConfigError, SolverError
from valveid.identification.checkpoint import snapshot_path
from valveid.identification.fit_file import FitConfig, read_fit_config, resolve
from valveid.identification.least_squares import minimize
from valveid.identification.mcmc import run_mcmc
from valveid.identification.posterior import Posterior
from valveid.identification.problem import Problem
from valveid.identification.results import FitResult, SamplingResult
from valveid.io.file_checks import check_outputs, same_file
from valveid.io.file_lock import lock_path
from valveid.io.records import Record, read_record, record_files
from valveid.valvetrain import Valvetrain

__all__ = [
    "build_problem",
    "check_solved",
    "export_arviz",
    "fit",
    "report",
    "sample",
    "sampling_start",
    "start_and_scale",
]

Config = FitConfig | str | os.PathLike[str] | None
#: Factor by which the first walkers' spread exceeds the Wald standard errors.
OVERDISPERSION = 3.0
#: End points of the multistart within this chi-square of the best may centre an ensemble.
START_DELTA_CHI2 = 25.0

logger = logging.getLogger(__name__)


def build_problem(
    records: Sequence[str | os.PathLike[str] | Record],
    valvetrain: Valvetrain | None = None,
    config: Config = None,
    *,
    free: Sequence[str] | None = None,
    nuisance: bool | Mapping[str, Any] | None = None,
    fixed: Mapping[str, float] | None = None,
) -> Problem:
    """A problem from records, a valve train and an identification config.

    Parameters
    ----------
    records : sequence of paths or Record
        Record files (CSV or Parquet) or records.
    valvetrain : Valvetrain, optional
        Default :meth:`Valvetrain.default`.
    config : FitConfig or path, optional
        The identification config (:mod:`valveid.identification.fit_file`).
    free, nuisance : optional
        Win over the config's ``[fit] free`` and ``[nuisance]``.
    fixed : mapping, optional
        Added to (and winning over) the config's ``[fixed]``.

    Returns
    -------
    Problem

    Raises
    ------
    ConfigError
        No record.
    """
    config = read_fit_config(config)
    if not records:
        raise ConfigError("give at least one record file")
    _refuse_repeated(records)
    recs = [r if isinstance(r, Record) else read_record(r) for r in records]
    vt = valvetrain if valvetrain is not None else Valvetrain.default()
    _warn_other_valvetrain(recs, vt)
    free = resolve(free, config.free, None)
    return Problem(
        recs,
        vt,
        free=None if free is None else list(free),
        fixed={**config.fixed, **(fixed or {})},
        noise=config.noise or None,
        nuisance=resolve(nuisance, config.nuisance, False),
        priors=config.priors or None,
        bounds=config.bounds or None,
    )


def _refuse_repeated(records: Sequence[str | os.PathLike[str] | Record]) -> None:
    """The same record file given twice (under two names, or a link) would count its data
    twice: refuse it."""
    paths = [Path(r) for r in records if not isinstance(r, Record)]
    for k, path in enumerate(paths):
        for other in paths[:k]:
            if same_file(path, other):
                raise ConfigError(
                    f"record {path} is given twice (also as {other}); give each record once"
                )


def _warn_other_valvetrain(records: Sequence[Record], valvetrain: Valvetrain) -> None:
    """Warn, by name, of a record whose metadata names another valve train than the fit's."""
    own = valvetrain.config.source
    for rec in records:
        named = rec.metadata.get("valvetrain")
        if named is None or named == own or Path(named).name == Path(own).name:
            continue
        if "default" not in (named, own) and same_file(named, own):
            continue
        logger.warning(
            "record %s names the valve train %r in its metadata, but the fit uses %r: check "
            "that the record belongs to this valve train",
            rec.path or "<memory>",
            named,
            own,
        )


def _config_file(config: Config) -> Path | None:
    return None if config is None or isinstance(config, FitConfig) else Path(config)


def fit(
    records: Sequence[str | os.PathLike[str] | Record],
    *,
    valvetrain: Valvetrain | None = None,
    config: Config = None,
    free: Sequence[str] | None = None,
    nuisance: bool | Mapping[str, Any] | None = None,
    fixed: Mapping[str, float] | None = None,
    starts: int | None = None,
    rng: int | np.random.Generator | None = None,
    profile: bool | None = None,
    output: str | os.PathLike[str] | None = None,
    progress: bool = False,
) -> FitResult:
    """Multistart least squares of records, like ``valveid fit``.

    Parameters
    ----------
    records, valvetrain, config, free, nuisance, fixed
        As :func:`build_problem`.
    starts : int, optional
        Least-squares starts; default the config's ``[fit] starts``, else
        :data:`valveid.defaults.STARTS`.
    rng : int, numpy.random.Generator or None
        Seed of the Latin-hypercube starts; default the config's ``[fit] seed``, else
        :data:`valveid.defaults.SEED`.
    profile : bool, optional
        Compute profile likelihoods; default the config's ``[fit] profile``, else
        :data:`valveid.defaults.PROFILE`.
    output : path, optional
        Write the result here as JSON (record paths relative to it). Finished starts are
        journalled next to it (``<output>.starts.jsonl``) so that a rerun after an interruption
        continues; the journal is removed once the result is written.
    progress : bool
        Show a progress bar over the starts.

    Returns
    -------
    FitResult

    Examples
    --------
    >>> result = valveid.fit(["rec_1600.csv", "rec_3000.csv"], free=["alpha", "beta"])
    ... # doctest: +SKIP
    >>> valveid.sample(result, "posterior.h5")  # doctest: +SKIP
    """
    journal = None if output is None else Path(f"{output}.starts.jsonl")
    vt = valvetrain if valvetrain is not None else Valvetrain.default()
    check_outputs(
        [(output, "fit result"), (journal, "start journal")],
        [
            *(f for r in records if not isinstance(r, Record) for f in record_files(r)),
            (_config_file(config), "identification config"),
            *vt.input_files,
        ],
    )
    config = read_fit_config(config)
    problem = build_problem(records, vt, config, free=free, nuisance=nuisance, fixed=fixed)
    result = minimize(
        problem,
        starts=resolve(starts, config.starts, defaults.STARTS),
        rng=resolve(rng, config.seed, defaults.SEED),
        profile=resolve(profile, config.profile, defaults.PROFILE),
        progress=progress,
        journal=journal,
    )
    check_solved(result, problem, journal)
    if output is not None:
        result.to_json(output)
        journal.unlink(missing_ok=True)
    return result


def check_solved(result: FitResult, problem: Problem, journal: Path | None) -> None:
    """Refuse a fit none of whose starts could be solved: its numbers are a solver failure's,
    not an estimate (the start journal, of failed starts only, is removed).

    Raises
    ------
    SolverError
        Naming the records' camshaft speeds and the first start's failure.
    """
    chi2 = [s["chi_square"] for s in result.starts]
    if any(c is not None and math.isfinite(c) for c in chi2):
        return
    if journal is not None:
        journal.unlink(missing_ok=True)
    speeds = ", ".join(f"{r.cam_rpm:g}" for r in problem.records)
    raise SolverError(
        f"no least-squares start could be solved for the records at camshaft {speeds} rev/min "
        f"({result.starts[0]['message']}); check the records' speeds and the [noise] sigmas",
        "failed",
    )


def start_and_scale(
    fit: FitResult, problem: Problem, ensembles: int = defaults.ENSEMBLES
) -> tuple[np.ndarray, np.ndarray]:
    """Centres and spread of the first walkers of a chain: overdispersed, from the fit.

    Centres: the distinct end points of the multistart least squares whose chi-square is within
    :data:`START_DELTA_CHI2` of the best (best first; distinct: apart by more than 0.1 % of a
    box in some parameter), one per ensemble, the best again where there are fewer. Spread:
    the Wald covariance inflated :data:`OVERDISPERSION` times in standard deviation; a
    parameter without a standard error (at a bound, or none computed) or with one wider than
    its box spreads over its whole box, uncorrelated.

    Returns
    -------
    centres : numpy.ndarray
        ``(ensembles, k)``.
    cov : numpy.ndarray
        ``(k, k)`` covariance of the values.
    """
    names = problem.names
    k = problem.k
    best = np.array([fit.values[n] for n in names], dtype=float)
    box = problem.scales.box(problem.bounds)
    width_u = box[:, 1] - box[:, 0]
    ends = sorted(
        (s for s in fit.starts if s["chi_square"] is not None and np.isfinite(s["chi_square"])),
        key=lambda s: s["chi_square"],
    )
    limit = min(s["chi_square"] for s in ends) + START_DELTA_CHI2 if ends else np.inf
    centres = [best]
    for s in ends:
        x = np.array([s["value"][n] for n in names], dtype=float)
        inside = np.all((x >= problem.bounds[:, 0]) & (x <= problem.bounds[:, 1]))
        u = problem.scales.to_internal(x)
        apart = all(
            np.any(np.abs(u - problem.scales.to_internal(c)) > 1e-3 * width_u) for c in centres
        )
        if s["chi_square"] <= limit and inside and apart and len(centres) < ensembles:
            centres.append(x)
    centres += [best] * (ensembles - len(centres))
    se = np.array([fit.stderr.get(n, np.nan) for n in names], dtype=float)
    corr = np.array(fit.correlation, dtype=float) if fit.correlation else np.eye(k)
    d = problem.scales.spread(best, np.ones(k))  # d coordinate / d value
    sd_u = OVERDISPERSION * se * d
    wald = np.isfinite(sd_u) & (sd_u > 0) & (sd_u < width_u)
    sd_u = np.where(wald, sd_u, width_u)
    corr = np.where(np.outer(wald, wald) & np.isfinite(corr), corr, np.eye(k))
    cov_u = corr * np.outer(sd_u, sd_u)
    eig, vec = np.linalg.eigh(0.5 * (cov_u + cov_u.T))  # a valid covariance, whatever corr is
    cov_u = (vec * np.maximum(eig, 1e-12 * np.max(eig))) @ vec.T
    return np.array(centres), cov_u / np.outer(d, d)


def sampling_start(
    fit: FitResult, fitted: Problem, ensembles: int = defaults.ENSEMBLES
) -> tuple[Problem, np.ndarray, np.ndarray]:
    """What a chain of a fit samples and where its walkers start: :meth:`Problem.for_sampling`
    of the fitted problem at the best estimate and its standard errors (warm starts), and
    :func:`start_and_scale`."""
    start, scale = start_and_scale(fit, fitted, ensembles)
    stderr = [fit.stderr.get(n, np.nan) for n in fitted.names]
    return fitted.for_sampling(start[0], stderr), start, scale


def sample(
    fit: FitResult | str | os.PathLike[str],
    path: str | os.PathLike[str],
    *,
    config: Config = None,
    walkers: int | None = None,
    ensembles: int | None = None,
    max_steps: int | None = None,
    check_every: int | None = None,
    moves: str | None = None,
    rng: int | np.random.Generator | None = None,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = False,
) -> SamplingResult:
    """MCMC from a fit result into an HDF5 checkpoint (resumable), like ``valveid sample``.

    The chain samples :meth:`Problem.for_sampling` of the fitted problem (warm starts at the
    optimum), its ensembles started overdispersed around the least-squares end points
    (:func:`start_and_scale`). The fit result is
    stored with the chain, its record paths relative to the chain's folder, so the posterior
    file (with the records beside it, as they were) is enough to rebuild the problem for
    predictions and reports, also after the folder moves.

    Parameters
    ----------
    fit : FitResult or path
        A fit result, or its JSON file.
    path : path
        The checkpoint (:mod:`valveid.identification.checkpoint`).
    config : FitConfig or path, optional
        Its ``[sample]`` section gives the settings not given here.
    walkers, ensembles, max_steps, check_every, moves : optional
        As :func:`valveid.identification.mcmc.run_mcmc`; default the config's ``[sample]``
        values, else :mod:`valveid.defaults` (walkers: ``2 k + 2`` per ensemble). A resumed
        chain keeps its stored walkers, ensembles, moves and check interval (a different
        number of walkers or ensembles, or other moves, is an error).
    rng : int, numpy.random.Generator or None
        Seed of a new chain; default the config's ``[sample] seed``, else
        :data:`valveid.defaults.SEED`.
    resume, overwrite, progress : bool
        As :func:`valveid.identification.mcmc.run_mcmc`.

    Returns
    -------
    SamplingResult

    Raises
    ------
    OutputFileError
        If ``path`` (or its snapshot or lock file) is the fit result, the config or a record.
    InputFileError
        If another process is sampling into ``path`` (:func:`~valveid.identification.mcmc.
        run_mcmc` holds its lock).
    """
    settings = read_fit_config(config).sample
    fit_file = None if isinstance(fit, FitResult) else Path(fit)
    if fit_file is not None:
        fit = FitResult.from_json(fit_file.resolve())
    check_outputs(
        [
            (path, "posterior"),
            (snapshot_path(Path(path)), "posterior's snapshot"),
            (lock_path(path), "posterior's lock file"),
        ],
        [
            (fit_file, "fit result"),
            (_config_file(config), "identification config"),
            *fit.input_files(),
        ],
    )
    fitted = fit.problem(fit.base_dir)
    n_ens = resolve(ensembles, settings.ensembles, defaults.ENSEMBLES)
    problem, start, scale = sampling_start(fit, fitted, n_ens)
    definition: dict[str, Any] = fit.to_dict()
    definition["problem"] = problem.to_dict(Path(path).resolve().parent)
    return run_mcmc(
        problem,
        None if resume else start,
        None if resume else scale,
        path=Path(path),
        walkers=resolve(walkers, settings.walkers, None if resume else defaults.WALKERS),
        ensembles=resolve(ensembles, settings.ensembles, None if resume else defaults.ENSEMBLES),
        max_steps=resolve(max_steps, settings.max_steps, defaults.MAX_STEPS),
        check_every=resolve(check_every, settings.check_every, defaults.CHECK_EVERY),
        moves=resolve(moves, settings.moves, None if resume else defaults.MOVES),
        rng=resolve(rng, settings.seed, defaults.SEED),
        resume=resume,
        overwrite=overwrite,
        definition=json.dumps(definition),
        progress=progress,
    )


def report(
    posterior: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    draws: int = defaults.REPORT_DRAWS,
    sweep_draws: int = defaults.REPORT_SWEEP_DRAWS,
    sweep_speeds_cam_rpm: np.ndarray | None = None,
    reference_cam_rpm: float | None = None,
    rng: int | np.random.Generator | None = defaults.SEED,
    progress: Callable[[str], None] | None = None,
    assessment: Mapping[str, Any] | None = None,
) -> dict[str, Path]:
    """The identification report of a posterior: ``report.html``, ``report.pdf``,
    ``summary.json`` (and their manifest) in ``out_dir`` (like ``valveid report``).

    Parameters
    ----------
    posterior : path
        The MCMC checkpoint.
    out_dir : path
        Created if missing.
    draws, sweep_draws, sweep_speeds_cam_rpm, reference_cam_rpm, rng, progress, assessment
        As :func:`valveid.identification.report_data.build_report_data`.

    Returns
    -------
    dict of str to pathlib.Path
        ``html``, ``pdf``, ``summary`` and ``manifest``
        (:func:`valveid.reporting.report.write_report`).
    """
    from valveid.identification.report_data import build_report_data
    from valveid.reporting.report import MANIFEST, REPORT_FILES, write_report

    check_outputs(
        [(Path(out_dir) / name, name) for name in (*REPORT_FILES, MANIFEST)],
        Posterior.load(posterior).input_files(),
    )
    data = build_report_data(
        posterior,
        n_draws=draws,
        sweep_draws=sweep_draws,
        sweep_speeds_cam_rpm=sweep_speeds_cam_rpm,
        reference_cam_rpm=reference_cam_rpm,
        rng=rng,
        progress=progress,
        assessment=assessment,
    )
    return write_report(data, out_dir)


def export_arviz(
    posterior: Posterior | str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    predictive_draws: int = defaults.PREDICTIVE_DRAWS,
    rng: int | np.random.Generator | None = defaults.SEED,
) -> Path:
    """A posterior as ArviZ netCDF, with replicated records as its posterior predictive.

    Parameters
    ----------
    posterior : Posterior or path
        The posterior, or its MCMC checkpoint.
    output : path
        The ``.nc`` file, written atomically.
    predictive_draws : int
        Posterior samples (the last steps of every walker) re-simulated for the
        ``posterior_predictive`` group (:func:`valveid.identification.predict.replicate_walkers`);
        0 leaves the group (and ``observed_data``) out.
    rng : int, numpy.random.Generator or None
        Seed of the measurement noise added to the replicated records.

    Returns
    -------
    pathlib.Path
    """
    from valveid.identification.predict import replicate_walkers
    from valveid.io.arviz_export import from_posterior, write_netcdf

    post = posterior if isinstance(posterior, Posterior) else Posterior.load(posterior)
    check_outputs([(output, "ArviZ file")], post.input_files())
    predictive, observed = replicate_walkers(post, predictive_draws, rng=rng)
    return write_netcdf(
        from_posterior(post, posterior_predictive=predictive, observed=observed), output
    )
