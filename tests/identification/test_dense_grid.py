"""The dense solutions' interpolation to record angles: known answers on analytic periodic
functions, the order of accuracy, the grid's wrap-around, the rows and the phase shift."""

from __future__ import annotations

import numpy as np

from valveid.identification.dense_grid import interpolate_rows

OMEGA = 250.0  # rad/s: a velocity is omega times the angle derivative


def _states(n_grid: int, g0: float) -> tuple[np.ndarray, float]:
    """Two sets on the grid ``g0 + i h``: columns (x, z, dx/dt, dz/dt) of periodic functions."""
    h = 2 * np.pi / n_grid
    a = g0 + h * np.arange(n_grid)
    sets = []
    for k in (1.0, 2.0):
        x, dx = np.sin(k * a) + 0.3 * np.cos(3 * a), k * np.cos(k * a) - 0.9 * np.sin(3 * a)
        z, dz = np.exp(np.cos(a)), -np.sin(a) * np.exp(np.cos(a))
        sets.append(np.stack([x, z, OMEGA * dx, OMEGA * dz], axis=-1))
    return np.stack(sets), h


def _exact(k: float, x: np.ndarray) -> dict[str, np.ndarray]:
    return {
        "x": np.sin(k * x) + 0.3 * np.cos(3 * x),
        "z": np.exp(np.cos(x)),
        "dx": OMEGA * (k * np.cos(k * x) - 0.9 * np.sin(3 * x)),
    }


def _errors(n_grid: int) -> tuple[float, float]:
    g0 = -2.5
    states, h = _states(n_grid, g0)
    angles = np.linspace(-4.0, 4.0, 301)  # beyond the grid's first angle on both sides: wraps
    phase = np.array([0.0, 0.37])
    rows = np.array([1, 0])
    kwargs = dict(g0=g0, h=h, omega=OMEGA, factor=1.0)
    lift = interpolate_rows(states, rows, angles, phase, col=0, velocity=False, **kwargs)
    speed = interpolate_rows(states, rows, angles, phase, col=0, velocity=True, **kwargs)
    shape_err = speed_err = 0.0
    for a, (r, ph) in enumerate(zip(rows, phase, strict=True)):
        exact = _exact(1.0 + r, angles + ph)
        shape_err = max(shape_err, float(np.max(np.abs(lift[a] - exact["x"]))))
        speed_err = max(speed_err, float(np.max(np.abs(speed[a] - exact["dx"]) / OMEGA)))
    return shape_err, speed_err


def test_interpolation_is_fourth_order_for_displacements_and_velocities():
    """Cubic Hermite (the velocity as slope) and four-point Lagrange: the error falls by about
    2^4 per halving of the grid spacing, and at 0.25 degrees it is below 1e-9 of the unit
    amplitude; a linear interpolation (error O(h^2)) or a shifted index fails both."""
    e720, v720 = _errors(720)
    e1440, v1440 = _errors(1440)
    assert e1440 < 1e-9
    assert 12.0 < e720 / e1440 < 20.0
    assert 12.0 < v720 / v1440 < 20.0


def test_rows_columns_factor_and_phase():
    """Each output row is its own set's column (rows repeated and reordered), shifted by its
    own phase, times the factor; the second displacement column reads its own slope."""
    g0 = 0.1
    states, h = _states(1440, g0)
    angles = np.radians(np.arange(-180.0, 180.0, 7.3))
    rows = np.array([1, 1, 0])
    phase = np.array([0.0, -0.2, 0.5])
    z = interpolate_rows(
        states, rows, angles, phase, g0=g0, h=h, col=1, velocity=False, omega=OMEGA, factor=1e3
    )
    for a, ph in enumerate(phase):
        np.testing.assert_allclose(z[a], 1e3 * _exact(1.0, angles + ph)["z"], atol=1e-6)
    assert not np.allclose(z[0], z[1])  # the phase moved it
    bad = interpolate_rows(
        states,
        rows,
        angles,
        np.array([0.0, np.nan, 0.5]),
        g0=g0,
        h=h,
        col=1,
        velocity=False,
        omega=OMEGA,
        factor=1e3,
    )
    assert np.all(np.isnan(bad[1]))  # a phase without a grid cell gives NaN, not a stray read
    np.testing.assert_array_equal(bad[[0, 2]], z[[0, 2]])
