"""The equations of motion (the paper's 6 DOF, or more spring masses): the one definition of
the physics.

State ``y`` (SI): ``[Yv, Yt, Yf, theta_f, Ys1, ..., Ysn]`` and their time derivatives. ``Yv``
valve lift, ``Yt`` plunger travel into the lash adjuster, ``Yf`` vertical travel of the
follower's mass centre, ``theta_f`` follower rotation, ``Ys1 ... Ysn`` valve-spring masses
(``n = 2``, the paper's 6 DOF, unless a richer spring is asked for). All are
measured from the static equilibrium on the base circle and positive in the valve-opening
direction (docs/model.md derives every term).

The functions here are written once, in plain Python on arrays, and decorated with numba's
``register_jitable``: called from Python they run as Python (the ``solver="python"`` path, the
hand-written scipy LSODA baseline, uses them so), and called from compiled code they are
compiled into it (the compiled solver, and ``rhs_compiled`` that the Radau reference calls).
There is no second copy of the equations.

Parameter vector ``p``: indices are the module constants below; :func:`build_vector` fills it
from registry values. Table ``tab`` (``NTAB`` columns over a uniform periodic cam-angle grid):
effective cam lift ``e``, its derivative ``de/dtheta``, and the lever arms (tappet, cam, valve)
with their derivatives, for cubic Hermite interpolation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numba.extending import register_jitable
from scipy.interpolate import CubicSpline

from valveid.dynamics.spring import SpringChain, TwoMassSpring
from valveid.errors import GeometryError
from valveid.kinematics.table import KinematicsTable

(
    MV,
    MT,
    MF,
    IF,
    F0,
    KC,
    CC,
    KT,
    CT,
    KV,
    CV,
    KS,
    CS,
    KH,
    CH_DOWN,
    CH_UP,
    FH,
    FSP,
    KSP,
    FC0,
    FT0,
    FV0,
    FS0,
    OMEGA,
    THETA0,
    GRID0,
    DGRID,
    NGRID,
    NSPRING,
    INV_MV,
    INV_MT,
    INV_MF,
    INV_IF,
    INV_DGRID,
) = range(34)
# INV_* are reciprocals that build_vector derives from the entries they name: the right-hand side
# multiplies instead of dividing, 5 % of a solve (measured). The valve-spring chain follows the
# fixed part of p: n masses, n + 1 stiffnesses, n + 1 dampers, then the n masses' reciprocals.
SPRING = 34
# Aliases for the paper's two-mass spring (n = 2).
M1, M2, K1, K2, K3, C1, C2, C3 = range(SPRING, SPRING + 8)
NSTATE = 12  # state size with the two-mass spring; in general 2 * (4 + n)
# Columns of the force vector written by rhs_into; spring element j at F_SPRING1 + j. ON_* are
# the four compression-only contacts' indicators (see _contact_indicator): positive exactly while
# the contact carries force, continuous, so their zero crossings are where contacts close and
# open. The events and the compiled solver's contact switching are read off them.
(F_CAM, F_TAPPET, F_VALVE, F_SEAT, F_HLA, ARM_T, ARM_C, ARM_V, CAM_E, CAM_DE) = range(10)
(ON_CAM, ON_TAPPET, ON_VALVE, ON_SEAT) = range(10, 14)
F_SPRING1 = 14
F_SPRING2, F_SPRING3 = 15, 16
NFORCE = 17  # force-vector size with the two-mass spring; in general 15 + n
# Table columns.
(T_E, T_DE, T_AT, T_DAT, T_AC, T_DAC, T_AV, T_DAV) = range(8)
NTAB = 8


def n_par(n_spring: int) -> int:
    """Length of the parameter vector with an ``n_spring``-mass valve spring."""
    return SPRING + 4 * n_spring + 2


def n_state(n_spring: int) -> int:
    """State size with an ``n_spring``-mass valve spring."""
    return 2 * (4 + n_spring)


@register_jitable
def n_force(p):
    """Force-vector size for parameter vector ``p``."""
    return F_SPRING1 + int(p[NSPRING]) + 1


@register_jitable
def _contact_indicator(elastic, damping):
    """``min(elastic, elastic + damping)``: positive exactly while a compression-only contact
    carries force, that is while the bodies overlap (``elastic > 0``) and the damper does not
    pull the total below zero. Continuous in the state, unlike the force: where a contact closes,
    the damper's force jumps from nothing to the closing speed times its coefficient."""
    return min(elastic, elastic + damping)


