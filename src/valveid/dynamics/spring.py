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

    def natural_frequencies_hz(self) -> np.ndarray:
        """Undamped natural frequencies of the chain clamped at both ends, Hz."""
        stiffness = np.array([[self.k1 + self.k2, -self.k2], [-self.k2, self.k2 + self.k3]])
        mass = np.diag([self.m1, self.m2])
        eig = np.linalg.eigvals(np.linalg.solve(mass, stiffness))
        return np.sort(np.sqrt(np.real(eig))) / (2.0 * np.pi)
