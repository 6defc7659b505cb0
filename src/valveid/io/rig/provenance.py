"""What an import says about itself: record metadata, warnings on the angle, the summary.

Pure functions of an import's results; :mod:`valveid.io.rig.importer` calls them. The keys
are listed in docs/rig-import.md ("Metadata of an imported record").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from valveid.io.rig.angle import AngleBase
from valveid.io.rig.channel_map import ChannelMap
from valveid.io.rig.cycles import MIN_SPEED_SAMPLES

if TYPE_CHECKING:  # the importer imports this module
    from valveid.io.rig.importer import RigImport, StepResult

__all__ = ["ANGLE_ERROR_LIMIT_DEG", "angle_warnings", "record_metadata", "summary_lines"]

ANGLE_ERROR_LIMIT_DEG = 0.1
"""An angle error implied by the within-revolution speed above this is warned about."""


def _ripple_for_limit(order: int) -> float:
    """Relative speed ripple at cam ``order`` that moves a trigger's angle by the limit.

    Linear interpolation between once-per-revolution triggers misses the ripple's angle
    ``(a / k) sin(k phi)`` rad; its worst case over the trigger's position is ``2 a / k``.
    """
    return math.radians(ANGLE_ERROR_LIMIT_DEG) * order / 2.0


def angle_warnings(
    cmap: ChannelMap, pieces: Sequence[AngleBase], steps: Sequence[StepResult]
) -> list[str]:
    """Warnings on the cam angle's accuracy under within-revolution speed variation.

    An angle source that cannot measure the within-revolution speed (a trigger without a
    speed channel of enough samples a revolution, an encoder with too few pulses for the
    smoothed speed) always gets one: nothing in the file can bound its error between pulses.
    Any step whose measured variation implies an angle error above
    :data:`ANGLE_ERROR_LIMIT_DEG` for the angle source's interpolation gets one.
    """
    out = []
    src = cmap.angle
    if any(not math.isfinite(s.interpolation_error_deg) for s in steps):
        how = pieces[0].profile if pieces else src.kind
        if src.kind == "trigger":
            what = "the once-per-revolution trigger"
            fix = f"an encoder, or a speed channel sampled at least {MIN_SPEED_SAMPLES} times"
        else:
            what = f"the encoder ({src.pulses_per_rev} pulses a revolution)"
            fix = "an encoder with more pulses"
        out.append(
            f"cam angle from {what} {src.channel!r} ({how}): the speed variation within a "
            "revolution cannot be measured here, and it moves the angle between pulses: "
            "between once-per-revolution triggers, a ripple of relative amplitude a at cam "
            f"order k by up to 2a/k rad, {ANGLE_ERROR_LIMIT_DEG:g} deg already at a = "
            f"{_ripple_for_limit(2):.3%} (k = 2) or {_ripple_for_limit(4):.3%} (k = 4); see "
            f"the accuracy table in docs/rig-import.md, or map {fix} a revolution"
        )
    for s in steps:
        if s.interpolation_error_deg > ANGLE_ERROR_LIMIT_DEG:
            out.append(
                f"speed step {s.number} ({s.nominal_rpm:.1f} cam rpm): the speed varies by "
                f"{s.speed_variation:.2%} within a revolution, which implies an angle error of "
                f"{s.interpolation_error_deg:.3f} deg between the pulses of {src.channel!r} "
                f"(above {ANGLE_ERROR_LIMIT_DEG:g} deg); use a finer encoder or a speed channel"
            )
    return out


def _angle_source(cmap: ChannelMap, pieces: Sequence[AngleBase]) -> str:
    src = cmap.angle
    profile = pieces[0].profile if pieces else ""
    if src.kind == "encoder":
        return (
            f"encoder {src.channel} ({src.signal}, {src.pulses_per_rev}/rev on the "
            f"{src.encoder_on}), index {src.index_channel} at {src.angle_at_index_deg:g} deg"
        )
    return (
        f"trigger {src.channel} on the {src.encoder_on} at {src.angle_at_index_deg:g} deg, "
        f"angle between triggers from the {profile}"
    )


def record_metadata(result: RigImport, step: StepResult) -> dict[str, Any]:
    """Provenance of one step's record: source, settings, counts and statistics."""
    cmap = result.channel_map
    speeds = result.cycles.cam_rpm[step.kept]
    channels = "; ".join(
        f"{ch} = {spec.name} [{spec.unit}] x {spec.sign * spec.scale:g}"
        for ch, spec in cmap.channels.items()
    )
    meta: dict[str, Any] = {
        "source": result.path,
        "source_format": result.format,
        "source_sha256": result.sha256,
        "source_channels": channels,
        "channel_map": cmap.path,
        "angle_source": _angle_source(cmap, result.angle),
        "angle_at_index_deg": cmap.angle.angle_at_index_deg,
        "speed_step": f"{step.number} of {len(result.steps)}",
        "source_start_s": step.start_s,
        "source_end_s": step.end_s,
        "nominal_cam_rpm": step.nominal_rpm,
        "cam_rpm_cycle_std": float(np.std(speeds, ddof=1)) if speeds.size > 1 else 0.0,
        "speed_tolerance": cmap.speed_tolerance,
        "min_cycles": cmap.min_cycles,
        "gap_tolerance": cmap.gap_tolerance,
        "grid_step_deg": cmap.grid_step_deg,
        "cycles_kept": int(step.kept.size),
        "cycles_dropped": int(step.dropped.size),
        "steps_skipped": len(result.skipped),
        "cycles_between_steps": int(result.transitions.size),
        "gaps": len(result.gaps),
        "cycles_at_gaps": result.cycles_at_gaps,
        "cycles_uncovered": result.cycles_uncovered,
        "synthetic": result.synthetic,
    }
    if math.isfinite(step.speed_variation):
        meta["speed_variation_within_rev"] = step.speed_variation
        meta["angle_interpolation_error_deg"] = step.interpolation_error_deg
    for ch, stats in step.stats.items():
        meta[f"cycle_spread_{ch}"] = stats.spread
        meta[f"mean_stderr_{ch}"] = stats.mean_stderr
        if math.isfinite(step.sensor_noise[ch]):
            meta[f"sensor_noise_{ch}"] = step.sensor_noise[ch]
        model = stats.model
        if model is not None:
            meta[f"cycle_offset_std_{ch}"] = float(np.std(model.offset, ddof=1))
            meta[f"cycle_gain_std_{ch}"] = float(np.std(model.gain, ddof=1))
            meta[f"cycle_phase_std_deg_{ch}"] = float(np.std(model.phase_deg, ddof=1))
            meta[f"angle_noise_deg_{ch}"] = model.angle_noise_deg
            meta[f"cycle_sensor_noise_{ch}"] = model.sensor_noise
    return meta


