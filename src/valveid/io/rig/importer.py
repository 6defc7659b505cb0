"""Import a rig file (MDF4 or TDMS) as valveid records, one per speed step.

:func:`analyse_rig_file` reads the channels a channel map names, checks their units, derives
the cam angle, splits the record into cycles, groups them into speed steps, drops outlying
cycles and computes the ensemble mean and spread of every channel per step.
:func:`import_rig_file` then writes one record per step with at least ``min_cycles`` cycles
(:func:`valveid.io.records.write_record`), with its provenance in the metadata.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from valveid.errors import InputFileError
from valveid.io.records import Record, make_record, write_record
from valveid.io.rig.angle import (
    AngleBase,
    CycleStats,
    CycleTable,
    SpeedStep,
    counter_edges,
    cycle_statistics,
    encoder_angle,
    resample_cycles,
    rising_edges,
    sensor_noise,
    speed_steps,
    split_cycles,
    trigger_angle,
)
from valveid.io.rig.channel_map import ChannelMap, ChannelSpec, normalise_unit, read_channel_map
from valveid.io.rig.mdf import read_mdf
from valveid.io.rig.rigfile import RigFile, check_exists
from valveid.io.rig.tdms import read_tdms

__all__ = [
    "RigImport",
    "StepResult",
    "analyse_rig_file",
    "angle_from_rig",
    "import_rig_file",
    "read_rig_file",
    "write_records",
]

logger = logging.getLogger(__name__)

MDF_SUFFIXES = (".mf4", ".mdf", ".mf3", ".dat")
TDMS_SUFFIXES = (".tdms",)


@dataclass(frozen=True, eq=False)
class StepResult:
    """One speed step of a rig file.

    Attributes
    ----------
    number : int
        1-based, in time order.
    nominal_rpm : float
        Median cam speed of the step's cycles, rev/min.
    cam_rpm : float
        Mean cam speed of the kept cycles (the record's ``cam_rpm``), rev/min.
    cycles, kept, dropped : numpy.ndarray
        Cycle indices (into :attr:`RigImport.cycles`): all, within tolerance, beyond it.
    start_s, end_s : float
        Time span of the step in the file, s.
    speed_variation : float
        Median over kept cycles of the largest within-revolution speed deviation (relative);
        NaN for a trigger.
    stats : dict of str to CycleStats
        Per valveid channel: ensemble mean, per-angle spread, noise (empty when skipped).
    sensor_noise : dict of str to float
        Per valveid channel: noise of the raw samples (second differences), valveid units.
    record : Record or None
        The record (None when skipped).
    skipped : str or None
        Why the step gave no record.
    """

    number: int
    nominal_rpm: float
    cam_rpm: float
    cycles: np.ndarray
    kept: np.ndarray
    dropped: np.ndarray
    start_s: float
    end_s: float
    speed_variation: float
    stats: dict[str, CycleStats] = field(default_factory=dict)
    sensor_noise: dict[str, float] = field(default_factory=dict)
    record: Record | None = None
    skipped: str | None = None


@dataclass(frozen=True, eq=False)
class RigImport:
    """Everything :func:`analyse_rig_file` found in one rig file.

    Attributes
    ----------
    path, format, sha256 : str
        The rig file, ``"mdf"`` or ``"tdms"``, its SHA-256.
    channel_map : ChannelMap
    angle : AngleBase
        Cam angle against time.
    cycles : CycleTable
        Every whole cycle covered by all channels.
    steps : list of StepResult
        Every speed step, skipped ones included.
    grid_deg : numpy.ndarray
        The records' cam-angle grid.
    cycles_uncovered : int
        Whole cycles of the angle base that some channel does not cover (not used).
    """

    path: str
    format: str
    sha256: str
    channel_map: ChannelMap
    angle: AngleBase
    cycles: CycleTable
    steps: list[StepResult]
    grid_deg: np.ndarray
    cycles_uncovered: int = 0

    @property
    def records(self) -> list[Record]:
        """The records of the steps that were kept."""
        return [s.record for s in self.steps if s.record is not None]

    @property
    def skipped(self) -> list[StepResult]:
        """The steps that gave no record."""
        return [s for s in self.steps if s.record is None]

    def summary(self) -> str:
        """A few lines for the command line: steps kept and skipped, cycles, speeds."""
        lines = [
            f"{self.path} ({self.format}, sha256 {self.sha256[:12]}...): {len(self.cycles)} "
            f"cycles, {len(self.steps)} speed steps"
        ]
        for s in self.steps:
            what = (
                f"{s.kept.size} cycles kept, {s.dropped.size} dropped"
                if s.skipped is None
                else f"skipped: {s.skipped}"
            )
            lines.append(f"  step {s.number}: {s.nominal_rpm:.1f} cam rpm, {what}")
        return "\n".join(lines)


def read_rig_file(path: str | os.PathLike[str], channel_map: ChannelMap) -> RigFile:
    """Read the channels ``channel_map`` needs, by suffix: MDF (.mf4 .mdf .mf3 .dat) or TDMS."""
    file = check_exists(path, "rig file")
    suffix = file.suffix.lower()
    names = channel_map.file_channels
    if suffix in MDF_SUFFIXES:
        return read_mdf(file, names)
    if suffix in TDMS_SUFFIXES:
        return read_tdms(
            file, names, group=channel_map.group, time_channel=channel_map.time_channel
        )
    valid = ", ".join(MDF_SUFFIXES + TDMS_SUFFIXES)
    raise InputFileError(str(file), f"unknown rig-file suffix {file.suffix!r}; expected {valid}")


def _convert(rig: RigFile, spec: ChannelSpec) -> tuple[np.ndarray, np.ndarray]:
    """A mapped channel's time and values in valveid units; the file's unit must match."""
    data = rig.channels[spec.name]
    stated = normalise_unit(data.unit)
    if stated and stated != spec.unit:
        msg = (
            f"channel {spec.name!r} ({spec.channel}): the file states unit {data.unit!r} "
            f"but the channel map says {spec.unit!r}; set unit = {stated!r} in "
            f"[channels.{spec.channel}] if the file is right (valveid then converts it)"
        )
        raise InputFileError(rig.path, msg)
    if not stated:
        logger.info(
            "%s: channel %r states no unit; using the map's %r", rig.path, spec.name, spec.unit
        )
    return data.time_s, data.values * spec.factor


def angle_from_rig(rig: RigFile, cmap: ChannelMap) -> AngleBase:
    """The cam-angle base from the angle channels of ``rig`` (encoder or trigger, per ``cmap``)."""
    src = cmap.angle
    main = rig.channels[src.channel]
    if src.kind == "encoder" and src.signal == "counter":
        edges = counter_edges(main.time_s, main.values, path=rig.path, channel=src.channel)
    else:
        edges = rising_edges(
            main.time_s, main.values, threshold=src.threshold, path=rig.path, channel=src.channel
        )
    if src.kind == "trigger":
        return trigger_angle(
            edges,
            encoder_on=src.encoder_on,
            angle_at_index_deg=src.angle_at_index_deg,
            path=rig.path,
            channel=src.channel,
        )
    assert src.index_channel is not None and src.pulses_per_rev is not None
    index = rig.channels[src.index_channel]
    try:
        index_edges = rising_edges(
            index.time_s,
            index.values,
            threshold=src.index_threshold,
            path=rig.path,
            channel=src.index_channel,
        )
    except InputFileError:
        index_edges = np.empty(0)
    return encoder_angle(
        edges,
        index_edges,
        pulses_per_rev=src.pulses_per_rev,
        encoder_on=src.encoder_on,
        angle_at_index_deg=src.angle_at_index_deg,
        path=rig.path,
        channel=src.channel,
        index_channel=src.index_channel,
    )


def analyse_rig_file(
    path: str | os.PathLike[str], channel_map: ChannelMap | str | os.PathLike[str]
) -> RigImport:
    """Read a rig file and compute every speed step's cycle statistics and record.

    Parameters
    ----------
    path : str or os.PathLike
        The MDF4 or TDMS file.
    channel_map : ChannelMap or path
        The channel map, or its TOML file (:func:`read_channel_map`).

    Returns
    -------
    RigImport
        With a :class:`~valveid.io.records.Record` for each step of at least ``min_cycles``
        kept cycles; other steps are listed with the reason they were skipped.

    Raises
    ------
    ConfigError
        For a bad channel map.
    InputFileError
        For a missing channel (the message lists the file's channels), a unit that differs
        from the map's, missing index pulses, a wrong pulse count, or no whole cycle.
    RigDependencyError
        If asammdf (MDF) or npTDMS (TDMS) is not installed.
    """
    cmap = channel_map if isinstance(channel_map, ChannelMap) else read_channel_map(channel_map)
    rig = read_rig_file(path, cmap)
    converted = {ch: _convert(rig, spec) for ch, spec in cmap.channels.items()}
    base = angle_from_rig(rig, cmap)
    all_cycles = split_cycles(base, cmap.grid_start_deg)
    covered = np.ones(len(all_cycles), dtype=bool)
    for t, _ in converted.values():
        covered &= (all_cycles.start_s >= t[0]) & (all_cycles.end_s <= t[-1])
    cycles = CycleTable(
        *(
            getattr(all_cycles, f)[covered]
            for f in ("start_angle_deg", "start_s", "end_s", "cam_rpm", "speed_variation")
        )
    )
    if len(cycles) == 0:
        msg = (
            f"no whole cam revolution covered by the angle source ({cmap.angle.channel!r}) "
            f"and every channel; found {len(all_cycles)} revolutions of the angle source"
        )
        raise InputFileError(rig.path, msg)
    offsets = np.arange(0.0, 360.0, cmap.grid_step_deg)
    groups = speed_steps(cycles.cam_rpm, cmap.speed_tolerance)
    ctx = _Context(rig, cmap, base, cycles, converted, offsets, int((~covered).sum()), len(groups))
    steps = [_step(ctx, number, group) for number, group in enumerate(groups, start=1)]
    steps = _count_skipped(steps)
    grid = cmap.grid_start_deg + offsets
    result = RigImport(
        rig.path, rig.format, rig.sha256, cmap, base, cycles, steps, grid, int((~covered).sum())
    )
    for s in result.skipped:
        logger.warning(
            "%s: speed step %d (%.1f cam rpm) skipped: %s",
            rig.path,
            s.number,
            s.nominal_rpm,
            s.skipped,
        )
    if not result.records:
        found = "; ".join(
            f"step {s.number}: {s.nominal_rpm:.1f} rpm, {s.kept.size} cycles" for s in steps
        )
        msg = (
            f"no speed step has min_cycles = {cmap.min_cycles} cycles within "
            f"speed_tolerance = {cmap.speed_tolerance:g} ({found}); record longer at each "
            "speed, or lower min_cycles / raise speed_tolerance in the channel map"
        )
        raise InputFileError(rig.path, msg)
    return result


def _count_skipped(steps: list[StepResult]) -> list[StepResult]:
    """Add the file-wide counts of skipped steps and their cycles to every record."""
    skipped = [s for s in steps if s.record is None]
    extra = {
        "steps_skipped": str(len(skipped)),
        "cycles_in_skipped_steps": str(sum(int(s.cycles.size) for s in skipped)),
    }
    out = []
    for step in steps:
        rec = step.record
        if rec is not None:
            meta = {**rec.metadata, **extra}
            rec = Record(rec.path, rec.cam_rpm, rec.cam_angle_deg, rec.channels, meta)
        out.append(replace(step, record=rec))
    return out


@dataclass(frozen=True, eq=False)
class _Context:
    """What every speed step of one file shares."""

    rig: RigFile
    cmap: ChannelMap
    base: AngleBase
    cycles: CycleTable
    converted: dict[str, tuple[np.ndarray, np.ndarray]]
    offsets: np.ndarray
    uncovered: int
    n_steps: int


def _step(ctx: _Context, number: int, group: SpeedStep) -> StepResult:
    """Statistics and record of one speed step, or the reason it is skipped."""
    cmap, cycles = ctx.cmap, ctx.cycles
    kept, dropped = group.kept, group.dropped
    span = (float(cycles.start_s[group.cycles[0]]), float(cycles.end_s[group.cycles[-1]]))
    variation = (
        float(np.median(cycles.speed_variation[kept]))
        if kept.size and np.all(np.isfinite(cycles.speed_variation[kept]))
        else math.nan
    )
    cam_rpm = float(np.mean(cycles.cam_rpm[kept])) if kept.size else group.nominal_rpm
    common = dict(
        number=number,
        nominal_rpm=group.nominal_rpm,
        cam_rpm=cam_rpm,
        cycles=group.cycles,
        kept=kept,
        dropped=dropped,
        start_s=span[0],
        end_s=span[1],
        speed_variation=variation,
    )
    if kept.size < cmap.min_cycles:
        why = (
            f"{kept.size} cycle{'s' if kept.size != 1 else ''} within the speed tolerance, "
            f"fewer than min_cycles = {cmap.min_cycles}"
        )
        return StepResult(**common, skipped=why)
    stats, noise = {}, {}
    for ch, (t, v) in ctx.converted.items():
        matrix = resample_cycles(ctx.base, t, v, cycles.start_angle_deg[kept], ctx.offsets)
        if not np.all(np.isfinite(matrix)):
            return StepResult(**common, skipped=f"channel {ch} does not cover every cycle")
        stats[ch] = cycle_statistics(matrix)
        inside = (t >= cycles.start_s[kept[0]]) & (t <= cycles.end_s[kept[-1]])
        noise[ch] = sensor_noise(v[inside])
    result = StepResult(**common, stats=stats, sensor_noise=noise)
    grid = cmap.grid_start_deg + ctx.offsets
    means = {ch: s.mean for ch, s in stats.items()}
    try:
        record = make_record(grid, cam_rpm, means, _metadata(ctx, result))
    except InputFileError as exc:
        msg = f"speed step {number}: the record is invalid ({exc}); check the map's units/scale"
        raise InputFileError(ctx.rig.path, msg) from None
    return replace(result, record=record)


def _metadata(ctx: _Context, step: StepResult) -> dict[str, object]:
    """Provenance of a step's record."""
    rig, cmap = ctx.rig, ctx.cmap
    src = cmap.angle
    if src.kind == "encoder":
        angle = (
            f"encoder {src.channel} ({src.signal}, {src.pulses_per_rev}/rev on the "
            f"{src.encoder_on}), index {src.index_channel} at {src.angle_at_index_deg:g} deg"
        )
    else:
        angle = f"trigger {src.channel} on the {src.encoder_on} at {src.angle_at_index_deg:g} deg"
    channels = "; ".join(
        f"{ch} = {spec.name} [{spec.unit}] x {spec.sign * spec.scale:g}"
        for ch, spec in cmap.channels.items()
    )
    speeds = ctx.cycles.cam_rpm[step.kept]
    meta: dict[str, object] = {
        "source": rig.path,
        "source_format": rig.format,
        "source_sha256": rig.sha256,
        "source_channels": channels,
        "channel_map": cmap.path,
        "angle_source": angle,
        "speed_step": f"{step.number} of {ctx.n_steps}",
        "source_start_s": step.start_s,
        "source_end_s": step.end_s,
        "nominal_cam_rpm": float(np.median(speeds)),
        "cam_rpm_cycle_std": float(np.std(speeds, ddof=1)) if speeds.size > 1 else 0.0,
        "speed_tolerance": cmap.speed_tolerance,
        "cycles_kept": int(step.kept.size),
        "cycles_dropped": int(step.dropped.size),
        "cycles_uncovered": ctx.uncovered,
        "grid_step_deg": cmap.grid_step_deg,
        "synthetic": rig.metadata.get("synthetic", "false") == "true",
    }
    if math.isfinite(step.speed_variation):
        meta["speed_variation_within_rev"] = step.speed_variation
    for ch, stats in step.stats.items():
        meta[f"noise_{ch}"] = stats.noise
        meta[f"noise_of_mean_{ch}"] = stats.noise_of_mean
        if math.isfinite(step.sensor_noise[ch]):
            meta[f"sensor_noise_{ch}"] = step.sensor_noise[ch]
    return meta


def import_rig_file(
    path: str | os.PathLike[str],
    channel_map_path: str | os.PathLike[str] | ChannelMap,
    out_dir: str | os.PathLike[str],
    *,
    suffix: str = ".csv",
) -> list[Path]:
    """Import a rig file: one valveid record per speed step, written to ``out_dir``.

    Parameters
    ----------
    path : str or os.PathLike
        The MDF4 (.mf4) or TDMS (.tdms) file.
    channel_map_path : str, os.PathLike or ChannelMap
        The channel-map TOML file (docs/rig-import.md).
    out_dir : str or os.PathLike
        Created if need be. Records are named ``<stem>_step<NN>_<rpm>rpm<suffix>``.
    suffix : {".csv", ".parquet"}
        Record format.

    Returns
    -------
    list of pathlib.Path
        The records written, in time order. Skipped steps are logged (warning) and counted
        in every record's metadata (``steps_skipped``).

    Raises
    ------
    ConfigError, InputFileError, RigDependencyError
        As :func:`analyse_rig_file`; InputFileError also when no step has enough cycles.

    Examples
    --------
    >>> paths = import_rig_file("run12.mf4", "rig3.toml", "records/")  # doctest: +SKIP
    """
    result = analyse_rig_file(path, channel_map_path)
    return write_records(result, out_dir, suffix=suffix)


def write_records(
    result: RigImport, out_dir: str | os.PathLike[str], *, suffix: str = ".csv"
) -> list[Path]:
    """Write the records of :func:`analyse_rig_file`'s result, one per kept speed step.

    Parameters
    ----------
    result : RigImport
    out_dir : str or os.PathLike
        Created if need be; records are named ``<stem>_step<NN>_<rpm>rpm<suffix>``.
    suffix : {".csv", ".parquet"}
        Record format.

    Returns
    -------
    list of pathlib.Path
        The records written, in time order.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = Path(result.path).stem
    written = []
    for step in result.steps:
        if step.record is None:
            continue
        target = out / f"{stem}_step{step.number:02d}_{round(step.cam_rpm)}rpm{suffix}"
        write_record(target, step.record)
        written.append(target)
        logger.info(
            "wrote %s: %.2f cam rpm, %d cycles (%d dropped)",
            target,
            step.cam_rpm,
            step.kept.size,
            step.dropped.size,
        )
    return written
