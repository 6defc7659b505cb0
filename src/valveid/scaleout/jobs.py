"""Batches of fits and posterior-predictive sweeps, run on any :class:`Executor`.

Each job is a module-level function of paths and plain values: the worker reads the records
or the posterior itself and builds its own valve train and problem, so nothing large or
unpicklable crosses the process boundary, and a Dask worker on another machine only needs the
files under the same paths.

Determinism. A group's least-squares seed is :func:`job_seed` of the base seed and the group's
name, so a group gets the same seed whatever the executor, the worker count, the order of the
groups or which other groups are in the batch. A posterior's draws use the base seed itself,
exactly as ``valveid predict --seed``; a sweep split into chunks of draws is reassembled in
draw order, so the table equals :func:`valveid.identification.predict.predict_sweep` on the
same draws.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from valveid import defaults, seeding
from valveid.errors import ConfigError, ValveidError
from valveid.scaleout.executor import Executor, make_executor
from valveid.scaleout.grouping import safe_name

if TYPE_CHECKING:
    from valveid.identification.predict import NoFollow

__all__ = ["GroupFit", "SweepPrediction", "fit_many", "job_seed", "predict_sweep_many"]

logger = logging.getLogger(__name__)

INDEX_FILE = "fit_many.json"


def job_seed(base_seed: int, name: str) -> int:
    """The seed of job ``name``: a :class:`numpy.random.SeedSequence` child of ``base_seed``.

    The child is the one ``SeedSequence(base_seed).spawn`` would give at a spawn key taken from
    the SHA-256 of the name instead of the job's position, so it depends on nothing but the
    base seed and the name.

    Examples
    --------
    >>> job_seed(0, "cyl1") == job_seed(0, "cyl1") != job_seed(0, "cyl2")
    True
    """
    if isinstance(base_seed, bool) or not isinstance(base_seed, (int, np.integer)) or base_seed < 0:
        raise ConfigError(f"the base seed must be a non-negative integer, got {base_seed!r}")
    key = int.from_bytes(hashlib.sha256(name.encode("utf-8")).digest()[:8], "little")
    child = np.random.SeedSequence(int(base_seed), spawn_key=(key,))
    return int(child.generate_state(1, dtype=np.uint32)[0])


# --------------------------------------------------------------------------------------------
# fits
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GroupFit:
    """Outcome of one group's fit.

    Attributes
    ----------
    name : str
        Group name (the output file is ``<safe name>.json``).
    records : tuple of str
        Its record files.
    seed : int
        The least-squares seed used (:func:`job_seed`).
    path : pathlib.Path
        The fit result JSON (written only when ``error`` is None).
    success : bool
        The optimiser's success flag; False when the job failed.
    message : str
        The optimiser's message, or the error.
    chi_square : float
    values : dict of str to float
        Fitted values by parameter name.
    error : str or None
        ``"<ErrorType>: <message>"`` when the job raised a valveid or file error.
    wall_s : float
        Seconds the job took in its worker.
    """

    name: str
    records: tuple[str, ...]
    seed: int
    path: Path
    success: bool
    message: str
    chi_square: float = float("nan")
    values: dict[str, float] = field(default_factory=dict)
    error: str | None = None
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (as in ``fit_many.json``)."""
        chi2 = self.chi_square if np.isfinite(self.chi_square) else None
        return {
            "name": self.name,
            "records": list(self.records),
            "seed": self.seed,
            "path": self.path.name,
            "success": self.success,
            "message": self.message,
            "chi_square": chi2,
            "values": self.values,
            "error": self.error,
        }


