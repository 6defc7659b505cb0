"""A motored-rig DAQ with known truth, written the way real acquisition systems write MDF4 and TDMS.

The camshaft runs speed steps joined by S-shaped (half-cosine) ramps, with speed ripple at
whole cam orders. The true cam angle is ``theta = psi + w(psi)``: ``psi`` is the mean rotation
(its rate is the programme's speed), ``w`` the ripple's angle, so the relative speed is
``1 + sum(a_k cos(k (psi - index) + phase_k))`` and every revolution takes exactly the
programme's period. Four acquisition groups, each on its own clock and start time:

- ``digital`` (100 kHz): a 360-pulse (``encoder_ppr``) cam encoder ``ENC_A`` with its index
  ``ENC_Z``, a 180-pulse crank encoder ``CRK_A`` / ``CRK_Z``, and a Hall cam trigger
  ``HALL`` (0/1);
- ``counter`` (100 kHz): ``CNT``, a hardware count of the cam encoder's rising edges;
- ``analog`` (50 kHz): valve lift ``LIFT`` as uint16 counts (µm = 0.25 counts - 500) and
  tappet ``HLA`` in mm with the opposite sign; optionally ``TACHO``, the instantaneous cam
  speed in rpm (a fast tachometer);
- ``slow`` (100 Hz): ``DYNO``, the engine (crankshaft) speed averaged over a 10 ms gate, and
  ``OIL_T``.

The valve lift has per-cycle gain and angle jitter and white noise; gaps (samples a group
lost, as in a buffer overrun) and group start offsets are set per group. Writers:
:func:`write_mdf` (start offsets in the time stamps, or as a linear conversion of each group's
master channel) and :func:`write_tdms` (``wf_start_time`` or ``wf_start_offset`` per group;
a group with a gap gets an explicit ``Time`` channel of TDMS time stamps, since a waveform
cannot hold a gap). Map texts for each angle source: :func:`channel_map`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

ORIGIN = np.datetime64("2024-05-13T09:30:00", "ns")
"""Wall-clock time of the simulation's t = 0."""

INDEX_DEG = 47.0
"""True cam angle of the encoder's index pulse."""
HALL_DEG = 47.0
"""True cam angle of the Hall trigger's rising edge."""
LIFT_MM, LIFT_CENTER_DEG, LIFT_HALF_WIDTH_DEG = 9.0, INDEX_DEG + 180.0, 65.0
TAPPET_MM = 0.05
COUNT_UM, COUNT_OFFSET_UM = 0.25, -500.0
"""The lift counts' linear conversion: µm = COUNT_UM * counts + COUNT_OFFSET_UM."""
GROUPS = ("digital", "counter", "analog", "slow")
GROUP_CHANNELS = {
    "digital": ("ENC_A", "ENC_Z", "CRK_A", "CRK_Z", "HALL"),
    "counter": ("CNT",),
    "analog": ("LIFT", "HLA", "TACHO"),
    "slow": ("DYNO", "OIL_T"),
}


@dataclass(frozen=True)
class Ripple:
    """Relative speed ripple ``amplitude * cos(order * (psi - INDEX_DEG) + phase)``."""

    order: int
    amplitude: float
    phase_deg: float = 0.0


@dataclass(frozen=True)
class Gap:
    """Samples of ``group`` lost from ``start_s`` for ``length_s``."""

    group: str
    start_s: float
    length_s: float


ISSUE_RIPPLE = (Ripple(2, 0.008, 30.0), Ripple(4, 0.004, 100.0))
"""The ripple of issue 20: 0.8 % at twice and 0.4 % at four times cam order."""


