"""Hertz contact stiffness (paper 2.1) and the default contact parameters against Table 2."""

from __future__ import annotations

import numpy as np
import pytest

from valveid.dynamics import hertz

E_STEEL, NU_STEEL = 2.1e11, 0.3
STEEL = hertz.Material(E_STEEL, NU_STEEL)
BALL, SOCKET = 4e-3, 6.76e-3


def hertz_sphere_approach(force: np.ndarray) -> np.ndarray:
    """Independent Hertz point contact: radius ``a = (3 F R / 4 E*)^(1/3)``, approach a^2 / R,
    with ``1/R = 1/R_ball - 1/R_socket`` (internal contact) and ``1/E* = 2 (1 - nu^2) / E``."""
    e_star = E_STEEL / (2.0 * (1.0 - NU_STEEL**2))
    r = 1.0 / (1.0 / BALL - 1.0 / SOCKET)
    a = (3.0 * force * r / (4.0 * e_star)) ** (1.0 / 3.0)
    return a * a / r


def sphere_fit(f_min: float, f_max: float) -> float:
    return hertz.fitted_stiffness(
        hertz.sphere_in_socket_approach,
        f_min,
        f_max,
        ball_radius=BALL,
        socket_radius=SOCKET,
        m1=STEEL,
        m2=STEEL,
    )


def test_sphere_in_socket_approach_is_hertz():
    force = np.linspace(1.0, 1000.0, 50)
    got = hertz.sphere_in_socket_approach(force, BALL, SOCKET, STEEL, STEEL)
    np.testing.assert_allclose(got, hertz_sphere_approach(force), rtol=1e-12)


@pytest.mark.parametrize("centre", [30.0, 150.0, 450.0])
def test_narrow_range_fit_is_the_tangent_stiffness(centre):
    """Over F +- 3 % the least-squares line is the tangent ``dF/d delta = 3/2 F / delta``
    at the centre force, 1e-3 relative."""
    tangent = 1.5 * centre / hertz_sphere_approach(np.array(centre))
    assert sphere_fit(0.97 * centre, 1.03 * centre) == pytest.approx(tangent, rel=1e-3)


@pytest.mark.parametrize(("f_min", "f_max"), [(20.0, 500.0), (50.0, 1200.0)])
def test_wide_range_fit_is_the_least_squares_slope(f_min, f_max):
    """Over a wide range the fit is the least-squares slope of F on delta = c F^(2/3) for F
    uniform on [f_min, f_max], computed here in closed form from the moments of F (0.5 %,
    the fit uses 200 samples); it lies between the tangent stiffnesses at the range's ends and
    within 7 % of the tangent at the range's centroid force (a secant-like average)."""
    c = hertz_sphere_approach(np.array(1.0))

    def moment(p: float) -> float:  # E[F^p], F uniform on [f_min, f_max]
        return (f_max ** (p + 1) - f_min ** (p + 1)) / ((p + 1) * (f_max - f_min))

    slope = (moment(5 / 3) - moment(2 / 3) * moment(1)) / (c * (moment(4 / 3) - moment(2 / 3) ** 2))
    k = sphere_fit(f_min, f_max)
    assert k == pytest.approx(slope, rel=5e-3)

    def tangent(f: float) -> float:
        return 1.5 * f / hertz_sphere_approach(np.array(f))

    assert tangent(f_min) < k < tangent(f_max)
    assert k == pytest.approx(tangent(0.5 * (f_min + f_max)), rel=0.07)


def test_line_contact_is_symmetric_in_the_two_bodies():
    """Two equal-material cylinders: swapping them changes nothing."""
    force = np.linspace(50.0, 1200.0, 20)
    a = hertz.line_contact_approach(force, (5.8e-3, 27.26e-3), 2.36e-3, STEEL, STEEL)
    b = hertz.line_contact_approach(force, (27.26e-3, 5.8e-3), 2.36e-3, STEEL, STEEL)
    np.testing.assert_allclose(a, b, rtol=1e-12)
    assert np.all(np.diff(a) > 0)


