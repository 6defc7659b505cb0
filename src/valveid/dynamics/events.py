"""Events read off a simulated revolution: separation, seating, bounce.

A contact is *separated* where it carries no force: where its indicator
(``valveid.dynamics.model._contact_indicator``, the smaller of the elastic force and the elastic
plus damping force) is not positive, because the bodies have parted or are parting faster than
the contact spring relaxes. Event angles are located by linear interpolation of that indicator,
which is continuous and changes sign where a contact opens or closes, between output points, so
they are found to a small fraction of the output step.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Interval:
    """An angular interval, cam degrees, ``start < end`` (may pass the revolution's end)."""

    start_deg: float
    end_deg: float

    @property
    def span_deg(self) -> float:
        """Length of the interval in cam degrees."""
        return self.end_deg - self.start_deg


@dataclass(frozen=True)
class Events:
    """What happened during the simulated revolution.

    Attributes
    ----------
    separation : dict
        Contact name (``cam``, ``tappet``, ``valve``) to its separation intervals (jump is the
        cam separations within the lift event, see :attr:`jump`).
    valve_open : Interval or None
        The lift event: the valve's open interval that holds its peak lift.
    seating_angle_deg, seating_velocity_m_s : float or None
        The seat impact that ends the lift event, and the valve velocity there (negative:
        closing); None if the valve does not reseat within the revolution.
    bounces : list of Interval
        Every other open interval of the revolution: the valve leaving the seat again after
        seating (in a periodic revolution, bounces of the previous closing come first).
    """

    separation: dict[str, list[Interval]]
    valve_open: Interval | None
    seating_angle_deg: float | None
    seating_velocity_m_s: float | None
    bounces: list[Interval]

    @property
    def bounce_count(self) -> int:
        """Number of valve bounces after seating."""
        return len(self.bounces)

    @property
    def jump(self) -> list[Interval]:
        """Cam-contact separations that begin while the valve is open: the follower has jumped
        off the cam during the lift event (separations after seating belong to bounce)."""
        if self.valve_open is None:
            return []
        end = self.seating_angle_deg if self.seating_angle_deg is not None else np.inf
        return [i for i in self.separation["cam"] if self.valve_open.start_deg <= i.start_deg < end]

    def separated(self, contact: str | None = None) -> bool:
        """Whether a contact (or any contact) separated during the revolution."""
        names = [contact] if contact else list(self.separation)
        return any(self.separation[n] for n in names)

    def to_dict(self) -> dict:
        """Plain-dict form for JSON."""
        return asdict(self)


def _crossings(angle: np.ndarray, indicator: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angles where ``indicator > 0`` switches, and the direction (+1 closes, -1 opens)."""
    closed = indicator > 0.0
    idx = np.flatnonzero(closed[1:] != closed[:-1])
    a0, a1 = angle[idx], angle[idx + 1]
    f0, f1 = indicator[idx], indicator[idx + 1]
    where = a0 + (a1 - a0) * f0 / (f0 - f1)
    return where, np.where(closed[idx + 1], 1, -1)


def _open_intervals(angle: np.ndarray, indicator: np.ndarray) -> list[Interval]:
    where, direction = _crossings(angle, indicator)
    out = []
    start = angle[0] if indicator[0] <= 0.0 else None
    for a, d in zip(where, direction, strict=True):
        if d < 0:
            start = a
        elif start is not None:
            out.append(Interval(float(start), float(a)))
            start = None
    if start is not None:
        out.append(Interval(float(start), float(angle[-1])))
    return out


def find_events(
    angle_deg: np.ndarray,
    contacts: dict[str, np.ndarray],
    seat: np.ndarray,
    valve_velocity: np.ndarray,
    valve_accel: np.ndarray,
    deg_per_s: float,
) -> Events:
    """Locate separations, seating and bounces on a revolution sampled in angle order.

    Parameters
    ----------
    angle_deg : numpy.ndarray
        Increasing cam angles of the revolution, starting on the base circle.
    contacts : dict
        Contact name to its indicator (N); positive while the contact carries force.
    seat : numpy.ndarray
        The seat's indicator (N); positive while the valve is closed.
    valve_velocity, valve_accel : numpy.ndarray
        Valve velocity (m/s) and acceleration (m/s^2) at each angle.
    deg_per_s : float
        Camshaft speed in degrees per second.

    Notes
    -----
    The seating velocity is extrapolated from the last sample before the impact with that
    sample's acceleration, so that it does not depend on the output step (interpolating across
    the impact would mix in the seat's rebound).
    """
    separation = {name: _open_intervals(angle_deg, on) for name, on in contacts.items()}
    lifts = _open_intervals(angle_deg, seat)
    if not lifts:
        return Events(separation, None, None, None, [])
    peak = angle_deg[int(np.argmin(seat))]
    main = next(i for i in lifts if i.start_deg <= peak <= i.end_deg)
    seating = main.end_deg if main.end_deg < angle_deg[-1] else None
    seat_v = None
    if seating is not None:
        k = int(np.searchsorted(angle_deg, seating)) - 1
        seat_v = float(valve_velocity[k] + valve_accel[k] * (seating - angle_deg[k]) / deg_per_s)
    return Events(separation, main, seating, seat_v, [i for i in lifts if i is not main])
