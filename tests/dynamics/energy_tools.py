"""Work and energy of a simulated valve train, computed from its states and its geometry.

Nothing here uses the model's own compressions or contact geometry: the pad centre, valve end
and mass centre come from :meth:`FollowerGeometry.rotate` and the states, and the cam contact
(its common normal and the cam surface's velocity there) from a brute-force nearest point on
the cam profile of Eq. 7. Only the contact and element forces are the model's. The hydraulic
lash adjuster's chamber stores the work of compressing its oil and air, computed here from the
mixture's volume law (:func:`chamber_work`), not from the model's bulk modulus.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.optimize import brentq

from valveid.dynamics import hla
from valveid.dynamics import model as m
from valveid.dynamics.solvers import compiled

P_ATM = 101325.0


def nearest_normal(cam, theta: np.ndarray, cx: np.ndarray, cy: np.ndarray):
    """Common normal (fixed frame) and the cam surface's normal velocity per unit cam angle
    at the point of the cam nearest each pad centre ``(cx, cy)`` at cam angle ``theta``; see
    :func:`nearest_point`."""
    nx, ny, vn, _ = nearest_point(cam, theta, cx, cy)
    return nx, ny, vn


def nearest_point(cam, theta: np.ndarray, cx: np.ndarray, cy: np.ndarray):
    """The point of the cam nearest each pad centre ``(cx, cy)`` at cam angle ``theta``: the
    common normal there (fixed frame), the cam surface's normal velocity per unit cam angle,
    and the distance from the pad centre (m).

    A grid over the profile (0.1 deg of normal angle, within 20 deg of the pad's direction),
    then Newton's method on the squared distance along Eq. 7's parametrisation.
    """
    # the pad centre in the cam frame: rotate by -(pi/2 - theta)
    ang = theta - np.pi / 2
    qx = np.cos(ang) * cx - np.sin(ang) * cy
    qy = np.sin(ang) * cx + np.cos(ang) * cy
    base = np.arctan2(qy, qx)
    offsets = np.radians(np.arange(-20.0, 20.0, 0.1))
    best = np.empty(theta.size)
    for start in range(0, theta.size, 512):
        sl = slice(start, start + 512)
        psi = base[sl, None] + offsets[None, :]
        px, py = cam.profile(psi)
        dist = (px - qx[sl, None]) ** 2 + (py - qy[sl, None]) ** 2
        best[sl] = psi[np.arange(psi.shape[0]), np.argmin(dist, axis=1)]
    psi = best
    for _ in range(8):  # minimise |Q - X(psi)|^2: X' = rho t, so (Q - X) . t = 0
        px, py = cam.profile(psi)
        tx, ty = -np.sin(psi), np.cos(psi)
        rho = cam.radius_of_curvature(psi)
        resid = (qx - px) * tx + (qy - py) * ty
        curv = -rho - ((qx - px) * np.cos(psi) + (qy - py) * np.sin(psi))
        psi = psi - resid / curv
    sigma = psi + np.pi / 2 - theta
    px, py = cam.profile(psi)
    return np.cos(sigma), np.sin(sigma), cam.lift(psi, 1), np.hypot(qx - px, qy - py)


def power_balance(vt, fm, p, t: np.ndarray, y: np.ndarray) -> dict[str, np.ndarray]:
    """Powers (W) at each time: the cam's input, and what each element of the train absorbs.

    The element powers are force times deformation rate; over a periodic revolution each
    integrates to its dissipated work (a conservative element's to zero), so their sum plus
    the kinetic energy's change must equal the cam's input work.
    """
    g = vt.geometry
    nq = y.shape[1] // 2
    forces = compiled.along(t, y, p, fm.tab, m.hydraulic_block(p))[0]
    w = p[m.OMEGA]
    theta = p[m.THETA0] + w * t
    yp, phi = y[:, 2], y[:, 3]
    vv, vt_, vp, vphi = y[:, nq], y[:, nq + 1], y[:, nq + 2], y[:, nq + 3]
    pad = g.pad_center_base(vt.cam.base_circle_radius_m)
    cx, cy = g.rotate(pad, phi)
    cy = cy + yp
    ex, _ = g.rotate(np.array([g.valve_end_x_m, g.valve_end_y_m]), phi)
    nx, ny, vn = nearest_normal(vt.cam, theta, cx, cy)
    # pad-centre velocity: the pivot's rise plus the rotation about it
    ccx = -vphi * (cy - yp - g.pivot_y_m)
    ccy = vp + vphi * (cx - g.pivot_x_m)
    rate = {
        "cam": w * vn - (nx * ccx + ny * ccy),
        "tappet": vp - vt_,
        "valve": vp + vphi * (ex - g.pivot_x_m) - vv,
        "seat": -vv,
    }
    powers = {
        "cam_input": forces[:, m.F_CAM] * w * vn,
        "cam": forces[:, m.F_CAM] * rate["cam"],
        "tappet": forces[:, m.F_TAPPET] * rate["tappet"],
        "valve": forces[:, m.F_VALVE] * rate["valve"],
        "seat": forces[:, m.F_SEAT] * rate["seat"],
        "lash_adjuster": forces[:, m.F_HLA] * vt_,
    }
    ns = int(p[m.NSPRING])
    nodes = [vv] + [y[:, nq + 4 + j] for j in range(ns)] + [np.zeros_like(vv)]
    powers["valve_spring"] = p[m.F0] * vv + sum(
        forces[:, m.F_SPRING1 + j] * (nodes[j] - nodes[j + 1]) for j in range(ns + 1)
    )
    return powers


def kinetic_energy(vt, p, y: np.ndarray) -> np.ndarray:
    """Kinetic energy (J) of every mass, the follower's from its mass centre's velocity."""
    g = vt.geometry
    nq = y.shape[1] // 2
    phi, vp, vphi = y[:, 3], y[:, nq + 2], y[:, nq + 3]
    gx, gy = g.rotate(np.array([g.mass_center_x_m, g.mass_center_y_m]), phi)
    vgx = -vphi * (gy - g.pivot_y_m)
    vgy = vp + vphi * (gx - g.pivot_x_m)
    ns = int(p[m.NSPRING])
    spring = sum(0.5 * p[m.SPRING + j] * y[:, nq + 4 + j] ** 2 for j in range(ns))
    return (
        0.5 * p[m.MV] * y[:, nq] ** 2
        + 0.5 * p[m.MT] * y[:, nq + 1] ** 2
        + 0.5 * p[m.MF] * (vgx**2 + vgy**2)
        + 0.5 * p[m.IF] * vphi**2
        + spring
    )


def switch_aware_nodes(
    switch_times: np.ndarray, period: float, pieces: int, order: int = 6
) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights over ``[0, period]`` that never straddle a contact
    switch (where a damper's force jumps): each interval between switches is cut into pieces
    of about ``period / pieces`` and integrated with ``order`` points each."""
    cuts = np.unique(np.concatenate([[0.0, period], np.clip(switch_times, 0.0, period)]))
    x, wts = np.polynomial.legendre.leggauss(order)
    nodes, weights = [], []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        if b - a <= 0.0:
            continue
        k = max(1, int(np.ceil((b - a) / period * pieces)))
        edges = np.linspace(a, b, k + 1)
        half = 0.5 * np.diff(edges)
        mid = 0.5 * (edges[:-1] + edges[1:])
        nodes.append((mid[:, None] + half[:, None] * x[None, :]).ravel())
        weights.append((half[:, None] * wts[None, :]).ravel())
    return np.concatenate(nodes), np.concatenate(weights)


def mixture_volume(p: np.ndarray, params: Mapping[str, float], v0: float) -> np.ndarray:
    """Volume of the chamber's oil and free air at gauge pressure ``p``, for the content that
    fills ``v0`` at the supply pressure: oil of constant compressibility (its volume
    ``1 - q / E_l`` of its atmospheric one), air compressed polytropically from its volume at
    atmospheric pressure, ``(alpha + nucleus) / (1 - alpha)`` of the oil's (the model's gas
    nucleus added to the air fraction)."""
    alpha, e_l = params["hla_air_fraction"], params["hla_oil_bulk_modulus"]
    n, ps = params["hla_polytropic_index"], params["hla_supply_pressure"]
    gas = (alpha + hla.GAS_NUCLEUS) / (1.0 - alpha)

    def content(q):
        return 1.0 - q / e_l + gas * (P_ATM / (q + P_ATM)) ** (1.0 / n)

    return v0 * content(np.asarray(p, dtype=float)) / content(ps)


def chamber_work(params, yt: np.ndarray, yt0: float = 0.0) -> np.ndarray:
    """Work done on a sealed chamber's content (which fills it at the supply pressure with the
    plunger at ``yt0``) pushing the plunger to each travel ``yt`` (J): the integral of pressure
    times area over the travel, the pressure where the content fills the chamber's volume by
    :func:`mixture_volume`."""
    ae = np.pi * params["hla_plunger_radius"] ** 2
    he = params["hla_chamber_length"]
    yt = np.asarray(yt, dtype=float)
    grid = np.linspace(min(yt.min(), yt0), max(yt.max(), yt0), 4001)
    pressure = np.array(
        [
            brentq(
                lambda q, g=g: mixture_volume(q, params, ae * (he - yt0)) - ae * (he - g),
                -P_ATM + 1.0,
                1e9,
                xtol=1e-9,
            )
            for g in grid
        ]
    )
    work = cumulative_trapezoid(pressure * ae, grid, initial=0.0)
    return np.interp(yt, grid, work) - np.interp(yt0, grid, work)
