"""The valve spring as two masses, three springs and three dampers (paper section 2.2).

Assumptions (paper): symmetric (``k1 = k3``, ``c1 = c3``); the model's static rate and
fundamental frequency equal the real spring's; clamped-clamped, so the second mode is twice the
first; proportional viscous damping. Solving the chain valve-k1-m1-k2-m2-k3-ground with those
conditions gives ``k1 = k3 = 8 K0 / 3``, ``k2 = 4 K0``, ``m1 = m2 = k1 / (2 pi f0)^2``, and
stiffness-proportional damping ``c = (2 zeta / omega0) k`` gives ``zeta`` in the first mode.
For the paper's spring (35 kN/m, 504.46 Hz, 4 %) this is Table 2: 9.33e4 and 1.40e5 N/m,
0.0093 kg, 2.355 and 3.534 N s/m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TwoMassSpring:
    """Lumped two-mass valve spring (SI units)."""

    k1: float
    k2: float
    k3: float
    m1: float
    m2: float
    c1: float
    c2: float
    c3: float

    @classmethod
    def from_rate(cls, rate: float, f0: float, zeta: float) -> TwoMassSpring:
        """Build the spring from its static rate (N/m), first natural frequency (Hz) and damping.

        Examples
        --------
        >>> s = TwoMassSpring.from_rate(35e3, 504.46, 0.04)
        >>> round(s.k1), round(s.k2), round(s.m1, 5)
        (93333, 140000, 0.00929)
        """
        omega0 = 2.0 * np.pi * f0
        k1 = 8.0 * rate / 3.0
        k2 = 4.0 * rate
        m = k1 / omega0**2
        ratio = 2.0 * zeta / omega0
        return cls(k1, k2, k1, m, m, ratio * k1, ratio * k2, ratio * k1)

    @property
    def static_rate(self) -> float:
        """Series rate of the three springs, N/m."""
        return 1.0 / (1.0 / self.k1 + 1.0 / self.k2 + 1.0 / self.k3)

    def chain(self) -> SpringChain:
        """The same spring as a general chain."""
        return SpringChain(
            np.array([self.m1, self.m2]),
            np.array([self.k1, self.k2, self.k3]),
            np.array([self.c1, self.c2, self.c3]),
        )

    def natural_frequencies_hz(self) -> np.ndarray:
        """Undamped natural frequencies of the chain clamped at both ends, Hz."""
        stiffness = np.array([[self.k1 + self.k2, -self.k2], [-self.k2, self.k2 + self.k3]])
        mass = np.diag([self.m1, self.m2])
        eig = np.linalg.eigvals(np.linalg.solve(mass, stiffness))
        return np.sort(np.sqrt(np.real(eig))) / (2.0 * np.pi)


@dataclass(frozen=True)
class SpringChain:
    """A valve spring as ``n`` masses joined by ``n + 1`` spring-dampers, clamped at both ends.

    Element 0 joins the valve to mass 1, element ``n`` joins mass ``n`` to the cylinder head.
    """

    masses: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray

    @property
    def n(self) -> int:
        """Number of masses."""
        return int(self.masses.size)

    @classmethod
    def uniform(cls, rate: float, f0: float, zeta: float, n: int) -> SpringChain:
        """Uniform chain with the given static rate, first natural frequency and damping ratio.

        ``k = (n + 1) K0`` keeps the series rate; ``m = 4 k sin^2(pi / (2 (n + 1))) / omega0^2``
        puts the first clamped-clamped mode at ``f0``; stiffness-proportional damping gives
        ``zeta`` in that mode. As ``n`` grows the chain approaches the continuous spring
        (modes at integer multiples of ``f0``, total mass ``K0 / (4 f0^2)``).
        """
        if n < 1:
            raise ValueError(f"a spring chain needs at least one mass, got {n}")
        omega0 = 2.0 * np.pi * f0
        k = (n + 1) * rate
        m = 4.0 * k * np.sin(np.pi / (2 * (n + 1))) ** 2 / omega0**2
        c = 2.0 * zeta / omega0 * k
        return cls(np.full(n, m), np.full(n + 1, k), np.full(n + 1, c))

    def natural_frequencies_hz(self) -> np.ndarray:
        """Undamped natural frequencies of the clamped chain, Hz."""
        k = self.stiffness
        stiffness = np.diag(k[:-1] + k[1:]) - np.diag(k[1:-1], 1) - np.diag(k[1:-1], -1)
        eig = np.linalg.eigvals(stiffness / self.masses[:, None])
        return np.sort(np.sqrt(np.real(eig))) / (2.0 * np.pi)
