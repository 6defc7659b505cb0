"""Import a rig file (MDF4 or TDMS) as valveid records, one per speed step.

:func:`analyse_rig_file` reads the channels a channel map names and checks their units;
:mod:`~valveid.io.rig.timeline` finds the gaps, builds the cam angle on every continuous
span of the angle channels and cuts it into revolutions; within each span that every channel
covers, :mod:`~valveid.io.rig.plateaus` finds the speed steps; per step every channel is
resampled per revolution and its ensemble mean and spread computed
(:mod:`~valveid.io.rig.statistics`). :func:`import_rig_file` then writes one record per step
(:func:`valveid.io.records.write_record`) with its provenance in the metadata
(:mod:`~valveid.io.rig.provenance`).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from valveid.errors import InputFileError
from valveid.io.records import Record, make_record, write_record
from valveid.io.rig.angle import AngleBase
from valveid.io.rig.channel_map import (
    SPEED_UNIT_FACTORS,
    UNIT_FACTORS,
    ChannelMap,
    ChannelSpec,
    read_channel_map,
)
from valveid.io.rig.cycles import CycleTable, step_speed
from valveid.io.rig.mdf import read_mdf
from valveid.io.rig.plateaus import SpeedStep, find_steps
from valveid.io.rig.provenance import angle_warnings, record_metadata, summary_lines
from valveid.io.rig.rigfile import ChannelData, RigFile, check_exists, normalise_unit
from valveid.io.rig.statistics import CycleStats, cycle_statistics, resample_cycles, sensor_noise
from valveid.io.rig.tdms import read_tdms
from valveid.io.rig.timeline import GapSplit, Timeline, build_timeline

__all__ = [
    "RigImport",
    "StepResult",
    "analyse_rig_file",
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
        Median cam speed of the step's kept revolutions, rev/min.
    cam_rpm : float
        Mean cam speed of the kept revolutions (the record's ``cam_rpm``), rev/min.
    cycles, kept, dropped : numpy.ndarray
        Revolution indices (into :attr:`RigImport.cycles`): all from the first to the last,
        within tolerance, isolated ones beyond it.
    start_s, end_s : float
        Time span of the step in the file, s.
    speed_variation : float
        Largest deviation of the smoothed speed from its mean over the step's mean
        revolution (relative; :func:`~valveid.io.rig.cycles.step_speed`); NaN where the
        angle source cannot measure it.
    interpolation_error_deg : float
        The angle error that variation implies for the angle source's interpolation between
        its pulses, cam degrees; NaN where not measured.
    stats : dict of str to CycleStats
        Per valveid channel: ensemble mean, per-angle spread and its sources.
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
    interpolation_error_deg: float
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
    angle : tuple of AngleBase
        Cam angle against time, one per continuous span of the angle channels.
    cycles : CycleTable
        Every whole revolution of the angle source.
    steps : list of StepResult
        Every speed step, skipped ones included.
    grid_deg : numpy.ndarray
        The records' cam-angle grid.
    gaps : tuple of GapSplit
        Where the file was split, and the revolutions each gap cost.
    cycles_uncovered : int
        Revolutions outside the time every channel covers (the file's ends).
    transitions : numpy.ndarray
        Revolutions usable but in no speed step (ramps, unsteady stretches).
    warnings : tuple of str
        What the import warned about besides the gaps (also logged).
    synthetic : bool
        The file says it is synthetic.
    """

    path: str
    format: str
    sha256: str
    channel_map: ChannelMap
    angle: tuple[AngleBase, ...]
    cycles: CycleTable
    steps: list[StepResult]
    grid_deg: np.ndarray
    gaps: tuple[GapSplit, ...] = ()
    cycles_uncovered: int = 0
    transitions: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=int))
    warnings: tuple[str, ...] = ()
    synthetic: bool = False

    @property
    def records(self) -> list[Record]:
        """The records of the steps that were kept."""
        return [s.record for s in self.steps if s.record is not None]

    @property
    def skipped(self) -> list[StepResult]:
        """The steps that gave no record."""
        return [s for s in self.steps if s.skipped is not None]

    @property
    def cycles_at_gaps(self) -> int:
        """Revolutions dropped at gaps (partly estimated where the angle has the gap)."""
        return sum(g.revolutions for g in self.gaps)

    def angle_at(self, time_s: np.ndarray) -> np.ndarray:
        """Cam angle at ``time_s`` from whichever piece covers it; NaN where none does."""
        out = np.full(np.shape(time_s), np.nan)
        for base in self.angle:
            here = base.angle_at(time_s)
            out = np.where(np.isfinite(here), here, out)
        return out

    def summary(self) -> str:
        """A few lines for the command line: gaps, steps, revolutions unused, warnings."""
        return "\n".join(summary_lines(self))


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