def _fit_group(
    name: str,
    records: Sequence[str],
    out_path: str,
    seed: int,
    *,
    valvetrain_file: str | None,
    cam_file: str | None,
    free: Sequence[str] | None,
    starts: int | None,
    nuisance: bool | None,
    profile: bool | None,
    config_file: str | None,
    fixed: Mapping[str, float] | None,
) -> GroupFit:
    """One group's fit, as ``valveid fit`` does it (runs in a worker)."""
    t0 = time.perf_counter()
    from valveid import pipeline
    from valveid.valvetrain import Valvetrain

    try:
        vt = (
            Valvetrain.default()
            if valvetrain_file is None
            else Valvetrain.from_toml(valvetrain_file)
        )
        if cam_file is not None:
            vt = vt.with_cam(cam_file)
        result = pipeline.fit(
            list(records),
            valvetrain=vt,
            config=config_file,
            free=free,
            nuisance=nuisance,
            fixed=dict(fixed or {}),
            starts=starts,
            rng=seed,
            profile=profile,
            output=out_path,
        )
    except (ValveidError, OSError) as exc:
        return GroupFit(
            name,
            tuple(records),
            seed,
            Path(out_path),
            False,
            str(exc),
            error=f"{type(exc).__name__}: {exc}",
            wall_s=time.perf_counter() - t0,
        )
    return GroupFit(
        name,
        tuple(records),
        seed,
        Path(out_path),
        bool(result.success),
        result.message,
        float(result.chi_square),
        dict(result.values),
        wall_s=time.perf_counter() - t0,
    )


def _named_groups(
    record_groups: Sequence[Sequence[str | os.PathLike[str]]]
    | Mapping[str, Sequence[str | os.PathLike[str]]],
) -> list[tuple[str, list[str]]]:
    if isinstance(record_groups, Mapping):
        items = [(str(k), list(v)) for k, v in record_groups.items()]
    else:
        items = [(f"group{i:03d}", list(v)) for i, v in enumerate(record_groups)]
    if not items:
        raise ConfigError("fit_many needs at least one group of records")
    out, seen = [], {}
    for name, paths in items:
        if not paths:
            raise ConfigError(f"group {name!r} has no record files")
        if f"{safe_name(name)}.json".casefold() == INDEX_FILE.casefold():
            raise ConfigError(
                f"group {name!r} would be written to {INDEX_FILE}, the index of all groups; "
                "rename the group (its subfolder or metadata value)"
            )
        other = seen.setdefault(safe_name(name), name)
        if other != name:
            raise ConfigError(
                f"groups {other!r} and {name!r} both give the output name "
                f"{safe_name(name)!r}.json; rename one"
            )
        out.append((name, [str(Path(p).resolve()) for p in paths]))
    return out


def fit_many(
    record_groups: Sequence[Sequence[str | os.PathLike[str]]]
    | Mapping[str, Sequence[str | os.PathLike[str]]],
    *,
    out_dir: str | os.PathLike[str],
    valvetrain_file: str | os.PathLike[str] | None = None,
    cam_file: str | os.PathLike[str] | None = None,
    free: Sequence[str] | None = None,
    starts: int | None = None,
    rng: int | np.random.Generator | None = None,
    nuisance: bool | None = None,
    profile: bool | None = False,
    config_file: str | os.PathLike[str] | None = None,
    fixed: Mapping[str, float] | None = None,
    executor: Executor | None = None,
) -> list[GroupFit]:
    """Fit each group of records on its own, in parallel; one fit JSON per group.

    Parameters
    ----------
    record_groups : sequence of sequences of paths, or mapping of name to paths
        One group per engine, cylinder or valve (:func:`~valveid.scaleout.group_records`
        gives the mapping form). A plain sequence names its groups ``group000``, ...
    out_dir : path
        Created if missing. Gets ``<group>.json`` (a ``valveid fit`` result, readable by
        ``valveid sample``) per group and ``fit_many.json``, the index of all groups.
    valvetrain_file, cam_file : path, optional
        As ``valveid fit --valvetrain/--cam``; default the built-in valve train.
    free : sequence of str, optional
        Free parameters (default as ``valveid fit``).
    starts : int, optional
        Least-squares starts per group; default the config's ``[fit] starts``, else
        :data:`valveid.defaults.STARTS`.
    rng : int, numpy.random.Generator or None
        Base seed; group ``name`` uses ``job_seed(base, name)``. Default the config's ``[fit]
        seed``, else :data:`valveid.defaults.SEED`; a Generator draws the base seed.
    profile : bool or None, default False
        Compute profile likelihoods; ``None`` takes the config's ``[fit] profile``, else
        :data:`valveid.defaults.PROFILE` (what ``valveid fit-many`` does).
    nuisance, config_file, fixed
        As ``valveid fit --nuisance``, ``--config``, ``--set`` (``fixed`` must be checked
        values, e.g. from ``parse_overrides``).
    executor : Executor, optional
        Where to run; default a local process pool (:func:`make_executor`), closed after.

    Returns
    -------
    list of GroupFit
        In the order of ``record_groups``. A group whose records or settings are invalid gets
        ``error`` set (the other groups still run); check ``error`` and ``success``.

    Raises
    ------
    ConfigError
        No groups, an empty group, colliding group names, a group named after the index
        (``fit_many``), or invalid options.
    """
    from valveid.identification.fit_file import read_fit_config, resolve

    groups = _named_groups(record_groups)
    config = read_fit_config(config_file)
    starts = resolve(starts, config.starts, defaults.STARTS)
    if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
        raise ConfigError(f"starts must be a whole number >= 1, got {starts!r}")
    if isinstance(rng, np.random.Generator):
        rng = int(rng.integers(2**32))
    seed = resolve(rng, config.seed, defaults.SEED)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    options = dict(
        valvetrain_file=None if valvetrain_file is None else str(Path(valvetrain_file).resolve()),
        cam_file=None if cam_file is None else str(Path(cam_file).resolve()),
        free=None if free is None else list(free),
        starts=int(starts),
        nuisance=nuisance,
        profile=resolve(profile, config.profile, defaults.PROFILE),
        config_file=None if config_file is None else str(Path(config_file).resolve()),
        fixed=dict(fixed or {}),
    )
    own = executor is None
    ex = make_executor() if own else executor
    try:
        futures = [
            ex.submit(
                _fit_group,
                name,
                paths,
                str((out / f"{safe_name(name)}.json").resolve()),
                job_seed(seed, name),
                **options,
            )
            for name, paths in groups
        ]
        results = [f.result() for f in futures]
    finally:
        if own:
            ex.close()
    from valveid.io.atomic import atomic_write_text

    index = {
        "format": "valveid-fit-many/1",
        "seed": int(seed),
        "groups": [r.to_dict() for r in results],
    }
    atomic_write_text(out / INDEX_FILE, json.dumps(index, indent=2) + "\n")
    for r in results:
        if r.error:
            logger.warning("group %s failed: %s", r.name, r.error)
    return results


