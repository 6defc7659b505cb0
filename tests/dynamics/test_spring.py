"""The two-mass valve spring reproduces the paper's spring and Table 2 (paper section 2.2)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import eig

from valveid.dynamics.spring import TwoMassSpring

RATE, F0, ZETA = 35e3, 504.46, 0.04


@pytest.fixture(scope="module")
def spring() -> TwoMassSpring:
    return TwoMassSpring.from_rate(RATE, F0, ZETA)


def test_natural_frequencies_and_static_rate(spring):
    """Modes 504.46 and 1008.92 Hz (clamped-clamped: the second is twice the first), 0.01 Hz;
    series rate 35 000 N/m; symmetric chain."""
    np.testing.assert_allclose(spring.natural_frequencies_hz(), [F0, 2 * F0], rtol=0, atol=0.01)
    assert spring.static_rate == pytest.approx(RATE, rel=1e-12)
    assert (spring.k1, spring.m1, spring.c1) == (spring.k3, spring.m2, spring.c3)


def test_frequencies_from_an_independent_eigenproblem(spring):
    """The chain valve-k1-m1-k2-m2-k3-ground rebuilt here as K x = w^2 M x, not via the class."""
    k = np.array([[spring.k1 + spring.k2, -spring.k2], [-spring.k2, spring.k2 + spring.k3]])
    w2 = np.sort(np.real(eig(k, np.diag([spring.m1, spring.m2]), right=False)))
    np.testing.assert_allclose(np.sqrt(w2) / (2 * np.pi), [F0, 2 * F0], rtol=0, atol=0.01)


@pytest.mark.parametrize(
    ("attr", "table2"),
    [("k1", 9.33e4), ("k2", 1.40e5), ("m1", 0.00929), ("c1", 2.355), ("c2", 3.534)],
)
def test_matches_paper_table_2(spring, attr, table2):
    """k1, k2, m1, c1, c2 within 0.5 % of Table 2 (m1: the brief's checked 0.00929 kg)."""
    assert getattr(spring, attr) == pytest.approx(table2, rel=5e-3)


def test_first_mode_damping_ratio_is_zeta(spring):
    """Proportional damping: the damped chain's first mode has damping ratio 0.04, the second
    (stiffness-proportional, twice the frequency) 0.08. From the state-space eigenvalues."""
    m = np.diag([spring.m1, spring.m2])
    k = np.array([[spring.k1 + spring.k2, -spring.k2], [-spring.k2, spring.k2 + spring.k3]])
    c = np.array([[spring.c1 + spring.c2, -spring.c2], [-spring.c2, spring.c2 + spring.c3]])
    a = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(m, k), -np.linalg.solve(m, c)]])
    lam = np.linalg.eigvals(a)
    lam = lam[np.imag(lam) > 0]
    lam = lam[np.argsort(np.abs(lam))]
    ratios = -np.real(lam) / np.abs(lam)
    np.testing.assert_allclose(ratios, [ZETA, 2 * ZETA], rtol=1e-9)
    np.testing.assert_allclose(np.abs(lam) / (2 * np.pi), [F0, 2 * F0], rtol=1e-9)


def test_static_rate_scales_and_zero_damping():
    """Doubling the rate doubles every stiffness; zeta = 0 gives no damping at all."""
    a = TwoMassSpring.from_rate(RATE, F0, 0.0)
    b = TwoMassSpring.from_rate(2 * RATE, F0, 0.0)
    assert (a.c1, a.c2, a.c3) == (0.0, 0.0, 0.0)
    assert b.static_rate == pytest.approx(2 * RATE, rel=1e-12)
    np.testing.assert_allclose(b.natural_frequencies_hz(), [F0, 2 * F0], atol=0.01)
