"""A lash-adjuster rig: the hydraulic lash adjuster alone, its plunger loaded by a force (or
moved along a prescribed path), integrated by scipy's Radau at tight tolerances.

The chamber is the model's own (:func:`valveid.dynamics.hla.chamber`, run as Python); the rig
adds a plunger mass, an optional dashpot (a rig's damper, so that a load step does not ring the
plunger on its oil spring for the whole run) and the load. Everything the tests compare it
with (Poiseuille's leak, the paper's Ke and Ct, the mixture's volume law) they compute
themselves from the dimensions, not through the module.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np
from energy_tools import P_ATM, mixture_volume  # noqa: F401  (the tests use them from here)
from scipy.integrate import solve_ivp

from valveid import Valvetrain
from valveid.dynamics import hla


def hla_params(**overrides: float) -> dict[str, float]:
    """The default valve train's registry values with overrides."""
    values = Valvetrain.default().parameters
    values.update(overrides)
    return values


def block(params: Mapping[str, float]) -> np.ndarray:
    """The solver's hydraulic block for these values (no bounds checked)."""
    out = np.zeros(hla.N_HYD)
    hla.fill_block(params, out)
    return out


def area(params: Mapping[str, float]) -> float:
    return math.pi * params["hla_plunger_radius"] ** 2


def poiseuille_conductance(params: Mapping[str, float]) -> float:
    """Annular Poiseuille flow per pressure difference through the eccentric clearance."""
    h, e = params["hla_clearance"], params["hla_eccentricity"]
    d = 2.0 * params["hla_plunger_radius"]
    mu, length = params["hla_oil_viscosity"], params["hla_leak_length"]
    return math.pi * d * h**3 * (1.0 + 1.5 * e**2) / (12.0 * mu * length)


def run(
    params: Mapping[str, float],
    load: Callable[[float, float, float], float],
    t_end: float,
    *,
    h: np.ndarray | None = None,
    mass: float = 0.0284,
    dashpot: float = 0.0,
    y0=(0.0, 0.0, 0.0, 0.0),
    t_eval: np.ndarray | None = None,
    events=None,
    rtol: float = 1e-10,
    max_step: float = np.inf,
):
    """Integrate the plunger ``[Yt, dYt/dt, dP, c]`` under ``load(t, Yt, dYt/dt)`` (N, pushing
    the plunger in) with the plunger spring of ``params``; the solve_ivp result."""
    h = block(params) if h is None else h
    f_sp, k_sp = params["tappet_spring_preload"], params["tappet_spring_rate"]

    def rhs(t, y):
        yt, vt, dp, cv = y
        _, push, rate, rate_c, _, _ = hla.chamber(h, 0, yt, vt, dp, cv)
        force = push + f_sp + k_sp * yt + dashpot * vt
        return [vt, (load(t, yt, vt) - force) / mass, rate, rate_c]

    atol = [1e-13, 1e-10, 1e-4, 1e-10]
    return solve_ivp(
        rhs,
        (0.0, t_end),
        list(y0),
        method="Radau",
        rtol=rtol,
        atol=atol,
        t_eval=t_eval,
        events=events,
        dense_output=t_eval is None and events is None,
        max_step=max_step,
    )


def driven(
    params: Mapping[str, float],
    motion: Callable[[float], tuple[float, float]],
    t_eval: np.ndarray,
    *,
    h: np.ndarray | None = None,
    rtol: float = 1e-10,
):
    """The chamber with the plunger moved along ``motion(t) -> (Yt, dYt/dt)``: the chamber's
    force on the plunger (N), its pressure (Pa), valve flow (m^3/s) and valve opening at
    ``t_eval``."""
    h = block(params) if h is None else h

    def rhs(t, y):
        yt, vt = motion(t)
        _, _, rate, rate_c, _, _ = hla.chamber(h, 0, yt, vt, y[0], y[1])
        return [rate, rate_c]

    sol = solve_ivp(
        rhs,
        (0.0, float(t_eval[-1])),
        [0.0, 0.0],
        method="Radau",
        rtol=rtol,
        atol=[1e-4, 1e-10],
        t_eval=t_eval,
    )
    assert sol.success, sol.message
    out = np.array(
        [hla.chamber(h, 0, *motion(t), sol.y[0, j], sol.y[1, j]) for j, t in enumerate(sol.t)]
    )
    return out[:, 1], out[:, 0], out[:, 5], sol.y[1]
