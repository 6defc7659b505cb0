"""The equations of motion (the paper's 6 DOF, or more spring masses): the one definition of
the physics.

State ``y`` (SI): ``[Yv, Yt, Yp, phi, Ys1, ..., Ysn]`` and their time derivatives. ``Yv``
valve lift, ``Yt`` plunger travel into the lash adjuster, ``Yp`` vertical travel of the
follower at its ball socket (the pivot), ``phi`` the follower's rotation about that point from
its base pose (its real angle, not a small-angle variable), ``Ys1 ... Ysn`` valve-spring masses
(``n = 2``, the paper's 6 DOF, unless a richer spring is asked for). Displacements are measured
from the static equilibrium on the base circle and are positive in the valve-opening direction.
With the hydraulic lash adjuster (:mod:`valveid.dynamics.hla`) the state has two more entries,
the chamber pressure above the supply pressure (Pa) closing the first half and the check valve's
opening closing the second: ``[Yv, ..., Ysn, dP, dYv/dt, ..., dYsn/dt, c]``. Either way the
state has two halves of equal length and each mechanical coordinate's rate sits half the state's
length after it.

The follower is a rigid body held horizontally by the lash adjuster's ball (a socket on a ball:
the ball's horizontal reaction does no work) and pushed by three compression-only contacts:

* the **cam**, along the common normal through the pad centre. The compression is exact: the
  pad circle against the cam's support function ``h = Rc + S``, whose closest point (the normal
  tilt ``alpha``) is found by a Newton step from the kinematic contact, so the force acts where
  and in the direction it really does, and the cam's input power is the force times ``omega
  S'(theta + alpha)``, the cam surface's normal velocity;
* the **valve** tip, a flat pushed vertically by the follower's cylindrical valve end;
* the **tappet** ball, vertically at the pivot.

The equations are Lagrange's for the coordinates ``(Yp, phi)``: each contact's generalised
force is its force times the gradient of its own compression, so virtual work holds by
construction (docs/model.md, section 4).

The functions here are written once, in plain Python on arrays, and decorated with numba's
``register_jitable``: called from Python they run as Python (the ``solver="python"`` path, the
hand-written scipy LSODA baseline, uses them so), and called from compiled code they are
compiled into it (the compiled solver, and ``rhs_compiled`` that the Radau reference calls).
There is no second copy of the equations.

Parameter vector ``p``: indices are the module constants below; :func:`build_vector` fills it
from registry values and the base pose. Table ``tab`` (``NTAB`` columns over a uniform periodic
cam-angle grid): the kinematic follower angle and contact-normal tilt with their cosines and
sines (the bases of the rotations), and the cam lift ``S`` with ``S'`` against the normal angle,
for cubic Hermite interpolation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from valveid.dynamics import hla
from valveid.dynamics.spring import SpringChain, TwoMassSpring
from valveid.errors import GeometryError, ParameterError
from valveid.kinematics.cam import CamProfile
from valveid.kinematics.follower import FollowerGeometry
from valveid.kinematics.table import KinematicsTable
from valveid.parameters import CAM_ERROR_HARMONICS, CAM_ERROR_NAMES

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
    PX,
    PY,
    RCX,
    RCY,
    REX,
    REY,
    RGX,
    RGY,
    RBASE,
    RPAD,
    INV_MV,
    INV_MT,
    INV_DGRID,
    IP,
    HLA,
) = range(44)
# PX, PY: pivot at the base pose; RC*, RE*, RG*: pad centre, valve-end centre and mass centre
# relative to it at the base pose; RBASE, RPAD: cam base-circle and pad radii. INV_* and IP (the
# follower's inertia about the pivot, If + Mf |G - P|^2) are derived by set_reciprocals. HLA is
# the lash adjuster's variant (its index in HLA_VARIANTS); the hydraulic variant's block of
# hla.N_HYD entries starts at HYD. The valve-spring chain follows the fixed part of p: n masses,
# n + 1 stiffnesses, n + 1 dampers, then the n masses' reciprocals.
HYD = 44
# The cam-profile error's block follows the hydraulic one: the number of harmonics the
# right-hand side sums (the highest with a nonzero amplitude), the reciprocal of the peak lift,
# then the sine and cosine amplitudes of harmonics 1 to CAM_ERROR_HARMONICS (m).
CAMERR = HYD + hla.N_HYD
SPRING = CAMERR + 2 + 2 * CAM_ERROR_HARMONICS
#: The lash-adjuster variants: the paper's blend of its two limits, and the chamber with a
#: pressure state (:mod:`valveid.dynamics.hla`).
HLA_VARIANTS = ("paper", "hydraulic")
# Aliases for the paper's two-mass spring (n = 2).
M1, M2, K1, K2, K3, C1, C2, C3 = range(SPRING, SPRING + 8)
NSTATE = 12  # state size with the two-mass spring; in general 2 * (4 + n), + 2 if hydraulic
# Columns of the force vector written by rhs_into. Contacts in the order cam, tappet, valve,
# seat: ON_* their indicators (see _contact_indicator: positive exactly while the contact
# carries force, continuous, so their zero crossings are where contacts close and open), EL_*
# their elastic forces F_pre + k delta (negative: the surfaces are apart by -EL/k), DEL_* the
# elastic forces' rates k d(delta)/dt. Then the valve-spring elements, element j at
# F_SPRING1 + j.
(F_CAM, F_TAPPET, F_VALVE, F_SEAT, F_HLA, F_BALL_X, CAM_TILT, CAM_VN, NORMAL_ARM, VALVE_ARM) = (
    range(10)
)
(ON_CAM, ON_TAPPET, ON_VALVE, ON_SEAT) = range(10, 14)
(EL_CAM, EL_TAPPET, EL_VALVE, EL_SEAT) = range(14, 18)
(DEL_CAM, DEL_TAPPET, DEL_VALVE, DEL_SEAT) = range(18, 22)
N_CONTACTS = 4
# The hydraulic lash adjuster's chamber gauge pressure (Pa), leak flow out of the chamber and
# check-valve flow into it (m^3/s), and the check valve's opening (0 to 1); zero for "paper".
(F_HLA_PRESSURE, F_HLA_LEAK, F_HLA_VALVE, F_HLA_OPEN) = range(22, 26)
F_SPRING1 = 26
NFORCE = 29  # force-vector size with the two-mass spring; in general F_SPRING1 + n + 1
# Table columns, row i for the grid angle i: the kinematic follower angle, its cosine and sine;
# the kinematic normal tilt, its change to row i + 1, its cosine and sine; the coefficients of
# the cubic piece of the cam's support function h = Rc + S on the interval from psi = the grid
# angle i to i + 1, in the fraction of the interval.
(T_PHI, T_CPHI, T_SPHI, T_ALF, T_DALF, T_CALF, T_SALF, T_H0, T_H1, T_H2, T_H3) = range(11)
NTAB = 11
TAYLOR_LIMIT_RAD = 0.3  # rotations from a table basis are Taylor series up to this angle


def n_par(n_spring: int) -> int:
    """Length of the parameter vector with an ``n_spring``-mass valve spring."""
    return SPRING + 4 * n_spring + 2


def n_state(n_spring: int, hla_variant: str = "paper") -> int:
    """State size with an ``n_spring``-mass valve spring and a lash-adjuster variant."""
    return 2 * (4 + n_spring) + (2 if hla_variant == "hydraulic" else 0)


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
def cam_error(p, psi, lift, d1, d2, d3):
    """The cam-profile error and its first three derivatives in cam angle at ``psi`` (rad):
    ``w(psi) E(psi)`` with the lift's weight ``w = S / S_peak`` (zero on the base circle, where
    the lash adjuster takes up any runout) and the Fourier series ``E = sum_k a_k sin(k psi) +
    b_k cos(k psi)`` of the block at :data:`CAMERR`; ``lift`` and ``d1``-``d3`` are ``S`` and its
    derivatives there."""
    s1, c1 = math.sin(psi), math.cos(psi)
    sk, ck = s1, c1
    e0 = e1 = e2 = e3 = 0.0
    for k in range(1, int(p[CAMERR]) + 1):
        a, b = p[CAMERR + 2 * k], p[CAMERR + 2 * k + 1]
        even = a * sk + b * ck  # the term, and its odd derivatives' part over k
        odd = a * ck - b * sk
        e0 += even
        e1 += k * odd
        e2 -= k * k * even
        e3 -= k * k * k * odd
        sk, ck = sk * c1 + ck * s1, ck * c1 - sk * s1
    inv_peak = p[CAMERR + 1]
    return (
        inv_peak * lift * e0,
        inv_peak * (d1 * e0 + lift * e1),
        inv_peak * (d2 * e0 + 2.0 * d1 * e1 + lift * e2),
        inv_peak * (d3 * e0 + 3.0 * d2 * e1 + 3.0 * d1 * e2 + lift * e3),
    )


@register_jitable
def rhs_into(t, y, p, tab, f, dydt, full=True, hyd=None):
    """Right-hand side ``dy/dt`` of the equations of motion, written into ``dydt``; the model's
    internal forces (``NFORCE`` columns) are written into ``f``: with ``full`` false only the
    contacts' indicators, elastic forces and their rates and the spring elements, which is what
    an integrator needs. ``hyd`` is the hydraulic lash adjuster's block of ``p``
    (:func:`hydraulic_block`), or None for the paper's variant: compiled code is specialised on
    it, so the paper's never carries the chamber's code."""
    theta = p[THETA0] + p[OMEGA] * t
    n = int(p[NGRID])
    u = (theta - p[GRID0]) * p[INV_DGRID]
    k = math.floor(u)
    s = u - k
    i0 = int(k)
    if i0 < 0 or i0 >= n:  # the solvers keep t within one revolution: no division there
        i0 %= n
    a = tab[i0]
    w = p[OMEGA]
    nq = y.size // 2
    ns = int(p[NSPRING])
    nm = 4 + ns  # mechanical coordinates (nq - 1 with the hydraulic lash adjuster)
    yv, yt, yp, phi = y[0], y[1], y[2], y[3]
    vv, vt, vp, vphi = y[nq], y[nq + 1], y[nq + 2], y[nq + 3]
    # The follower turned by phi about the pivot, which is raised by yp.
    dphi = phi - a[T_PHI]
    if abs(dphi) < 0.01:  # Taylor series from the table's basis, exact in double precision
        d2 = dphi * dphi
        sd = dphi * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0))
        cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0))
    elif abs(dphi) < TAYLOR_LIMIT_RAD:
        d2 = dphi * dphi
        sd = dphi * (
            1.0
            - d2
            / 6.0
            * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0 * (1.0 - d2 / 72.0 * (1.0 - d2 / 110.0))))
        )
        cd = 1.0 - d2 / 2.0 * (
            1.0
            - d2
            / 12.0
            * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0 * (1.0 - d2 / 90.0 * (1.0 - d2 / 132.0))))
        )
    else:
        sd, cd = math.sin(dphi), math.cos(dphi)
    cphi = a[T_CPHI] * cd - a[T_SPHI] * sd
    sphi = a[T_SPHI] * cd + a[T_CPHI] * sd
    rcx, rcy = cphi * p[RCX] - sphi * p[RCY], sphi * p[RCX] + cphi * p[RCY]
    rex, rey = cphi * p[REX] - sphi * p[REY], sphi * p[REX] + cphi * p[REY]
    gx, gy = cphi * p[RGX] - sphi * p[RGY], sphi * p[RGX] + cphi * p[RGY]
    cx, cy = p[PX] + rcx, p[PY] + yp + rcy
    # Cam: the pad centre's distance from the cam is max over the normal tilt alpha of
    # C . n(alpha) - h(theta + alpha), n = (-sin alpha, cos alpha). One Newton step on its
    # stationarity, from the kinematic tilt, finds alpha to far below the tolerances.
    d = s * a[T_DALF]  # within a grid interval: far below 0.01, where the series is exact
    alf = a[T_ALF] + d
    d2 = d * d
    sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0))
    cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0)
    ca = a[T_CALF] * cd - a[T_SALF] * sd
    sa = a[T_SALF] * cd + a[T_CALF] * sd
    # The cam's support function h = Rc + S at psi = theta + alpha: the cubic piece of its
    # interval, h = H0 + x (H1 + x (H2 + x H3)) in x = psi - the interval's start (rad).
    u = (theta + alf - p[GRID0]) * p[INV_DGRID]
    k = math.floor(u)
    x = u - k
    j = int(k)
    if j < 0:
        j += n
    elif j >= n:
        j -= n
    c = tab[j]
    x *= p[DGRID]
    hc = c[T_H0] + x * (c[T_H1] + x * (c[T_H2] + x * c[T_H3]))
    slope = c[T_H1] + x * (2.0 * c[T_H2] + 3.0 * x * c[T_H3])
    curv = 2.0 * c[T_H2] + 6.0 * x * c[T_H3]
    jerk = 6.0 * c[T_H3]
    if p[CAMERR] > 0.0:
        e0, e1, e2, e3 = cam_error(p, theta + alf, hc - p[RBASE], slope, curv, jerk)
        hc += e0
        slope += e1
        curv += e2
        jerk += e3
    # Taylor series of f(alpha) = C . n(alpha) - h(theta + alpha) at the first guess, through
    # the lift's cubic piece: one Newton step, then f, the normal and h' there.
    f0 = cy * ca - cx * sa - hc
    g0 = -cx * ca - cy * sa - slope
    g1 = -(f0 + hc) - curv
    g2 = -(g0 + slope) - jerk
    step = -g0 / g1
    gap = f0 + step * (0.5 * g0 + step * step * g2 / 6.0)
    half = 0.5 * step * step
    nx = -(sa + step * ca - half * sa)
    ny = ca - step * sa - half * ca
    slope += step * (curv + 0.5 * step * jerk)
    normal_arm = rcx * ny - rcy * nx  # (C - P) x n: the normal force's arm about the pivot
    # Each contact's compression rate: the cam's by its surface's normal velocity omega h'.
    rate_c = w * slope - ny * vp - normal_arm * vphi
    rate_t = vp - vt
    rate_v = vp + rex * vphi - vv
    el_c = p[FC0] + p[KC] * (p[RPAD] - gap)
    el_t = p[FT0] + p[KT] * (yp - yt)
    el_v = p[FV0] + p[KV] * (yp + rey - p[REY] - yv)
    el_s = p[FS0] - p[KS] * yv
    d_c = p[CC] * rate_c
    d_t = p[CT] * rate_t
    d_v = p[CV] * rate_v
    d_s = -p[CS] * vv
    on_c = _contact_indicator(el_c, d_c)
    on_t = _contact_indicator(el_t, d_t)
    on_v = _contact_indicator(el_v, d_v)
    on_s = _contact_indicator(el_s, d_s)
    fc = _compression_force(on_c, el_c, d_c)
    ft = _compression_force(on_t, el_t, d_t)
    fv = _compression_force(on_v, el_v, d_v)
    fs = _compression_force(on_s, el_s, d_s)
    # The soft plunger spring pushes the plunger out, whatever the oil does. The "paper" oil
    # chamber adds the supply pressure's force and the blended stiffness and leakage terms; it
    # cannot pull (the check valve opens and the oil cavitates), hence >= 0. The hydraulic one
    # pushes with its pressure, a state of its own.
    if hyd is None:
        leak = p[CH_DOWN] if vt > 0.0 else p[CH_UP]
        fh = max(0.0, p[FH] + p[KH] * yt + leak * vt) + p[FSP] + p[KSP] * yt
    else:
        pg, push, pressure_rate, opening_rate, q_leak, q_valve = hla.chamber(
            hyd, 0, yt, vt, y[nq - 1], y[-1]
        )
        fh = push + p[FSP] + p[KSP] * yt
        dydt[nq - 1] = pressure_rate
        dydt[-1] = opening_rate
        if full:
            f[F_HLA_PRESSURE] = pg
            f[F_HLA_LEAK] = q_leak
            f[F_HLA_VALVE] = q_valve
            f[F_HLA_OPEN] = min(max(y[-1], 0.0), 1.0)
    # Follower: Lagrange's equations in (yp, phi). Generalised forces are each contact force
    # times the gradient of its compression; the mass matrix is [[Mf, Mf gx], [Mf gx, Ip]].
    q_y = fc * ny - ft - fv + p[MF] * vphi * vphi * gy
    q_phi = fc * normal_arm - fv * rex
    inv_det = 1.0 / (p[MF] * (p[IF] + p[MF] * gy * gy))
    acc_p = (p[IP] * q_y - p[MF] * gx * q_phi) * inv_det
    acc_phi = p[MF] * (q_phi - gx * q_y) * inv_det
    f[ON_CAM] = on_c
    f[ON_TAPPET] = on_t
    f[ON_VALVE] = on_v
    f[ON_SEAT] = on_s
    f[EL_CAM] = el_c
    f[EL_TAPPET] = el_t
    f[EL_VALVE] = el_v
    f[EL_SEAT] = el_s
    f[DEL_CAM] = p[KC] * rate_c
    f[DEL_TAPPET] = p[KT] * rate_t
    f[DEL_VALVE] = p[KV] * rate_v
    f[DEL_SEAT] = -p[KS] * vv
    if full:
        f[F_CAM] = fc
        f[F_TAPPET] = ft
        f[F_VALVE] = fv
        f[F_SEAT] = fs
        f[F_HLA] = fh
        f[F_BALL_X] = -p[MF] * (acc_phi * gy + vphi * vphi * gx) - fc * nx
        f[CAM_TILT] = alf + step
        f[CAM_VN] = slope
        f[NORMAL_ARM] = normal_arm
        f[VALVE_ARM] = rex
        if hyd is None:
            f[F_HLA_PRESSURE] = f[F_HLA_LEAK] = f[F_HLA_VALVE] = f[F_HLA_OPEN] = 0.0
    # Spring chain: element j joins node j (0 = valve, j = spring mass j) to node j + 1
    # (n + 1 = the cylinder head); its force is positive in compression beyond the preload.
    for j in range(ns + 1):
        xa = yv if j == 0 else y[3 + j]
        va = vv if j == 0 else y[nq + 3 + j]
        xb = y[4 + j] if j < ns else 0.0
        vb = y[nq + 4 + j] if j < ns else 0.0
        f[F_SPRING1 + j] = p[SPRING + ns + j] * (xa - xb) + p[SPRING + 2 * ns + 1 + j] * (va - vb)
    for i in range(nm):
        dydt[i] = y[nq + i]
    dydt[nq] = (fv + fs - p[F0] - f[F_SPRING1]) * p[INV_MV]
    dydt[nq + 1] = (ft - fh) * p[INV_MT]
    dydt[nq + 2] = acc_p
    dydt[nq + 3] = acc_phi
    for j in range(ns):
        dydt[nq + 4 + j] = (f[F_SPRING1 + j] - f[F_SPRING1 + j + 1]) * p[SPRING + 3 * ns + 2 + j]


@register_jitable
def rhs(t, y, p, tab, hyd=None):
    """Allocating form of :func:`rhs_into`, ``f(t, y)`` for scipy's solvers."""
    dydt = np.empty(y.size)
    f = np.empty(n_force(p))
    rhs_into(t, y, p, tab, f, dydt, True, hyd)
    return dydt


