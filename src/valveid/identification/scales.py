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
  ``u`` and samples the density of ``u``, ``p(x(u)) |dx/du|``: for a log parameter
  ``log |dx/du| = u``. The posterior of the values ``x`` is therefore unchanged; only the
  moves differ. The checkpoint stores the walkers' coordinates and their scales, and every
  reader (:func:`valveid.identification.checkpoint.read`) gives back values ``x``.

A log scale needs a box with a positive lower bound.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from valveid.errors import ParameterError

__all__ = ["SCALES", "Scales"]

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