@dataclass(frozen=True)
class DaqSpec:
    """What the simulated rig does and how its DAQ records it."""

    steps_rpm: tuple[float, ...] = (800.0, 1600.0, 2400.0)
    step_revs: int = 20
    ramp_s: float = 1.6
    ramp_shape: str = "s"  # "s" (half-cosine) or "linear"
    ripple: tuple[Ripple, ...] = ISSUE_RIPPLE
    gain_std: float = 0.003
    jitter_std_deg: float = 0.05
    lift_noise_um: float = 4.0
    tappet_noise_mm: float = 0.001
    fs: dict[str, float] = field(
        default_factory=lambda: {"digital": 100e3, "counter": 100e3, "analog": 50e3, "slow": 100.0}
    )
    start_s: dict[str, float] = field(default_factory=dict)
    gaps: tuple[Gap, ...] = ()
    edge_jitter_s: float = 0.2e-6
    preroll_s: float = 0.08
    tail_s: float = 0.08
    tacho: bool = False
    encoder_ppr: int = 360
    seed: int = 0


@dataclass(frozen=True, eq=False)
class Channel:
    """One channel's samples as the DAQ recorded them (times are true times, s)."""

    group: str
    name: str
    time_s: np.ndarray
    values: np.ndarray
    unit: str = ""