def hydraulic_block(p: np.ndarray) -> np.ndarray | None:
    """The hydraulic lash adjuster's parameters in a solver vector (``p`` of one set, or
    ``(n_sets, n_par)``), the solvers' ``hyd`` argument; None for the paper's variant."""
    hydraulic = p[..., HLA] != 0.0
    if not np.any(hydraulic):
        return None
    if not np.all(hydraulic):
        raise ParameterError("a batch of solver vectors mixes the lash-adjuster variants")
    return np.ascontiguousarray(p[..., HYD : HYD + hla.N_HYD])


@dataclass(frozen=True)
class BasePose:
    """The follower on the base circle, where every solve starts (SI).

    Attributes
    ----------
    normal_x, normal_y : float
        The cam contact's common normal (from the cam into the pad).
    normal_arm_m : float
        The cam normal force's lever arm about the pivot, ``(C - P) x n``.
    valve_arm_m : float
        The valve force's lever arm about the pivot, ``E_x - P_x``.
    mass_center_arm_m : float
        ``G_x - P_x``.
    """

    normal_x: float
    normal_y: float
    normal_arm_m: float
    valve_arm_m: float
    mass_center_arm_m: float

    @classmethod
    def from_kinematics(
        cls, kin: KinematicsTable, geometry: FollowerGeometry, theta: float
    ) -> BasePose:
        """The pose at the table angle nearest ``theta`` (rad), which must be on the base
        circle."""
        i = int(np.argmin(np.abs(np.angle(np.exp(1j * (kin.cam_angle_rad - theta))))))
        return cls(
            normal_x=float(kin.contact.normal_x[i]),
            normal_y=float(kin.contact.normal_y[i]),
            normal_arm_m=float(kin.normal_arm_m[i]),
            valve_arm_m=float(kin.valve_arm_m[i]),
            mass_center_arm_m=geometry.mass_center_x_m - geometry.pivot_x_m,
        )

    def contact_jacobians(self) -> dict[str, np.ndarray]:
        """Each contact's compression gradient in the follower coordinates ``(Yp, phi)``."""
        return {
            "cam": np.array([-self.normal_y, -self.normal_arm_m]),
            "tappet": np.array([1.0, 0.0]),
            "valve": np.array([1.0, self.valve_arm_m]),
        }


