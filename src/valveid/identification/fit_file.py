"""The identification config file (TOML): what to fit, with which priors, and how to sample.

Sections (all optional; unknown sections and keys are refused with the valid ones listed)::

    [fit]            free = ["alpha", "beta", "c_cam"], starts = 8, seed = 1, profile = true
    [fixed]          c_seat = 600.0                      # registry values held fixed (SI)
    [bounds]         c_cam = [50.0, 800.0]               # search / prior box per free name
    [priors.alpha]   dist = "normal", mu = 0.6, sigma = 0.1
    [noise]          valve_lift_mm = 0.003, kind = "white"   # given sigmas; others estimated
                     # kind = "student_t" (robust to outliers), nu = 4: its degrees of freedom
    [nuisance]       phase = true, offset = true, shared = true
    [sample]         walkers = 12, ensembles = 4, max_steps = 20000, check_every = 200,
                     seed = 1, moves = "de"                  # walkers: of each ensemble
    [models]         spring_masses = [2, 4, 8], discrepancy = "gp", select = "loso"
                     lash_adjuster = ["paper", "hydraulic"]   # [tappet] hla of the candidates
                     cam_error = "auto"      # or "none", or harmonics such as [3, 7]
    [known]          spring_rate = 0.02                  # a measured input: relative sd
    [holdout]        speeds = [3000.0]                   # or auto = true: each speed in turn

``[models]``, ``[known]`` and ``[holdout]`` are read by ``valveid identify``
(:mod:`valveid.pipeline.identify`): the candidate models compared (every combination of the
listed valve-train settings, and the cam-profile error terms tried on the one they select),
the discrepancy of the likelihood, the rule that selects a candidate, measured inputs freed
with a normal prior of the stated relative standard deviation, and the speeds held out to
check predictions.

``[fit]`` is read by ``valveid fit`` (and :func:`valveid.fit`), ``[sample]`` by ``valveid
sample --config`` (and :func:`valveid.sample`); the problem sections are applied by the fit
and stored in its result, so a chain sampled from that result uses them. An option given
explicitly (on the command line or as a keyword) wins over the file, which wins over the
default of :mod:`valveid.defaults` (:func:`resolve`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from valveid import defaults
from valveid.errors import ConfigError, ParameterError, did_you_mean
from valveid.identification.fit_config import NuisanceSettings, true_or_false
from valveid.io.schema import is_number
from valveid.io.toml_file import read_toml
from valveid.limits import COUNTS, MAX_CAM_RPM
from valveid.parameters import HLA_PARAMETERS, cam_error_names

_T = TypeVar("_T")

_KEYS: dict[str, tuple[str, ...] | None] = {
    "fit": ("free", "starts", "seed", "profile"),
    "fixed": None,
    "bounds": None,
    "priors": None,
    "noise": None,
    "nuisance": None,
    "sample": ("walkers", "ensembles", "max_steps", "check_every", "seed", "moves"),
    "models": ("spring_masses", "lash_adjuster", "discrepancy", "select", "cam_error"),
    "known": None,
    "holdout": ("speeds", "auto"),
}
DISCREPANCIES = ("gp", "none")
CAM_ERROR_MODES = ("auto", "none")
SELECTIONS = ("loso", "bic")


def resolve(given: _T | None, configured: _T | None, default: _T) -> _T:
    """The setting to use: the explicit value if given, else the config file's, else the default.

    Examples
    --------
    >>> resolve(None, 4, 8), resolve(2, 4, 8), resolve(None, None, 8)
    (4, 2, 8)
    """
    if given is not None:
        return given
    return configured if configured is not None else default


@dataclass(frozen=True)
class SampleConfig:
    """The ``[sample]`` section: MCMC settings (``None`` where the file does not set them)."""

    walkers: int | None = None
    ensembles: int | None = None
    max_steps: int | None = None
    check_every: int | None = None
    seed: int | None = None
    moves: str | None = None


@dataclass(frozen=True)
class ModelsConfig:
    """The ``[models]`` section (``None`` where the file does not set a key)."""

    spring_masses: tuple[int, ...] | None = None
    discrepancy: str | None = None
    select: str | None = None
    lash_adjuster: tuple[str, ...] | None = None
    #: ``"auto"`` (harmonics the residuals ask for), ``"none"``, or the harmonics themselves.
    cam_error: str | tuple[int, ...] | None = None


@dataclass(frozen=True)
class HoldoutConfig:
    """The ``[holdout]`` section: camshaft speeds held out, or each speed in turn (``auto``)."""

    speeds: tuple[float, ...] = ()
    auto: bool | None = None


@dataclass(frozen=True)
class FitConfig:
    """Parsed identification config (values unchecked beyond structure; the problem checks).

    ``free``, ``starts``, ``seed`` and ``profile`` are the ``[fit]`` section (``None`` where
    the file does not set them), ``sample`` the ``[sample]`` section.
    """

    free: list[str] | None = None
    starts: int | None = None
    seed: int | None = None
    profile: bool | None = None
    fixed: dict[str, float] = field(default_factory=dict)
    bounds: dict[str, list[float]] = field(default_factory=dict)
    priors: dict[str, dict[str, Any]] = field(default_factory=dict)
    noise: dict[str, Any] = field(default_factory=dict)
    nuisance: dict[str, Any] | bool = False
    sample: SampleConfig = field(default_factory=SampleConfig)
    models: ModelsConfig = field(default_factory=ModelsConfig)
    known: dict[str, float] = field(default_factory=dict)
    holdout: HoldoutConfig = field(default_factory=HoldoutConfig)


def _check_keys(source: str, section: str, table: Any, valid: tuple[str, ...] | None) -> dict:
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: [{section}] must be a table")
    if valid is not None:
        for key in table:
            if key not in valid:
                hint = did_you_mean(key, valid)
                raise ConfigError(
                    f"{source}: unknown key '{section}.{key}'{hint}; valid: {', '.join(valid)}"
                )
    return table


def _int(source: str, key: str, value: Any, minimum: int) -> int:
    """An integer key of at least ``minimum`` and within its :data:`valveid.limits.COUNTS`."""
    low, high = COUNTS.get(key.rpartition(".")[2], (minimum, None))
    low = max(low, minimum)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"{source}: '{key}' must be an integer >= {low}, got {value!r}")
    if high is not None and value > high:
        raise ConfigError(f"{source}: '{key}' = {value} is above the limit {high}")
    return value


def parse_fit_config(data: dict[str, Any], source: str = "<config>") -> FitConfig:
    """Check the structure of a parsed identification config."""
    for section in data:
        if section not in _KEYS:
            hint = did_you_mean(section, _KEYS, template="[{}]")
            raise ConfigError(
                f"{source}: unknown section [{section}]{hint}; valid: {', '.join(_KEYS)}"
            )
    tables = {s: _check_keys(source, s, data.get(s, {}), v) for s, v in _KEYS.items()}
    fit, sample = tables["fit"], tables["sample"]
    free = fit.get("free")
    if free is not None and (
        not isinstance(free, list) or not all(isinstance(n, str) for n in free)
    ):
        raise ConfigError(f"{source}: 'fit.free' must be a list of parameter names")
    for name, box in tables["bounds"].items():
        if not (isinstance(box, list) and len(box) == 2 and all(is_number(v) for v in box)):
            raise ConfigError(f"{source}: 'bounds.{name}' must be [lower, upper]")
    for name, value in tables["fixed"].items():
        if not is_number(value):
            raise ConfigError(f"{source}: 'fixed.{name}' must be a number, got {value!r}")
    for name, prior in tables["priors"].items():
        if not isinstance(prior, dict):
            raise ConfigError(
                f"{source}: 'priors.{name}' must be a table such as "
                f'{{dist = "normal", mu = 0.6, sigma = 0.1}}, got {prior!r}'
            )
    nuisance = tables["nuisance"] if tables["nuisance"] else False
    try:
        NuisanceSettings.from_arg(nuisance)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    moves = sample.get("moves")
    if moves is not None and moves not in defaults.MOVE_NAMES:
        raise ConfigError(
            f"{source}: 'sample.moves' = {moves!r}; valid: {', '.join(defaults.MOVE_NAMES)}"
        )
    models, holdout = tables["models"], tables["holdout"]
    masses = models.get("spring_masses")
    if masses is not None:
        if not isinstance(masses, list) or not masses:
            raise ConfigError(f"{source}: 'models.spring_masses' must be a list of integers")
        masses = tuple(_int(source, "models.spring_masses", m, 1) for m in masses)
    variants = models.get("lash_adjuster")
    if variants is not None:
        if (
            not isinstance(variants, list)
            or not variants
            or any(v not in HLA_PARAMETERS for v in variants)
        ):
            raise ConfigError(
                f"{source}: 'models.lash_adjuster' must be a list of lash-adjuster variants "
                f"({', '.join(HLA_PARAMETERS)}), got {variants!r}"
            )
        variants = tuple(dict.fromkeys(variants))
    cam_error = models.get("cam_error")
    if isinstance(cam_error, list):
        try:
            cam_error_names(cam_error)
        except ParameterError as exc:
            raise ConfigError(f"{source}: 'models.cam_error': {exc}") from None
        if not cam_error:
            raise ConfigError(f"{source}: 'models.cam_error' = []; say \"none\" for no terms")
        cam_error = tuple(sorted(set(cam_error)))
    elif cam_error is not None and cam_error not in CAM_ERROR_MODES:
        raise ConfigError(
            f"{source}: 'models.cam_error' = {cam_error!r}; valid: "
            f"{', '.join(CAM_ERROR_MODES)}, or a list of harmonics"
        )
    for key, valid in (("discrepancy", DISCREPANCIES), ("select", SELECTIONS)):
        if key in models and models[key] not in valid:
            raise ConfigError(
                f"{source}: 'models.{key}' = {models[key]!r}; valid: {', '.join(valid)}"
            )
    known = {}
    for name, rel in tables["known"].items():
        if not (is_number(rel) and 0 < rel < 1):
            raise ConfigError(
                f"{source}: 'known.{name}' must be a relative standard deviation in (0, 1), "
                f"got {rel!r}"
            )
        known[name] = float(rel)
    speeds = holdout.get("speeds", [])
    if not isinstance(speeds, list) or not all(
        is_number(v) and 0 < v <= MAX_CAM_RPM for v in speeds
    ):
        raise ConfigError(
            f"{source}: 'holdout.speeds' must be a list of camshaft rpm, each positive and at "
            f"most {MAX_CAM_RPM:g} (valveid.limits)"
        )
    return FitConfig(
        free=free,
        starts=_int(source, "fit.starts", fit["starts"], 1) if "starts" in fit else None,
        seed=_int(source, "fit.seed", fit["seed"], 0) if "seed" in fit else None,
        profile=true_or_false("fit.profile", fit["profile"], source) if "profile" in fit else None,
        fixed=dict(tables["fixed"]),
        bounds={k: list(v) for k, v in tables["bounds"].items()},
        priors={k: dict(v) for k, v in tables["priors"].items()},
        noise=dict(tables["noise"]),
        nuisance=nuisance,
        sample=SampleConfig(
            moves=moves,
            **{
                k: _int(source, f"sample.{k}", v, 0 if k == "seed" else 1)
                for k, v in sample.items()
                if k != "moves"
            },
        ),
        models=ModelsConfig(
            masses,
            models.get("discrepancy"),
            models.get("select"),
            lash_adjuster=variants,
            cam_error=cam_error,
        ),
        known=known,
        holdout=HoldoutConfig(
            tuple(float(v) for v in speeds),
            true_or_false("holdout.auto", holdout["auto"], source) if "auto" in holdout else None,
        ),
    )


def read_fit_config(path: str | Path | FitConfig | None) -> FitConfig:
    """Read and check an identification config file.

    Parameters
    ----------
    path : str, pathlib.Path, FitConfig or None
        The file; a ``FitConfig`` is returned as it is, ``None`` gives the empty config.

    Returns
    -------
    FitConfig

    Raises
    ------
    MissingFileError, InputFileError, ConfigError
        If the file is missing, not TOML, or has unknown or malformed sections and keys.
    """
    if path is None:
        return FitConfig()
    if isinstance(path, FitConfig):
        return path
    data = read_toml(path, "identification config")
    return parse_fit_config(data, str(path))
