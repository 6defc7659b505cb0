"""Events of a simulated revolution: separation, seating, bounce, jump.

The solver locates every switch of a contact (where its indicator
``min(F_pre + k delta, F_pre + k delta + c d(delta)/dt)`` changes sign, see
``valveid.dynamics.model``) and, for each interval in which a contact carried no force, the
largest distance by which its surfaces were apart (the smallest elastic force ``F_pre + k
delta``, over ``k``). Those logs, not an output grid, define the events, so that counts and
angles do not depend on the output step:

* a **separation** of a contact (cam, tappet, valve) is an interval without force whose gap
  exceeds :attr:`EventThresholds.separation_gap_m`;
* the **lift event** is the valve's open interval (seat without force) that reaches the highest
  lift; its end is the **seating**, and the valve velocity there the seating velocity;
* a **bounce** is any other open interval of the valve whose re-lift off the seat exceeds
  :attr:`EventThresholds.bounce_lift_m`;
* a **jump** is a cam separation that starts within the lift event, before seating.

Intervals shorter in gap than the thresholds (a contact that rings at its preload without
really parting, surface roughness and oil-film scale) are counted in
:attr:`Events.below_threshold` but are not events. docs/model.md, section 7, gives the
thresholds' reasons.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from valveid.dynamics.solvers.compiled import (
    EV_AT_END,
    EV_AT_START,
    EV_CLOSE_T,
    EV_FLAGS,
    EV_OPEN_T,
    EV_PEAK_EL,
    EV_PEAK_T,
    EV_VALVE_V,
    MAX_EVENTS,
)

CONTACTS = ("cam", "tappet", "valve", "seat")


@dataclass(frozen=True)
class EventThresholds:
    """How far surfaces must part to count as an event (m).

    Attributes
    ----------
    bounce_lift_m : float
        Re-lift of the valve off its seat that counts as a bounce (default 2 micrometres).
    separation_gap_m : float
        Gap at a follower contact that counts as a separation, and at the cam as a jump
        (default 1 micrometre).
    """

    bounce_lift_m: float = 2e-6
    separation_gap_m: float = 1e-6


@dataclass(frozen=True)
class Interval:
    """An angular interval in cam degrees, ``start_deg < end_deg`` (it may pass the
    revolution's end), with the largest gap reached in it and where."""

    start_deg: float
    end_deg: float
    peak_gap_m: float = 0.0
    peak_deg: float = 0.0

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
        The lift event: the valve's open interval with the highest lift.
    seating_angle_deg, seating_velocity_m_s : float or None
        The seat impact that ends the lift event, and the valve velocity there (negative:
        closing); None if the valve does not reseat within the revolution.
    bounces : list of Interval
        Every other open interval of the valve with a re-lift above the bounce threshold (in a
        periodic revolution, bounces of the previous closing can come first).
    below_threshold : dict
        Contact name (``cam``, ``tappet``, ``valve``, ``seat``) to the number of intervals
        without force whose gap stayed below the threshold.
    open_intervals : dict
        Contact name (``cam``, ``tappet``, ``valve``, ``seat``) to every interval in which it
        carried no force, below the thresholds too (for the seat: the valve's open intervals).
    thresholds : EventThresholds
    log_full : bool
        True if a contact opened more often than the solver's log holds (later intervals are
        missing).
    """

    separation: dict[str, list[Interval]]
    valve_open: Interval | None
    seating_angle_deg: float | None
    seating_velocity_m_s: float | None
    bounces: list[Interval]
    below_threshold: dict[str, int] = field(default_factory=dict)
    open_intervals: dict[str, list[Interval]] = field(default_factory=dict)
    thresholds: EventThresholds = field(default_factory=EventThresholds)
    log_full: bool = False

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

    @property
    def lift_event_cam_gap_m(self) -> float:
        """The largest gap between cam and follower that opens during the lift event, counted
        as jump or not (0 if the cam contact never unloads there)."""
        if self.valve_open is None:
            return 0.0
        end = self.seating_angle_deg if self.seating_angle_deg is not None else np.inf
        gaps = [
            i.peak_gap_m
            for i in self.open_intervals.get("cam", [])
            if self.valve_open.start_deg <= i.start_deg < end
        ]
        return max([0.0, *gaps])

    @property
    def max_bounce_lift_m(self) -> float:
        """The highest re-lift of the valve off its seat after seating (0 without bounce)."""
        return max([0.0, *(i.peak_gap_m for i in self.bounces)])

    def separated(self, contact: str | None = None) -> bool:
        """Whether a contact (or any contact) separated during the revolution."""
        names = [contact] if contact else list(self.separation)
        return any(self.separation[n] for n in names)

    def to_dict(self) -> dict:
        """Plain-dict form for JSON."""
        return asdict(self)


def _intervals(
    rows: np.ndarray, stiffness: float, start_deg: float, deg_per_s: float
) -> list[tuple[Interval, float, int]]:
    """Open intervals of one contact from its log rows, joined across the revolution's end
    (the revolution is periodic), each with the valve velocity at its end and its flags
    (``EV_AT_END``: it had not ended when the revolution did)."""
    out = []
    for r in rows:
        out.append(
            [
                start_deg + r[EV_OPEN_T] * deg_per_s,
                start_deg + r[EV_CLOSE_T] * deg_per_s,
                -r[EV_PEAK_EL] / stiffness,
                start_deg + r[EV_PEAK_T] * deg_per_s,
                r[EV_VALVE_V],
                int(r[EV_FLAGS]),
            ]
        )
    if len(out) > 1 and out[0][5] & int(EV_AT_START) and out[-1][5] & int(EV_AT_END):
        first, last = out.pop(0), out[-1]
        if first[2] > last[2]:
            last[2], last[3] = first[2], first[3] + 360.0
        last[1], last[4], last[5] = first[1] + 360.0, first[4], 0
    return [(Interval(a, b, gap, at), v, flags) for a, b, gap, at, v, flags in out]


def find_events(
    evlog: np.ndarray,
    evn: np.ndarray,
    stiffness: tuple[float, float, float, float],
    start_deg: float,
    deg_per_s: float,
    thresholds: EventThresholds,
) -> Events:
    """Events from a solver's event log of one revolution.

    Parameters
    ----------
    evlog, evn : numpy.ndarray
        The log (``(4, MAX_EVENTS, N_EVCOL)``) and the count of intervals per contact, in the
        order cam, tappet, valve, seat (:mod:`valveid.dynamics.solvers.compiled`).
    stiffness : tuple of float
        The contacts' stiffnesses in that order (N/m): a gap is minus the elastic force over it.
    start_deg : float
        Cam angle at the revolution's start.
    deg_per_s : float
        Camshaft speed in degrees per second.
    thresholds : EventThresholds
    """
    logged = {
        name: _intervals(
            evlog[c, : min(int(evn[c]), MAX_EVENTS)], stiffness[c], start_deg, deg_per_s
        )
        for c, name in enumerate(CONTACTS)
    }
    below = {
        name: sum(
            1
            for i, _, _ in rows
            if i.peak_gap_m
            <= (thresholds.bounce_lift_m if name == "seat" else thresholds.separation_gap_m)
        )
        for name, rows in logged.items()
    }
    separation = {
        name: [i for i, _, _ in logged[name] if i.peak_gap_m > thresholds.separation_gap_m]
        for name in CONTACTS[:3]
    }
    full = bool(np.any(evn > MAX_EVENTS))
    every = {name: [i for i, _, _ in rows] for name, rows in logged.items()}
    lifts = logged["seat"]
    if not lifts:
        return Events(separation, None, None, None, [], below, every, thresholds, full)
    main, seat_v, flags = max(lifts, key=lambda entry: entry[0].peak_gap_m)
    unseated = bool(flags & int(EV_AT_END))
    seating = None if unseated else main.end_deg
    bounces = [i for i, _, _ in lifts if i is not main and i.peak_gap_m > thresholds.bounce_lift_m]
    below["seat"] -= int(main.peak_gap_m <= thresholds.bounce_lift_m)
    return Events(
        separation,
        main,
        seating,
        None if unseated else float(seat_v),
        bounces,
        below,
        every,
        thresholds,
        full,
    )