def build_table(kin: KinematicsTable, cam: CamProfile) -> tuple[np.ndarray, float, float]:
    """Interpolation table of the follower's kinematic pose and the cam lift.

    Parameters
    ----------
    kin : KinematicsTable
        Kinematics on a uniform grid covering one revolution (endpoint excluded).
    cam : CamProfile
        The cam whose lift the table samples against the normal angle, on the same grid.

    Returns
    -------
    tab : numpy.ndarray
        ``(n, NTAB)``.
    grid0, dgrid : float
        First angle and spacing of the grid, radians.
    """
    theta = kin.cam_angle_rad
    dgrid = float(theta[1] - theta[0])
    if not np.allclose(np.diff(theta), dgrid) or not np.isclose(theta.size * dgrid, 2 * np.pi):
        raise GeometryError("kinematics for the dynamics must be on a uniform one-revolution grid")
    phi = kin.contact.follower_angle_rad
    tilt = kin.normal_tilt_rad
    tab = np.empty((theta.size, NTAB))
    tab[:, T_PHI], tab[:, T_CPHI], tab[:, T_SPHI] = phi, np.cos(phi), np.sin(phi)
    tab[:, T_ALF], tab[:, T_CALF], tab[:, T_SALF] = tilt, np.cos(tilt), np.sin(tilt)
    tab[:, T_DALF] = np.roll(tilt, -1) - tilt
    # cubic Hermite of h through the grid values and slopes, as a polynomial in the fraction
    h0 = cam.support(theta)
    h1 = np.roll(h0, -1)
    m0 = dgrid * cam.lift(theta, 1)
    m1 = np.roll(m0, -1)
    tab[:, T_H0], tab[:, T_H1] = h0, m0 / dgrid
    tab[:, T_H2] = (3.0 * (h1 - h0) - 2.0 * m0 - m1) / dgrid**2
    tab[:, T_H3] = (2.0 * (h0 - h1) + m0 + m1) / dgrid**3
    return tab, float(theta[0]), dgrid


