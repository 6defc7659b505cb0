"""Settling to the periodic state (issue 4): the compiled solver's Anderson extrapolation
against plain revolutions.

Plain revolutions are the fixed-point iteration of the revolution map, one compiled revolution
per call, each started from the previous one's end. The solver must reach the same periodic
state in fewer revolutions.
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


@pytest.mark.parametrize(("cam_rpm", "fewer_by"), [(3000.0, 1), (4000.0, 2)])
def test_extrapolation_settles_sooner_on_the_same_periodic_state(default_vt, cam_rpm, fewer_by):
    """At 3000 rpm 4 revolutions instead of 5, at 4000 rpm 5 instead of 7 (measured), and the
    end state is the fully converged periodic state within twice the settle tolerance."""
    fm = default_vt.forward_model
    settings = SolverSettings()
    p = fm.vector(fm.resolve(None), cam_rpm)
    _, status, revs, y_end = fm.solve_vectors(
        cam_rpm, p[None, :], angle_rad=np.zeros(1), settings=settings, return_end=True
    )
    assert status[0] == compiled.OK
    plain, _ = plain_revolutions(fm, p, cam_rpm, settings.settle_tol_m)
    _, periodic = plain_revolutions(fm, p, cam_rpm, 1e-14)
    assert revs[0] <= plain - fewer_by
    w = fm.settle_weights()
    assert np.max(np.abs(y_end[0] - periodic) * w) < 2 * settings.settle_tol_m