def _check_unit(
    rig: RigFile,
    data: ChannelData,
    label: str,
    where: tuple[str, str, str],
    factors: dict[str, float],
) -> None:
    """The unit the file states for ``data`` must convert as the map's does.

    ``where`` is (key, table, unit) of the map's entry; ``factors`` maps the units valveid
    knows for that entry to their conversion factors (synonyms convert alike).
    """
    key, table, mapped = where
    stated = normalise_unit(data.unit)
    if not stated:
        logger.info("%s: %s states no unit; using the map's %r", rig.path, label, mapped)
    elif factors.get(stated) != factors[mapped]:
        msg = (
            f"{label}: the file states unit {data.unit!r} but the channel map says "
            f"{mapped!r}; set {key} = {stated!r} in {table} if the file is right (valveid "
            "then converts it)"
        )
        raise InputFileError(rig.path, msg)


def _convert(rig: RigFile, spec: ChannelSpec) -> tuple[np.ndarray, np.ndarray]:
    """A mapped channel's time and values in valveid units; the file's unit must match."""
    data = rig.channels[spec.name]
    label = f"{data.where} ({spec.channel})"
    where = ("unit", f"[channels.{spec.channel}]", spec.unit)
    _check_unit(rig, data, label, where, UNIT_FACTORS[spec.channel])
    return data.time_s, data.values * spec.factor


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
        With a :class:`~valveid.io.records.Record` for each speed step; gaps, revolutions
        dropped and warnings listed.

    Raises
    ------
    ConfigError
        For a bad channel map.
    InputFileError
        For a missing channel (the message lists the file's channels), a unit that differs
        from the map's, missing index pulses, a wrong pulse count, a speed channel that
        disagrees with the trigger, no whole revolution, or no speed step.
    RigDependencyError
        If asammdf (MDF) or npTDMS (TDMS) is not installed.
    """
    cmap = channel_map if isinstance(channel_map, ChannelMap) else read_channel_map(channel_map)
    rig = read_rig_file(path, cmap)
    converted = {ch: _convert(rig, spec) for ch, spec in cmap.channels.items()}
    if cmap.angle.speed_channel is not None:
        speed = rig.channels[cmap.angle.speed_channel]
        where = ("speed_unit", "[angle]", cmap.angle.speed_unit or "")
        _check_unit(rig, speed, f"speed {speed.where}", where, SPEED_UNIT_FACTORS)
    timeline = build_timeline(rig, cmap)
    cycles = timeline.cycles
    usable = timeline.segment >= 0
    if not usable.any():
        msg = (
            f"no whole cam revolution covered by the angle source ({cmap.angle.channel!r}) "
            f"and every channel without a gap; found {len(cycles)} revolutions of the angle "
            f"source, {int(np.sum(timeline.segment < 0))} not covered"
        )
        raise InputFileError(rig.path, msg)
    offsets = np.arange(0.0, 360.0, cmap.grid_step_deg)
    groups, transitions = [], []
    for k in np.unique(timeline.segment[usable]):
        members = np.flatnonzero(timeline.segment == k)
        found, between = find_steps(
            cycles.cam_rpm[members], tolerance=cmap.speed_tolerance, min_cycles=cmap.min_cycles
        )
        groups += [
            SpeedStep(members[g.cycles], members[g.kept], members[g.dropped], g.nominal_rpm)
            for g in found
        ]
        transitions.append(members[between])
    ctx = _Context(rig, cmap, timeline, converted, offsets)
    steps = [_step(ctx, number, group) for number, group in enumerate(groups, start=1)]
    found_warnings = angle_warnings(cmap, timeline.pieces, steps) + [
        f"speed step {s.number} ({s.nominal_rpm:.1f} cam rpm) skipped: {s.skipped}"
        for s in steps
        if s.skipped is not None
    ]
    for text in found_warnings:
        logger.warning("%s: %s", rig.path, text)
    warnings = list(timeline.warnings) + found_warnings
    result = RigImport(
        rig.path,
        rig.format,
        rig.sha256,
        cmap,
        timeline.pieces,
        cycles,
        steps,
        cmap.grid_start_deg + offsets,
        timeline.gaps,
        timeline.uncovered,
        np.concatenate(transitions) if transitions else np.empty(0, dtype=int),
        tuple(warnings),
        rig.metadata.get("synthetic", "false") == "true",
    )
    result = replace(result, steps=_with_records(result))
    if not result.records:
        longest = _longest_run(cycles.cam_rpm[usable], cmap)
        msg = (
            f"no speed step: no {cmap.min_cycles} consecutive revolutions (min_cycles) within "
            f"speed_tolerance = {cmap.speed_tolerance:g} of their median among "
            f"{int(usable.sum())} usable revolutions ({longest}); record longer at each "
            "speed, or lower min_cycles / raise speed_tolerance in the channel map"
        )
        raise InputFileError(rig.path, msg)
    return result


def _longest_run(speeds: np.ndarray, cmap: ChannelMap) -> str:
    """The longest steady run there is, for the error that finds no step."""
    for n in range(cmap.min_cycles - 1, 1, -1):
        found, _ = find_steps(speeds, tolerance=cmap.speed_tolerance, min_cycles=n)
        if found:
            best = max(found, key=lambda s: s.kept.size)
            return f"the longest: {best.kept.size} at {best.nominal_rpm:.1f} cam rpm"
    return "not even two revolutions agree"


def _with_records(result: RigImport) -> list[StepResult]:
    """Every step's record: the ensemble means, with the provenance and file-wide counts."""
    out = []
    for step in result.steps:
        if step.skipped is None:
            means = {ch: s.mean for ch, s in step.stats.items()}
            meta = record_metadata(result, step)
            try:
                record = make_record(result.grid_deg, step.cam_rpm, means, meta)
            except InputFileError as exc:
                msg = (
                    f"speed step {step.number}: the record is invalid ({exc}); check the "
                    "map's units and scale"
                )
                raise InputFileError(result.path, msg) from None
            step = replace(step, record=record)
        out.append(step)
    return out


@dataclass(frozen=True, eq=False)
class _Context:
    """What every speed step of one file shares."""

    rig: RigFile
    cmap: ChannelMap
    timeline: Timeline
    converted: dict[str, tuple[np.ndarray, np.ndarray]]
    offsets: np.ndarray


def _step(ctx: _Context, number: int, group: SpeedStep) -> StepResult:
    """Statistics of one speed step (its record comes later), or why it is skipped."""
    cmap, cycles = ctx.cmap, ctx.timeline.cycles
    kept = group.kept
    variation, error = step_speed(cycles, kept)
    common = dict(
        number=number,
        nominal_rpm=group.nominal_rpm,
        cam_rpm=float(np.mean(cycles.cam_rpm[kept])),
        cycles=group.cycles,
        kept=kept,
        dropped=group.dropped,
        start_s=float(cycles.start_s[group.cycles[0]]),
        end_s=float(cycles.end_s[group.cycles[-1]]),
        speed_variation=variation,
        interpolation_error_deg=error,
    )
    base = ctx.timeline.pieces[int(cycles.piece[kept[0]])]
    stats, noise = {}, {}
    for ch, (t, v) in ctx.converted.items():
        matrix, factor = resample_cycles(base, t, v, cycles.start_angle_deg[kept], ctx.offsets)
        if not np.all(np.isfinite(matrix)):
            return StepResult(**common, skipped=f"channel {ch} does not cover every revolution")
        stats[ch] = cycle_statistics(matrix, cmap.grid_step_deg, factor)
        inside = (t >= cycles.start_s[kept[0]]) & (t <= cycles.end_s[kept[-1]])
        noise[ch] = sensor_noise(v[inside])
    return StepResult(**common, stats=stats, sensor_noise=noise)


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
