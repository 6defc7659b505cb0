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
``adapt(theta)`` (optional)
    Called with the walkers' values ``(n, k)`` at every convergence check (and, on resume,
    with those of the last check). What it changes must depend on ``theta`` alone, never on
    an earlier call, so that a resumed chain continues exactly.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from valveid.errors import ConfigError
from valveid.identification.scales import Coordinates, Scales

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
    plus the Jacobian of the coordinates (:class:`~valveid.identification.scales.Coordinates`);
    counts points, checks the shape, refuses ``nan``."""

    def __init__(self, target: Any, k: int, coordinates: Coordinates) -> None:
        self.target = target
        self.k = k
        self.coordinates = coordinates
        self.evaluations = 0

    def __call__(self, coords: np.ndarray) -> np.ndarray:
        coords = np.atleast_2d(np.asarray(coords, dtype=float))
        theta = self.coordinates.to_physical(coords)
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
        if not self.coordinates.identity:
            lp = lp + self.coordinates.log_jacobian(coords)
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
    centres: np.ndarray,
    cov: np.ndarray,
    walkers: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """The first walkers: ``walkers`` per ensemble drawn from ``N(centre, cov)`` in the scale
    coordinates (the covariance of the values mapped to them to first order), reflected into
    the box, redrawn where the log density is ``-inf``, and given in the sampler's coordinates.

    Parameters
    ----------
    fn : LogDensity
    centres : numpy.ndarray
        ``(ensembles, k)`` centre of each ensemble (values).
    cov : numpy.ndarray
        ``(k, k)`` covariance of the spread (values).
    walkers : int
        Walkers per ensemble.
    rng : numpy.random.Generator

    Returns
    -------
    coords : numpy.ndarray
        ``(ensembles * walkers, k)`` sampler coordinates, ensemble by ensemble.
    log_prob : numpy.ndarray
        Their log density.

    Raises
    ------
    ConfigError
        When some walkers cannot be placed after :data:`INIT_ROUNDS` redraws.
    """
    k = centres.shape[1]
    coordinates = fn.coordinates
    scales, box = coordinates.scales, coordinates.box
    d = scales.spread(centres[0], np.ones(k))  # d scale coordinate / d value, to first order
    chol = np.linalg.cholesky(d[:, None] * cov * d[None, :])
    centre = np.repeat(scales.to_internal(centres), walkers, axis=0)

    def draw(rows: np.ndarray) -> np.ndarray:
        u = _into_box(rows + rng.standard_normal(rows.shape) @ chol.T, box)
        return coordinates.from_scale(u)

    coords = draw(centre)
    lp = fn(coords)
    for _ in range(INIT_ROUNDS):
        bad = ~np.isfinite(lp)
        if not np.any(bad):
            return coords, lp
        coords[bad] = draw(centre[bad])
        lp[bad] = fn(coords[bad])
    bad = ~np.isfinite(lp)
    at_start = fn(coordinates.to_internal(centres))
    raise ConfigError(
        f"could not place {int(bad.sum())} of {len(coords)} walkers where the log posterior is "
        f"finite after {INIT_ROUNDS} redraws (log posterior at the centres: "
        f"{at_start.tolist()}); start from the least-squares estimate and shrink scale, or "
        "check the bounds and the prior"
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


def _positive_definite(cov: np.ndarray) -> bool:
    """Whether a symmetric ``cov`` is a positive definite covariance, judged on its correlation
    form: the parameters' units make its variances span many decades (a cam-error amplitude in
    m beside a damping in N s/m), where the eigenvalues of ``cov`` itself are lost to rounding
    and the smallest can come out negative, while a Cholesky factor is indifferent to the
    scaling."""
    var = np.diag(cov)
    if not (np.all(np.isfinite(cov)) and np.all(var > 0)):
        return False
    sd = np.sqrt(var)
    try:
        np.linalg.cholesky(cov / np.outer(sd, sd))
    except np.linalg.LinAlgError:
        return False
    return True


def check_start(
    names: list[str], bounds: np.ndarray, start: Any, scale: Any, ensembles: int
) -> tuple[np.ndarray, np.ndarray]:
    """Check the centres and spread of the first walkers.

    Parameters
    ----------
    names : list of str
    bounds : numpy.ndarray
        Box of the values, ``(k, 2)``.
    start : array_like
        ``(k,)`` one centre for every ensemble, or ``(ensembles, k)`` one per ensemble.
    scale : array_like
        ``(k,)`` standard deviations, or ``(k, k)`` a covariance (of the values).
    ensembles : int

    Returns
    -------
    centres : numpy.ndarray
        ``(ensembles, k)``.
    cov : numpy.ndarray
        ``(k, k)``.

    Raises
    ------
    ConfigError
        Wrong shapes, a spread that is not positive (definite), centres outside the box.
    """
    k = len(names)
    start = np.asarray(start, dtype=float)
    scale = np.asarray(scale, dtype=float)
    centres = np.tile(start.reshape(1, -1), (ensembles, 1)) if start.ndim <= 1 else start
    if centres.shape != (ensembles, k) or scale.shape not in ((k,), (k, k)):
        raise ConfigError(
            f"start needs {k} values (or {ensembles} rows of {k}) and scale {k} values (or a "
            f"{k} x {k} covariance) for {names}, got shapes {start.shape} and {scale.shape}"
        )
    if scale.ndim == 1:
        if not (np.all(np.isfinite(scale)) and np.all(scale > 0)):
            raise ConfigError(f"scale must be positive and finite, got {scale.tolist()}")
        cov = np.diag(scale**2)
    else:
        cov = 0.5 * (scale + scale.T)
        if not _positive_definite(cov):
            raise ConfigError("scale must be a positive definite covariance")
    inside = (centres >= bounds[:, 0]) & (centres <= bounds[:, 1]) & np.isfinite(centres)
    outside = [n for n, ok in zip(names, np.all(inside, axis=0), strict=True) if not ok]
    if outside:
        raise ConfigError(f"start is outside the bounds (or not finite) for {outside}")
    return centres, cov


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
