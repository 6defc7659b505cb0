"""Default model parameters derived from a valve train's physical description.

This is where every registry default that is *computed* comes from:

* contact stiffness and damping: by default (``[contacts] values = "table2"``) the paper's
  stated Table 2 values, :data:`PAPER_TABLE2`. With ``values = "derived"``, for a user's own
  geometry: stiffness ``k_cam``, ``k_tappet``, ``k_valve`` by :mod:`valveid.dynamics.hertz`
  from the contact dimensions (the default dimensions are effective lumped compliances chosen
  to reproduce Table 2, not drawing dimensions), and damping from a damping ratio ``zeta`` of
  the critical value of Eq. 1, ``c = 2 zeta sqrt(k M1 M2 / (M1 + M2))``, with the follower's
  equivalent mass at a contact ``1 / Me = J M^-1 J^T`` from its mass matrix ``M`` in the
  coordinates of the dynamics and the contact's compression gradient ``J`` (for a vertical
  force a horizontal distance ``l`` from the mass centre this is the rigid-body
  ``1/Me = 1/Mf + l^2/If``), the cam's mass infinite;
* the tappet's oil-chamber stiffness ``Ke = E Ae / He`` (Eq. 4), leakage damping
  ``Ct = 6 pi mu L Rp^3 / h^3`` (Poiseuille flow through the annular clearance, the textbook
  form of the lost Eq. 5), and its static force, supply pressure times plunger area plus the
  plunger spring's preload;
* the hydraulic lash adjuster's values (``hla_*``) from the ``[tappet]`` dimensions and the
  ``[hydraulic]`` section, its oil viscosity by Walther's law (:func:`walther_viscosity`).
"""

from __future__ import annotations

import numpy as np

from valveid.config import ValvetrainConfig
from valveid.dynamics import hertz
from valveid.dynamics.model import BasePose
from valveid.kinematics.cam import CamProfile
from valveid.parameters import CAM_ERROR_NAMES

#: The paper's Table 2 contact values (N/m, N s/m), as stated; the exponents lost in the OCR are
#: those that give the stated damping ratio with the stated masses (docs/model.md, section 5).
PAPER_TABLE2 = {
    "k_cam": 8.37e7,
    "c_cam": 197.97,
    "k_tappet": 5.52e7,
    "c_tappet": 118.97,
    "k_valve": 4.33e7,
    "c_valve": 94.13,
}


def follower_mass_matrix(mass: float, inertia: float, gx: float, gy: float) -> np.ndarray:
    """The follower's mass matrix in ``(Yp, phi)``, the vertical travel at its pivot and its
    rotation about it, with the mass centre at ``(gx, gy)`` from the pivot (kg, kg m, kg m^2)."""
    return np.array([[mass, mass * gx], [mass * gx, inertia + mass * (gx * gx + gy * gy)]])


def equivalent_mass(mass_matrix: np.ndarray, jacobian: np.ndarray) -> float:
    """Equivalent mass (kg) of a body at a contact whose compression has gradient ``jacobian``
    in the body's coordinates: ``1 / (J M^-1 J^T)``."""
    return 1.0 / float(jacobian @ np.linalg.solve(mass_matrix, jacobian))


def critical_damping(stiffness: float, m1: float, m2: float = np.inf) -> float:
    """Critical damping (N s/m) of Eq. 1 for two masses joined by ``stiffness``."""
    reduced = m1 if np.isinf(m2) else m1 * m2 / (m1 + m2)
    return 2.0 * np.sqrt(stiffness * reduced)


def _hertz_contacts(config: ValvetrainConfig, cam: CamProfile, pose: BasePose) -> dict:
    """Contact stiffness from Hertz theory and damping from the damping ratio."""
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
    mass_matrix = follower_mass_matrix(
        g("masses", "follower_kg"),
        g("masses", "follower_inertia_kg_m2"),
        g("geometry", "mass_center_x_mm") - g("geometry", "pivot_x_mm"),
        g("geometry", "mass_center_y_mm") - g("geometry", "pivot_y_mm"),
    )
    me = {name: equivalent_mass(mass_matrix, j) for name, j in pose.contact_jacobians().items()}
    zeta = g("contacts", "damping_ratio")
    return {
        "k_cam": k_cam,
        "k_tappet": k_tappet,
        "k_valve": k_valve,
        "c_cam": zeta * critical_damping(k_cam, me["cam"]),
        "c_tappet": zeta * critical_damping(k_tappet, me["tappet"], g("masses", "tappet_kg")),
        "c_valve": zeta * critical_damping(k_valve, me["valve"], g("masses", "valve_kg")),
    }


