"""The two-mass valve spring reproduces the paper's spring and Table 2 (paper section 2.2);
the uniform n-mass chain has the discrete string's modes, damping, static rate and mass."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import eig

from valveid.dynamics.spring import SpringChain, TwoMassSpring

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


def _clamped_matrices(chain) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass, stiffness and damping matrices of a clamped chain, assembled element by element.

    Element ``e`` joins node ``e - 1`` to node ``e`` (node -1 the valve, node ``n`` the head,
    both held), so each element adds its 2x2 block where both ends are free.
    """
    n = chain.n
    k_mat, c_mat = np.zeros((n, n)), np.zeros((n, n))
    for e in range(n + 1):
        for mat, value in ((k_mat, chain.stiffness[e]), (c_mat, chain.damping[e])):
            ends = [i for i in (e - 1, e) if 0 <= i < n]
            for i in ends:
                mat[i, i] += value
            if len(ends) == 2:
                mat[ends[0], ends[1]] -= value
                mat[ends[1], ends[0]] -= value
    return np.diag(chain.masses), k_mat, c_mat


CHAIN_SIZES = [1, 3, 5, 12]


@pytest.mark.parametrize("n", CHAIN_SIZES)
def test_uniform_chain_frequencies_are_the_clamped_string_modes(n):
    """A uniform clamped chain of n masses has f_j = f0 sin(j pi / 2(n+1)) / sin(pi / 2(n+1)),
    j = 1..n (the discrete string): checked to 1e-9 from a generalised eigenproblem built here."""
    chain = SpringChain.uniform(RATE, F0, ZETA, n)
    m, k, _ = _clamped_matrices(chain)
    w2 = np.sort(eig(k, m, right=False).real)
    j = np.arange(1, n + 1)
    expected = F0 * np.sin(j * np.pi / (2 * (n + 1))) / np.sin(np.pi / (2 * (n + 1)))
    np.testing.assert_allclose(np.sqrt(w2) / (2 * np.pi), expected, rtol=1e-9)
    np.testing.assert_allclose(chain.natural_frequencies_hz(), expected, rtol=1e-9)


@pytest.mark.parametrize("n", CHAIN_SIZES)
def test_uniform_chain_first_mode_damping_ratio_is_zeta(n):
    """State-space eigenvalues of the damped chain: the first mode has damping ratio 0.04 and
    frequency f0 (1e-9); stiffness-proportional damping gives mode j the ratio zeta f_j / f0."""
    chain = SpringChain.uniform(RATE, F0, ZETA, n)
    m, k, c = _clamped_matrices(chain)
    minv = np.linalg.inv(m)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ k, -minv @ c]])
    lam = np.linalg.eigvals(a)
    lam = lam[np.imag(lam) > 0]
    lam = lam[np.argsort(np.abs(lam))]
    ratios = -lam.real / np.abs(lam)
    omega_hz = np.abs(lam) / (2 * np.pi)
    assert ratios[0] == pytest.approx(ZETA, rel=1e-9)
    assert omega_hz[0] == pytest.approx(F0, rel=1e-9)
    np.testing.assert_allclose(ratios, ZETA * omega_hz / F0, rtol=1e-9)


@pytest.mark.parametrize("n", CHAIN_SIZES)
def test_uniform_chain_static_rate(n):
    """Valve end moved 1 mm, head held, the masses at rest where their forces balance: the
    force on the valve is the static rate times 1 mm (35 N, 1e-9)."""
    chain = SpringChain.uniform(RATE, F0, ZETA, n)
    _, k, _ = _clamped_matrices(chain)
    x_valve = 1e-3
    load = np.zeros(n)
    load[0] = chain.stiffness[0] * x_valve  # the valve end pulls mass 1 through element 0
    u = np.linalg.solve(k, load)
    force = chain.stiffness[0] * (x_valve - u[0])
    assert force == pytest.approx(RATE * x_valve, rel=1e-9)


def test_uniform_chain_mass_tends_to_the_continuous_spring():
    """A clamped continuous spring of rate K0 and first frequency f0 has mass K0 / (4 f0^2).

    The chain lumps it at its n interior nodes, so it misses the two half elements at the
    clamped ends: its total mass falls short by 1 / (n + 1) to leading order (the discrete
    dispersion adds a term in 1 / n^2). The shortfall times (n + 1) approaches 1 from above,
    within 2 % from n = 64 on.
    """
    limit = RATE / (4.0 * F0**2)
    shortfall = []
    for n in (8, 64, 256, 1024):
        total = SpringChain.uniform(RATE, F0, ZETA, n).masses.sum()
        shortfall.append((1.0 - total / limit) * (n + 1))
    assert all(0.9 < s < 1.1 for s in shortfall)
    np.testing.assert_allclose(shortfall[1:], 1.0, rtol=0.02)
    assert shortfall == sorted(shortfall, reverse=True)


def test_uniform_chain_needs_a_mass():
    with pytest.raises(ValueError, match="at least one mass"):
        SpringChain.uniform(RATE, F0, ZETA, 0)
