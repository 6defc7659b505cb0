"""Start states for the sampler's solves: the periodic state predicted at each parameter set.

A periodic solve (:func:`valveid.dynamics.solvers.compiled.solve_periodic`) integrates
revolutions until one ends where it began, so the closer its start state is to the periodic
state, the fewer revolutions it takes; one whole revolution is always integrated. During
sampling every set lies within a few standard deviations of the least-squares estimate, where
the periodic state is a smooth function of the parameters. :class:`StartStates` models it, per
camshaft speed, as a separable quadratic in the scale coordinates (the log of a log-scale
parameter, :mod:`~valveid.identification.scales`): the periodic state at the estimate, and for
each physical parameter the parabola through it and the periodic states at two nodes along
that parameter (:func:`node_offsets`), solved to a tenth of the sampler's settling tolerance
(and settled: a node that is not is left out with its parameter) so that their differences are
clean. Each parameter's move is clipped to one node spacing (the shortest distance between the
estimate and its nodes) beyond its outer node, so a walker far out (an overdispersed first
walker) is not given a state extrapolated far.

The separable model misses how two parameters act together, which the posterior's
correlations make matter. At every convergence check the sampler refits it to where its
walkers are (:meth:`StartStates.refit`, :class:`QuadraticStart`): the full quadratic in the
scale coordinates (each coordinate standardised by the walkers' spread; without the products
of two coordinates where there are fewer than twice as many walkers as its terms), fitted by
least squares to the periodic states at the walkers' positions, solved from the node model's
starts; it replaces the node model at a speed where it predicts those states better (left
out in turn, so that a fit to the noise of the settling does not count), and is clipped to
half the walkers' span beyond their range.

The prediction depends on the parameter set alone and, after a refit, on the positions it was
fitted to (summed elementwise, so not on the other sets of a batch either): the walkers at the
last convergence check, which the chain stores, so a resumed chain refits to them and
continues exactly (with the same code: another version may settle the same set to another
state within the tolerance). The solve still settles to the periodic state within
``settle_tol_m`` from whatever start, so the start moves the likelihood only within the
settling tolerance (``tests/identification/test_problem.py`` checks both, and that a set's
likelihood does not depend on its batch).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = [
    "BOX_FRACTION",
    "NODE_SE",
    "QuadraticStart",
    "SpeedStart",
    "StartStates",
    "node_offsets",
]

#: Nodes sit this many standard errors from the estimate, in the scale coordinates.
NODE_SE = 1.5
#: Node step of a parameter without a usable standard error (at a bound, or wider than its
#: box): this fraction of its box.
BOX_FRACTION = 1.0 / 3.0

# ``solve(speed, du, y0) -> (ok, y_end)``: the periodic states at the estimate moved by the
# rows of ``du`` (``(n, k)``, the scale coordinates), from the start state ``y0``
# (``(n_state,)``, or None for the static equilibrium); ``ok`` marks the usable solves.
PeriodicSolve = Callable[[float, np.ndarray, np.ndarray | None], tuple[np.ndarray, np.ndarray]]


def node_offsets(
    centre: np.ndarray, box: np.ndarray, step: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The two nodes of each parameter, as offsets from the estimate in its coordinate.

    Symmetric, at ``-h`` and ``+h`` with ``h`` the smaller of ``step`` and 0.9 of the room to
    the nearer bound, where that room is at least half a step; otherwise both on the side with
    more room, at ``step`` and ``2 step`` (shortened to 0.45 and 0.9 of that room). Nodes stay
    strictly inside the box. A parameter with no room on either side, or no positive step, gets
    NaN nodes (it is left out of the model).

    Parameters
    ----------
    centre : numpy.ndarray
        The estimate in the scale coordinates, ``(k,)``.
    box : numpy.ndarray
        The box in those coordinates, ``(k, 2)``.
    step : numpy.ndarray
        Node step per parameter, ``(k,)``.

    Returns
    -------
    a, b : numpy.ndarray
        ``(k,)`` each, distinct and non-zero where finite.
    """
    below = np.maximum(centre - box[:, 0], 0.0)
    above = np.maximum(box[:, 1] - centre, 0.0)
    near, room = np.minimum(below, above), np.maximum(below, above)
    symmetric = near >= 0.5 * step
    h = np.minimum(step, 0.9 * near)
    sign = np.where(above >= below, 1.0, -1.0)
    a = np.where(symmetric, -h, sign * np.minimum(step, 0.45 * room))
    b = np.where(symmetric, h, sign * np.minimum(2.0 * step, 0.9 * room))
    usable = np.isfinite(step) & (step > 0.0) & (room > 0.0)
    return np.where(usable, a, np.nan), np.where(usable, b, np.nan)