def summary_lines(result: RigImport) -> list[str]:
    """The import in a few lines: the file, its gaps, its steps, what was not used, warnings."""
    cmap = result.channel_map
    lines = [
        f"{result.path} ({result.format}, sha256 {result.sha256[:12]}...): "
        f"{len(result.cycles)} revolutions, {len(result.steps)} speed steps "
        f"(steps: at least min_cycles = {cmap.min_cycles} revolutions within "
        f"speed_tolerance = {cmap.speed_tolerance:g} of their median)"
    ]
    lines += [f"  gap: {g.describe()}" for g in result.gaps]
    for s in result.steps:
        what = (
            f"{s.kept.size} revolutions kept, {s.dropped.size} dropped"
            if s.skipped is None
            else f"skipped: {s.skipped}"
        )
        span = f"t = {s.start_s:.3f} to {s.end_s:.3f} s"
        lines.append(f"  step {s.number}: {s.nominal_rpm:.1f} cam rpm, {what}, {span}")
    unused = [
        (int(result.transitions.size), "between steps (ramps, unsteady speed)"),
        (result.cycles_at_gaps, "at gaps"),
        (result.cycles_uncovered, "outside the time every channel covers"),
    ]
    lines += [f"  {n} revolution{'s' if n != 1 else ''} {why}: not used" for n, why in unused if n]
    lines += [f"  warning: {w}" for w in result.warnings]
    return lines