@register_jitable
def _compression_force(indicator, elastic, damping):
    """Compression-only contact, given its indicator: no force while open, never a pull."""
    return elastic + damping if indicator > 0.0 else 0.0


@register_jitable
def rhs_into(t, y, p, tab, f, dydt):
    """Right-hand side ``dy/dt`` of the equations of motion, written into ``dydt``; every
    internal force of the model (``NFORCE`` columns) is written into ``f``.

    One function body on purpose: split into helpers that return tuples (a table lookup per
    column, the contact forces), the compiled solver ran 1.6 times slower.
    """
    # Cam input and lever arms: cubic Hermite between table rows i0 and i1, with value weights
    # w* and slope weights g* shared by the four columns (each value, then its derivative).
    theta = p[THETA0] + p[OMEGA] * t
    n = int(p[NGRID])
    h = p[DGRID]
    u = (theta - p[GRID0]) * p[INV_DGRID]
    k = math.floor(u)
    s = u - k
    i0 = int(k)
    if i0 < 0 or i0 >= n:  # the solvers keep t within one revolution: no division there
        i0 %= n
    i1 = i0 + 1
    if i1 == n:
        i1 = 0
    s2 = s * s
    s3 = s2 * s
    w0, w1, w2, w3 = 2 * s3 - 3 * s2 + 1, (s3 - 2 * s2 + s) * h, 3 * s2 - 2 * s3, (s3 - s2) * h
    g0, g1, g3 = (6 * s2 - 6 * s) * p[INV_DGRID], 3 * s2 - 4 * s + 1, 3 * s2 - 2 * s
    a, b = tab[i0], tab[i1]
    e = w0 * a[T_E] + w1 * a[T_DE] + w2 * b[T_E] + w3 * b[T_DE]
    de = g0 * (a[T_E] - b[T_E]) + g1 * a[T_DE] + g3 * b[T_DE]
    at = w0 * a[T_AT] + w1 * a[T_DAT] + w2 * b[T_AT] + w3 * b[T_DAT]
    dat = g0 * (a[T_AT] - b[T_AT]) + g1 * a[T_DAT] + g3 * b[T_DAT]
    ac = w0 * a[T_AC] + w1 * a[T_DAC] + w2 * b[T_AC] + w3 * b[T_DAC]
    dac = g0 * (a[T_AC] - b[T_AC]) + g1 * a[T_DAC] + g3 * b[T_DAC]
    av = w0 * a[T_AV] + w1 * a[T_DAV] + w2 * b[T_AV] + w3 * b[T_DAV]
    dav = g0 * (a[T_AV] - b[T_AV]) + g1 * a[T_DAV] + g3 * b[T_DAV]
    w = p[OMEGA]
    nq = y.size // 2
    yv, yt, yf, th = y[0], y[1], y[2], y[3]
    vv, vt, vf, vth = y[nq], y[nq + 1], y[nq + 2], y[nq + 3]
    # Follower displacement at a contact is Yf + arm * theta_f; the dampers act on the rate of
    # the contact compression, which includes the arm's own rate (the contact point slides
    # along the follower), so a rigid-body motion of the train stretches no damper.
    el_c = p[FC0] + p[KC] * (e - yf - ac * th)
    d_c = p[CC] * (w * de - vf - ac * vth - w * dac * th)
    el_t = p[FT0] + p[KT] * (yf + at * th - yt)
    d_t = p[CT] * (vf + at * vth + w * dat * th - vt)
    el_v = p[FV0] + p[KV] * (yf + av * th - yv)
    d_v = p[CV] * (vf + av * vth + w * dav * th - vv)
    el_s, d_s = p[FS0] - p[KS] * yv, -p[CS] * vv
    on_c = _contact_indicator(el_c, d_c)
    on_t = _contact_indicator(el_t, d_t)
    on_v = _contact_indicator(el_v, d_v)
    on_s = _contact_indicator(el_s, d_s)
    fc = _compression_force(on_c, el_c, d_c)
    ft = _compression_force(on_t, el_t, d_t)
    fv = _compression_force(on_v, el_v, d_v)
    fs = _compression_force(on_s, el_s, d_s)
    # The oil chamber pushes the plunger out with the supply pressure's force plus the blended
    # stiffness and leakage terms; it cannot pull (the check valve opens and the oil cavitates),
    # hence >= 0. The soft plunger spring pushes in parallel, whatever the oil does.
    leak = p[CH_DOWN] if vt > 0.0 else p[CH_UP]
    fh = max(0.0, p[FH] + p[KH] * yt + leak * vt) + p[FSP] + p[KSP] * yt
    f[F_CAM] = fc
    f[F_TAPPET] = ft
    f[F_VALVE] = fv
    f[F_SEAT] = fs
    f[F_HLA] = fh
    f[ARM_T] = at
    f[ARM_C] = ac
    f[ARM_V] = av
    f[CAM_E] = e
    f[CAM_DE] = de
    f[ON_CAM] = on_c
    f[ON_TAPPET] = on_t
    f[ON_VALVE] = on_v
    f[ON_SEAT] = on_s
    # Spring chain: element j joins node j (0 = valve, j = spring mass j) to node j + 1
    # (n + 1 = the cylinder head); its force is positive in compression beyond the preload.
    ns = int(p[NSPRING])
    for j in range(ns + 1):
        xa = yv if j == 0 else y[3 + j]
        va = vv if j == 0 else y[nq + 3 + j]
        xb = y[4 + j] if j < ns else 0.0
        vb = y[nq + 4 + j] if j < ns else 0.0
        f[F_SPRING1 + j] = p[SPRING + ns + j] * (xa - xb) + p[SPRING + 2 * ns + 1 + j] * (va - vb)
    for i in range(nq):
        dydt[i] = y[nq + i]
    dydt[nq] = (fv + fs - p[F0] - f[F_SPRING1]) * p[INV_MV]
    dydt[nq + 1] = (ft - fh) * p[INV_MT]
    dydt[nq + 2] = (fc - ft - fv) * p[INV_MF]
    dydt[nq + 3] = (ac * fc - at * ft - av * fv) * p[INV_IF]
    for j in range(ns):
        dydt[nq + 4 + j] = (f[F_SPRING1 + j] - f[F_SPRING1 + j + 1]) * p[SPRING + 3 * ns + 2 + j]


