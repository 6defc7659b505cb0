"""Parameter scales: the coordinates in which the optimiser and the sampler move each parameter.

Each registry parameter has a scale (:attr:`valveid.parameters.ParameterSpec.scale`):
``"linear"`` moves the value itself, ``"log"`` its natural logarithm, which suits a positive
quantity known only to a decade or two (a contact stiffness). A :class:`Problem
<valveid.identification.problem.Problem>` takes its free parameters' scales from the registry
unless told otherwise; nuisance terms are linear.

* Least squares (:func:`valveid.identification.least_squares.minimize`) draws its
  Latin-hypercube starts uniformly in these coordinates (log-uniformly for a log parameter)
  and lets lmfit vary the log of a log parameter.
* MCMC (:func:`valveid.identification.mcmc.run_mcmc`) moves the walkers in these coordinates
  ``u``, each mapped from its box onto the real line (:class:`Coordinates`), and samples the
  density of the walkers' coordinates ``z``, ``p(x(z)) |dx/dz|``: for a log parameter
  ``log |dx/du| = u``. The posterior of the values ``x`` is therefore unchanged; only the
  moves differ. The checkpoint stores the walkers' coordinates, their scales and whether the
  boxes were mapped, and every reader (:func:`valveid.identification.checkpoint.read`) gives
  back values ``x``.

A log scale needs a box with a positive lower bound.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from valveid.errors import ParameterError

__all__ = ["SCALES", "Coordinates", "Scales"]

#: The scales a parameter can have.
SCALES = ("linear", "log")


@dataclass(frozen=True)
class Scales:
    """The scale of each of ``k`` parameters, in order.

    Parameters
    ----------
    kinds : tuple of str
        One of :data:`SCALES` per parameter.

    Examples
    --------
    >>> s = Scales(("linear", "log"))
    >>> u = s.to_internal(np.array([[0.5, 1e8]]))
    >>> u.round(3).tolist()
    [[0.5, 18.421]]
    >>> bool(np.allclose(s.to_physical(u), [[0.5, 1e8]], rtol=1e-14))
    True
    """

    kinds: tuple[str, ...]

    def __post_init__(self) -> None:
        bad = [k for k in self.kinds if k not in SCALES]
        if bad:
            raise ParameterError(f"unknown scale(s) {bad}; valid: {', '.join(SCALES)}")

    @classmethod
    def linear(cls, k: int) -> Scales:
        """``k`` linear scales: the coordinates are the values themselves."""
        return cls(("linear",) * int(k))

    @property
    def log(self) -> np.ndarray:
        """Boolean mask of the log-scale parameters, shape ``(k,)``."""
        return np.array([k == "log" for k in self.kinds], dtype=bool)

    @property
    def any_log(self) -> bool:
        """Whether any parameter moves on a log scale (otherwise every map is the identity)."""
        return "log" in self.kinds

    def check_box(self, names: Sequence[str], bounds: np.ndarray) -> None:
        """Refuse a log scale on a box that reaches zero or below.

        Raises
        ------
        ParameterError
            Naming the parameter and its box.
        """
        for name, kind, (lo, hi) in zip(names, self.kinds, np.asarray(bounds), strict=True):
            if kind == "log" and not lo > 0.0:
                raise ParameterError(
                    f"{name} moves on a log scale, which needs a positive box; got "
                    f"[{lo:g}, {hi:g}]: give bounds with a positive lower value or a linear scale"
                )

    def to_internal(self, x: np.ndarray) -> np.ndarray:
        """Coordinates ``u`` of values ``x`` (``(..., k)``): ``log(x)`` on log columns."""
        x = np.asarray(x, dtype=float)
        if not self.any_log:
            return x
        u = x.copy()
        with np.errstate(divide="ignore", invalid="ignore"):
            u[..., self.log] = np.log(x[..., self.log])
        return u

    def to_physical(self, u: np.ndarray) -> np.ndarray:
        """Values ``x`` of coordinates ``u`` (``(..., k)``): ``exp(u)`` on log columns."""
        u = np.asarray(u, dtype=float)
        if not self.any_log:
            return u
        x = u.copy()
        # a proposal far beyond the box maps to inf, which the prior's box rejects
        with np.errstate(over="ignore"):
            x[..., self.log] = np.exp(u[..., self.log])
        return x

    def log_jacobian(self, u: np.ndarray) -> np.ndarray:
        """``log |dx/du|`` per row of ``u``, ``(n, k) -> (n,)``: the sum of its log columns."""
        u = np.atleast_2d(np.asarray(u, dtype=float))
        return u[:, self.log].sum(axis=1)

    def box(self, bounds: np.ndarray) -> np.ndarray:
        """The box ``(k, 2)`` in coordinates ``u`` (log of the bounds on log columns)."""
        return self.to_internal(np.asarray(bounds, dtype=float).T).T

    def spread(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """A spread ``dx`` around ``x`` in coordinates ``u``: ``dx / x`` on log columns."""
        dx = np.asarray(dx, dtype=float)
        if not self.any_log:
            return dx
        out = dx.copy()
        out[self.log] = dx[self.log] / np.asarray(x, dtype=float)[self.log]
        return out


@dataclass(frozen=True, eq=False)
class Coordinates:
    """Where a chain's walkers move: each parameter's scale coordinate ``u`` (:class:`Scales`),
    optionally mapped from its box onto the whole real line.

    With ``unbounded``, ``z = logit((u - lower) / (upper - lower))`` (Stan's transform of a
    bounded parameter): a proposal can never leave the box, and a posterior that piles
    against a bound or spreads over the whole box (a barely identified damping) becomes a
    smooth density with exponential tails instead of a wall that rejects every other
    proposal. The sampler's density of ``z`` is ``p(x(z)) |dx/dz|``, so the posterior of the
    values is unchanged (:meth:`log_jacobian`).

    Parameters
    ----------
    scales : Scales
    box : numpy.ndarray
        ``(k, 2)`` box in the scale coordinates (:meth:`Scales.box`).
    unbounded : bool
        Map the box onto the real line.
    """

    scales: Scales
    box: np.ndarray
    unbounded: bool

    @property
    def identity(self) -> bool:
        """Whether the coordinates are the values themselves."""
        return not (self.unbounded or self.scales.any_log)

    @property
    def _width(self) -> np.ndarray:
        return self.box[:, 1] - self.box[:, 0]

    def from_scale(self, u: np.ndarray) -> np.ndarray:
        """Sampler coordinates of scale coordinates ``u`` (``(..., k)``)."""
        u = np.asarray(u, dtype=float)
        if not self.unbounded:
            return u
        t = (u - self.box[:, 0]) / self._width
        with np.errstate(divide="ignore"):
            return np.log(t) - np.log1p(-t)

    def to_scale(self, z: np.ndarray) -> np.ndarray:
        """Scale coordinates of sampler coordinates ``z``."""
        z = np.asarray(z, dtype=float)
        if not self.unbounded:
            return z
        return self.box[:, 0] + self._width * np.exp(-np.logaddexp(0.0, -z))

    def to_internal(self, x: np.ndarray) -> np.ndarray:
        """Sampler coordinates of values ``x``."""
        return self.from_scale(self.scales.to_internal(x))

    def to_physical(self, z: np.ndarray) -> np.ndarray:
        """Values of sampler coordinates ``z``."""
        return self.scales.to_physical(self.to_scale(z))

    def log_jacobian(self, z: np.ndarray) -> np.ndarray:
        """``log |dx/dz|`` per row of ``z``, ``(n, k) -> (n,)``."""
        z = np.atleast_2d(np.asarray(z, dtype=float))
        out = self.scales.log_jacobian(self.to_scale(z))
        if self.unbounded:  # du/dz = width s (1 - s), s = 1 / (1 + exp(-z))
            dz = np.log(self._width) - np.logaddexp(0.0, -z) - np.logaddexp(0.0, z)
            out = out + dz.sum(axis=1)
        return out
