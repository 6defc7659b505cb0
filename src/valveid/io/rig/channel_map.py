"""The channel map: which rig-file channel is which valveid channel, and where angle comes from.

A channel map is a small TOML file (docs/rig-import.md)::

    speed_tolerance = 0.005       # optional, relative band of a speed step
    min_cycles = 10               # optional, fewest revolutions of a speed step
    gap_tolerance = 0.5           # optional, a sample step beyond 1.5 intervals is a gap
    grid_step_deg = 0.5           # optional
    group = "rig"                 # optional, TDMS only

    [channels.valve_lift_mm]
    name = "LVDT_valve"           # the channel's name in the file
    unit = "um"                   # the unit the file uses for it
    sign = -1                     # optional, +1 or -1
    scale = 1.0                   # optional, a dimensionless gain correction

    [angle]
    kind = "encoder"              # or "trigger"
    channel = "ENC_A"
    pulses_per_rev = 360
    index_channel = "ENC_Z"
    encoder_on = "camshaft"       # or "crankshaft"
    angle_at_index_deg = 0.0

Every key is checked: an unknown key, a missing one or a wrong value is a
:class:`~valveid.errors.ConfigError` that names the file and the key and lists the valid keys.
A channel's value in valveid units is ``sign * scale * value * UNIT_FACTORS[unit]``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from valveid.errors import ConfigError, did_you_mean
from valveid.io.record_checks import CHANNELS
from valveid.io.rig.rigfile import normalise_unit
from valveid.io.schema import is_number
from valveid.io.toml_file import read_toml
from valveid.limits import MIN_STEP_DEG

__all__ = [
    "AngleSource",
    "ChannelMap",
    "ChannelSpec",
    "SPEED_UNIT_FACTORS",
    "UNIT_FACTORS",
    "normalise_unit",
    "read_channel_map",
    "parse_channel_map",
]

_LENGTH = {"mm": 1.0, "um": 1e-3, "m": 1e3, "cm": 10.0}
_SPEED = {"m/s": 1.0, "mm/s": 1e-3, "um/s": 1e-6}
UNIT_FACTORS: dict[str, dict[str, float]] = {
    "valve_lift_mm": _LENGTH,
    "tappet_disp_mm": _LENGTH,
    "valve_velocity_m_s": _SPEED,
}
"""Per valveid channel: unit as the file states it -> factor to the valveid unit (mm, m/s)."""

SPEED_UNIT_FACTORS: dict[str, float] = {
    "rpm": 6.0,
    "1/min": 6.0,
    "rev/min": 6.0,
    "Hz": 360.0,
    "rev/s": 360.0,
    "rad/s": 180.0 / math.pi,
    "deg/s": 1.0,
}
"""A speed channel's unit -> degrees per second of the shaft it is on."""

SPEED_TOLERANCE, MIN_CYCLES = 0.005, 10
"""Defaults of a speed step: every revolution within 0.5 % of the step's median, 10 at least."""

_TOP = (
    "speed_tolerance",
    "min_cycles",
    "gap_tolerance",
    "grid_step_deg",
    "grid_start_deg",
    "group",
    "time_channel",
    "channels",
    "angle",
)
_CHANNEL_KEYS = ("name", "unit", "sign", "scale")
_ANGLE_COMMON = ("kind", "channel", "encoder_on", "angle_at_index_deg", "threshold")
_ANGLE_KEYS = {
    "encoder": (*_ANGLE_COMMON, "signal", "pulses_per_rev", "index_channel", "index_threshold"),
    "trigger": (*_ANGLE_COMMON, "speed_channel", "speed_unit", "speed_on"),
}


@dataclass(frozen=True)
class ChannelSpec:
    """One mapped channel.

    Attributes
    ----------
    channel : str
        The valveid channel, one of :data:`~valveid.io.record_checks.CHANNELS`.
    name : str
        Its name in the rig file.
    unit : str
        The unit the file uses (normalised, see :func:`normalise_unit`).
    sign : int
        +1 or -1.
    scale : float
        Dimensionless gain applied with the sign.
    """

    channel: str
    name: str
    unit: str
    sign: int = 1
    scale: float = 1.0

    @property
    def factor(self) -> float:
        """File value to valveid unit: ``sign * scale * UNIT_FACTORS[channel][unit]``."""
        return self.sign * self.scale * UNIT_FACTORS[self.channel][self.unit]


