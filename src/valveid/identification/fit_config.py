"""Checked settings of an identification problem: priors, bounds, nuisance terms (the noise
model is :mod:`valveid.identification.likelihood`).

Everything here is plain data with a ``to_dict`` / ``from_dict`` pair, so a
:class:`valveid.identification.problem.Problem` can be written to JSON and rebuilt exactly.
Unknown keys and names are rejected with the list of valid ones.

Priors
------
Per free parameter, one of

* ``{"dist": "uniform", "lower": a, "upper": b}``: flat on ``[a, b]``, which also becomes the
  parameter's search box (it must lie within the registry bounds);
* ``{"dist": "loguniform", "lower": a, "upper": b}``: flat in ``log(value)`` on ``[a, b]``
  (``0 < a``), which also becomes the box;
* ``{"dist": "normal", "mu": m, "sigma": s}``: Gaussian in the value, truncated to the box;
* ``{"dist": "lognormal", "mu": m, "sigma": s}``: Gaussian in ``log(value)`` (``mu`` and
  ``sigma`` are those of the log value), truncated to the box, which must be positive.

The default is uniform on the box in the parameter's coordinate (:mod:`valveid.identification.
scales`): uniform for a linear parameter, log-uniform for a log-scale one (the contact
dampings, known only to a decade or two); the box defaults to the registry's ``fit_bounds``. Log
densities are not renormalised for the truncation (a constant per parameter, irrelevant to
optimisation and sampling).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from valveid.errors import ConfigError, ParameterError
from valveid.io.records import CHANNELS
from valveid.io.schema import is_number

PRIOR_KEYS = {
    "uniform": ("lower", "upper"),
    "loguniform": ("lower", "upper"),
    "normal": ("mu", "sigma"),
    "lognormal": ("mu", "sigma"),
}
#: Priors that are flat on a box (in the value or its log), which they also set.
BOX_PRIORS = ("uniform", "loguniform")
NUISANCE_KEYS = ("phase", "offset", "phase_bound_deg", "offset_bound", "offset_channels", "shared")
DISPLACEMENT_CHANNELS = ("valve_lift_mm", "tappet_disp_mm")


def true_or_false(key: str, value: Any, source: str | None = None) -> bool:
    """The value of a boolean key: ``true`` or ``false`` only, never a string or a number.

    Every boolean key of an identification config is read here (a string ``"false"`` would
    otherwise count as true).

    Parameters
    ----------
    key : str
        The key, as the message names it (e.g. ``"fit.profile"``).
    value : object
        What the file or caller gave.
    source : str, optional
        The file, to begin the message with.

    Raises
    ------
    ConfigError
        ``"'KEY' must be true or false, got VALUE"``.

    Examples
    --------
    >>> true_or_false("fit.profile", False)
    False
    """
    if not isinstance(value, bool):
        where = f"{source}: " if source else ""
        raise ConfigError(f"{where}'{key}' must be true or false, got {value!r}")
    return value


def _positive(key: str, value: Any) -> float:
    """A positive, finite number (not a boolean)."""
    if not (is_number(value) and math.isfinite(value) and value > 0):
        raise ConfigError(f"'{key}' must be a positive, finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Prior:
    """One parameter's prior: ``dist`` and its two numbers (see the module docstring)."""

    dist: str
    a: float
    b: float

    @classmethod
    def from_dict(cls, name: str, d: Mapping[str, Any]) -> Prior:
        """Check and build a prior from ``{"dist": ..., ...}``.

        Raises
        ------
        ConfigError
            Unknown distribution or keys, missing or non-finite numbers, sigma <= 0.
        """
        if not isinstance(d, Mapping) or "dist" not in d:
            raise ConfigError(
                f"prior for {name}: expected a table with 'dist' (one of {', '.join(PRIOR_KEYS)})"
            )
        dist = str(d["dist"])
        if dist not in PRIOR_KEYS:
            raise ConfigError(
                f"prior for {name}: unknown dist '{dist}'; valid: {', '.join(PRIOR_KEYS)}"
            )
        keys = PRIOR_KEYS[dist]
        extra = sorted(set(d) - {"dist", *keys})
        if extra:
            raise ConfigError(
                f"prior for {name}: unknown key(s) {', '.join(extra)}; valid for "
                f"{dist}: dist, {', '.join(keys)}"
            )
        missing = [k for k in keys if k not in d]
        if missing:
            raise ConfigError(f"prior for {name}: missing '{missing[0]}' for {dist}")
        if not all(is_number(d[k]) for k in keys):
            raise ConfigError(f"prior for {name}: {', '.join(keys)} must be numbers")
        a, b = (float(d[k]) for k in keys)
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ConfigError(f"prior for {name}: {', '.join(keys)} must be finite")
        if dist in BOX_PRIORS and not a < b:
            raise ConfigError(f"prior for {name}: need lower < upper, got {a:g}, {b:g}")
        if dist == "loguniform" and not a > 0.0:
            raise ConfigError(f"prior for {name}: a log-uniform prior needs lower > 0, got {a:g}")
        if dist not in BOX_PRIORS and not b > 0.0:
            raise ConfigError(f"prior for {name}: sigma must be positive, got {b:g}")
        return cls(dist, a, b)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form accepted by :meth:`from_dict`."""
        k1, k2 = PRIOR_KEYS[self.dist]
        return {"dist": self.dist, k1: self.a, k2: self.b}

    def log_density(self, x: np.ndarray) -> np.ndarray:
        """Unnormalised-for-truncation log density at values ``x`` (inside the box)."""
        if self.dist == "uniform":
            return np.full(np.shape(x), -math.log(self.b - self.a))
        if self.dist == "loguniform":
            with np.errstate(divide="ignore", invalid="ignore"):
                return np.where(x > 0, -np.log(x) - math.log(math.log(self.b / self.a)), -np.inf)
        if self.dist == "normal":
            z = (x - self.a) / self.b
            return -0.5 * z * z - math.log(self.b * math.sqrt(2 * math.pi))
        with np.errstate(divide="ignore", invalid="ignore"):
            lx = np.log(x)
            z = (lx - self.a) / self.b
            out = -0.5 * z * z - lx - math.log(self.b * math.sqrt(2 * math.pi))
        return np.where(x > 0, out, -np.inf)

    def variance(self) -> float:
        """The variance of the value under the prior (a Gaussian prior's without its box)."""
        a, b = self.a, self.b
        if self.dist == "uniform":
            return (b - a) ** 2 / 12.0
        if self.dist == "loguniform":
            w = math.log(b / a)
            mean = (b - a) / w
            return (b * b - a * a) / (2.0 * w) - mean * mean
        if self.dist == "normal":
            return b * b
        return math.expm1(b * b) * math.exp(2.0 * a + b * b)

    def deviation(self, x: float) -> tuple[float, float] | None:
        """The standardised deviation ``z`` of a Gaussian prior at ``x`` and ``dz/dx``; None
        for a prior flat on its box.

        ``z = (x - mu) / sigma`` for a normal prior, ``(log x - mu) / sigma`` for a lognormal
        one, so that ``-z**2 / 2`` is the log density's Gaussian kernel: least squares adds
        ``z`` as one more residual (the prior as a measurement of the parameter, or of its
        log).
        """
        if self.dist in BOX_PRIORS:
            return None
        if self.dist == "normal":
            return (x - self.a) / self.b, 1.0 / self.b
        return (math.log(x) - self.a) / self.b, 1.0 / (x * self.b)


@dataclass(frozen=True)
class NuisanceSettings:
    """Per-record nuisance terms: a phase (cam degrees) and per-channel offsets.

    The model value at record angle ``a`` is ``model(a + phase) + offset``. ``offset_bound``
    is in the channel's unit (mm for displacements); offsets are added for
    ``offset_channels`` that the record has (default: the displacement channels). With
    ``shared`` one phase and one offset per channel serve every record (one rig: the same
    encoder and probes for every speed), named ``phase_shared`` and ``offset_<channel>_shared``;
    otherwise each record ``i`` has its own ``phase_r<i>`` and ``offset_<channel>_r<i>``.
    """

    phase: bool = False
    offset: bool = False
    phase_bound_deg: float = 2.0
    offset_bound: float = 0.2
    offset_channels: tuple[str, ...] = DISPLACEMENT_CHANNELS
    shared: bool = False

    @classmethod
    def from_arg(cls, arg: bool | Mapping[str, Any] | None) -> NuisanceSettings:
        """From ``False``/``None`` (none), ``True`` (phase and offsets) or a table of keys.

        Raises
        ------
        ConfigError
            Unknown keys or channels, a switch that is not true or false, bounds that are not
            positive, finite numbers; the key is named.
        """
        if arg is None or arg is False:
            return cls()
        if arg is True:
            return cls(phase=True, offset=True)
        if not isinstance(arg, Mapping):
            raise ConfigError(f"nuisance must be a bool or a table, got {type(arg).__name__}")
        extra = sorted(set(arg) - set(NUISANCE_KEYS))
        if extra:
            raise ConfigError(
                f"nuisance: unknown key(s) {', '.join(extra)}; valid: {', '.join(NUISANCE_KEYS)}"
            )
        channels = arg.get("offset_channels", DISPLACEMENT_CHANNELS)
        if not isinstance(channels, list | tuple) or not all(isinstance(c, str) for c in channels):
            raise ConfigError(
                f"'nuisance.offset_channels' must be a list of channel names, got {channels!r}"
            )
        bad = [c for c in channels if c not in CHANNELS]
        if bad:
            raise ConfigError(
                f"nuisance offset_channels: unknown {', '.join(bad)}; valid: {', '.join(CHANNELS)}"
            )
        return cls(
            phase=true_or_false("nuisance.phase", arg.get("phase", True)),
            offset=true_or_false("nuisance.offset", arg.get("offset", True)),
            phase_bound_deg=_positive("nuisance.phase_bound_deg", arg.get("phase_bound_deg", 2.0)),
            offset_bound=_positive("nuisance.offset_bound", arg.get("offset_bound", 0.2)),
            offset_channels=tuple(channels),
            shared=true_or_false("nuisance.shared", arg.get("shared", False)),
        )

    @property
    def enabled(self) -> bool:
        """Whether any nuisance parameter is added."""
        return self.phase or self.offset

    def to_dict(self) -> dict[str, Any]:
        """JSON form accepted by :meth:`from_arg`."""
        return {
            "phase": self.phase,
            "offset": self.offset,
            "phase_bound_deg": self.phase_bound_deg,
            "offset_bound": self.offset_bound,
            "offset_channels": list(self.offset_channels),
            "shared": self.shared,
        }


def check_box(name: str, box: tuple[float, float], reg: tuple[float, float]) -> tuple[float, float]:
    """Check that a search box is ordered and within the registry bounds.

    Raises
    ------
    ParameterError
        If ``lower >= upper`` or the box leaves the registry bounds.
    """
    lo, hi = float(box[0]), float(box[1])
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ParameterError(
            f"bounds for {name} must be finite with lower < upper, got [{lo:g}, {hi:g}]"
        )
    if lo < reg[0] or hi > reg[1]:
        raise ParameterError(
            f"bounds for {name} [{lo:g}, {hi:g}] leave the registry bounds [{reg[0]:g}, {reg[1]:g}]"
        )
    return lo, hi
