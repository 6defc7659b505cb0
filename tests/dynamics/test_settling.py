"""Settling to the periodic state (issue 4): the compiled solver's Anderson extrapolation
against plain revolutions.

Plain revolutions are the fixed-point iteration of the revolution map, one compiled revolution
per call, each started from the previous one's end. The solver must reach the same periodic
state in fewer revolutions. The extrapolation itself is checked against a known answer: on an
affine map of dimension ``m``, Anderson's step with ``m`` residual differences lands exactly
on the fixed point.
"""

from __future__ import annotations

import numpy as np
import pytest

from valveid.dynamics.simulate import SolverSettings
from valveid.dynamics.solvers import compiled


def plain_revolutions(fm, p: np.ndarray, cam_rpm: float, tol: float) -> tuple[int, np.ndarray]:
    """Revolutions of the plain iteration until one changes the state by at most ``tol``
    (weighted as the solver weighs it), and the state after it."""
    w = fm.settle_weights()
    y = np.zeros(fm.n_state)
    for rev in range(1, 41):
        status, y_end = fm.revolution(p, cam_rpm, y)
        assert status in (compiled.OK, compiled.NOT_SETTLED)
        change = np.max(np.abs(y_end - y) * w)
        y = y_end
        if change <= tol:
            return rev, y
    raise AssertionError(f"plain revolutions did not settle to {tol} at {cam_rpm} rpm")


@pytest.mark.parametrize("cam_rpm", [3000.0, 4000.0])
def test_extrapolation_settles_sooner_on_the_same_periodic_state(default_vt, cam_rpm):
    """Fewer revolutions than the plain iteration to the same tolerance, and the end state is
    the fully converged periodic state within twice the settle tolerance."""
    fm = default_vt.forward_model
    settings = SolverSettings()
    p = fm.vector(fm.resolve(None), cam_rpm)
    _, status, revs, y_end = fm.solve_vectors(
        cam_rpm, p[None, :], angle_rad=np.zeros(1), settings=settings, return_end=True
    )
    assert status[0] == compiled.OK
    plain, _ = plain_revolutions(fm, p, cam_rpm, settings.settle_tol_m)
    _, periodic = plain_revolutions(fm, p, cam_rpm, 1e-14)
    assert revs[0] < plain
    w = fm.settle_weights()
    assert np.max(np.abs(y_end[0] - periodic) * w) < 2 * settings.settle_tol_m


@pytest.mark.parametrize("dim", [1, 2])
def test_anderson_step_is_exact_on_an_affine_map(dim):
    """For G(y) = A y + b in ``dim`` dimensions, ``dim + 1`` revolutions of the plain iteration
    and one Anderson step with ``dim`` differences give (I - A)^-1 b to 1e-10 (the residuals
    span the space, so the least-squares combination has zero residual), whatever the
    weights; the plain iterate after them is still far off."""
    rng = np.random.default_rng(dim)
    a = rng.uniform(-0.4, 0.4, (dim, dim)) + 0.5 * np.eye(dim)
    b = rng.normal(0.0, 1.0, dim)
    fixed = np.linalg.solve(np.eye(dim) - a, b)
    starts = np.zeros((3, dim))
    ends = np.zeros((3, dim))
    y = rng.normal(0.0, 5.0, dim)
    for i in range(dim + 1):
        starts[i], ends[i] = y, a @ y + b
        y = ends[i]
    out = np.empty(dim)
    compiled._anderson(starts, ends, dim + 1, rng.uniform(0.5, 2.0, dim), out)
    np.testing.assert_allclose(out, fixed, rtol=0, atol=1e-10 * np.max(np.abs(fixed)))
    assert np.max(np.abs(ends[dim] - fixed)) > 1e-3