@dataclass(frozen=True)
class AngleSource:
    """Where the cam angle comes from.

    Attributes
    ----------
    kind : str
        ``"encoder"`` (A pulses plus an index pulse) or ``"trigger"`` (once per revolution).
    channel : str
        The encoder A channel, or the trigger channel.
    encoder_on : str
        ``"camshaft"`` or ``"crankshaft"`` (two crank revolutions per cam revolution).
    angle_at_index_deg : float
        Cam angle at the index pulse (encoder) or the trigger, degrees.
    pulses_per_rev : int or None
        Encoder pulses per revolution of the shaft it is on (encoder only).
    index_channel : str or None
        The once-per-revolution index channel (encoder only).
    signal : str
        ``"digital"`` (a sampled pulse train, edges where it rises through ``threshold``) or
        ``"counter"`` (a pulse count; an edge wherever it steps up).
    threshold : float or None
        Level of a rising edge for the A or trigger channel; None: midway between the
        channel's smallest and largest value.
    index_threshold : float or None
        The same for the index channel.
    speed_channel : str or None
        A trigger's speed channel (a dyno or tachometer speed), whose profile the angle
        follows between triggers; None: the speed profile of the trigger periods.
    speed_unit : str or None
        Its unit, a key of :data:`SPEED_UNIT_FACTORS`.
    speed_on : str
        The shaft it measures, ``"camshaft"`` or ``"crankshaft"``.
    """

    kind: str
    channel: str
    encoder_on: str
    angle_at_index_deg: float
    pulses_per_rev: int | None = None
    index_channel: str | None = None
    signal: str = "digital"
    threshold: float | None = None
    index_threshold: float | None = None
    speed_channel: str | None = None
    speed_unit: str | None = None
    speed_on: str = "camshaft"

    @property
    def speed_factor(self) -> float:
        """Speed channel value -> cam degrees per second."""
        if self.speed_unit is None:
            raise ValueError("no speed channel")
        shaft = 0.5 if self.speed_on == "crankshaft" else 1.0
        return SPEED_UNIT_FACTORS[self.speed_unit] * shaft

    @property
    def cam_deg_per_index(self) -> float:
        """Cam degrees between index (or trigger) pulses: 360 on the camshaft, 180 on the crank."""
        return 360.0 if self.encoder_on == "camshaft" else 180.0

    @property
    def file_channels(self) -> tuple[str, ...]:
        """The file channels the angle needs."""
        extra = (self.index_channel, self.speed_channel)
        return (self.channel, *(name for name in extra if name))


@dataclass(frozen=True)
class ChannelMap:
    """A checked channel map (:func:`read_channel_map`).

    Attributes
    ----------
    path : str
        The TOML file, or ``<memory>``.
    channels : dict of str to ChannelSpec
        By valveid channel.
    angle : AngleSource
    speed_tolerance : float
        A speed step's revolutions all lie within this of its median (relative, default
        0.005; :mod:`valveid.io.rig.plateaus`).
    min_cycles : int
        Fewest revolutions of a speed step, and so of a record (default 10).
    gap_tolerance : float
        A step between two time stamps longer than ``1 + gap_tolerance`` times the channel's
        sample interval is a gap (default 0.5; :mod:`valveid.io.rig.coverage`).
    grid_step_deg : float
        Cam-angle grid step of the records (default 0.5); must divide 360.
    grid_start_deg : float
        First grid angle; each cycle runs from it over 360 degrees (default: the index angle).
    group : str or None
        TDMS group holding the channels (None: search every group).
    time_channel : str or None
        TDMS channel holding the time, s (None: the channels' waveform properties).
    """

    path: str
    channels: dict[str, ChannelSpec]
    angle: AngleSource
    speed_tolerance: float = SPEED_TOLERANCE
    min_cycles: int = MIN_CYCLES
    gap_tolerance: float = 0.5
    grid_step_deg: float = 0.5
    grid_start_deg: float = 0.0
    group: str | None = None
    time_channel: str | None = None

    @property
    def file_channels(self) -> tuple[str, ...]:
        """Every file channel the import reads (measurements, then angle)."""
        names = [spec.name for spec in self.channels.values()] + list(self.angle.file_channels)
        return tuple(dict.fromkeys(names))


def read_channel_map(path: str | os.PathLike[str]) -> ChannelMap:
    """Read and check a channel-map TOML file.

    Parameters
    ----------
    path : str or os.PathLike
        The TOML file.

    Returns
    -------
    ChannelMap

    Raises
    ------
    MissingFileError
        If the file does not exist.
    ConfigError
        If it is not TOML, or a key is unknown, missing or has a bad value.
    """
    path = Path(path)
    table = read_toml(path, "channel map")
    return parse_channel_map(table, str(path))


