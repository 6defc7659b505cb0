"""Speed steps: plateaus of the camshaft speed, found revolution by revolution.

A **speed step** is a run of at least ``min_cycles`` consecutive revolutions whose speeds all
lie within ``tolerance`` (relative) of the run's own median, and whose least-squares linear
trend changes the speed by at most ``DRIFT_FRACTION * tolerance`` (relative) from the run's
first revolution to its last. The second rule tells the slow ends of a ramp from a step: near
its ends an S-shaped ramp may stay within the band for a dozen revolutions, but it keeps
climbing, while a steady speed scatters about a level.

How the runs are found:

1. candidates: runs grown from the left; from revolution ``i`` the run takes the next
   revolution while the whole run still meets both rules; a run shorter than ``min_cycles``
   is no candidate and the search goes on from ``i + 1``;
2. the longest candidate first, each grows both ways, revolution by revolution, while the
   rules hold and the revolutions are not already in a (longer) step; a candidate whose
   revolutions a longer step took keeps the rest only if it still has ``min_cycles``.

So a plateau claims the slow end of the ramp that leads into it, instead of that end forming
a step of its own. Revolutions in no step are **transitions** (ramps, unsteady stretches). One
isolated revolution off the band, whose neighbour beyond is back in it, does not end a step:
it is **dropped** (counted in the step) and the run goes on.

A linear ramp gives a step only if its speed changes by less than ``DRIFT_FRACTION *
tolerance`` over ``min_cycles`` revolutions: slower than that it cannot be told from a steady
speed at that tolerance. A step whose speed drifts by more than that ends and another starts. The
rules are written out here, rather than taken from a change-point library, because they are
the definition the channel map's two numbers state.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

__all__ = ["DRIFT_FRACTION", "SpeedStep", "find_steps"]

DRIFT_FRACTION = 0.25
"""A step's linear trend may change its speed by this fraction of the tolerance, first to last."""


@dataclass(frozen=True, eq=False)
class SpeedStep:
    """Revolutions at one steady speed.

    Attributes
    ----------
    cycles : numpy.ndarray
        Indices of every revolution from the step's first to its last (dropped ones too).
    kept : numpy.ndarray
        Those within the tolerance of the step's median.
    dropped : numpy.ndarray
        Isolated revolutions beyond it.
    nominal_rpm : float
        Median speed of the kept revolutions, rev/min.
    """

    cycles: np.ndarray
    kept: np.ndarray
    dropped: np.ndarray
    nominal_rpm: float


