"""The hydraulic lash adjuster (``hla = "hydraulic"``): a high-pressure chamber with its own
pressure state, leak-down through the plunger clearance, a check valve that refills it from the
supply, and the plunger spring (docs/model.md, section 4).

The chamber under the plunger holds aerated oil at gauge pressure ``P``; the plunger's travel
into the lash adjuster ``Yt`` shrinks its volume ``V = Ae (He - Yt)``. Mass conservation with a
pressure-dependent effective bulk modulus ``E(P)`` gives

    dP/dt = E(P) / V * (Ae dYt/dt - Q_leak + Q_valve)

* **Aerated oil.** Free air of volume fraction ``alpha0`` at atmospheric pressure, compressed
  polytropically (``p V^n`` constant, ``n = 1`` isothermal), in oil of constant
  compressibility ``1 / E_l`` (its volume ``V_oil,0 (1 - P / E_l)``). With
  ``r0 = (alpha0 + nu) / (1 - alpha0)`` the air's volume over the oil's at atmospheric
  pressure (``nu`` the gas nucleus below) and ``pi = (p_atm / p)^(1/n)`` at absolute pressure
  ``p = P + p_atm``, the mixture's effective bulk modulus ``-V dP/dV`` is

      E = (1 - P / E_l + r0 pi) / (1 / E_l + r0 pi / (n p))

  the free-air model that Gholizadeh, Burton and Schoenau ("Fluid bulk modulus: comparison of
  low pressure models", International Journal of Fluid Power 13(1), 2012) compare as the
  standard form below the critical pressure (also Merritt, "Hydraulic Control Systems", 1967,
  section 2.3). It is exact for that mixture: integrating the equation above for a sealed
  chamber gives the mixture's volume law, which ``tests/dynamics/test_hla.py`` checks by
  energy conservation. A gas nucleus of :data:`GAS_NUCLEUS` is always present, so that a
  chamber pulled below the supply faster than the valve can fill it cavitates (its gas expands
  towards zero absolute pressure) instead of reaching a negative absolute pressure.
* **Leak-down** through the plunger-body clearance into the reservoir at supply pressure:
  annular Poiseuille flow ``Q_leak = pi D h^3 (1 + 1.5 e^2) / (12 mu L) (P - P_s)`` (``D`` the
  plunger diameter, ``h`` the radial clearance, ``e`` the eccentricity ratio, ``L`` the leak
  length; e.g. Merritt, section 4.6). The plunger's own shear drag and the Couette flow it
  drags along are smaller by ``h^2 / Rp^2`` and ``h / Rp`` and are neglected.
* **Plunger stop**: the plunger extends at most ``hla_plunger_stroke`` beyond its working
  position before its retaining ring stops it (a compression-only spring of
  :data:`STOP_STIFFNESS`); only a lash adjuster pumping up far reaches it.
* **Check valve**: a ball whose opening ``c`` (0 shut, 1 fully lifted) follows its quasi-static
  lift, smooth in ``x = (P_s - P - dp_open) / dp_band`` (``3 x^2 - 2 x^3`` on [0, 1]), with a
  first-order lag ``tau`` (the closing delay: after the pressure difference falls below the
  opening pressure it is 95 % shut after ``3 tau``, and reverse flow passes while it closes;
  below an opening of :data:`SHUT` it passes nothing). Its flow is an orifice,
  ``Q_valve = c Cd A sqrt(2 / rho) d / (d^2 + P_LAMINAR^2)^(1/4)`` with ``d = P_s - P``:
  the turbulent ``sqrt(2 |d| / rho)`` above :data:`P_LAMINAR`, laminar (linear) below.

The chamber and an open valve relax towards each other within microseconds (``V / (E G)``
with ``G`` the valve's conductance), far faster than anything in the valve train, and an
explicit solver cannot step that. While the valve is open, the pressure therefore relaxes
towards its quasi-steady value ``P_q`` (where the valve passes exactly the flow the plunger
and the leak need) with the physical relaxation time and :data:`RELAX_TIME_S` in series (a
singular-perturbation reduction): the rate ``r`` of the equation above becomes
``r |P_q - P| / (|P_q - P| + RELAX_TIME_S |r|)``, so the quasi-steady pressure of a refill is
exact and only transients faster than that lag. The reported valve flow is the one that
conserves the chamber's mass. Where the valve cannot pass the flow even against a vacuum (it is
saturated: the chamber cavitates) the physical rate applies.

The parameter block (``H_*`` offsets, at ``model.HYD`` in a solver vector) is filled by
:func:`fill_block` from the registry's ``hla_*`` values; the solvers take it as their ``hyd``
argument (``model.hydraulic_block``), so that the paper variant's compiled code never carries
this module's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numba.extending import register_jitable

P_ATM = 101325.0  # the air fraction's reference pressure, Pa (absolute)
GAS_NUCLEUS = 1e-6  # free gas always present (volume fraction at p_atm): the chamber cavitates
P_LAMINAR = 1e3  # the check valve's orifice law is linear below this pressure difference, Pa
RELAX_TIME_S = 1e-5  # fastest relaxation of the chamber through the open check valve
P_VAPOUR = 2e3  # absolute pressure below which the valve cannot pull the chamber (cavitation)
STOP_STIFFNESS = 5e7  # the plunger's retaining ring, N/m (of the order of the steel contacts)
SHUT = 1e-9  # check-valve opening below which it passes nothing (a millionth of the leak's flow)
(
    H_AREA,
    H_LENGTH,
    H_COND,
    H_PS,
    H_INV_EL,
    H_GAS,
    H_INV_N,
    H_VALVE_K,
    H_OPEN,
    H_INV_BAND,
    H_INV_TAU,
    H_STROKE,
) = range(12)
N_HYD = 12


def plunger_area(params: Mapping[str, float]) -> float:
    """The plunger's pressed area Ae = pi Rp^2, m^2."""
    return math.pi * params["hla_plunger_radius"] ** 2