class DaqRun:
    """A simulated run: its channels (``run.channels[name]``) and the truth behind them."""

    def __init__(self, spec: DaqSpec) -> None:
        self.spec = spec
        rng = np.random.default_rng(spec.seed)
        self._programme()
        self.channels: dict[str, Channel] = {}
        self._digital(rng)
        self._counter()
        self._analog(rng)
        self._slow(rng)

    # --- truth ------------------------------------------------------------------------------

    def _programme(self) -> None:
        """Segments of the mean-rotation speed: (t0, duration, w0 deg/s, w1 deg/s, psi0)."""
        s = self.spec
        segs: list[tuple[float, float, float, float]] = []  # duration, w0, w1, shape
        for i, rpm in enumerate(s.steps_rpm):
            w = 6.0 * rpm
            duration = s.step_revs * 60.0 / rpm
            if i == 0:
                duration += s.preroll_s
            if i == len(s.steps_rpm) - 1:
                duration += s.tail_s
            segs.append((duration, w, w))
            if i + 1 < len(s.steps_rpm):
                segs.append((s.ramp_s, w, 6.0 * s.steps_rpm[i + 1]))
        t0, psi0 = 0.0, INDEX_DEG - 6.0 * s.steps_rpm[0] * s.preroll_s
        rows, plateaus, ramps = [], [], []
        for k, (duration, w0, w1) in enumerate(segs):
            rows.append((t0, duration, w0, w1, psi0))
            span = (t0, t0 + duration)
            (plateaus if w0 == w1 else ramps).append(span)
            psi0 += self._advance(duration, w0, w1, duration)
            t0 += duration
            del k
        self._segs = np.array(rows)
        self.duration_s = t0
        self.plateau_spans = plateaus
        self.ramp_spans = ramps

    def _advance(self, tau, w0, w1, duration):
        """Mean-rotation angle advanced ``tau`` s into a segment (deg)."""
        dw = w1 - w0
        if self.spec.ramp_shape == "linear":
            return w0 * tau + 0.5 * dw * tau**2 / duration
        return w0 * tau + dw * (
            0.5 * tau - duration / (2 * math.pi) * np.sin(math.pi * tau / duration)
        )

    def _rate(self, tau, w0, w1, duration):
        dw = w1 - w0
        if self.spec.ramp_shape == "linear":
            return w0 + dw * tau / duration
        return w0 + 0.5 * dw * (1.0 - np.cos(math.pi * tau / duration))

    def psi(self, t: np.ndarray) -> np.ndarray:
        """Mean-rotation angle at true time ``t``, deg."""
        t = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self._segs[:, 0], t, side="right") - 1, 0, len(self._segs) - 1)
        t0, duration, w0, w1, psi0 = np.moveaxis(self._segs[k], -1, 0)
        return psi0 + self._advance(t - t0, w0, w1, duration)

    def mean_speed_deg_s(self, t: np.ndarray) -> np.ndarray:
        """The programme's speed (without ripple) at ``t``, cam deg/s."""
        t = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self._segs[:, 0], t, side="right") - 1, 0, len(self._segs) - 1)
        t0, duration, w0, w1, _ = np.moveaxis(self._segs[k], -1, 0)
        return self._rate(t - t0, w0, w1, duration)

    def ripple_angle(self, psi: np.ndarray) -> np.ndarray:
        """``w(psi)``, deg: the angle by which ripple moves the cam ahead of its mean rotation."""
        x = np.radians(np.asarray(psi, dtype=float) - INDEX_DEG)
        out = np.zeros_like(x)
        for r in self.spec.ripple:
            out += np.degrees(r.amplitude / r.order) * np.sin(
                r.order * x + math.radians(r.phase_deg)
            )
        return out

    def relative_speed(self, psi: np.ndarray) -> np.ndarray:
        """Instantaneous speed over the programme's speed, ``1 + w'(psi)``."""
        x = np.radians(np.asarray(psi, dtype=float) - INDEX_DEG)
        out = np.ones_like(x)
        for r in self.spec.ripple:
            out += r.amplitude * np.cos(r.order * x + math.radians(r.phase_deg))
        return out

    def theta(self, t: np.ndarray) -> np.ndarray:
        """True unwrapped cam angle at true time ``t``, deg."""
        p = self.psi(t)
        return p + self.ripple_angle(p)

    def cam_speed_deg_s(self, t: np.ndarray) -> np.ndarray:
        """True instantaneous cam speed, deg/s."""
        p = self.psi(t)
        return self.mean_speed_deg_s(t) * self.relative_speed(p)

    def time_at(self, theta: np.ndarray) -> np.ndarray:
        """True time at which the cam reaches unwrapped angle ``theta`` (Newton, vectorised)."""
        p = self._solve_psi(theta)
        starts = self._segs[:, 4]
        k = np.clip(np.searchsorted(starts, p, side="right") - 1, 0, len(self._segs) - 1)
        t0, duration, w0, w1, psi0 = np.moveaxis(self._segs[k], -1, 0)
        tau = (p - psi0) / (0.5 * (w0 + w1))
        for _ in range(12):
            tau -= (self._advance(tau, w0, w1, duration) - (p - psi0)) / self._rate(
                tau, w0, w1, duration
            )
        return t0 + tau

    def speed_variation(self) -> float:
        """True peak relative deviation of the speed from its revolution mean (at a step)."""
        psi = np.linspace(0.0, 360.0, 36001)
        return float(np.max(np.abs(self.relative_speed(psi) - 1.0)))

    def trigger_angle_error_deg(self, trigger_deg: float = HALL_DEG) -> float:
        """Largest angle error at a step of a cam angle linear in time between triggers.

        At constant programme speed the linear angle is ``trigger_deg + psi - psi0`` (``psi0``
        the mean-rotation angle at the trigger), so the error is ``w(psi) - w(psi0)``.
        """
        psi0 = float(self._solve_psi(np.array([trigger_deg]))[0])
        psi = np.linspace(psi0, psi0 + 360.0, 36001)
        return float(np.max(np.abs(self.ripple_angle(psi) - self.ripple_angle(psi0))))

    def _solve_psi(self, theta: np.ndarray) -> np.ndarray:
        """Mean-rotation angle at which the cam is at ``theta`` (Newton)."""
        p = np.asarray(theta, dtype=float).copy()
        for _ in range(8):
            p -= (p + self.ripple_angle(p) - theta) / self.relative_speed(p)
        return p

    def step_cycles(self, *, index_deg: float = INDEX_DEG) -> list[tuple[float, float]]:
        """True (start, end) times of the whole index-to-index revolutions inside each plateau."""
        out = []
        for t0, t1 in self.plateau_spans:
            a, b = self.theta(np.array([t0, t1]))
            k0 = math.ceil((a - index_deg) / 360.0)
            k1 = math.floor((b - index_deg) / 360.0)
            out.append(
                (
                    float(self.time_at(index_deg + 360.0 * k0)),
                    float(self.time_at(index_deg + 360.0 * k1)),
                )
            )
        return out

    # --- the DAQ ----------------------------------------------------------------------------

    def sample_times(self, group: str) -> np.ndarray:
        """The true times at which ``group`` took its samples (gaps removed)."""
        s = self.spec
        start = s.start_s.get(group, 0.0)
        t = start + np.arange(math.floor((self.duration_s - start) * s.fs[group])) / s.fs[group]
        for gap in s.gaps:
            if gap.group == group:
                t = t[(t < gap.start_s) | (t >= gap.start_s + gap.length_s)]
        return t

    def _pulses(self, rng, phase0_deg, step_deg, high_deg, every=None):
        """Rise and fall times of a pulse train at ``phase0 + m step`` (high for ``high_deg``)."""
        first, last = self.theta(np.array([0.0, self.duration_s]))
        m = np.arange(
            math.ceil((first - phase0_deg) / step_deg) + 1,
            math.floor((last - phase0_deg) / step_deg) - 1,
        )
        if every is not None:
            m = m[m % every == 0]
        jitter = self.spec.edge_jitter_s
        rise = self.time_at(phase0_deg + m * step_deg) + rng.normal(0.0, jitter, m.size)
        fall = self.time_at(phase0_deg + m * step_deg + high_deg) + rng.normal(0.0, jitter, m.size)
        return m, rise, fall

    @staticmethod
    def _level(t, rise, fall):
        return (
            np.searchsorted(rise, t, side="right") - np.searchsorted(fall, t, side="right")
        ).astype(np.uint8)

    def _add(self, group, name, t, values, unit=""):
        self.channels[name] = Channel(group, name, t, values, unit)

    def _digital(self, rng) -> None:
        t = self.sample_times("digital")
        ppr = self.spec.encoder_ppr
        m, rise, fall = self._pulses(rng, INDEX_DEG, 360.0 / ppr, 180.0 / ppr)
        self._enc_rise = rise
        on = m % ppr == 0
        self._add("digital", "ENC_A", t, self._level(t, rise, fall))
        z_rise = rise[on] + rng.normal(0.0, self.spec.edge_jitter_s, on.sum())
        self._add("digital", "ENC_Z", t, self._level(t, z_rise, fall[on]))
        m, rise, fall = self._pulses(rng, INDEX_DEG + 0.5, 1.0, 0.5)
        on = m % 180 == 0
        self._add("digital", "CRK_A", t, self._level(t, rise, fall))
        self._add("digital", "CRK_Z", t, self._level(t, rise[on], fall[on]))
        _, rise, fall = self._pulses(rng, HALL_DEG, 360.0, 40.0)
        self._add("digital", "HALL", t, self._level(t, rise, fall))

    def _counter(self) -> None:
        t = self.sample_times("counter")
        count = np.searchsorted(self._enc_rise, t, side="right").astype(np.int32)
        self._add("counter", "CNT", t, count)

    def cycle_number(self, theta: np.ndarray) -> np.ndarray:
        """Index-to-index revolution number of cam angle ``theta``."""
        return np.floor((np.asarray(theta) - INDEX_DEG) / 360.0).astype(np.int64)

    def cycle_gain(self, cycle: np.ndarray) -> np.ndarray:
        return self._gain[np.asarray(cycle) - self._first_cycle]

    def cycle_jitter_deg(self, cycle: np.ndarray) -> np.ndarray:
        return self._jitter[np.asarray(cycle) - self._first_cycle]

    def _analog(self, rng) -> None:
        s = self.spec
        t = self.sample_times("analog")
        theta = self.theta(t)
        cycle = self.cycle_number(theta)
        self._first_cycle = int(cycle.min()) - 1
        n = int(cycle.max()) - self._first_cycle + 2
        self._gain = rng.normal(0.0, s.gain_std, n)
        self._jitter = rng.normal(0.0, s.jitter_std_deg, n)
        phi = theta + self.cycle_jitter_deg(cycle)
        lift_um = 1e3 * (1.0 + self.cycle_gain(cycle)) * lift_mm(phi)
        lift_um += rng.normal(0.0, s.lift_noise_um, t.size)
        counts = np.round((lift_um - COUNT_OFFSET_UM) / COUNT_UM).astype(np.uint16)
        self._add("analog", "LIFT", t, counts, "µm")
        tappet = tappet_mm(phi) + rng.normal(0.0, s.tappet_noise_mm, t.size)
        self._add("analog", "HLA", t, (-tappet).astype(np.float64), "mm")
        if s.tacho:
            self._add("analog", "TACHO", t, self.cam_speed_deg_s(t) / 6.0, "rpm")

    def _slow(self, rng) -> None:
        t = self.sample_times("slow")
        gate = 0.01
        engine_rpm = 2.0 * (self.theta(t) - self.theta(t - gate)) / gate / 6.0
        self._add("slow", "DYNO", t, engine_rpm + rng.normal(0.0, 0.3, t.size), "rpm")
        self._add("slow", "OIL_T", t, 90.0 + rng.normal(0.0, 0.05, t.size), "°C")

    def lift_counts_to_mm(self, counts: np.ndarray) -> np.ndarray:
        return 1e-3 * (COUNT_UM * np.asarray(counts, dtype=float) + COUNT_OFFSET_UM)

    def group_channels(self, group: str) -> list[Channel]:
        return [c for c in self.channels.values() if c.group == group]