def parse_channel_map(table: dict[str, Any], source: str = "<memory>") -> ChannelMap:
    """Check a channel map given as a parsed TOML table (see :func:`read_channel_map`)."""
    _known(table, _TOP, source, "")
    channels_table = _table(table, "channels", source, "")
    if not channels_table:
        raise ConfigError(
            f"{source}: [channels] is empty; expected one or more of "
            + ", ".join(f"[channels.{c}]" for c in CHANNELS)
        )
    channels = {}
    for channel, raw in channels_table.items():
        if channel not in CHANNELS:
            raise ConfigError(_unknown_msg(source, "[channels]", channel, CHANNELS, "channel"))
        channels[channel] = _channel_spec(channel, raw, source)
    angle = _angle_source(_table(table, "angle", source, ""), source)
    tolerance = _number(table, "speed_tolerance", source, "", SPEED_TOLERANCE)
    if not 0 < tolerance < 0.5:
        raise ConfigError(
            f"{source}: speed_tolerance = {tolerance!r}: expected a relative "
            f"tolerance between 0 and 0.5, e.g. {SPEED_TOLERANCE}"
        )
    gap = _number(table, "gap_tolerance", source, "", 0.5)
    if not 0 < gap <= 100:
        raise ConfigError(
            f"{source}: gap_tolerance = {gap!r}: expected a fraction of the sample "
            "interval between 0 and 100, e.g. 0.5"
        )
    step = _number(table, "grid_step_deg", source, "", 0.5)
    count = 360.0 / step if step > 0 else 0.0
    if not (step >= MIN_STEP_DEG and abs(count - round(count)) < 1e-9 and count >= 8):
        raise ConfigError(
            f"{source}: grid_step_deg = {step!r}: expected a step of at least {MIN_STEP_DEG:g} "
            "that divides 360 into at least 8 steps, e.g. 0.5"
        )
    start = _number(table, "grid_start_deg", source, "", angle.angle_at_index_deg)
    min_cycles = _integer(table, "min_cycles", source, "", MIN_CYCLES, minimum=2)
    return ChannelMap(
        path=source,
        channels=channels,
        angle=angle,
        speed_tolerance=tolerance,
        min_cycles=min_cycles,
        gap_tolerance=gap,
        grid_step_deg=step,
        grid_start_deg=start,
        group=_string(table, "group", source, "", None),
        time_channel=_string(table, "time_channel", source, "", None),
    )


def _channel_spec(channel: str, raw: Any, source: str) -> ChannelSpec:
    where = f"[channels.{channel}]"
    if not isinstance(raw, dict):
        raise ConfigError(
            f"{source}: {where} must be a table with keys " + ", ".join(_CHANNEL_KEYS)
        )
    _known(raw, _CHANNEL_KEYS, source, where)
    name = _string(raw, "name", source, where)
    unit = normalise_unit(_string(raw, "unit", source, where))
    valid = UNIT_FACTORS[channel]
    if unit not in valid:
        raise ConfigError(
            f"{source}: {where} unit = {unit!r}: not a unit valveid converts "
            f"for {channel}; valid: {', '.join(valid)}"
        )
    sign = raw.get("sign", 1)
    if isinstance(sign, bool) or sign not in (1, -1):
        raise ConfigError(f"{source}: {where} sign = {sign!r}: expected 1 or -1")
    scale = _number(raw, "scale", source, where, 1.0)
    if not scale > 0:
        raise ConfigError(
            f"{source}: {where} scale = {scale!r}: expected a positive gain "
            "(use sign = -1 to flip a channel)"
        )
    return ChannelSpec(channel, name, unit, int(sign), scale)


