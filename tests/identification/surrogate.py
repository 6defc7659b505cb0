"""A surrogate valve train for calibration studies of the statistics, microseconds a solve.

It has the interface :class:`~valveid.identification.problem.Problem` uses
(``forward_model.resolve / vector / solve_vectors``, ``output_angles_rad``), so every line of
the identification (the interpolation to the records' angles, the phase and offset nuisance
terms, the noise model, least squares, the ensembles, the stopping rule, the posterior)
runs as on the real train; only the periodic solution is an explicit, smooth function of
alpha, beta and c_cam instead of the integrated dynamics:

    valve (mm)  = 8 (1 + 0.3 (alpha - 0.6)) B(phi / w)
                  + 5e-4 log(c / 100) cos 3 phi
    tappet (mm) = 0.05 alpha sin(phi) + 0.03 beta cos(2 phi) + 2e-4 log(c / 100) sin(5 phi)

with ``B(x) = exp(-x^2)`` and the lift's width ``w = 0.8 (1 + 0.5 (beta - 0.4))`` rad. The
state's velocities are the derivatives in time, so the Hermite interpolation of Problem is
exact to O(h^4) as on the real train. c_cam (log scale, log-uniform prior on 10..1000 N s/m)
is weakly identified at micrometre noise, alpha and beta well: the two regimes of the real
problem.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from valveid.dynamics import model as m
from valveid.dynamics.solvers.compiled import OK
from valveid.parameters import REGISTRY

NAMES = ("alpha", "beta", "c_cam")
SLOTS = {name: i for i, name in enumerate(NAMES)}


def _shapes(p: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, ...]:
    """Valve and tappet displacement (mm) and their derivatives in phi, ``(n, m)`` each."""
    a, b, c = (p[:, SLOTS[n]][:, None] for n in NAMES)
    lc = np.log(c / 100.0)
    width = 0.8 * (1.0 + 0.5 * (b - 0.4))
    x = phi[None, :] / width
    lift = 8.0 * (1.0 + 0.3 * (a - 0.6)) * np.exp(-x * x)
    valve = lift + 5e-4 * lc * np.cos(3 * phi)
    dvalve = lift * (-2.0 * x / width) - 1.5e-3 * lc * np.sin(3 * phi)
    tappet = 0.05 * a * np.sin(phi) + 0.03 * b * np.cos(2 * phi) + 2e-4 * lc * np.sin(5 * phi)
    dtappet = 0.05 * a * np.cos(phi) - 0.06 * b * np.sin(2 * phi) + 1e-3 * lc * np.cos(5 * phi)
    return valve, dvalve, tappet, dtappet


class SurrogateModel:
    """The forward model's interface, on the explicit solution of the module docstring."""

    n_state = 4

    def resolve(self, overrides):
        values = {
            n: spec.lower if math.isfinite(spec.lower) else 0.0 for n, spec in REGISTRY.items()
        }
        values.update({"alpha": 0.6, "beta": 0.4, "c_cam": 100.0})
        values.update(overrides or {})
        return values

    def vector(self, params, cam_rpm):
        out = np.zeros(max(m.OMEGA + 1, len(NAMES)))
        for name, i in SLOTS.items():
            out[i] = params[name]
        out[m.OMEGA] = 2 * math.pi * cam_rpm / 60.0
        return out

    def solve_vectors(
        self, cam_rpm, pvecs, *, angle_rad, settings, y0=None, columns=None, return_end=False
    ):
        valve, dvalve, tappet, dtappet = _shapes(pvecs, np.asarray(angle_rad))
        omega = pvecs[:, m.OMEGA][:, None]
        states = np.stack([valve, tappet, dvalve * omega, dtappet * omega], axis=2) * 1e-3
        if columns is not None:
            states = states[:, :, columns]
        status = np.full(len(pvecs), OK)
        revs = np.ones(len(pvecs), dtype=int)
        if return_end:
            return states, status, revs, states[:, -1, :].copy()
        return states, status, revs


def surrogate_valvetrain() -> SimpleNamespace:
    """What Problem uses of a Valvetrain, on :class:`SurrogateModel`."""

    def output_angles_rad(angles_deg, step_deg):
        return np.radians(np.arange(-180.0, 180.0, step_deg))

    return SimpleNamespace(
        forward_model=SurrogateModel(),
        output_angles_rad=output_angles_rad,
        config=SimpleNamespace(source="surrogate", changes={}),
        cam_replaced=False,
        hla="paper",
    )