def lift_mm(phi: np.ndarray) -> np.ndarray:
    """True valve lift, mm, at cam angle ``phi`` (deg): a C2-smooth bump ``(1 - x^2)^3``."""
    x = (
        (np.asarray(phi, dtype=float) - LIFT_CENTER_DEG + 180.0) % 360.0 - 180.0
    ) / LIFT_HALF_WIDTH_DEG
    return np.where(np.abs(x) < 1.0, LIFT_MM * np.clip(1.0 - x**2, 0.0, None) ** 3, 0.0)


def tappet_mm(phi: np.ndarray) -> np.ndarray:
    """True tappet displacement, mm: a small bump following the lift."""
    return TAPPET_MM * lift_mm(phi) / LIFT_MM


def simulate(spec: DaqSpec | None = None, **changes) -> DaqRun:
    """A :class:`DaqRun` of ``spec`` (default :class:`DaqSpec`) with fields changed."""
    base = spec or DaqSpec()
    return DaqRun(base if not changes else _replace(base, **changes))


def _replace(spec: DaqSpec, **changes) -> DaqSpec:
    from dataclasses import replace

    return replace(spec, **changes)


# --- writers ----------------------------------------------------------------------------------


def write_mdf(path: Path, run: DaqRun, *, master_offsets: bool = False) -> Path:
    """Write ``run`` as MDF 4.10: one channel group per DAQ group, each with its time master.

    ``master_offsets``: each group's master holds time from its own start and a linear
    conversion adds the start (as some DAQs write it); otherwise the master holds true time.
    """
    pytest.importorskip("asammdf")
    from asammdf import MDF, Signal
    from asammdf.blocks import v4_blocks, v4_constants

    mdf = MDF(version="4.10")
    for group in GROUPS:
        channels = run.group_channels(group)
        if not channels:
            continue
        start = run.spec.start_s.get(group, 0.0) if master_offsets else 0.0
        signals = []
        for c in channels:
            extra = {}
            if c.name == "LIFT":
                extra["conversion"] = {"a": COUNT_UM, "b": COUNT_OFFSET_UM}
            signals.append(Signal(c.values, c.time_s - start, name=c.name, unit=c.unit, **extra))
        mdf.append(signals, comment=group, acq_name=group)
        if master_offsets:
            index = len(mdf.groups) - 1
            master = mdf.groups[index].channels[mdf.masters_db[index]]
            master.conversion = v4_blocks.ChannelConversion(
                conversion_type=v4_constants.CONVERSION_TYPE_LIN, a=1.0, b=start
            )
    mdf.header.comment = (
        "<HDcomment><TX>simulated DAQ run</TX><common_properties>"
        '<e name="synthetic">true</e></common_properties></HDcomment>'
    )
    mdf.save(str(path), overwrite=True)
    mdf.close()
    return path