class _Run:
    """A growing run: speeds kept sorted (median, extremes) and sums for the linear trend."""

    def __init__(self, tolerance: float, index: int, first: float) -> None:
        self.tolerance = tolerance
        self.sorted = [first]
        self.origin = self.low = self.high = index
        self.sums = np.array([1.0, 0.0, first, 0.0, 0.0])  # n, sum x, sum y, sum xy, sum xx

    def median(self, extra: float | None = None) -> float:
        """The run's median, or that of the run with ``extra`` added (nothing is copied)."""
        values = self.sorted
        if extra is None:
            n = len(values)
            return 0.5 * (values[(n - 1) // 2] + values[n // 2])
        n, pos = len(values) + 1, bisect.bisect_left(values, extra)

        def at(i: int) -> float:
            return values[i] if i < pos else (extra if i == pos else values[i - 1])

        return 0.5 * (at((n - 1) // 2) + at(n // 2))

    def _terms(self, index: int, value: float) -> np.ndarray:
        x = float(index - self.origin)
        return np.array([1.0, x, value, x * value, x * x])

    def in_band(self, value: float) -> bool:
        """Would the run with ``value`` added still lie within tolerance of its median?"""
        med = self.median(value)
        low, high = min(self.sorted[0], value), max(self.sorted[-1], value)
        return high - med <= self.tolerance * med and med - low <= self.tolerance * med

    def fits(self, index: int, value: float) -> bool:
        """Would the run with revolution ``index`` at ``value`` still meet both rules?"""
        if not self.in_band(value):
            return False
        n, sx, sy, sxy, sxx = self.sums + self._terms(index, value)
        slope = (n * sxy - sx * sy) / (n * sxx - sx * sx)
        span = max(self.high, index) - min(self.low, index)
        return abs(slope) * span <= DRIFT_FRACTION * self.tolerance * self.median(value)

    def add(self, index: int, value: float) -> None:
        bisect.insort(self.sorted, value)
        self.sums += self._terms(index, value)
        self.low, self.high = min(self.low, index), max(self.high, index)

    @property
    def size(self) -> int:
        return len(self.sorted)


def find_steps(
    cam_rpm: np.ndarray, *, tolerance: float, min_cycles: int
) -> tuple[list[SpeedStep], np.ndarray]:
    """The speed steps of consecutive revolutions, and the revolutions between them.

    Parameters
    ----------
    cam_rpm : numpy.ndarray
        Mean speed of each revolution, in time order (one continuous span of the file).
    tolerance : float
        Relative band around a step's median, e.g. 0.005 (its trend may change the speed by
        :data:`DRIFT_FRACTION` of it).
    min_cycles : int
        Fewest revolutions of a step (at least 2).

    Returns
    -------
    steps : list of SpeedStep
        In time order.
    transitions : numpy.ndarray
        Indices of the revolutions in no step.
    """
    speeds = np.asarray(cam_rpm, dtype=float)
    owner = np.full(speeds.size, -1)
    found: list[tuple[list[int], list[int], float]] = []
    for kept, _ in sorted(_candidates(speeds, tolerance, min_cycles), key=lambda c: -len(c[0])):
        free = _longest_free_block(kept, owner)
        if len(free) < min_cycles:
            continue
        run = _Run(tolerance, free[0], float(speeds[free[0]]))
        members = [free[0]]
        for i in free[1:]:
            if not run.fits(i, float(speeds[i])):
                break
            run.add(i, float(speeds[i]))
            members.append(i)
        right = _grow(speeds, run, members[-1], +1, owner)
        left = _grow(speeds, run, members[0], -1, owner)
        kept_all = sorted(members + right[0] + left[0])
        if len(kept_all) < min_cycles:
            continue
        members_set = set(kept_all)
        dropped = [i for i in range(kept_all[0], kept_all[-1] + 1) if i not in members_set]
        owner[kept_all[0] : kept_all[-1] + 1] = len(found)
        found.append((kept_all, dropped, run.median()))
    steps = [
        SpeedStep(np.arange(k[0], k[-1] + 1), np.array(k), np.array(d, dtype=int), med)
        for k, d, med in sorted(found, key=lambda f: f[0][0])
    ]
    return steps, np.flatnonzero(owner < 0)


def _candidates(
    speeds: np.ndarray, tolerance: float, min_cycles: int
) -> list[tuple[list[int], list[int]]]:
    """Runs grown from the left (kept, dropped), each at least ``min_cycles`` long."""
    out = []
    i, n = 0, speeds.size
    free = np.full(n, -1)
    while i < n:
        run = _Run(tolerance, i, float(speeds[i]))
        kept, dropped = _grow(speeds, run, i, +1, free)
        kept = [i, *kept]
        if len(kept) >= min_cycles:
            out.append((kept, dropped))
            i = kept[-1] + 1
        else:
            i += 1
    return out


def _grow(
    speeds: np.ndarray, run: _Run, edge: int, direction: int, owner: np.ndarray
) -> tuple[list[int], list[int]]:
    """Add free revolutions beyond ``edge`` (one way) while the run's rules hold.

    Returns the revolutions added and those skipped as isolated outliers.
    """
    kept: list[int] = []
    dropped: list[int] = []
    n = speeds.size
    j = edge + direction

    def free(k: int) -> bool:
        return 0 <= k < n and owner[k] < 0

    while free(j):
        if run.fits(j, float(speeds[j])):
            run.add(j, float(speeds[j]))
            kept.append(j)
            j += direction
        elif (  # an isolated revolution off the band (a glitch), not a trend
            run.size >= 2
            and not run.in_band(float(speeds[j]))
            and free(j + direction)
            and run.fits(j + direction, float(speeds[j + direction]))
        ):
            dropped.append(j)
            run.add(j + direction, float(speeds[j + direction]))
            kept.append(j + direction)
            j += 2 * direction
        else:
            break
    return kept, dropped


def _longest_free_block(kept: list[int], owner: np.ndarray) -> list[int]:
    """The longest stretch of ``kept`` not owned by a step yet (an isolated gap allowed)."""
    blocks: list[list[int]] = []
    for i in kept:
        if owner[i] >= 0:
            blocks.append([])
        elif blocks and blocks[-1] and i - blocks[-1][-1] <= 2:
            blocks[-1].append(i)
        else:
            blocks.append([i])
    return max(blocks, key=len, default=[])