def walther_viscosity(temperature_c: float, nu40: float, nu100: float) -> float:
    """Kinematic viscosity (mm^2/s) at ``temperature_c`` by Walther's law through the oil's
    datasheet viscosities at 40 and 100 C (mm^2/s).

    ASTM D341: ``log10 log10(nu + 0.7) = A - B log10 T`` with ``T`` in kelvin, the standard
    viscosity-temperature chart of petroleum oils, valid above about 2 mm^2/s.
    """

    def z(nu: float) -> float:
        return float(np.log10(np.log10(nu + 0.7)))

    t40, t100 = np.log10(313.15), np.log10(373.15)
    slope = (z(nu40) - z(nu100)) / (t100 - t40)
    zt = z(nu100) - slope * (np.log10(temperature_c + 273.15) - t100)
    return float(10.0 ** (10.0**zt) - 0.7)


def _hydraulic(config: ValvetrainConfig) -> dict[str, float]:
    """The hydraulic lash adjuster's registry values."""
    g = config.get
    nu = walther_viscosity(
        g("hydraulic", "oil_temperature_C"),
        g("hydraulic", "oil_viscosity_40C_mm2_per_s"),
        g("hydraulic", "oil_viscosity_100C_mm2_per_s"),
    )
    density = g("hydraulic", "oil_density_kg_per_m3")
    return {
        "hla_plunger_radius": g("tappet", "plunger_radius_mm"),
        "hla_chamber_length": g("tappet", "chamber_length_mm"),
        "hla_leak_length": g("tappet", "leak_length_mm"),
        "hla_plunger_stroke": g("hydraulic", "plunger_stroke_mm"),
        "hla_clearance": g("hydraulic", "plunger_clearance_um"),
        "hla_eccentricity": g("hydraulic", "eccentricity"),
        "hla_oil_viscosity": nu * 1e-6 * density,
        "hla_oil_density": density,
        "hla_oil_bulk_modulus": g("hydraulic", "air_free_bulk_modulus_Pa"),
        "hla_air_fraction": g("hydraulic", "air_fraction"),
        "hla_polytropic_index": g("hydraulic", "polytropic_index"),
        "hla_supply_pressure": g("tappet", "supply_pressure_Pa"),
        "hla_check_open_pressure": g("hydraulic", "check_open_pressure_Pa"),
        "hla_check_full_open": g("hydraulic", "check_full_open_Pa"),
        "hla_check_flow_area": g("hydraulic", "check_flow_area_mm2"),
        "hla_check_delay": g("hydraulic", "check_delay_ms"),
    }


def derive_parameters(
    config: ValvetrainConfig, cam: CamProfile, pose: BasePose
) -> dict[str, float]:
    """All registry parameters for a valve train, before ``[parameters]`` overrides.

    Parameters
    ----------
    config : ValvetrainConfig
    cam : CamProfile
        The cam; its nose radius of curvature enters the cam contact's Hertz fit.
    pose : BasePose
        The follower on the base circle (the contacts' directions and lever arms).
    """
    g = config.get
    contacts = (
        dict(PAPER_TABLE2)
        if g("contacts", "values") == "table2"
        else _hertz_contacts(config, cam, pose)
    )
    rp = g("tappet", "plunger_radius_mm")
    area = np.pi * rp**2
    return {
        "valve_mass": g("masses", "valve_kg"),
        "follower_mass": g("masses", "follower_kg"),
        "follower_inertia": g("masses", "follower_inertia_kg_m2"),
        "tappet_mass": g("masses", "tappet_kg"),
        "spring_rate": g("spring", "rate_N_per_m"),
        "spring_f0": g("spring", "f0_Hz"),
        "spring_zeta": g("spring", "zeta"),
        "spring_preload": g("spring", "installed_force_N"),
        **contacts,
        "k_seat": g("contacts", "seat_stiffness_N_per_m"),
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
        **_hydraulic(config),
        **dict.fromkeys(CAM_ERROR_NAMES, 0.0),
    }