def _tdms_time(t_s: np.ndarray) -> np.ndarray:
    return ORIGIN + np.round(np.asarray(t_s) * 1e9).astype("timedelta64[ns]")


def write_tdms(path: Path, run: DaqRun, *, offsets: str = "start_time") -> Path:
    """Write ``run`` as TDMS: one group per DAQ group.

    ``offsets``: ``"start_time"`` puts each group's start in ``wf_start_time`` (as NI DAQs
    do), ``"start_offset"`` in ``wf_start_offset`` with one ``wf_start_time`` for all. A group
    with a gap gets a ``Time`` channel of time stamps instead of waveform properties.
    """
    pytest.importorskip("nptdms")
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    objects = [RootObject({"synthetic": True, "description": "simulated DAQ run"})]
    for group in GROUPS:
        channels = run.group_channels(group)
        if not channels:
            continue
        start = run.spec.start_s.get(group, 0.0)
        gapped = any(g.group == group for g in run.spec.gaps)
        if offsets == "start_time":
            wf = {"wf_start_time": _tdms_time(start), "wf_start_offset": 0.0}
        else:
            wf = {"wf_start_time": ORIGIN, "wf_start_offset": start}
        wf["wf_increment"] = 1.0 / run.spec.fs[group]
        objects.append(GroupObject(group))
        if gapped:
            objects.append(ChannelObject(group, "Time", _tdms_time(channels[0].time_s)))
        for c in channels:
            props = {} if gapped else dict(wf)
            values = c.values
            if c.name == "LIFT":
                props.update(
                    {
                        "NI_Scaling_Status": "unscaled",
                        "NI_Number_Of_Scales": 2,
                        "NI_Scale[1]_Scale_Type": "Linear",
                        "NI_Scale[1]_Linear_Slope": COUNT_UM,
                        "NI_Scale[1]_Linear_Y_Intercept": COUNT_OFFSET_UM,
                    }
                )
            if c.unit:
                props["NI_UnitDescription" if c.name == "LIFT" else "unit_string"] = c.unit
            objects.append(ChannelObject(group, c.name, values, props))
    with TdmsWriter(str(path)) as writer:
        writer.write_segment(objects)
    return path


