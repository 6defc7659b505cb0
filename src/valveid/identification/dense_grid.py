"""A channel of dense periodic solutions, interpolated to a record's cam angles.

The problem solves every parameter set on a uniform grid of one revolution
(:mod:`valveid.identification.problem`) and reads each record's channels off it at the record's
angles shifted by the set's phase: a displacement by cubic Hermite interpolation (the state's
velocity gives the slopes, so the error is O(h^4)), a velocity by four-point cubic Lagrange
interpolation. :func:`interpolate_rows` does it for all the sets of a batch in one compiled
loop, parallel over the sets, in the arithmetic of the array expressions it replaced (the same
results to the bit).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["interpolate_rows"]


@njit(cache=True, parallel=True)
def _fill(states, rows, angles, phase, g0, h, col, dcol, slope, velocity, factor, out):
    """The loop of :func:`interpolate_rows`: ``col`` the column read, ``dcol`` the slope
    column of a displacement, ``slope`` the factor turning it into a slope per grid step."""
    ngrid = states.shape[1]
    two_pi = 2 * math.pi
    for a in prange(rows.size):
        r = rows[a]
        for j in range(angles.size):
            u = np.mod(angles[j] + phase[a] - g0, two_pi) / h
            if not np.isfinite(u):  # a non-finite angle or phase has no grid cell
                out[a, j] = np.nan
                continue
            fl = np.floor(u)
            s = u - fl
            i0 = np.int64(fl) % ngrid
            i1 = (i0 + 1) % ngrid
            if not velocity:
                v0 = states[r, i0, col]
                v1 = states[r, i1, col]
                d0 = states[r, i0, dcol] * slope
                d1 = states[r, i1, dcol] * slope
                s2 = s * s
                s3 = s * s * s
                value = (
                    (2 * s3 - 3 * s2 + 1) * v0
                    + (s3 - 2 * s2 + s) * d0
                    + (3 * s2 - 2 * s3) * v1
                    + (s3 - s2) * d1
                )
            else:
                im = (i0 - 1) % ngrid
                i2 = (i0 + 2) % ngrid
                value = (
                    -s * (s - 1) * (s - 2) / 6 * states[r, im, col]
                    + (s + 1) * (s - 1) * (s - 2) / 2 * states[r, i0, col]
                    - (s + 1) * s * (s - 2) / 2 * states[r, i1, col]
                    + (s + 1) * s * (s - 1) / 6 * states[r, i2, col]
                )
            out[a, j] = value * factor


def interpolate_rows(
    states: np.ndarray,
    rows: np.ndarray,
    angles_rad: np.ndarray,
    phase_rad: np.ndarray,
    *,
    g0: float,
    h: float,
    col: int,
    velocity: bool,
    omega: float,
    factor: float,
) -> np.ndarray:
    """One state column of dense solutions ``states[rows]`` at ``angles_rad + phase_rad``.

    Parameters
    ----------
    states : numpy.ndarray
        ``(n_sets, n_grid, n_state)`` states on the grid ``g0 + i h`` (rad), ``i < n_grid``,
        one revolution (``n_grid h = 2 pi``); velocities follow the displacements.
    rows : numpy.ndarray
        Which sets, ``(n,)`` integers.
    angles_rad : numpy.ndarray
        The record's cam angles, ``(m,)``.
    phase_rad : numpy.ndarray
        Each row's phase shift, ``(n,)``.
    g0, h : float
        The grid's first angle and spacing (rad).
    col : int
        The displacement column; for ``velocity``, its velocity is interpolated.
    velocity : bool
        Interpolate the velocity of ``col`` (four-point Lagrange) instead of the displacement
        (cubic Hermite with the velocity as slope).
    omega : float
        Camshaft angular speed (rad/s), which turns a velocity into a slope per grid step.
    factor : float
        Multiplies the result (to channel units).

    Returns
    -------
    numpy.ndarray
        ``(n, m)``; NaN where an angle or phase is not finite.

    Examples
    --------
    >>> n_grid = 360
    >>> grid = np.arange(n_grid) * (2 * np.pi / n_grid)
    >>> states = np.stack([np.sin(grid), np.cos(grid)], axis=-1)[None]  # omega = 1 rad/s
    >>> x = np.array([0.1234, 3.0])
    >>> lift = interpolate_rows(states, np.array([0]), x, np.zeros(1), g0=0.0,
    ...                         h=2 * np.pi / n_grid, col=0, velocity=False, omega=1.0,
    ...                         factor=1.0)
    >>> bool(np.max(np.abs(lift - np.sin(x))) < 1e-9)
    True
    """
    half = states.shape[2] // 2
    out = np.empty((rows.size, angles_rad.size))
    _fill(
        states,
        np.ascontiguousarray(rows, dtype=np.int64),
        np.ascontiguousarray(angles_rad, dtype=float),
        np.ascontiguousarray(phase_rad, dtype=float),
        float(g0),
        float(h),
        int(col + half if velocity else col),
        int(col + half),
        float(h / omega),
        bool(velocity),
        float(factor),
        out,
    )
    return out