@register_jitable
def rhs(t, y, p, tab):
    """Allocating form of :func:`rhs_into`, ``f(t, y)`` for scipy's solvers."""
    dydt = np.empty(y.size)
    f = np.empty(n_force(p))
    rhs_into(t, y, p, tab, f, dydt)
    return dydt


def build_table(kin: KinematicsTable) -> tuple[np.ndarray, float, float]:
    """Interpolation table of the cam input and lever arms.

    Parameters
    ----------
    kin : KinematicsTable
        Kinematics on a uniform grid covering one revolution (endpoint excluded).

    Returns
    -------
    tab : numpy.ndarray
        ``(n, NTAB)`` values and cam-angle derivatives from periodic cubic splines.
    grid0, dgrid : float
        First angle and spacing of the grid, radians.
    """
    theta = kin.cam_angle_rad
    dgrid = float(theta[1] - theta[0])
    if not np.allclose(np.diff(theta), dgrid) or not np.isclose(theta.size * dgrid, 2 * np.pi):
        raise GeometryError("kinematics for the dynamics must be on a uniform one-revolution grid")
    knots = np.append(theta, theta[0] + 2 * np.pi)
    tab = np.empty((theta.size, NTAB))
    for col, values in (
        (T_E, kin.effective_cam_lift_m),
        (T_AT, kin.arm_tappet_m),
        (T_AC, kin.arm_cam_m),
        (T_AV, kin.arm_valve_m),
    ):
        spline = CubicSpline(knots, np.append(values, values[0]), bc_type="periodic")
        tab[:, col] = values
        tab[:, col + 1] = spline(theta, 1)
    return tab, float(theta[0]), dgrid


