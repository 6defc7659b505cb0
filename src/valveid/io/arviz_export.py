"""Export an emcee chain (and posterior predictive draws) to ArviZ, and to netCDF.

emcee stores samples as ``(steps, walkers, k)``; ArviZ wants ``(chain, draw, ...)``, so each
walker becomes a chain and each step a draw. Works with ArviZ 0.x (``InferenceData``) and
ArviZ 1.x (``arviz_base.from_dict`` returning an ``xarray.DataTree``); both write netCDF,
here atomically (:func:`valveid.io.atomic.atomic_path`).
ArviZ is optional: ``pip install valveid[arviz]``.

Examples
--------
>>> import numpy as np
>>> chain = np.zeros((100, 8, 2)); lp = np.zeros((100, 8))
>>> idata = to_inference_data(chain, ["k_valve", "c_valve"], lp)  # doctest: +SKIP
>>> write_netcdf(idata, "posterior.nc")                            # doctest: +SKIP
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from valveid.errors import ConfigError, ValveidError
from valveid.io.atomic import atomic_path

__all__ = [
    "ArvizDependencyError",
    "from_posterior",
    "read_netcdf",
    "to_inference_data",
    "write_netcdf",
]

logger = logging.getLogger(__name__)


class ArvizDependencyError(ValveidError, ImportError):
    """ArviZ (or its netCDF engine) is not installed."""

    def __init__(self, what: str = "exporting to ArviZ") -> None:
        super().__init__(
            f"{what} needs arviz and h5netcdf, which are not installed: pip install valveid[arviz]"
        )


def _arviz() -> tuple[Any, bool]:
    """The ``from_dict`` provider and whether it takes a dict of groups (ArviZ 1.x)."""
    try:
        import arviz_base  # ArviZ 1.x

        return arviz_base, True
    except ImportError:
        pass
    try:
        import arviz
    except ImportError as exc:
        raise ArvizDependencyError() from exc
    major = int(str(arviz.__version__).split(".")[0])
    return arviz, major >= 1


def to_inference_data(
    chain: np.ndarray,
    names: Sequence[str],
    log_prob: np.ndarray,
    *,
    posterior_predictive: Mapping[str, np.ndarray] | None = None,
    observed: Mapping[str, np.ndarray] | None = None,
    coords: Mapping[str, Any] | None = None,
    attrs: Mapping[str, Any] | None = None,
) -> Any:
    """Build an ArviZ object from an emcee chain.

    Parameters
    ----------
    chain : numpy.ndarray
        Shape ``(steps, walkers, k)``, emcee's ``get_chain()`` layout.
    names : list of str
        The ``k`` parameter names; each becomes a posterior variable of shape
        ``(chain=walkers, draw=steps)``.
    log_prob : numpy.ndarray
        Shape ``(steps, walkers)``; stored as ``sample_stats.lp``.
    posterior_predictive : dict of str to numpy.ndarray, optional
        Name -> ``(draws, walkers, n_points)``: predicted channels, dims
        ``(chain, draw, <name>_dim_0)`` unless ``coords`` names a dim ``<name>_point``.
    observed : dict of str to numpy.ndarray, optional
        Name -> ``(n_points,)`` measured values (``observed_data``), on the same point dim
        as the prediction of the same name.
    coords : dict, optional
        Coordinate values; a key ``"<name>_point"`` (e.g. ``"valve_lift_mm_point"``, the cam
        angles) labels the point dim of that channel.
    attrs : dict, optional
        Global attributes (strings, numbers), e.g. the valveid version and record paths.

    Returns
    -------
    arviz.InferenceData or xarray.DataTree
        By ArviZ version (0.x or 1.x).

    Raises
    ------
    ConfigError
        For shapes that do not agree (the message gives them) or duplicate names.
    ArvizDependencyError
        If ArviZ is not installed.
    """
    chain = np.asarray(chain, dtype=float)
    log_prob = np.asarray(log_prob, dtype=float)
    names = list(names)
    if chain.ndim != 3:
        raise ConfigError(f"chain has shape {chain.shape}; expected (steps, walkers, k)")
    steps, walkers, k = chain.shape
    if len(names) != k:
        raise ConfigError(
            f"{len(names)} names for {k} parameters in the chain; expected one name per parameter"
        )
    if len(set(names)) != len(names):
        raise ConfigError(f"parameter names repeat: {names}")
    if log_prob.shape != (steps, walkers):
        raise ConfigError(
            f"log_prob has shape {log_prob.shape}; expected {(steps, walkers)} (steps, walkers)"
        )
    posterior = {name: chain[:, :, j].T for j, name in enumerate(names)}
    sample_stats = {"lp": log_prob.T}
    coords = dict(coords or {})
    dims: dict[str, list[str]] = {}
    predictive = {}
    for name, draws in (posterior_predictive or {}).items():
        draws = np.asarray(draws, dtype=float)
        if draws.ndim != 3 or draws.shape[1] != walkers:
            raise ConfigError(
                f"posterior_predictive[{name!r}] has shape {draws.shape}; "
                f"expected (draws, {walkers} walkers, n_points)"
            )
        predictive[name] = np.swapaxes(draws, 0, 1)
        dims[name] = [_point_dim(name, coords, draws.shape[2])]
    observed_data = {}
    for name, values in (observed or {}).items():
        values = np.asarray(values, dtype=float)
        if values.ndim != 1:
            raise ConfigError(f"observed[{name!r}] has shape {values.shape}; expected (n_points,)")
        if name in predictive and predictive[name].shape[2] != values.size:
            raise ConfigError(
                f"observed[{name!r}] has {values.size} points but its posterior "
                f"predictive has {predictive[name].shape[2]}"
            )
        observed_data[name] = values
        dims.setdefault(name, [_point_dim(name, coords, values.size)])
    attrs = {
        key: (value if isinstance(value, int | float | str) else str(value))
        for key, value in (attrs or {}).items()
    }
    attrs.setdefault("valveid_layout", "chain = emcee walker, draw = emcee step")
    provider, groups_first = _arviz()
    groups = {"posterior": posterior, "sample_stats": sample_stats}
    if predictive:
        groups["posterior_predictive"] = predictive
    if observed_data:
        groups["observed_data"] = observed_data
    used = {d for ds in dims.values() for d in ds}
    coords = {key: np.asarray(value) for key, value in coords.items() if key in used}
    if groups_first:
        obj = provider.from_dict(groups, coords=coords or None, dims=dims or None)
        obj.attrs.update(attrs)
    else:
        obj = provider.from_dict(**groups, coords=coords or None, dims=dims or None)
    for group in groups:  # the same attributes on every group (ArviZ versions differ here)
        obj[group].attrs.update(attrs)
    return obj


def from_posterior(
    posterior: Any,
    *,
    posterior_predictive: Mapping[str, np.ndarray] | None = None,
    observed: Mapping[str, np.ndarray] | None = None,
    coords: Mapping[str, Any] | None = None,
    attrs: Mapping[str, Any] | None = None,
) -> Any:
    """:func:`to_inference_data` for a loaded posterior (burn-in removed, thinned).

    Parameters
    ----------
    posterior : valveid.identification.posterior.Posterior
        Or any object with ``names``, ``walkers`` (of each ensemble), ``samples`` (flat
        ``(steps * walkers * ensembles, k)`` in emcee's step-major order) and ``log_prob``
        (``(steps * walkers * ensembles,)``), optionally ``ensembles`` (default 1); every
        walker becomes an ArviZ chain. ``path``, ``burn_in``, ``thin``, ``converged``,
        ``seed`` and ``ensembles`` are copied into the attributes when present.
        (Duck-typed so that :mod:`valveid.io` does not import identification.)
    posterior_predictive, observed, coords, attrs
        As :func:`to_inference_data`.
    """
    names = list(posterior.names)
    walkers = int(posterior.walkers) * int(getattr(posterior, "ensembles", 1))
    samples = np.asarray(posterior.samples, dtype=float)
    if samples.ndim != 2 or samples.shape[1] != len(names) or samples.shape[0] % walkers:
        raise ConfigError(
            f"posterior samples have shape {samples.shape}; expected (steps * {walkers} "
            f"walkers, {len(names)} parameters)"
        )
    chain = samples.reshape(-1, walkers, len(names))
    log_prob = np.asarray(posterior.log_prob, dtype=float).reshape(chain.shape[0], walkers)
    facts = {}
    for key in ("path", "burn_in", "thin", "converged", "seed", "ensembles"):
        value = getattr(posterior, key, None)
        if value is not None:
            facts[f"valveid_{key}"] = int(value) if isinstance(value, bool) else value
    return to_inference_data(
        chain,
        names,
        log_prob,
        posterior_predictive=posterior_predictive,
        observed=observed,
        coords=coords,
        attrs={**facts, **(attrs or {})},
    )


def _point_dim(name: str, coords: Mapping[str, Any], size: int) -> str:
    dim = f"{name}_point"
    if dim in coords and np.asarray(coords[dim]).size != size:
        raise ConfigError(
            f"coords[{dim!r}] has {np.asarray(coords[dim]).size} values but "
            f"{name} has {size} points"
        )
    return dim


def write_netcdf(obj: Any, path: str | os.PathLike[str]) -> Path:
    """Write an ArviZ object to netCDF atomically (:func:`valveid.io.atomic.atomic_path`).

    Parameters
    ----------
    obj : arviz.InferenceData or xarray.DataTree
        From :func:`to_inference_data`.
    path : str or os.PathLike
        Destination (``.nc``); its directory must exist. An existing file is replaced only
        once the new one is complete.

    Returns
    -------
    pathlib.Path
    """
    target = Path(path)
    with atomic_path(target) as temp:
        try:
            obj.to_netcdf(temp, engine="h5netcdf")
        except (ValueError, ImportError) as exc:
            if "h5netcdf" not in str(exc):
                raise
            obj.to_netcdf(temp)  # another engine (netCDF4, scipy) where h5netcdf is missing
    logger.info("wrote %s", target)
    return target


def read_netcdf(path: str | os.PathLike[str]) -> Any:
    """Read back a file from :func:`write_netcdf` (``InferenceData`` or ``DataTree``)."""
    provider, groups_first = _arviz()
    if hasattr(provider, "from_netcdf"):
        return provider.from_netcdf(os.fspath(path))
    import xarray as xr  # ArviZ 1.x without from_netcdf: open the tree directly

    return xr.open_datatree(os.fspath(path))