# --------------------------------------------------------------------------------------------
# posterior-predictive sweeps
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepPrediction:
    """A posterior-predictive speed sweep of one posterior.

    Attributes
    ----------
    posterior : pathlib.Path
    table : pandas.DataFrame
        As :func:`valveid.identification.predict.predict_sweep`: per speed the jump
        probability, quantiles of the no-follow margin, seating velocity and peak lift.
    no_follow : NoFollow
        No-follow camshaft speed of each draw, censored by the sweep
        (:class:`valveid.identification.predict.NoFollow`).
    seed : int
    draws : int
        Draws used (at most the posterior's samples).
    """

    posterior: Path
    table: pd.DataFrame
    no_follow: NoFollow
    seed: int
    draws: int

    def to_pandas(self) -> pd.DataFrame:
        """The per-speed table (:attr:`table`)."""
        return self.table


def _sweep_chunk(
    posterior: str,
    speeds: Sequence[float],
    n_draws: int,
    seed: int,
    resolution_rpm: float,
    chunk: int,
    n_chunks: int,
) -> tuple[list[list[dict[str, Any]]], NoFollow, int]:
    """Per-speed summaries and no-follow speeds of one chunk of a posterior's draws."""
    from valveid.identification.posterior import Posterior
    from valveid.identification.predict import (
        first_no_follow,
        no_follow_by_bisection,
        physical_sets,
        summarize_draws,
    )

    post = Posterior.load(posterior)
    problem = post.problem()
    draws = post.draws(min(n_draws, len(post.samples)), rng=seed)
    mine = np.array_split(np.arange(len(draws)), n_chunks)[chunk]
    sets = physical_sets(post.names, draws[mine], problem.fixed)
    vt = problem.valvetrain
    speeds = np.asarray(speeds, dtype=float)
    rows = [summarize_draws(vt, sets, speed) if sets else [] for speed in speeds]
    no_follow = no_follow_by_bisection(vt, sets, speeds, first_no_follow(rows), resolution_rpm)
    return rows, no_follow, len(draws)