def static_preloads(
    params: Mapping[str, float], pose: BasePose, hla_variant: str = "paper"
) -> dict[str, float]:
    """Contact forces at rest on the base circle (N): tappet, valve, cam, seat, and the ball's
    horizontal reaction.

    The lash adjuster's static force presses the follower against cam and valve: the registry's
    ``tappet_preload`` for the paper's variant, the supply pressure on the plunger plus the
    plunger spring's preload for the hydraulic one (:func:`valveid.dynamics.hla.static_force`).
    Moments about
    the pivot (the tappet force passes through it) give ``Fc d_c = Fv l_v``; vertical balance
    ``Fc n_y = Ft + Fv``; the ball takes the normal force's horizontal part. The valve spring's
    installed force, less the follower's push, rests on the seat.

    Raises
    ------
    GeometryError
        If there is no equilibrium with every contact in compression.
    """
    ft = params["tappet_preload"] if hla_variant == "paper" else hla.static_force(params)
    lever = pose.normal_y - pose.normal_arm_m / pose.valve_arm_m
    fc = ft / lever if lever > 0.0 else -1.0
    fv = fc * pose.normal_arm_m / pose.valve_arm_m
    fs = params["spring_preload"] - fv
    if fs <= 0.0 or fc <= 0.0 or fv < 0.0:
        raise GeometryError(
            f"no static equilibrium on the base circle: valve push {fv:.1f} N against a spring "
            f"preload of {params['spring_preload']:.1f} N (cam contact {fc:.1f} N)"
        )
    return {"tappet": ft, "valve": fv, "cam": fc, "seat": fs, "ball_x": -fc * pose.normal_x}


