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
}


@pytest.mark.parametrize("name", list(TABLE_2))
def test_default_contacts_reproduce_table_2(default_vt, name):
    """Derived contact stiffness (Hertz fits) and damping (zeta 0.06 of Eq. 1's critical value)
    of the default valve train within 2 % of the paper's Table 2."""
    assert default_vt.parameters[name] == pytest.approx(TABLE_2[name], rel=0.02)


@pytest.mark.parametrize(
    ("c", "k", "arm_index", "other"),
    [
        ("c_cam", "k_cam", 1, None),
        ("c_tappet", "k_tappet", 0, "tappet_mass"),
        ("c_valve", "k_valve", 2, "valve_mass"),
    ],
)
def test_contact_damping_is_six_percent_of_critical(default_vt, c, k, arm_index, other):
    """c = 0.06 * 2 sqrt(k M1 M2 / (M1 + M2)), follower side 1/Me = 1/Mf + l^2/If at the
    base-circle lever arm, cam side infinite (Eq. 1), recomputed here from the registry values."""
    p = default_vt.parameters
    arm = default_vt.forward_model.arms[arm_index]
    me = 1.0 / (1.0 / p["follower_mass"] + arm**2 / p["follower_inertia"])
    reduced = me if other is None else me * p[other] / (me + p[other])
    assert p[c] == pytest.approx(0.06 * 2.0 * np.sqrt(p[k] * reduced), rel=1e-9)
