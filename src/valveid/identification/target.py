"""What the sampler samples: the target protocol, the log density of the walkers' coordinates,
and the first walkers placed where it is finite.

Target protocol
---------------
``names : list[str]``
    Parameter names, ``k`` of them.
``bounds : numpy.ndarray``
    Box of shape ``(k, 2)``; walkers start inside it.
``log_posterior(theta) -> numpy.ndarray``
    ``theta`` of shape ``(n, k)`` (all walkers to evaluate in one call), returns shape ``(n,)``;
    ``-inf`` outside the prior and where a forward solve failed, never ``nan``.
``scales : Scales`` (optional)
    The coordinates the walkers move in; default every parameter linear.
``failures : int`` and ``evaluations : int`` (optional)
    Running counters; if ``failures`` exists, the failed solves during sampling are reported.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from valveid.errors import ConfigError
from valveid.identification.scales import Scales

__all__ = [
    "INIT_ROUNDS",
    "LogDensity",
    "SamplingTarget",
    "check_start",
    "check_target",
    "failures",
    "initial_walkers",
    "target_scales",
]

#: Redraw rounds for walkers that start where the posterior is ``-inf``.
INIT_ROUNDS = 100


@runtime_checkable
class SamplingTarget(Protocol):
    """What the sampler samples: names, a box and a batched log posterior."""

    names: list[str]
    bounds: np.ndarray

    def log_posterior(self, theta: np.ndarray) -> np.ndarray:  # pragma: no cover - protocol
        """Log posterior of each row of ``theta`` (shape ``(n, k)``), ``-inf`` where invalid."""
        ...


class LogDensity:
    """The log density of the walkers' coordinates: ``target.log_posterior`` of their values
    plus the log-scale Jacobian; counts points, checks the shape, refuses ``nan``."""

    def __init__(self, target: Any, k: int, scales: Scales) -> None:
        self.target = target
        self.k = k
        self.scales = scales
        self.evaluations = 0

    def __call__(self, coords: np.ndarray) -> np.ndarray:
        coords = np.atleast_2d(np.asarray(coords, dtype=float))
        theta = self.scales.to_physical(coords)
        lp = np.asarray(self.target.log_posterior(theta), dtype=float)
        self.evaluations += theta.shape[0]
        if lp.shape != (theta.shape[0],):
            raise ValueError(
                f"log_posterior of {theta.shape[0]} points returned shape {lp.shape}, "
                f"expected ({theta.shape[0]},)"
            )
        bad = np.isnan(lp) | (lp == np.inf)
        if np.any(bad):
            raise ValueError(
                f"log_posterior returned {lp[bad][0]} at theta={theta[bad][0].tolist()}; "
                "return -inf for failed solves and points outside the prior"
            )
        if self.scales.any_log:
            lp = lp + self.scales.log_jacobian(coords)
        return lp


def failures(target: Any) -> int | None:
    """The target's running count of failed solves, or ``None`` when it keeps none."""
    value = getattr(target, "failures", None)
    return None if value is None else int(value)


def _into_box(x: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    lo, hi = bounds[:, 0], bounds[:, 1]
    x = np.where(x < lo, 2 * lo - x, x)
    x = np.where(x > hi, 2 * hi - x, x)
    return np.clip(x, lo, hi)


def initial_walkers(
    fn: LogDensity,
    start: np.ndarray,
    scale: np.ndarray,
    bounds: np.ndarray,
    walkers: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    k = start.size
    coords = _into_box(start + scale * rng.standard_normal((walkers, k)), bounds)
    lp = fn(coords)
    for _ in range(INIT_ROUNDS):
        bad = ~np.isfinite(lp)
        if not np.any(bad):
            return coords, lp
        coords[bad] = _into_box(start + scale * rng.standard_normal((int(bad.sum()), k)), bounds)
        lp[bad] = fn(coords[bad])
    bad = ~np.isfinite(lp)
    at_start = float(fn(start[np.newaxis])[0])
    raise ConfigError(
        f"could not place {int(bad.sum())} of {walkers} walkers where the log posterior is "
        f"finite after {INIT_ROUNDS} redraws (log posterior at start: {at_start}); start "
        "from the least-squares estimate and shrink scale, or check the bounds and the prior"
    )


def check_target(target: Any) -> tuple[list[str], np.ndarray]:
    """The target's names and box, checked against the protocol."""
    missing = [a for a in ("names", "bounds", "log_posterior") if not hasattr(target, a)]
    if missing:
        raise ConfigError(
            f"target lacks {missing}; it needs names, bounds (k, 2) and a batched "
            "log_posterior(theta (n, k)) -> (n,)"
        )
    names = [str(n) for n in target.names]
    k = len(names)
    bounds = np.asarray(target.bounds, dtype=float)
    if bounds.shape != (k, 2) or np.any(bounds[:, 0] > bounds[:, 1]):
        raise ConfigError(f"target.bounds must be (k, 2) = ({k}, 2) with lower <= upper")
    return names, bounds


def check_start(
    names: list[str], bounds: np.ndarray, start: Any, scale: Any
) -> tuple[np.ndarray, np.ndarray]:
    k = len(names)
    start = np.asarray(start, dtype=float).reshape(-1)
    scale = np.asarray(scale, dtype=float).reshape(-1)
    if start.shape != (k,) or scale.shape != (k,):
        raise ConfigError(
            f"start and scale need {k} values for {names}, got {start.size} and {scale.size}"
        )
    if not (np.all(np.isfinite(scale)) and np.all(scale > 0)):
        raise ConfigError(f"scale must be positive and finite, got {scale.tolist()}")
    outside = [n for n, x, (lo, hi) in zip(names, start, bounds, strict=True) if not lo <= x <= hi]
    if outside or not np.all(np.isfinite(start)):
        raise ConfigError(f"start is outside the bounds (or not finite) for {outside or names}")
    return start, scale


def target_scales(target: Any, names: list[str], bounds: np.ndarray) -> Scales:
    """The target's scales (every parameter linear if it has none), checked."""
    scales = getattr(target, "scales", None)
    if scales is None:
        return Scales.linear(len(names))
    scales = scales if isinstance(scales, Scales) else Scales(tuple(scales))
    if len(scales.kinds) != len(names):
        raise ConfigError(f"target.scales has {len(scales.kinds)} entries for {len(names)} names")
    scales.check_box(names, bounds)
    return scales