def build_vector(
    params: Mapping[str, float],
    pose: BasePose,
    geometry: FollowerGeometry,
    base_circle_radius_m: float,
    *,
    omega: float,
    theta_start: float,
    grid0: float,
    dgrid: float,
    ngrid: int,
    spring_masses: int = 2,
    hla_variant: str = "paper",
    peak_lift_m: float = 1.0,
) -> np.ndarray:
    """The solver's parameter vector from registry values (SI).

    Parameters
    ----------
    params : mapping
        Every registry parameter.
    pose : BasePose
        The follower on the base circle (static preloads).
    geometry : FollowerGeometry
        Follower dimensions.
    base_circle_radius_m : float
        Cam base-circle radius.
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
    hla_variant : {"paper", "hydraulic"}
        The lash adjuster: the paper's blend (``alpha``, ``beta``) or the chamber with a
        pressure state (the ``hla_*`` parameters).
    peak_lift_m : float
        The cam's peak lift, the scale of the cam-profile error's weight (:func:`cam_error`).
    """
    rate, f0, zeta = params["spring_rate"], params["spring_f0"], params["spring_zeta"]
    spring = (
        TwoMassSpring.from_rate(rate, f0, zeta).chain()
        if spring_masses == 2
        else SpringChain.uniform(rate, f0, zeta, spring_masses)
    )
    if hla_variant not in HLA_VARIANTS:
        raise ParameterError(
            f"unknown lash-adjuster variant '{hla_variant}'; valid: {', '.join(HLA_VARIANTS)}"
        )
    pre = static_preloads(params, pose, hla_variant)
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
    g = geometry
    c0 = g.pad_center_base(base_circle_radius_m)
    p[[PX, PY]] = g.pivot_x_m, g.pivot_y_m
    p[[RCX, RCY]] = c0[0] - g.pivot_x_m, c0[1] - g.pivot_y_m
    p[[REX, REY]] = g.valve_end_x_m - g.pivot_x_m, g.valve_end_y_m - g.pivot_y_m
    p[[RGX, RGY]] = g.mass_center_x_m - g.pivot_x_m, g.mass_center_y_m - g.pivot_y_m
    p[[RBASE, RPAD]] = base_circle_radius_m, g.pad_radius_m
    p[HLA] = HLA_VARIANTS.index(hla_variant)
    p[HYD : HYD + hla.N_HYD] = 0.0
    if hla_variant == "hydraulic":
        hla.fill_block(params, p[HYD : HYD + hla.N_HYD])
    amplitudes = [params.get(n, 0.0) for n in CAM_ERROR_NAMES]
    nonzero = [i // 2 + 1 for i, a in enumerate(amplitudes) if a != 0.0]
    p[CAMERR] = max(nonzero, default=0)
    p[CAMERR + 1] = 1.0 / peak_lift_m
    p[CAMERR + 2 : SPRING] = amplitudes
    p[NSPRING] = spring.n
    ns = spring.n
    p[SPRING : SPRING + 3 * ns + 2] = np.concatenate(
        [spring.masses, spring.stiffness, spring.damping]
    )
    set_reciprocals(p)
    return p


def set_reciprocals(p: np.ndarray) -> None:
    """Fill the derived entries of a parameter vector (``INV_*``, ``IP``, the spring masses'
    reciprocals) from the entries they come from, in place; call it after changing a mass, the
    inertia or the grid spacing in a vector."""
    ns = int(p[NSPRING])
    p[[INV_MV, INV_MT, INV_DGRID]] = 1.0 / p[[MV, MT, DGRID]]
    p[IP] = p[IF] + p[MF] * (p[RGX] ** 2 + p[RGY] ** 2)
    p[SPRING + 3 * ns + 2 : SPRING + 4 * ns + 2] = 1.0 / p[SPRING : SPRING + ns]