def _sweep_table(speeds: np.ndarray, per_speed: list[list[dict[str, Any]]]) -> pd.DataFrame:
    """The table of ``predict_sweep`` from every draw's summary at each speed."""
    from valveid.identification.predict import sweep_row

    return pd.DataFrame(
        [sweep_row(speed, summ) for speed, summ in zip(speeds, per_speed, strict=True)]
    )


def predict_sweep_many(
    posterior_paths: Sequence[str | os.PathLike[str]],
    speeds: Sequence[float],
    *,
    draws: int = defaults.PREDICT_DRAWS,
    rng: int | np.random.Generator | None = defaults.SEED,
    resolution_rpm: float = defaults.RESOLUTION_RPM,
    chunks: int = 1,
    executor: Executor | None = None,
    out_dir: str | os.PathLike[str] | None = None,
) -> list[SweepPrediction]:
    """Posterior-predictive sweeps of several posteriors (or one, split into draw chunks).

    Parameters
    ----------
    posterior_paths : sequence of paths
        MCMC checkpoints written by ``valveid sample``.
    speeds : sequence of float
        Camshaft speeds, rev/min, increasing.
    draws : int
        Posterior draws per posterior (at most its samples), drawn with ``rng`` as
        ``valveid predict --draws --seed`` does.
    rng : int, numpy.random.Generator or None
        Seed of the draws (a Generator or ``None`` draws one, recorded in each result).
    resolution_rpm : float
        Bisection resolution of each draw's no-follow speed.
    chunks : int
        Split each posterior's draws into this many jobs (to spread one posterior over
        several workers); the result does not depend on it.
    executor : Executor, optional
        Default a local process pool, closed after.
    out_dir : path, optional
        If given, each table is also written (atomically) to ``<posterior stem>_sweep.csv``.

    Returns
    -------
    list of SweepPrediction
        In the order of ``posterior_paths``.

    Raises
    ------
    ConfigError
        Bad options, or a posterior without a fit result.
    InputFileError, MissingFileError
        A posterior cannot be read (raised from the worker).
    """
    if not posterior_paths:
        raise ConfigError("predict_sweep_many needs at least one posterior")
    grid = np.asarray(speeds, dtype=float)
    if (
        grid.ndim != 1
        or grid.size == 0
        or not np.all(np.isfinite(grid))
        or np.any(grid <= 0)
        or np.any(np.diff(grid) <= 0)
    ):
        raise ConfigError(
            "speeds must be positive, finite and strictly increasing camshaft rev/min"
        )
    for name, value in (("draws", draws), ("chunks", chunks)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"{name} must be a whole number >= 1, got {value!r}")
    if not resolution_rpm > 0:
        raise ConfigError(f"resolution_rpm must be positive, got {resolution_rpm!r}")
    seed = seeding.generator(rng, record_fresh=True)[1]
    if seed is None:  # a Generator: one seed from it serves every chunk
        seed = int(rng.integers(2**32))
    paths = [str(Path(p).resolve()) for p in posterior_paths]
    own = executor is None
    ex = make_executor() if own else executor
    try:
        futures = [
            [
                ex.submit(
                    _sweep_chunk,
                    p,
                    grid.tolist(),
                    int(draws),
                    int(seed),
                    float(resolution_rpm),
                    c,
                    int(chunks),
                )
                for c in range(chunks)
            ]
            for p in paths
        ]
        parts = [[f.result() for f in fs] for fs in futures]
    finally:
        if own:
            ex.close()
    out = []
    for p, chunk_results in zip(paths, parts, strict=True):
        per_speed = [[s for rows, _, _ in chunk_results for s in rows[k]] for k in range(grid.size)]
        from valveid.identification.predict import NoFollow

        no_follow = NoFollow.concat([nf for _, nf, _ in chunk_results])
        out.append(
            SweepPrediction(
                Path(p), _sweep_table(grid, per_speed), no_follow, int(seed), chunk_results[0][2]
            )
        )
    if out_dir is not None:
        from valveid.io.atomic import atomic_write_text

        folder = Path(out_dir)
        folder.mkdir(parents=True, exist_ok=True)
        for pred in out:
            atomic_write_text(
                folder / f"{pred.posterior.stem}_sweep.csv", pred.table.to_csv(index=False)
            )
    return out
