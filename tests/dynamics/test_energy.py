"""Energy conservation of the undamped model: the equations of motion come from one potential.

With every damper off and the cam at rest, the 6-DOF model is a conservative system. Its total
energy, with the potential written here from the force laws of
:func:`valveid.dynamics.model.rhs_into` (each contact ``U = F_pre delta + k delta^2 / 2``
for its compression ``delta``; the valve spring's installed force ``F0`` acting on the valve and
its three springs; the lash adjuster ``(FH + FSP) Yt + (KH + KSP) Yt^2 / 2``, oil chamber and
plunger spring) and the kinetic energy of the six
masses (the follower's rotation included), must stay constant. A lever arm missing from a
moment, a force acting on the wrong body, a wrong mass or a sign error in any coupling makes the
forces non-conservative (or inconsistent with the energy) and the energy drift by 1e-4 to 1e-2.
"""

from __future__ import annotations

import numpy as np
import pytest

from valveid.dynamics import model as m
from valveid.dynamics.simulate import SolverSettings
from valveid.dynamics.solvers import compiled

UNDAMPED = dict(c_cam=0.0, c_tappet=0.0, c_valve=0.0, c_seat=0.0, spring_zeta=0.0, beta=0.0)
DURATION_S = 0.02
OUTPUT_DT_S = 20e-6
RTOL, ATOL_M = 1e-12, 1e-16
DRIFT_TOL = 1e-6


def initial_state() -> np.ndarray:
    """A small displacement about the base-circle equilibrium (SI).

    Valve 0.4 um into the seat, follower 0.2 um up and turned 2 urad, first spring mass 1.2 um:
    the contact forces then stay above a third of their preloads (checked), so no contact
    opens and the motion stays on the smooth, linear branch of every force law.
    """
    y0 = np.zeros(m.NSTATE)
    y0[0], y0[2], y0[3], y0[4] = -4e-7, 2e-7, 2e-6, 1.2e-6
    return y0


def free_vibration(fm, overrides, *, perturb: tuple[int, float] | None = None):
    """Integrate 0.02 s with the cam at rest; return (times, states, parameter vector)."""
    p = fm.vector(fm.resolve(overrides), cam_rpm=100.0)
    p[m.OMEGA] = 0.0
    p_solve = p.copy()
    if perturb is not None:
        p_solve[perturb[0]] *= perturb[1]
        m.set_reciprocals(p_solve)
    t = np.arange(0.0, DURATION_S, OUTPUT_DT_S)
    out = np.empty((t.size, m.NSTATE))
    atol = SolverSettings(rtol=RTOL, atol_m=ATOL_M).atol()
    status, _, _, _ = compiled.solve_periodic(
        initial_state(),
        p_solve,
        fm.tab,
        DURATION_S,
        t,
        RTOL,
        atol,
        1e-5,
        10_000_000,
        1,
        np.inf,
        fm.settle_weights(),
        out,
    )
    assert status == compiled.OK
    return t, out, p


def total_energy(t: np.ndarray, y: np.ndarray, p: np.ndarray, tab: np.ndarray) -> np.ndarray:
    """Kinetic plus potential energy (J) of each state, relative to the equilibrium."""
    f = compiled.along(t, y, p, tab)[0]
    yv, yt, yf, th, ys1, ys2 = y[:, :6].T
    e, at, ac, av = f[:, m.CAM_E], f[:, m.ARM_T], f[:, m.ARM_C], f[:, m.ARM_V]
    compression = {  # (preload, stiffness, compression)
        "cam": (p[m.FC0], p[m.KC], e - yf - ac * th),
        "tappet": (p[m.FT0], p[m.KT], yf + at * th - yt),
        "valve": (p[m.FV0], p[m.KV], yf + av * th - yv),
        "seat": (p[m.FS0], p[m.KS], -yv),
    }
    u = sum(f0 * d + 0.5 * k * d**2 for f0, k, d in compression.values())
    u = u + (p[m.FH] + p[m.FSP]) * yt + 0.5 * (p[m.KH] + p[m.KSP]) * yt**2
    u = (
        u
        + p[m.F0] * yv
        + 0.5 * (p[m.K1] * (yv - ys1) ** 2 + p[m.K2] * (ys1 - ys2) ** 2 + p[m.K3] * ys2**2)
    )
    masses = p[[m.MV, m.MT, m.MF, m.IF, m.M1, m.M2]]
    kinetic = 0.5 * np.sum(masses * y[:, 6:] ** 2, axis=1)
    for name, (f0, _, d) in compression.items():
        assert np.all(f0 + compression[name][1] * d > f0 / 3.0), f"{name} contact nearly opened"
    return kinetic + u


@pytest.fixture(scope="module")
def fm(default_vt):
    return default_vt.forward_model


def test_undamped_free_vibration_conserves_energy(fm):
    """max |E - E0| / E0 < 1e-6 over 0.02 s (hundreds of periods of every mode).

    Tolerance: the Dormand-Prince integrator is not symplectic; at rtol 1e-12, atol 1e-16 m
    (the motion is ~1e-7 m, so atol sets the error) its drift here is ~4e-7, and it shrinks
    about tenfold per tenfold tighter atol: what remains is integration error, not the model.
    The coarser rtol 1e-10 / atol 1e-13 m drifts ~4e-4 at this amplitude (the brief's
    micrometre amplitudes open the contacts, leaving the smooth branch).
    """
    t, y, p = free_vibration(fm, UNDAMPED)
    energy = total_energy(t, y, p, fm.tab)
    assert energy[0] > 1e-5  # every term excited: about 2e-5 J
    assert np.ptp(y[:, 1]) > 1e-7 and np.ptp(y[:, 3]) > 1e-5  # tappet and rotation move
    assert np.max(np.abs(energy - energy[0])) / energy[0] < DRIFT_TOL


def test_damping_dissipates_energy(fm):
    """Negative control: with the default dampers on, the energy falls by more than 1 %."""
    t, y, p = free_vibration(fm, {})
    energy = total_energy(t, y, p, fm.tab)
    assert energy[-1] < 0.99 * energy[0]
    assert np.all(np.diff(energy) < 1e-3 * energy[0])  # never gains energy beyond noise


@pytest.mark.parametrize(
    ("index", "name"),
    [
        (m.IF, "inertia"),
        (m.MT, "tappet mass"),
        (m.KH, "lash-adjuster stiffness"),
        (m.K2, "spring stiffness"),
    ],
)
def test_energy_check_detects_an_inconsistent_equation(fm, index, name):
    """Control of the test's power: integrating with one parameter 1 % off from the one in the
    energy (a stand-in for an equation that uses a wrong coefficient) breaks the balance by far
    more than the tolerance (10x)."""
    t, y, p = free_vibration(fm, UNDAMPED, perturb=(index, 1.01))
    energy = total_energy(t, y, p, fm.tab)
    assert np.max(np.abs(energy - energy[0])) / energy[0] > 10 * DRIFT_TOL, name