def _angle_source(raw: dict[str, Any], source: str) -> AngleSource:
    where = "[angle]"
    kind = _string(raw, "kind", source, where)
    if kind not in _ANGLE_KEYS:
        raise ConfigError(
            f"{source}: {where} kind = {kind!r}: expected one of " + ", ".join(_ANGLE_KEYS)
        )
    for key in raw:
        if key not in _ANGLE_KEYS[kind]:
            other = [k for k, keys in _ANGLE_KEYS.items() if key in keys and k != kind]
            if other:
                raise ConfigError(
                    f"{source}: {where} key '{key}' is not used with kind = "
                    f"{kind!r}; valid keys: {', '.join(_ANGLE_KEYS[kind])}"
                )
            raise ConfigError(_unknown_msg(source, where, key, _ANGLE_KEYS[kind]))
    shaft = _string(raw, "encoder_on", source, where, "camshaft")
    if shaft not in ("camshaft", "crankshaft"):
        raise ConfigError(
            f"{source}: {where} encoder_on = {shaft!r}: expected 'camshaft' or 'crankshaft'"
        )
    angle0 = _number(raw, "angle_at_index_deg", source, where)
    threshold = _number(raw, "threshold", source, where, None)
    common = dict(
        kind=kind,
        channel=_string(raw, "channel", source, where),
        encoder_on=shaft,
        angle_at_index_deg=angle0,
        threshold=threshold,
    )
    if kind == "trigger":
        return AngleSource(**common, **_speed_channel(raw, source, where))
    signal = _string(raw, "signal", source, where, "digital")
    if signal not in ("digital", "counter"):
        raise ConfigError(
            f"{source}: {where} signal = {signal!r}: expected 'digital' "
            "(a sampled pulse train) or 'counter' (a pulse count)"
        )
    return AngleSource(
        **common,
        pulses_per_rev=_integer(raw, "pulses_per_rev", source, where, minimum=1),
        index_channel=_string(raw, "index_channel", source, where),
        signal=signal,
        index_threshold=_number(raw, "index_threshold", source, where, None),
    )


def _speed_channel(raw: dict[str, Any], source: str, where: str) -> dict[str, Any]:
    """The optional speed channel of a trigger: name, unit and shaft."""
    name = _string(raw, "speed_channel", source, where, None)
    given = [k for k in ("speed_unit", "speed_on") if k in raw]
    if name is None:
        if given:
            raise ConfigError(f"{source}: {where} '{given[0]}' needs 'speed_channel'")
        return {}
    unit = normalise_unit(_string(raw, "speed_unit", source, where))
    if unit not in SPEED_UNIT_FACTORS:
        raise ConfigError(
            f"{source}: {where} speed_unit = {unit!r}: expected one of "
            + ", ".join(SPEED_UNIT_FACTORS)
        )
    shaft = _string(raw, "speed_on", source, where, "camshaft")
    if shaft not in ("camshaft", "crankshaft"):
        raise ConfigError(
            f"{source}: {where} speed_on = {shaft!r}: expected 'camshaft' or 'crankshaft'"
        )
    return {"speed_channel": name, "speed_unit": unit, "speed_on": shaft}


_REQUIRED = object()


def _known(table: dict[str, Any], valid: tuple[str, ...], source: str, where: str) -> None:
    for key in table:
        if key not in valid:
            raise ConfigError(_unknown_msg(source, where, key, valid))


def _unknown_msg(
    source: str, where: str, key: str, valid: tuple[str, ...], kind: str = "key"
) -> str:
    hint = did_you_mean(str(key), valid, template="'{}'")
    place = f" {where}" if where else ""
    return f"{source}:{place} unknown {kind} '{key}'{hint}; valid: {', '.join(valid)}"


def _get(table: dict[str, Any], key: str, source: str, where: str, default: Any) -> Any:
    if key in table:
        return table[key]
    if default is _REQUIRED:
        place = f"{where} " if where else ""
        raise ConfigError(f"{source}: missing key {place}'{key}'")
    return default


def _table(table: dict[str, Any], key: str, source: str, where: str) -> dict[str, Any]:
    value = _get(table, key, source, where, _REQUIRED)
    if not isinstance(value, dict):
        raise ConfigError(f"{source}: '{key}' must be a table ([{key}]), got {value!r}")
    return value


def _string(
    table: dict[str, Any], key: str, source: str, where: str, default: Any = _REQUIRED
) -> Any:
    value = _get(table, key, source, where, default)
    if value is default and default is not _REQUIRED:
        return value
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(
            f"{source}: {where} key '{key}' must be a non-empty string, got {value!r}".replace(
                ":  ", ": "
            )
        )
    return value.strip() if key != "name" else value


def _number(
    table: dict[str, Any], key: str, source: str, where: str, default: Any = _REQUIRED
) -> Any:
    value = _get(table, key, source, where, default)
    if value is default and default is not _REQUIRED:
        return value
    if not (is_number(value) and math.isfinite(value)):
        raise ConfigError(
            f"{source}: {where} key '{key}' must be a finite number, got {value!r}".replace(
                ":  ", ": "
            )
        )
    return float(value)


def _integer(
    table: dict[str, Any],
    key: str,
    source: str,
    where: str,
    default: Any = _REQUIRED,
    *,
    minimum: int,
) -> int:
    value = _get(table, key, source, where, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(
            f"{source}: {where} key '{key}' must be an integer >= {minimum}, got {value!r}".replace(
                ":  ", ": "
            )
        )
    return int(value)
