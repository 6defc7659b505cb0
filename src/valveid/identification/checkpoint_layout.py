"""The layout of an MCMC checkpoint (``posterior.h5``), checked before anything in it is used.

:mod:`valveid.identification.checkpoint` reads the file; this module says what a readable one
looks like, so that a damaged, hand-edited or crafted file is refused with the file and the
object at fault, never a traceback or a wrong result:

* no soft or external links in the root and the two groups (an external link would make the
  reader open another file, a soft link can loop): HDF5 links are never followed;
* ``mcmc`` attributes ``iteration``, ``nwalkers``, ``ndim`` integers in range, and the random
  state of the last step (``random_state_0..4``) one that numpy accepts; datasets
  ``chain`` ``(steps, walkers, ndim)``, ``log_prob`` ``(steps, walkers)`` and ``accepted``
  ``(walkers,)`` of floating-point numbers;
* ``valveid`` attribute ``names``: a JSON array of distinct, non-empty names, one per
  parameter (statistics are reported by name); ``scales`` one of ``linear``/``log`` each;
  ``check_every`` and ``seed`` integers; the run state (``n_evaluations``, ``n_failures``,
  ``wall_s``, ``converged``, ``message``, ``moves``) of its types; dataset ``bounds``
  ``(ndim, 2)`` floats; ``definition`` a scalar string.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from valveid.errors import InputFileError
from valveid.limits import MAX_CHAIN_STEPS, MAX_WALKERS

__all__ = ["MAX_PARAMETERS", "check_layout", "check_links", "stored_names"]

#: Parameters of a chain (columns of ``chain``); far above any valve-train problem.
MAX_PARAMETERS = 1000
_SCALES = ("linear", "log")


def check_links(f: h5py.File, path: Path, groups: tuple[str, ...]) -> None:
    """Refuse soft and external links at the root and in ``groups`` (not followed).

    Raises
    ------
    InputFileError
        Naming the link and what kind it is.
    """
    for where in ("", *groups):
        group = f[where] if where else f
        if not isinstance(group, h5py.Group):
            continue
        for key in group:
            link = group.get(key, getlink=True)
            if isinstance(link, h5py.ExternalLink):
                raise InputFileError(
                    str(path),
                    f"/{where + '/' if where else ''}{key} is an external link to "
                    f"{link.filename}; valveid does not follow links into other files",
                )
            if isinstance(link, h5py.SoftLink):
                raise InputFileError(
                    str(path),
                    f"/{where + '/' if where else ''}{key} is a soft link; a valveid "
                    "checkpoint has none (links are not followed)",
                )


def _integer(path: Path, where: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InputFileError(str(path), f"{where} is {value!r}; expected an integer")
    if not low <= int(value) <= high:
        raise InputFileError(str(path), f"{where} = {int(value)}; expected {low} to {high}")
    return int(value)


def _dataset(path: Path, group: h5py.Group, name: str, shape: tuple[int | None, ...]) -> None:
    where = f"/{group.name.strip('/')}/{name}"
    obj = group.get(name)
    if not isinstance(obj, h5py.Dataset):
        raise InputFileError(str(path), f"{where} is missing or not a dataset")
    if obj.dtype.kind != "f":
        raise InputFileError(
            str(path), f"{where} holds {obj.dtype} values; expected floating-point numbers"
        )
    if len(obj.shape) != len(shape) or any(
        want is not None and got != want for got, want in zip(obj.shape, shape, strict=True)
    ):
        wanted = "(" + ", ".join("any" if w is None else str(w) for w in shape) + ")"
        raise InputFileError(str(path), f"{where} has shape {obj.shape}; expected {wanted}")


def _text_attr(attrs: Mapping[str, Any], key: str) -> Any:
    value = attrs[key]
    if isinstance(value, bytes):
        value = value.decode("utf-8", errors="replace")
    return value


def stored_names(path: Path, attrs: Mapping[str, Any], key: str, ndim: int) -> tuple[str, ...]:
    """The JSON array of names in attribute ``key``, checked: strings, distinct, ``ndim``."""
    where = f"/valveid attribute {key!r}"
    raw = _text_attr(attrs, key)
    try:
        value = json.loads(raw) if isinstance(raw, str) else None
    except ValueError:
        value = None
    if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
        raise InputFileError(str(path), f"{where} is not a JSON array of names")
    if len(value) != ndim:
        raise InputFileError(str(path), f"{where} has {len(value)} entries for {ndim} parameters")
    if len(set(value)) != len(value):
        twice = sorted({v for v in value if value.count(v) > 1})
        raise InputFileError(
            str(path), f"{where} names {', '.join(twice)} twice; expected distinct names"
        )
    return tuple(value)


def _run_state(path: Path, group: str, attrs: Mapping[str, Any]) -> None:
    """The run state at the last check: counts, wall time, verdict, message, moves."""
    big = 2**63 - 1
    for key, low in (("n_evaluations", 0), ("n_failures", -1)):
        if key in attrs:
            _integer(path, f"{group} {key}", attrs[key], low, big)
    if "wall_s" in attrs:
        value = attrs["wall_s"]
        if (
            not isinstance(value, (float, int, np.floating, np.integer))
            or isinstance(value, (bool, np.bool_))
            or not (math.isfinite(float(value)) and float(value) >= 0)
        ):
            raise InputFileError(str(path), f"{group} wall_s is {value!r}; expected seconds >= 0")
    if "converged" in attrs and not isinstance(attrs["converged"], (bool, np.bool_)):
        raise InputFileError(
            str(path), f"{group} converged is {attrs['converged']!r}; expected true or false"
        )
    for key in ("message", "moves"):
        if key in attrs and not isinstance(_text_attr(attrs, key), str):
            raise InputFileError(str(path), f"{group} {key} is {attrs[key]!r}; expected text")


def _random_state(path: Path, group: str, attrs: Mapping[str, Any]) -> None:
    """The generator state stored with the last step (emcee's ``random_state_0..4``): a state
    ``numpy.random.RandomState.set_state`` accepts, so a resumed chain continues exactly."""
    keys = [f"random_state_{i}" for i in range(5)]
    missing = [k for k in keys if k not in attrs]
    if missing:
        raise InputFileError(
            str(path), f"{group}: the random state of the last step is missing ({missing[0]})"
        )
    state = tuple(_text_attr(attrs, k) for k in keys)
    name, key, pos, has_gauss, gauss = state
    ok = (
        name == "MT19937"
        and isinstance(key, np.ndarray)
        and key.shape == (624,)
        and key.dtype.kind in "ui"
        and isinstance(pos, (int, np.integer))
        and 0 <= int(pos) <= 624
        and isinstance(has_gauss, (int, np.integer))
        and int(has_gauss) in (0, 1)
        and isinstance(gauss, (float, np.floating, int, np.integer))
        and math.isfinite(float(gauss))
    )
    if ok:
        try:
            np.random.RandomState().set_state(
                (name, key.astype(np.uint32), int(pos), int(has_gauss), float(gauss))
            )
        except (TypeError, ValueError):
            ok = False
    if not ok:
        raise InputFileError(
            str(path), f"{group}: the random state stored with the last step is damaged"
        )


def check_layout(f: h5py.File, path: Path, chain_group: str, meta_group: str) -> None:
    """Everything a reader of the checkpoint uses, with its type and shape (module docstring).

    Raises
    ------
    InputFileError
        Naming the file and the object at fault.
    """
    check_links(f, path, (chain_group, meta_group))
    g, meta = f[chain_group], f[meta_group]
    if not isinstance(g, h5py.Group) or not isinstance(meta, h5py.Group):
        raise InputFileError(str(path), f"/{chain_group} and /{meta_group} must be groups")
    for key in ("iteration", "nwalkers", "ndim"):
        if key not in g.attrs:
            raise InputFileError(str(path), f"/{chain_group} has no attribute {key!r}")
    it = _integer(path, f"/{chain_group} iteration", g.attrs["iteration"], 0, MAX_CHAIN_STEPS)
    walkers = _integer(path, f"/{chain_group} nwalkers", g.attrs["nwalkers"], 1, MAX_WALKERS)
    ndim = _integer(path, f"/{chain_group} ndim", g.attrs["ndim"], 1, MAX_PARAMETERS)
    _dataset(path, g, "chain", (None, walkers, ndim))
    _dataset(path, g, "log_prob", (None, walkers))
    _dataset(path, g, "accepted", (walkers,))
    for key in ("chain", "log_prob"):
        if g[key].shape[0] < it:
            raise InputFileError(
                str(path), f"/{chain_group}/{key} has {g[key].shape[0]} rows for {it} steps"
            )
    if it > 0:
        _random_state(path, f"/{chain_group}", g.attrs)
    if "ensembles" in meta.attrs:
        _integer(path, f"/{meta_group} ensembles", meta.attrs["ensembles"], 1, walkers)
    if "unbounded" in meta.attrs and not isinstance(meta.attrs["unbounded"], (bool, np.bool_)):
        raise InputFileError(str(path), f"/{meta_group} unbounded: expected true or false")
    if "burn_fraction" in meta.attrs:
        value = meta.attrs["burn_fraction"]
        if not isinstance(value, (float, np.floating)) or not 0.0 <= float(value) < 1.0:
            raise InputFileError(
                str(path), f"/{meta_group} burn_fraction is {value!r}; expected a number in [0, 1)"
            )
    if "names" not in meta.attrs:
        raise InputFileError(str(path), f"/{meta_group} has no attribute 'names'")
    stored_names(path, meta.attrs, "names", ndim)
    if "scales" in meta.attrs:
        raw = _text_attr(meta.attrs, "scales")
        try:
            scales = json.loads(raw) if isinstance(raw, str) else None
        except ValueError:
            scales = None
        if (
            not isinstance(scales, list)
            or len(scales) != ndim
            or any(s not in _SCALES for s in scales)
        ):
            raise InputFileError(
                str(path),
                f"/{meta_group} attribute 'scales' must be a JSON array of {ndim} of "
                f"{', '.join(_SCALES)}",
            )
    if "check_every" not in meta.attrs:
        raise InputFileError(str(path), f"/{meta_group} has no attribute 'check_every'")
    _integer(path, f"/{meta_group} check_every", meta.attrs["check_every"], 1, MAX_CHAIN_STEPS)
    if "seed" in meta.attrs:
        _integer(path, f"/{meta_group} seed", meta.attrs["seed"], 0, 2**64 - 1)
    _run_state(path, meta.name, meta.attrs)
    _dataset(path, meta, "bounds", (ndim, 2))
    if "definition" in meta:
        d = meta["definition"]
        if not isinstance(d, h5py.Dataset) or d.shape != () or d.dtype.kind not in "OSU":
            raise InputFileError(str(path), f"/{meta_group}/definition is not a scalar string")