@dataclass(frozen=True, eq=False)
class SpeedStart:
    """The separable quadratic model of the periodic state at one camshaft speed.

    Attributes
    ----------
    state : numpy.ndarray
        Periodic state at the estimate, ``(n_state,)``.
    slope, curvature : numpy.ndarray
        ``(k, n_state)``: first and second derivative of the state along each coordinate
        (of the parabola through the estimate and the two nodes); zero rows for a parameter
        left out.
    lower, upper : numpy.ndarray
        ``(k,)``: the moves beyond which a coordinate's offset is clipped.
    """

    state: np.ndarray
    slope: np.ndarray
    curvature: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def predict(self, du: np.ndarray) -> np.ndarray:
        """Predicted periodic states ``(n, n_state)`` at offsets ``du`` (``(n, k)``) from the
        estimate; a non-finite offset counts as none.

        Summed term by term, elementwise: a matrix product's rounding can depend on how many
        rows it multiplies, and a set's start state must not depend on the batch it is in.
        """
        x = np.clip(np.where(np.isfinite(du), du, 0.0), self.lower, self.upper)
        out = np.broadcast_to(self.state, (x.shape[0], self.state.size)).copy()
        for j in range(x.shape[1]):
            out += (
                x[:, j : j + 1] * self.slope[j] + (0.5 * x[:, j : j + 1] ** 2) * self.curvature[j]
            )
        return out


@dataclass(frozen=True, eq=False)
class QuadraticStart:
    """The full quadratic model of the periodic state at one camshaft speed, fitted to states
    at scattered parameter sets (:meth:`StartStates.refit`).

    Attributes
    ----------
    mean, spread : numpy.ndarray
        ``(k,)``: the offsets' centre and scale; a term's variable is
        ``z = (du - mean) / spread``.
    pairs : numpy.ndarray
        ``(n_terms, 2)`` integer: the coordinates of each term, ``-1`` for none (the constant
        ``(-1, -1)``, a linear term ``(i, -1)``, a product ``(i, j)``).
    coef : numpy.ndarray
        ``(n_terms, n_state)``.
    lower, upper : numpy.ndarray
        ``(k,)``: the range of ``z`` beyond which it is clipped.
    """

    mean: np.ndarray
    spread: np.ndarray
    pairs: np.ndarray
    coef: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @staticmethod
    def terms(k: int, *, cross: bool = True) -> np.ndarray:
        """The constant, ``k`` linear terms and the ``k (k + 1) / 2`` products (with
        ``cross``), or only the ``k`` squares among them."""
        out = [(-1, -1)] + [(i, -1) for i in range(k)]
        out += [(i, j) for i in range(k) for j in range(i, k) if cross or i == j]
        return np.array(out, dtype=int)

    @staticmethod
    def design(z: np.ndarray, pairs: np.ndarray) -> np.ndarray:
        """The terms' values at ``z`` (``(n, k)``): ``(n, n_terms)``."""
        one = np.ones((z.shape[0], 1))
        zz = np.concatenate([z, one], axis=1)  # index -1 reads the column of ones
        return zz[:, pairs[:, 0]] * zz[:, pairs[:, 1]]

    def predict(self, du: np.ndarray) -> np.ndarray:
        """Predicted periodic states ``(n, n_state)`` at offsets ``du`` (``(n, k)``) from the
        estimate; a non-finite offset counts as the walkers' centre. Summed term by term,
        elementwise (as :meth:`SpeedStart.predict`)."""
        z = np.where(np.isfinite(du), (du - self.mean) / self.spread, 0.0)
        x = self.design(np.clip(z, self.lower, self.upper), self.pairs)
        out = np.zeros((x.shape[0], self.coef.shape[1]))
        for t in range(x.shape[1]):
            out += x[:, t : t + 1] * self.coef[t]
        return out

    @classmethod
    def fit(cls, du: np.ndarray, states: np.ndarray) -> tuple[QuadraticStart, float] | None:
        """Least squares of ``states`` (``(n, n_state)``) on the quadratic terms of ``du``
        (``(n, k)``), and its leave-one-out mean squared error (each set predicted by the fit
        to the others, from the hat matrix's diagonal). With fewer than twice as many sets as
        terms, the products of two coordinates are left out (a quadratic without them, still
        fitted to the sets together); with fewer than twice as many as those, None. A
        coordinate that does not vary among the sets has no terms."""
        n, k = du.shape
        mean = du.mean(axis=0)
        spread = du.std(axis=0)
        varies = spread > 1e-12 * np.maximum(1.0, np.abs(mean))
        for cross in (True, False):
            pairs = cls.terms(k, cross=cross)
            pairs = pairs[np.all((pairs < 0) | varies[np.maximum(pairs, 0)], axis=1)]
            if n >= 2 * len(pairs):
                break
        else:
            return None
        spread = np.where(varies, spread, 1.0)
        z = (du - mean) / spread
        coef, loo = _least_squares(cls.design(z, pairs), np.ascontiguousarray(states, float))
        span = z.max(axis=0) - z.min(axis=0)
        lower = np.where(varies, z.min(axis=0) - 0.5 * span, 0.0)
        upper = np.where(varies, z.max(axis=0) + 0.5 * span, 0.0)
        return cls(mean, spread, pairs, coef, lower, upper), float(np.mean(loo * loo))