# --- channel maps ----------------------------------------------------------------------------

_MEASURED = """
[channels.valve_lift_mm]
name = "LIFT"
unit = "um"

[channels.tappet_disp_mm]
name = "HLA"
unit = "mm"
sign = -1
"""

_ANGLES = {
    "encoder": (
        'kind = "encoder"\nchannel = "ENC_A"\npulses_per_rev = 360\nindex_channel = "ENC_Z"\n'
    ),
    "counter": (
        'kind = "encoder"\nsignal = "counter"\nchannel = "CNT"\npulses_per_rev = 360\n'
        'index_channel = "ENC_Z"\n'
    ),
    "crank": (
        'kind = "encoder"\nchannel = "CRK_A"\npulses_per_rev = 180\nindex_channel = "CRK_Z"\n'
        'encoder_on = "crankshaft"\n'
    ),
    "trigger": 'kind = "trigger"\nchannel = "HALL"\n',
    "trigger_dyno": (
        'kind = "trigger"\nchannel = "HALL"\nspeed_channel = "DYNO"\nspeed_unit = "rpm"\n'
        'speed_on = "crankshaft"\n'
    ),
    "trigger_tacho": (
        'kind = "trigger"\nchannel = "HALL"\nspeed_channel = "TACHO"\nspeed_unit = "rpm"\n'
    ),
}
ANGLE_AT = {"encoder": INDEX_DEG, "counter": INDEX_DEG, "crank": INDEX_DEG + 0.5}


def channel_map(
    angle: str = "encoder",
    *,
    top: str = "",
    angle_at_index_deg: float | None = None,
    pulses_per_rev: int = 360,
) -> str:
    """Channel-map TOML text for ``run``'s files with the angle from ``angle`` (see _ANGLES)."""
    at = ANGLE_AT.get(angle, HALL_DEG) if angle_at_index_deg is None else angle_at_index_deg
    source = _ANGLES[angle].replace("pulses_per_rev = 360", f"pulses_per_rev = {pulses_per_rev}")
    return f"{top}\n{_MEASURED}\n[angle]\n{source}angle_at_index_deg = {at}\n"
