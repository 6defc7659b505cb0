"""Default model parameters derived from a valve train's physical description.

This is where every registry default that is *computed* comes from:

* contact stiffness ``k_cam``, ``k_tappet``, ``k_valve`` by :mod:`valveid.dynamics.hertz`;
* contact damping from a damping ratio ``zeta`` of the critical value of Eq. 1,
  ``c = 2 zeta sqrt(k M1 M2 / (M1 + M2))``, with the follower's equivalent mass at a point a
  horizontal distance ``l`` from its mass centre ``1/Me = 1/Mf + l^2/If`` (rigid body; the
  paper's Eq. 2 is lost) and the cam's mass infinite;
* the tappet's oil-chamber stiffness ``Ke = E Ae / He`` (Eq. 4), leakage damping
  ``Ct = 6 pi mu L Rp^3 / h^3`` (Poiseuille flow through the annular clearance, the textbook
  form of the lost Eq. 5), and its static force, supply pressure times plunger area plus the
  plunger spring's preload.
"""

from __future__ import annotations

import numpy as np

from valveid.config import ValvetrainConfig
from valveid.dynamics import hertz
from valveid.kinematics.cam import CamProfile


def follower_equivalent_mass(mass: float, inertia: float, arm: float) -> float:
    """Equivalent mass (kg) of the follower at a point ``arm`` metres from its mass centre."""
    return 1.0 / (1.0 / mass + arm**2 / inertia)


def critical_damping(stiffness: float, m1: float, m2: float = np.inf) -> float:
    """Critical damping (N s/m) of Eq. 1 for two masses joined by ``stiffness``."""
    reduced = m1 if np.isinf(m2) else m1 * m2 / (m1 + m2)
    return 2.0 * np.sqrt(stiffness * reduced)


def derive_parameters(
    config: ValvetrainConfig, cam: CamProfile, arms: tuple[float, float, float]
) -> dict[str, float]:
    """All registry parameters for a valve train, before ``[parameters]`` overrides.

    Parameters
    ----------
    config : ValvetrainConfig
    cam : CamProfile
        The cam; its nose radius of curvature enters the cam contact's Hertz fit.
    arms : tuple of float
        Lever arms (tappet, cam, valve) from the follower mass centre on the base circle, m.
    """
    g = config.get
    steel = hertz.Material(g("contacts", "youngs_modulus_Pa"), g("contacts", "poisson_ratio"))
    psi = np.linspace(-np.pi, np.pi, 3600, endpoint=False)
    nose_radius = float(np.min(cam.radius_of_curvature(psi)))
    k_cam = hertz.fitted_stiffness(
        hertz.line_contact_approach,
        g("contacts", "cam_force_min_N"),
        g("contacts", "cam_force_max_N"),
        radii=(nose_radius, g("geometry", "pad_radius_mm")),
        length=g("contacts", "cam_pad_width_mm"),
        m1=steel,
        m2=steel,
    )
    k_tappet = hertz.fitted_stiffness(
        hertz.sphere_in_socket_approach,
        g("contacts", "tappet_force_min_N"),
        g("contacts", "tappet_force_max_N"),
        ball_radius=g("contacts", "tappet_ball_radius_mm"),
        socket_radius=g("contacts", "tappet_socket_radius_mm"),
        m1=steel,
        m2=steel,
    )
    k_valve = hertz.fitted_stiffness(
        hertz.line_contact_approach,
        g("contacts", "valve_force_min_N"),
        g("contacts", "valve_force_max_N"),
        radii=(g("geometry", "valve_end_radius_mm"), g("contacts", "valve_tip_depth_mm")),
        length=g("contacts", "valve_end_width_mm"),
        m1=steel,
        m2=steel,
        flat_second=True,
    )
    mf, inertia = g("masses", "follower_kg"), g("masses", "follower_inertia_kg_m2")
    mv, mt = g("masses", "valve_kg"), g("masses", "tappet_kg")
    arm_t, arm_c, arm_v = arms
    zeta = g("contacts", "damping_ratio")
    rp = g("tappet", "plunger_radius_mm")
    area = np.pi * rp**2
    return {
        "valve_mass": mv,
        "follower_mass": mf,
        "follower_inertia": inertia,
        "tappet_mass": mt,
        "spring_rate": g("spring", "rate_N_per_m"),
        "spring_f0": g("spring", "f0_Hz"),
        "spring_zeta": g("spring", "zeta"),
        "spring_preload": g("spring", "installed_force_N"),
        "k_cam": k_cam,
        "k_tappet": k_tappet,
        "k_valve": k_valve,
        "k_seat": g("contacts", "seat_stiffness_N_per_m"),
        "c_cam": zeta * critical_damping(k_cam, follower_equivalent_mass(mf, inertia, arm_c)),
        "c_tappet": zeta
        * critical_damping(k_tappet, follower_equivalent_mass(mf, inertia, arm_t), mt),
        "c_valve": zeta
        * critical_damping(k_valve, follower_equivalent_mass(mf, inertia, arm_v), mv),
        "c_seat": g("contacts", "seat_damping_N_s_per_m"),
        "tappet_ke": g("tappet", "oil_bulk_modulus_Pa") * area / g("tappet", "chamber_length_mm"),
        "tappet_ct": 6.0
        * np.pi
        * g("tappet", "oil_viscosity_Pa_s")
        * g("tappet", "leak_length_mm")
        * rp**3
        / g("tappet", "clearance_um") ** 3,
        "alpha": g("tappet", "alpha"),
        "beta": g("tappet", "beta"),
        "tappet_refill_ratio": g("tappet", "refill_ratio"),
        "tappet_spring_rate": g("tappet", "plunger_spring_rate_N_per_m"),
        "tappet_spring_preload": g("tappet", "plunger_spring_preload_N"),
        "tappet_preload": g("tappet", "supply_pressure_Pa") * area
        + g("tappet", "plunger_spring_preload_N"),
    }
