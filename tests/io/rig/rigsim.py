"""A simulated motored rig with known truth, written as MDF4 and TDMS (fixtures in conftest.py).

The camshaft runs three speed steps (1000, 2000, 3000 cam rpm, 20 cycles each) joined by
4-cycle linear ramps, with one glitch cycle at +5 % inside the 2000 rpm step, and a
twice-per-revolution angle wobble of 1 deg (a 3.5 % within-revolution speed variation).
A 360-pulse encoder with an index pulse (edges jittered by 0.3 us) is sampled at about
200 kHz;
valve lift (a smooth 9 mm bump, written in um) and tappet displacement (written with the
opposite sign) at 100 kHz with white noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

ANGLE_AT_INDEX = 37.0
LIFT_MM, LIFT_CENTER, LIFT_HALF_WIDTH = 9.0, 140.0, 60.0
TAPPET_MM = 0.05
NOISE_MM, TAPPET_NOISE_MM = 0.01, 0.002
WOBBLE_DEG = 1.0


def lift_mm(phi: np.ndarray) -> np.ndarray:
    """True valve lift, mm, at cam angle ``phi`` (deg): a C1-smooth raised-cosine-squared bump."""
    x = (np.asarray(phi) - LIFT_CENTER + 180.0) % 360.0 - 180.0
    inside = np.abs(x) < LIFT_HALF_WIDTH
    return np.where(inside, LIFT_MM * (0.5 * (1 + np.cos(np.pi * x / LIFT_HALF_WIDTH))) ** 2, 0.0)


def tappet_mm(phi: np.ndarray) -> np.ndarray:
    """True tappet displacement, mm: a small bump following the lift."""
    return TAPPET_MM * lift_mm(phi) / LIFT_MM


@dataclass
class Rig:
    """The simulated signals and their truth."""

    t_enc: np.ndarray
    enc_a: np.ndarray
    enc_count: np.ndarray
    enc_z: np.ndarray
    t_lift: np.ndarray
    lift_um: np.ndarray
    tappet_neg_mm: np.ndarray
    phi_lift: np.ndarray  # true cam angle of each lift sample, deg (unwrapped)
    step_rpm: tuple[float, ...]
    cycles_per_step: int
    ramp_cycles: int
    glitch_cycles: int
    trigger: np.ndarray = field(default_factory=lambda: np.empty(0))


def _segments(steps, cycles, ramp, glitch_factor):
    """(revolutions, start deg/s, end deg/s) of the speed profile after a pre-roll."""
    segs = []
    for i, rpm in enumerate(steps):
        w = 6.0 * rpm
        if i == 1 and glitch_factor:
            segs += [(10, w, w), (1, w * glitch_factor, w * glitch_factor), (cycles - 11, w, w)]
        else:
            segs.append((cycles, w, w))
        if i + 1 < len(steps):
            segs.append((ramp, w, 6.0 * steps[i + 1]))
    return segs


def _base_angle(t: np.ndarray, segs, phi0: float) -> np.ndarray:
    """Piecewise (constant or linear-ramp speed) unwrapped angle from phi0 at t = 0."""
    starts, angles, w0s, accs = [], [], [], []
    time, angle = 0.0, phi0
    for revs, w1, w2 in segs:
        span = 360.0 * revs
        duration = span / w1 if w1 == w2 else 2.0 * span / (w1 + w2)
        starts.append(time)
        angles.append(angle)
        w0s.append(w1)
        accs.append((w2 - w1) / duration)
        time += duration
        angle += span
    k = np.clip(np.searchsorted(np.array(starts), t, side="right") - 1, 0, len(starts) - 1)
    tau = t - np.array(starts)[k]
    return np.array(angles)[k] + np.array(w0s)[k] * tau + 0.5 * np.array(accs)[k] * tau**2, time


def simulate_rig(
    seed: int = 7,
    *,
    steps=(1000.0, 2000.0, 3000.0),
    cycles: int = 20,
    ramp: int = 4,
    glitch_factor: float | None = 1.05,
    wobble_deg: float = WOBBLE_DEG,
    fs_enc: float = 199_993.0,  # a DAQ clock not locked to the shaft
    fs_lift: float = 100e3,
    ppr: int = 360,
    index_every: int | None = None,
    jitter_s: float = 0.3e-6,
    preroll_deg: float = 100.0,
    tail_deg: float = 60.0,
) -> Rig:
    rng = np.random.default_rng(seed)
    w_first, w_last = 6.0 * steps[0], 6.0 * steps[-1]
    segs = [
        (preroll_deg / 360.0, w_first, w_first),
        *_segments(steps, cycles, ramp, glitch_factor),
        (tail_deg / 360.0, w_last, w_last),
    ]
    phi_start = ANGLE_AT_INDEX - preroll_deg

    def phi_of(t):
        base, _ = _base_angle(t, segs, phi_start)
        return base + wobble_deg * np.sin(2.0 * np.radians(base - ANGLE_AT_INDEX))

    _, total = _base_angle(np.zeros(1), segs, phi_start)
    t_fine = np.arange(0.0, total, 1e-6)
    phi_fine = phi_of(t_fine)
    dtheta = 360.0 / ppr
    m = np.arange(
        math.ceil((phi_fine[0] - ANGLE_AT_INDEX) / dtheta) + 1,
        math.floor((phi_fine[-1] - ANGLE_AT_INDEX) / dtheta) - 1,
    )
    rise = np.interp(ANGLE_AT_INDEX + m * dtheta, phi_fine, t_fine)
    fall = np.interp(ANGLE_AT_INDEX + (m + 0.5) * dtheta, phi_fine, t_fine)
    rise = rise + rng.normal(0.0, jitter_s, rise.size)
    fall = fall + rng.normal(0.0, jitter_s, fall.size)
    on_index = m % (index_every or ppr) == 0
    z_rise = rise[on_index] + rng.normal(0.0, jitter_s, on_index.sum())
    z_fall = fall[on_index]
    t_enc = np.arange(0.0, total, 1.0 / fs_enc)
    count = np.searchsorted(rise, t_enc, side="right")
    enc_a = (count - np.searchsorted(fall, t_enc, side="right")).astype(np.uint8)
    enc_z = (
        np.searchsorted(z_rise, t_enc, side="right") - np.searchsorted(z_fall, t_enc, side="right")
    ).astype(np.uint8)
    t_lift = np.arange(0.0, total, 1.0 / fs_lift)
    phi_lift = phi_of(t_lift)
    lift = lift_mm(phi_lift) + rng.normal(0.0, NOISE_MM, t_lift.size)
    tappet = tappet_mm(phi_lift) + rng.normal(0.0, TAPPET_NOISE_MM, t_lift.size)
    return Rig(
        t_enc,
        enc_a,
        count.astype(np.int64),
        enc_z,
        t_lift,
        lift * 1e3,
        -tappet,
        phi_lift,
        tuple(steps),
        cycles,
        ramp,
        1 if glitch_factor else 0,
    )


def write_mdf(
    path: Path, rig: Rig, *, lift_unit: str = "um", synthetic: bool = True, index: bool = True
) -> Path:
    pytest.importorskip("asammdf")
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    z = rig.enc_z if index else np.zeros_like(rig.enc_z)
    mdf.append(
        [
            Signal(rig.enc_a, rig.t_enc, name="ENC_A", unit=""),
            Signal(z, rig.t_enc, name="ENC_Z", unit=""),
        ],
        comment="encoder",
    )
    mdf.append(
        [
            Signal(rig.lift_um, rig.t_lift, name="LVDT_valve", unit=lift_unit),
            Signal(rig.tappet_neg_mm, rig.t_lift, name="HLA_disp", unit="mm"),
        ],
        comment="displacements",
    )
    flag = "true" if synthetic else "false"
    mdf.header.comment = (
        f"<HDcomment><TX>simulated rig</TX><common_properties>"
        f'<e name="synthetic">{flag}</e></common_properties></HDcomment>'
    )
    mdf.save(str(path), overwrite=True)
    mdf.close()
    return path


def write_tdms(path: Path, rig: Rig) -> Path:
    pytest.importorskip("nptdms")
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    def wf(fs: float) -> dict:
        return {"wf_increment": 1.0 / fs, "wf_start_offset": 0.0}

    fs_enc = 1.0 / (rig.t_enc[1] - rig.t_enc[0])
    fs_lift = 1.0 / (rig.t_lift[1] - rig.t_lift[0])
    with TdmsWriter(str(path)) as writer:
        writer.write_segment(
            [
                RootObject({"synthetic": True, "description": "simulated rig"}),
                GroupObject("rig"),
                ChannelObject("rig", "Cam counter", rig.enc_count.astype(np.int32), wf(fs_enc)),
                ChannelObject("rig", "Cam index", rig.enc_z.astype(np.uint8), wf(fs_enc)),
                ChannelObject(
                    "rig",
                    "Valve lift",
                    rig.lift_um,
                    {**wf(fs_lift), "NI_UnitDescription": "\u00b5m"},
                ),
                ChannelObject(
                    "rig", "Tappet", rig.tappet_neg_mm, {**wf(fs_lift), "unit_string": "mm"}
                ),
            ]
        )
    return path


MDF_MAP = f"""
speed_tolerance = 0.005
grid_step_deg = 0.5
min_cycles = 5

[channels.valve_lift_mm]
name = "LVDT_valve"
unit = "um"

[channels.tappet_disp_mm]
name = "HLA_disp"
unit = "mm"
sign = -1

[angle]
kind = "encoder"
channel = "ENC_A"
pulses_per_rev = 360
index_channel = "ENC_Z"
encoder_on = "camshaft"
angle_at_index_deg = {ANGLE_AT_INDEX}
"""

TDMS_MAP = f"""
group = "rig"

[channels.valve_lift_mm]
name = "Valve lift"
unit = "um"

[channels.tappet_disp_mm]
name = "Tappet"
unit = "mm"
sign = -1

[angle]
kind = "encoder"
signal = "counter"
channel = "Cam counter"
pulses_per_rev = 360
index_channel = "Cam index"
angle_at_index_deg = {ANGLE_AT_INDEX}
"""