def leak_conductance(params: Mapping[str, float]) -> float:
    """Annular Poiseuille conductance of the plunger clearance, m^3 / (s Pa)."""
    h, e = params["hla_clearance"], params["hla_eccentricity"]
    d = 2.0 * params["hla_plunger_radius"]
    return (
        math.pi
        * d
        * h**3
        * (1.0 + 1.5 * e * e)
        / (12.0 * params["hla_oil_viscosity"] * (params["hla_leak_length"]))
    )


def static_force(params: Mapping[str, float]) -> float:
    """The lash adjuster's force at rest, N: the supply pressure on the plunger (the chamber is
    at supply pressure, leak and valve carry nothing) plus the plunger spring's preload."""
    return params["hla_supply_pressure"] * plunger_area(params) + params["tappet_spring_preload"]


def fill_block(params: Mapping[str, float], out: np.ndarray) -> None:
    """Write the solver's hydraulic block (``N_HYD`` entries, ``H_*`` order) into ``out``."""
    alpha = params["hla_air_fraction"]
    out[H_AREA] = plunger_area(params)
    out[H_LENGTH] = params["hla_chamber_length"]
    out[H_COND] = leak_conductance(params)
    out[H_PS] = params["hla_supply_pressure"]
    out[H_INV_EL] = 1.0 / params["hla_oil_bulk_modulus"]
    out[H_GAS] = (alpha + GAS_NUCLEUS) / (1.0 - alpha)
    out[H_INV_N] = 1.0 / params["hla_polytropic_index"]
    out[H_VALVE_K] = params["hla_check_flow_area"] * math.sqrt(2.0 / params["hla_oil_density"])
    out[H_OPEN] = params["hla_check_open_pressure"]
    out[H_INV_BAND] = 1.0 / params["hla_check_full_open"]
    out[H_INV_TAU] = 1.0 / params["hla_check_delay"]
    out[H_STROKE] = params["hla_plunger_stroke"]