def static_preloads(
    params: Mapping[str, float], arms: tuple[float, float, float]
) -> dict[str, float]:
    """Contact forces at rest on the base circle (N): tappet, valve, cam, seat.

    The lash adjuster's static force presses the follower against cam and valve; moment
    balance about the mass centre splits it; the valve spring's installed force, less the
    follower's push, rests on the seat.

    Raises
    ------
    GeometryError
        If the follower's push on the valve would exceed the spring preload (valve never closes).
    """
    at, ac, av = arms
    ft = params["tappet_preload"]
    fv = ft * (ac - at) / (av - ac)
    fc = ft + fv
    fs = params["spring_preload"] - fv
    if fs <= 0.0 or fc <= 0.0 or fv < 0.0:
        raise GeometryError(
            f"no static equilibrium on the base circle: valve push {fv:.1f} N against a spring "
            f"preload of {params['spring_preload']:.1f} N (cam contact {fc:.1f} N)"
        )
    return {"tappet": ft, "valve": fv, "cam": fc, "seat": fs}


def build_vector(
    params: Mapping[str, float],
    arms: tuple[float, float, float],
    *,
    omega: float,
    theta_start: float,
    grid0: float,
    dgrid: float,
    ngrid: int,
    spring_masses: int = 2,
) -> np.ndarray:
    """The solver's parameter vector from registry values (SI).

    Parameters
    ----------
    params : mapping
        Every registry parameter.
    arms : tuple of float
        Lever arms (tappet, cam, valve) on the base circle, m.
    omega : float
        Camshaft angular speed, rad/s.
    theta_start : float
        Cam angle at ``t = 0``, rad.
    grid0, dgrid, ngrid
        The interpolation grid of :func:`build_table`.
    spring_masses : int
        2 for the paper's two-mass spring; more for a uniform chain of that many masses with
        the same static rate, first natural frequency and damping (a richer spring, used to
        make data with model-form error).
    """
    rate, f0, zeta = params["spring_rate"], params["spring_f0"], params["spring_zeta"]
    spring = (
        TwoMassSpring.from_rate(rate, f0, zeta).chain()
        if spring_masses == 2
        else SpringChain.uniform(rate, f0, zeta, spring_masses)
    )
    pre = static_preloads(params, arms)
    ct = params["beta"] * params["tappet_ct"]
    p = np.empty(n_par(spring.n))
    p[[MV, MT, MF, IF]] = (
        params["valve_mass"],
        params["tappet_mass"],
        params["follower_mass"],
        params["follower_inertia"],
    )
    p[F0] = params["spring_preload"]
    p[[KC, CC, KT, CT, KV, CV, KS, CS]] = (
        params["k_cam"],
        params["c_cam"],
        params["k_tappet"],
        params["c_tappet"],
        params["k_valve"],
        params["c_valve"],
        params["k_seat"],
        params["c_seat"],
    )
    p[KH] = params["alpha"] * params["tappet_ke"]
    p[KSP] = params["tappet_spring_rate"]
    p[FSP] = min(params["tappet_spring_preload"], pre["tappet"])
    p[CH_DOWN] = ct
    p[CH_UP] = ct * params["tappet_refill_ratio"]
    p[FH] = pre["tappet"] - p[FSP]
    p[[FC0, FT0, FV0, FS0]] = (pre["cam"], pre["tappet"], pre["valve"], pre["seat"])
    p[[OMEGA, THETA0, GRID0, DGRID, NGRID]] = (omega, theta_start, grid0, dgrid, ngrid)
    p[NSPRING] = spring.n
    ns = spring.n
    p[SPRING : SPRING + 3 * ns + 2] = np.concatenate(
        [spring.masses, spring.stiffness, spring.damping]
    )
    set_reciprocals(p)
    return p


def set_reciprocals(p: np.ndarray) -> None:
    """Fill the reciprocal entries of a parameter vector (``INV_*``, the spring masses'
    reciprocals) from the entries they invert, in place; call it after changing a mass or the
    grid spacing in a vector."""
    ns = int(p[NSPRING])
    p[[INV_MV, INV_MT, INV_MF, INV_IF, INV_DGRID]] = 1.0 / p[[MV, MT, MF, IF, DGRID]]
    p[SPRING + 3 * ns + 2 : SPRING + 4 * ns + 2] = 1.0 / p[SPRING : SPRING + ns]