#: A term whose column keeps less than this fraction of its squared norm once the earlier
#: terms' columns are projected out depends on them, and is left out of the fit.
DEPENDENT = 1e-10


@njit(cache=True)
def _least_squares(
    x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Least squares of ``y`` (``(n, m)``) on ``x`` (``(n, p)``) and the leave-one-out
    residuals, in loops of fixed order: a Cholesky factor of ``x'x`` that leaves out a column
    dependent on the earlier ones (:data:`DEPENDENT`; its coefficient 0), and the residuals
    divided by one minus each row's leverage. No BLAS call, so the result does not depend on
    the number of threads (a resumed chain must refit to the same bits)."""
    n, p = x.shape
    m = y.shape[1]
    a = np.zeros((p, p))
    b = np.zeros((p, m))
    for i in range(n):
        for j in range(p):
            for k in range(p):
                a[j, k] += x[i, j] * x[i, k]
            for c in range(m):
                b[j, c] += x[i, j] * y[i, c]
    low = np.zeros((p, p))
    keep = np.zeros(p, dtype=np.bool_)
    for j in range(p):
        s = a[j, j]
        for k in range(j):
            s -= low[j, k] * low[j, k]
        if not s > DEPENDENT * a[j, j]:
            continue
        keep[j] = True
        low[j, j] = math.sqrt(s)
        for i in range(j + 1, p):
            t = a[i, j]
            for k in range(j):
                t -= low[i, k] * low[j, k]
            low[i, j] = t / low[j, j]
    w = np.zeros((p, m))  # low w = b, then low' coef = w, over the kept columns
    for j in range(p):
        if keep[j]:
            for c in range(m):
                t = b[j, c]
                for k in range(j):
                    t -= low[j, k] * w[k, c]
                w[j, c] = t / low[j, j]
    coef = np.zeros((p, m))
    for j in range(p - 1, -1, -1):
        if keep[j]:
            for c in range(m):
                t = w[j, c]
                for k in range(j + 1, p):
                    t -= low[k, j] * coef[k, c]
                coef[j, c] = t / low[j, j]
    loo = np.empty((n, m))
    v = np.zeros(p)
    for i in range(n):
        h = 0.0  # the leverage x_i' (x'x)^-1 x_i = |v|^2 with low v = x_i
        for j in range(p):
            if keep[j]:
                t = x[i, j]
                for k in range(j):
                    t -= low[j, k] * v[k]
                v[j] = t / low[j, j]
                h += v[j] * v[j]
        h = min(h, 1.0 - 1e-12)
        for c in range(m):
            r = y[i, c]
            for j in range(p):
                r -= x[i, j] * coef[j, c]
            loo[i, c] = r / (1.0 - h)
    return coef, loo


def _parabola(
    a: float, b: float, y0: np.ndarray, ya: np.ndarray, yb: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Slope and curvature at 0 of the parabola through ``(0, y0)``, ``(a, ya)``, ``(b, yb)``."""
    da, db = ya - y0, yb - y0
    det = 0.5 * a * b * (b - a)
    return (0.5 * b * b * da - 0.5 * a * a * db) / det, (a * db - b * da) / det


@dataclass(frozen=True, eq=False)
class StartStates:
    """Predicted periodic start states per camshaft speed (:class:`SpeedStart`).

    Attributes
    ----------
    centre : numpy.ndarray
        The estimate in the scale coordinates, ``(k,)``.
    speeds : dict of float to SpeedStart or QuadraticStart
        Per camshaft speed (rpm) whose solve at the estimate succeeded.
    """

    centre: np.ndarray
    speeds: dict[float, SpeedStart | QuadraticStart]

    @classmethod
    def build(
        cls,
        solve: PeriodicSolve,
        speeds: list[float],
        centre: np.ndarray,
        box: np.ndarray,
        step: np.ndarray | None,
    ) -> StartStates:
        """Solve the estimate and, with ``step``, each parameter's two nodes at every speed.

        Parameters
        ----------
        solve : callable
            ``solve(speed, du, y0) -> (ok, y_end)`` (``PeriodicSolve``): the periodic states
            at the estimate moved by the rows of ``du``, from ``y0`` (None: the static
            equilibrium), and which are usable.
        speeds : list of float
            Camshaft speeds, rpm.
        centre, box : numpy.ndarray
            As for :func:`node_offsets`.
        step : numpy.ndarray, optional
            Node steps (:func:`node_offsets`); None models the state as constant, the
            periodic state at the estimate.
        """
        k = centre.size
        a, b = node_offsets(centre, box, step) if step is not None else (np.full(k, np.nan),) * 2
        used = np.flatnonzero(np.isfinite(a))
        du = np.zeros((2 * used.size, k))
        du[2 * np.arange(used.size), used] = a[used]
        du[2 * np.arange(used.size) + 1, used] = b[used]
        out = {}
        for speed in speeds:
            ok, y = solve(speed, np.zeros((1, k)), None)
            if not ok[0]:
                continue
            state = y[0]
            slope = np.zeros((k, state.size))
            curvature = np.zeros((k, state.size))
            lower, upper = np.zeros(k), np.zeros(k)
            if used.size:
                ok, ends = solve(speed, du, state)
                for n, j in enumerate(used):
                    if ok[2 * n] and ok[2 * n + 1]:
                        aj, bj = a[j], b[j]
                        slope[j], curvature[j] = _parabola(
                            aj, bj, state, ends[2 * n], ends[2 * n + 1]
                        )
                        spacing = min(abs(aj), abs(bj), abs(bj - aj))
                        lower[j] = min(aj, bj, 0.0) - spacing
                        upper[j] = max(aj, bj, 0.0) + spacing
            out[float(speed)] = SpeedStart(state, slope, curvature, lower, upper)
        return cls(np.asarray(centre, dtype=float), out)

    def refit(
        self, u: np.ndarray, solve: Callable[[float, np.ndarray], tuple[np.ndarray, np.ndarray]]
    ) -> StartStates:
        """The model refitted to periodic states at scattered parameter sets (the walkers).

        Parameters
        ----------
        u : numpy.ndarray
            The sets' scale coordinates, ``(n, k)``.
        solve : callable
            ``solve(speed, y0) -> (ok, y_end)``: the sets' periodic solves at ``speed`` from
            start states ``y0`` (``(n, n_state)``, this model's), which settled and their
            periodic states ``(n, n_state)``. Called once per speed of this model.

        Returns
        -------
        StartStates
            At each speed, the :class:`QuadraticStart` fitted to the settled sets where it
            predicts their states better than this model does: its leave-one-out error (each
            set predicted from the others) against this model's, mean squares over the sets;
            this model's own where not, or where none settled.
        """
        out = dict(self.speeds)
        for speed in self.speeds:
            own = self.states(speed, u)
            ok, y_end = solve(speed, own)
            if np.count_nonzero(ok) == 0:
                continue
            du = u[ok] - self.centre
            fitted = QuadraticStart.fit(du, y_end[ok])
            if fitted is not None and fitted[1] < np.mean((own[ok] - y_end[ok]) ** 2):
                out[speed] = fitted[0]
        return StartStates(self.centre, out)

    def states(self, speed: float, u: np.ndarray) -> np.ndarray | None:
        """Start states ``(n, n_state)`` for parameter sets at coordinates ``u`` (``(n, k)``),
        or None at a speed without a model (the solve then starts from the static
        equilibrium)."""
        model = self.speeds.get(float(speed))
        return None if model is None else model.predict(u - self.centre)