TABLE_2 = {
    "k_cam": 8.37e7,
    "k_tappet": 5.52e7,
    "k_valve": 4.33e7,
    "c_cam": 197.97,
    "c_tappet": 118.97,
    "c_valve": 94.13,
    "k_seat": 1.31e7,
    "c_seat": 634.77,
}


@pytest.fixture(scope="module")
def derived_vt():
    """The default train with its contacts derived from the Hertz dimensions and the damping
    ratio instead of Table 2's stated values."""
    from valveid.config import default_config
    from valveid.valvetrain import Valvetrain

    config = default_config()
    config.sections["contacts"]["values"] = "derived"
    return Valvetrain(config)


@pytest.mark.parametrize("name", list(TABLE_2))
def test_default_contacts_are_table_2(default_vt, name):
    """The default train uses the paper's stated contact values (Table 2)."""
    assert default_vt.parameters[name] == pytest.approx(TABLE_2[name], rel=1e-12)


def test_seat_values_give_chan_and_pisanos_damping_ratio(default_vt):
    """Cse = 2 * 0.30 * sqrt(Kse Mv) to five figures with Kse = 1.31e7 N/m (the OCR lost the
    exponent; 1.31e8 would give a damping ratio of 0.095)."""
    p = default_vt.parameters
    zeta = p["c_seat"] / (2.0 * np.sqrt(p["k_seat"] * p["valve_mass"]))
    assert zeta == pytest.approx(0.30, rel=2e-5)


@pytest.mark.parametrize(
    ("name", "rel"),
    [("k_cam", 5e-3), ("k_tappet", 5e-3), ("k_valve", 5e-3), ("c_tappet", 3e-3), ("c_valve", 3e-3)],
)
def test_derived_contacts_reproduce_table_2(derived_vt, name, rel):
    """The Hertz dimensions of the default file are effective lumped compliances: with them
    the derived stiffnesses are Table 2's within 0.5 %, and the dampings of the two vertical
    contacts within 0.3 %. (The cam's differs: its force acts along the tilted common normal,
    whose equivalent mass is not the paper's vertical one.)"""
    assert derived_vt.parameters[name] == pytest.approx(TABLE_2[name], rel=rel)


@pytest.mark.parametrize(
    ("c", "k", "other"),
    [
        ("c_cam", "k_cam", None),
        ("c_tappet", "k_tappet", "tappet_mass"),
        ("c_valve", "k_valve", "valve_mass"),
    ],
)
def test_derived_damping_is_six_percent_of_critical(derived_vt, c, k, other):
    """c = 0.06 * 2 sqrt(k M1 M2 / (M1 + M2)) (Eq. 1) with the follower's equivalent mass at
    the contact 1 / (J M^-1 J^T) from its mass matrix about the pivot (vertical travel and
    rotation, mass centre at G - P) and the contact's compression gradient J, both rebuilt here
    from the geometry, the cam's common normal by brute force."""
    from energy_tools import nearest_normal

    p = derived_vt.parameters
    g = derived_vt.geometry
    gx, gy = g.mass_center_x_m - g.pivot_x_m, g.mass_center_y_m - g.pivot_y_m
    mf, inertia = p["follower_mass"], p["follower_inertia"]
    mass = np.array([[mf, mf * gx], [mf * gx, inertia + mf * (gx**2 + gy**2)]])
    pad = g.pad_center_base(derived_vt.cam.base_circle_radius_m)
    theta = np.array([derived_vt.forward_model.theta_start])
    nx, ny, _ = nearest_normal(derived_vt.cam, theta, pad[:1], pad[1:])
    arm = (pad[0] - g.pivot_x_m) * ny[0] - (pad[1] - g.pivot_y_m) * nx[0]
    jac = {
        "c_cam": np.array([ny[0], arm]),
        "c_tappet": np.array([1.0, 0.0]),
        "c_valve": np.array([1.0, g.valve_end_x_m - g.pivot_x_m]),
    }[c]
    me = 1.0 / (jac @ np.linalg.inv(mass) @ jac)
    reduced = me if other is None else me * p[other] / (me + p[other])
    assert p[c] == pytest.approx(0.06 * 2.0 * np.sqrt(p[k] * reduced), rel=1e-9)