@register_jitable
def bulk_modulus(pg, h, i, volume=1.0):
    """The aerated oil's effective bulk modulus ``E`` at gauge pressure ``pg`` (Pa), per
    ``volume`` (``E / V``, the chamber's pressure rise per volume squeezed in), parameters
    ``h[i + H_*]``."""
    pabs = max(pg + P_ATM, 1.0)
    inv_n = h[i + H_INV_N]
    # the air's volume over the oil's at atmospheric pressure, per the oil's, times p: r0 pi p
    rp = P_ATM if inv_n == 1.0 else pabs * (P_ATM / pabs) ** inv_n
    rp *= h[i + H_GAS]
    oil = 1.0 - pg * h[i + H_INV_EL]  # the oil's volume over its volume at atmospheric
    return pabs * (oil * pabs + rp) / ((h[i + H_INV_EL] * pabs * pabs + rp * inv_n) * volume)


@register_jitable
def _orifice(dp):
    """Orifice law ``dp / (dp^2 + P_LAMINAR^2)^(1/4)``, the flow per ``Cd A sqrt(2 / rho)``:
    ``sign(dp) sqrt(|dp|)`` (turbulent) above ``P_LAMINAR``, linear (laminar) below, smooth."""
    return dp / math.sqrt(math.sqrt(dp * dp + P_LAMINAR * P_LAMINAR))


@register_jitable
def _orifice_inverse(x):
    """The pressure difference at which :func:`_orifice` equals ``x`` (its closed form: the
    root of ``d^4 - x^4 d^2 - x^4 P_LAMINAR^2 = 0``)."""
    x2 = x * x
    if x2 >= P_LAMINAR:  # the same root, written so that it cannot overflow
        r = P_LAMINAR / x2
        d = x2 * math.sqrt(0.5 * (1.0 + math.sqrt(1.0 + 4.0 * r * r)))
    else:
        x4 = x2 * x2
        d = math.sqrt(0.5 * (x4 + math.sqrt(x4 * x4 + 4.0 * x4 * P_LAMINAR * P_LAMINAR)))
    return d if x >= 0.0 else -d


@register_jitable
def chamber(h, i, yt, vt, dp, cv):
    """The chamber's pressure rate and the check valve's opening rate.

    Parameters
    ----------
    h, i
        The parameter vector and the offset of its hydraulic block.
    yt, vt
        Plunger travel into the lash adjuster (m) and its rate.
    dp
        Chamber pressure above the supply pressure, Pa (the state; 0 at rest).
    cv
        Check-valve opening, 0 to 1 (the state; 0 at rest).

    Returns
    -------
    tuple
        ``(gauge pressure, push, d(dp)/dt, d(cv)/dt, leak flow out, valve flow in)``: the
        chamber's pressure, its force on the plunger less the retaining ring's once the plunger
        has extended by its stroke (N, outwards), the states' rates, flows in m^3/s.
    """
    area = h[i + H_AREA]
    pg = h[i + H_PS] + dp
    stiff = bulk_modulus(pg, h, i, area * (h[i + H_LENGTH] - yt))  # E / V
    q_leak = h[i + H_COND] * dp
    q_out = q_leak - area * vt  # what the chamber loses other than through the valve
    q_valve = 0.0
    rate = -stiff * q_out
    if cv > SHUT:
        k = h[i + H_VALVE_K] * min(cv, 1.0)
        q_valve = k * _orifice(-dp)
        rate = stiff * (q_valve - q_out)
        dq = -_orifice_inverse(q_out / k)  # the quasi-steady chamber pressure, less P_s
        if h[i + H_PS] + dq + P_ATM > P_VAPOUR:  # else the valve is saturated: cavitation
            # the physical relaxation towards dq and RELAX_TIME_S in series
            gap = abs(dq - dp)
            if gap > 0.0:
                rate *= gap / (gap + RELAX_TIME_S * abs(rate))
                q_valve = q_out + rate / stiff
    x = min(max((-dp - h[i + H_OPEN]) * h[i + H_INV_BAND], 0.0), 1.0)
    target = x * x * (3.0 - 2.0 * x)  # the ball's lift, smooth at the opening and at its stop
    push = pg * area - STOP_STIFFNESS * max(0.0, -h[i + H_STROKE] - yt)
    return pg, push, rate, (target - cv) * h[i + H_INV_TAU], q_leak, q_valve
