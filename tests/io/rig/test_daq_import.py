"""Rig files as a real DAQ writes them (daqsim): every case of issue 20 against known truth.

Each record is compared with the true lift at the record's own ``cam_angle_deg``, within
``5 x`` the standard error its cycles give (sensor noise, per-cycle gain and angle jitter)
plus the bias the encoder's edge timing can leave (half a sample period at that speed, times
the lift's slope), plus 0.5 µm.
"""

from __future__ import annotations

import logging
import math
import tomllib

import daqsim
import numpy as np
import pytest
from daqsim import INDEX_DEG, Gap

from valveid.cli import main
from valveid.errors import InputFileError
from valveid.io.records import read_record
from valveid.io.rig import analyse_rig_file, write_records
from valveid.io.rig.channel_map import parse_channel_map
from valveid.io.rig.importer import read_rig_file

OFFSETS = {"digital": 0.0, "counter": 0.0013, "analog": 0.0025, "slow": 0.004}
GAP_AT, GAP_S = 4.5, 0.02  # in the middle of the 1600 rpm step of 30 revolutions
STEPS = (800.0, 1600.0, 2400.0)


def cmap(angle: str = "encoder", top: str = "", **kw):
    return parse_channel_map(tomllib.loads(daqsim.channel_map(angle, top=top, **kw)))


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("daq")


@pytest.fixture(scope="module")
def run():
    return daqsim.simulate(tacho=True, start_s=OFFSETS)


@pytest.fixture(scope="module")
def files(run, folder):
    """The same run written four ways, each keeping the groups' start offsets differently."""
    return {
        "mdf": daqsim.write_mdf(folder / "run.mf4", run),
        "mdf_master": daqsim.write_mdf(folder / "run_master.mf4", run, master_offsets=True),
        "tdms_start_time": daqsim.write_tdms(folder / "run_st.tdms", run),
        "tdms_start_offset": daqsim.write_tdms(folder / "run_so.tdms", run, offsets="start_offset"),
    }


@pytest.fixture(scope="module")
def gap_run():
    gap = Gap("analog", GAP_AT, GAP_S)
    return daqsim.simulate(step_revs=30, gaps=(gap,), start_s={"analog": 0.0025})


@pytest.fixture(scope="module")
def gap_files(gap_run, folder):
    return {
        "mdf": daqsim.write_mdf(folder / "gap.mf4", gap_run),
        "tdms": daqsim.write_tdms(folder / "gap.tdms", gap_run),
    }


def tolerance_mm(run, step, angle):
    """Pointwise bound on a record's error (see the module docstring)."""
    s = run.spec
    lift = daqsim.lift_mm(angle)
    slope = np.abs(daqsim.lift_mm(angle + 0.01) - daqsim.lift_mm(angle - 0.01)) / 0.02
    spread = np.sqrt(
        (s.lift_noise_um * 1e-3) ** 2 + (s.gain_std * lift) ** 2 + (s.jitter_std_deg * slope) ** 2
    )
    quantum_deg = 6.0 * step.cam_rpm * 0.5 / s.fs["digital"]
    return 5.0 * spread / math.sqrt(step.kept.size) + slope * quantum_deg + 0.5e-3


def assert_records_true(run, result):
    """Every record within its pointwise bound of the truth, at its own cam angles."""
    assert result.records
    for step in (s for s in result.steps if s.record is not None):
        rec = step.record
        error = rec.channels["valve_lift_mm"] - daqsim.lift_mm(rec.cam_angle_deg)
        assert np.all(np.abs(error) <= tolerance_mm(run, step, rec.cam_angle_deg)), step.number
        assert np.sqrt(np.mean(error**2)) < 6e-3  # the wrong records: 8 to 86 um
        tappet = rec.channels["tappet_disp_mm"] - daqsim.tappet_mm(rec.cam_angle_deg)
        assert np.max(np.abs(tappet)) < 2e-3


def true_revolutions_over(run, start_s, end_s):
    """Index-to-index revolutions whose time span overlaps ``[start_s, end_s]``."""
    k = np.arange(-5, 400)
    t = run.time_at(INDEX_DEG + 360.0 * k)
    return int(np.sum((t[1:] > start_s) & (t[:-1] < end_s)))


# --- 1. time coverage sample by sample -------------------------------------------------------


@pytest.mark.parametrize("fmt", ["mdf", "tdms"])
@pytest.mark.parametrize("angle", ["encoder", "counter"])
def test_a_gap_in_the_analog_group_splits_the_file(gap_run, gap_files, fmt, angle):
    """A 20 ms buffer overrun in the analog group only: nothing is interpolated across it."""
    top = 'time_channel = "Time"' if fmt == "tdms" else ""
    result = analyse_rig_file(gap_files[fmt], cmap(angle, top))
    assert_records_true(gap_run, result)
    (split,) = result.gaps
    interval = 1.0 / gap_run.spec.fs["analog"]
    assert split.gap.start_s == pytest.approx(GAP_AT - interval, abs=1e-9)
    assert split.gap.length_s == pytest.approx(GAP_S + interval, abs=1e-9)
    assert split.gap.samples_missing == round(GAP_S / interval)
    truth = true_revolutions_over(gap_run, split.gap.start_s, split.gap.end_s)
    assert split.revolutions == truth and not split.estimated
    text = split.describe()
    assert "20.02 ms at t = 4.49998" in text and "'LIFT' (group 'analog')" in text
    assert f"split there, {truth} revolution{'s' if truth != 1 else ''} dropped" in text
    assert any(text in line for line in result.summary().splitlines())
    for step in result.steps:  # no kept revolution touches the gap
        start, end = result.cycles.start_s[step.kept], result.cycles.end_s[step.kept]
        assert np.all((end <= split.gap.start_s) | (start >= split.gap.end_s))
    assert [round(s.nominal_rpm) for s in result.steps] == [800, 1600, 1600, 2400]
    meta = result.records[1].metadata
    assert (meta["gaps"], meta["cycles_at_gaps"]) == ("1", str(truth))


def test_a_gap_in_every_group_splits_the_angle_too(folder):
    """The encoder loses the gap as well: the angle is rebuilt after it, not miscounted."""
    run = daqsim.simulate(step_revs=30, gaps=tuple(Gap(g, GAP_AT, GAP_S) for g in daqsim.GROUPS))
    path = daqsim.write_mdf(folder / "gap_all.mf4", run)
    result = analyse_rig_file(path, cmap())
    assert_records_true(run, result)
    assert len(result.angle) == 2
    (split,) = result.gaps
    assert "'ENC_A' (group 'digital')" in split.describe()
    truth = true_revolutions_over(run, split.gap.start_s, split.gap.end_s)
    # the revolutions inside the gap were never seen: estimated from the speed, and said so
    assert split.estimated and abs(split.revolutions - truth) <= 1
    assert "about" in split.describe()


def test_gap_tolerance_is_the_stated_fraction_of_the_sample_interval(folder):
    """One lost sample (a step of 2 intervals) is a gap at 0.5, not at 1.5."""
    run = daqsim.simulate(gaps=(Gap("analog", GAP_AT, 0.5 / 50e3),))
    path = daqsim.write_mdf(folder / "one_sample.mf4", run)
    (split,) = analyse_rig_file(path, cmap()).gaps
    assert split.gap.samples_missing == 1
    assert not analyse_rig_file(path, cmap(top="gap_tolerance = 1.5")).gaps


# --- 2. timing metadata: group-to-group alignment --------------------------------------------


@pytest.mark.parametrize("kind", ["mdf", "mdf_master", "tdms_start_time", "tdms_start_offset"])
def test_groups_started_apart_are_aligned(run, files, kind):
    """Groups started 1.3, 2.5 and 4 ms after the digital one, however the file says so."""
    rig = read_rig_file(files[kind], cmap())
    assert rig.channels["ENC_A"].time_s[0] == pytest.approx(0.0, abs=1e-12)
    assert rig.channels["LIFT"].time_s[0] == pytest.approx(OFFSETS["analog"], abs=1e-9)
    assert_records_true(run, analyse_rig_file(files[kind], cmap()))
    slow = read_rig_file(files[kind], cmap("trigger_dyno")).channels["DYNO"]
    assert slow.time_s[0] == pytest.approx(OFFSETS["slow"], abs=1e-9)
    assert (slow.group, rig.channels["LIFT"].group) == ("slow", "analog")


def test_records_at_their_own_angles_after_a_round_trip(run, files, tmp_path):
    result = analyse_rig_file(files["tdms_start_time"], cmap())
    written = write_records(result, tmp_path)
    assert len(written) == len(result.records) == 3
    for path, rec in zip(written, result.records, strict=True):
        back = read_record(path)
        np.testing.assert_array_equal(back.cam_angle_deg, rec.cam_angle_deg)
        for channel, values in rec.channels.items():
            np.testing.assert_array_equal(back.channels[channel], values)
        assert back.cam_angle_deg[0] == INDEX_DEG  # the grid starts at the index angle
        error = back.channels["valve_lift_mm"] - daqsim.lift_mm(back.cam_angle_deg)
        assert np.sqrt(np.mean(error**2)) < 5e-3


# --- 3. speed steps are plateaus ---------------------------------------------------------------


@pytest.mark.parametrize("ramp_s", [1.6, 4.0])
@pytest.mark.parametrize("settings", [None, (0.01, 8)])
def test_ramps_are_never_records(folder, ramp_s, settings):
    """Three steps, whatever the ramps; no record holds a revolution off its step's band."""
    run = daqsim.simulate(ramp_s=ramp_s)
    path = daqsim.write_mdf(folder / f"ramp_{ramp_s}.mf4", run)
    top = "" if settings is None else f"speed_tolerance = {settings[0]}\nmin_cycles = {settings[1]}"
    result = analyse_rig_file(path, cmap(top=top))
    tol = result.channel_map.speed_tolerance
    assert [round(s.nominal_rpm, 1) for s in result.steps] == list(STEPS)
    for step, rpm, (t0, t1) in zip(result.steps, STEPS, run.plateau_spans, strict=True):
        speeds = result.cycles.cam_rpm[step.kept]
        assert np.all(np.abs(speeds / rpm - 1.0) <= tol)
        assert step.cam_rpm == pytest.approx(rpm, rel=tol / 4)
        inside = (result.cycles.start_s >= t0) & (result.cycles.end_s <= t1)
        assert set(np.flatnonzero(inside)) <= set(step.kept)  # the whole plateau is used
    assert result.steps[0].record.metadata["min_cycles"] == str(result.channel_map.min_cycles)
    if settings is None:  # at the defaults only the last revolutions of a ramp join a step
        assert result.transitions.size > 0.8 * sum(
            true_revolutions_over(run, a, b) for a, b in run.ramp_spans
        )


# --- 4. trigger-only maps ------------------------------------------------------------------------


def test_trigger_under_ripple_warns_that_its_angle_cannot_be_checked(run, files, caplog):
    with caplog.at_level(logging.WARNING, logger="valveid.io.rig"):
        result = analyse_rig_file(files["mdf"], cmap("trigger"))
    assert any("cannot be measured" in r.getMessage() for r in caplog.records)
    (warning,) = result.warnings
    assert "cannot be measured" in warning and "'HALL'" in warning
    assert "warning: cam angle from the once-per-revolution trigger" in result.summary()
    assert all(math.isnan(s.speed_variation) for s in result.steps)
    meta = result.records[0].metadata
    assert "speed_variation_within_rev" not in meta
    assert "trigger-period speed profile" in meta["angle_source"]
    # the error it cannot see is the ripple's: a trigger-only record is off by far more than
    # an encoder's (this is what the warning and the accuracy table are about)
    error = result.records[0].channels["valve_lift_mm"] - daqsim.lift_mm(
        result.records[0].cam_angle_deg
    )
    assert np.sqrt(np.mean(error**2)) > 10e-3


def test_trigger_with_a_fast_speed_channel_follows_the_ripple(run, files, caplog):
    with caplog.at_level(logging.WARNING, logger="valveid.io.rig"):
        result = analyse_rig_file(files["mdf"], cmap("trigger_tacho"))
    assert not result.warnings and not caplog.records
    truth = run.speed_variation()
    for step in result.steps:
        assert step.speed_variation == pytest.approx(truth, rel=0.03)
        assert step.interpolation_error_deg < 0.01
        error = step.record.channels["valve_lift_mm"] - daqsim.lift_mm(step.record.cam_angle_deg)
        assert np.sqrt(np.mean(error**2)) < 5e-3
    assert "speed channel 'TACHO'" in result.records[0].metadata["angle_source"]


@pytest.mark.parametrize("angle", ["trigger", "trigger_dyno"])
def test_trigger_angle_follows_the_ramps(folder, angle):
    """Without ripple, on the ramps too: the speed profile, not a line, between triggers."""
    run = daqsim.simulate(ripple=(), jitter_std_deg=0.0, gain_std=0.0)
    path = daqsim.write_mdf(folder / "smooth.mf4", run)
    result = analyse_rig_file(path, cmap(angle))
    t = run.channels["LIFT"].time_s
    ramp = np.zeros(t.size, dtype=bool)
    for a, b in run.ramp_spans:
        ramp |= (t > a) & (t < b)
    got = result.angle_at(t[ramp])
    ok = np.isfinite(got)
    error = got[ok] - run.theta(t[ramp][ok])
    error -= 360.0 * np.round(np.median(error) / 360.0)
    # a line between triggers is off by up to acceleration x period^2 / 8: about 1.4 deg here
    assert np.max(np.abs(error)) < 0.1


def test_speed_channel_in_the_wrong_unit_is_refused(files):
    text = daqsim.channel_map("trigger_dyno").replace('speed_on = "crankshaft"', "")
    with pytest.raises(InputFileError, match=r"speed channel 'DYNO' \(group 'slow'\) gives 2"):
        analyse_rig_file(files["mdf"], parse_channel_map(tomllib.loads(text)))


# --- 5. statistics named for what they are ----------------------------------------------------


@pytest.mark.parametrize("angle", ["encoder", "counter", "crank"])
def test_within_revolution_speed_variation_is_the_ripple(run, files, angle):
    """Sampled at 100 kHz, the edges' timing (half a sample) limits it to a few per cent."""
    result = analyse_rig_file(files["mdf"], cmap(angle))
    steps = [s for s in result.steps if s.record is not None]
    for step in steps:
        assert step.speed_variation == pytest.approx(run.speed_variation(), rel=0.08)
    for step in steps:
        assert step.interpolation_error_deg < 0.01  # a 1-degree pulse follows the ripple
        meta = step.record.metadata
        assert float(meta["speed_variation_within_rev"]) == step.speed_variation
    assert not result.warnings


def test_within_revolution_speed_variation_with_fine_edge_timing(folder):
    fs = {"digital": 1e6, "counter": 100e3, "analog": 50e3, "slow": 100.0}
    run = daqsim.simulate(steps_rpm=(800.0, 2400.0), step_revs=12, ramp_s=0.5, fs=fs)
    result = analyse_rig_file(daqsim.write_mdf(folder / "1MHz.mf4", run), cmap())
    for step in (s for s in result.steps if s.record is not None):
        assert step.speed_variation == pytest.approx(run.speed_variation(), rel=0.02)


def test_no_ripple_no_speed_variation(folder):
    run = daqsim.simulate(ripple=(), steps_rpm=(1600.0,), step_revs=15)
    result = analyse_rig_file(daqsim.write_mdf(folder / "flat.mf4", run), cmap())
    (step,) = result.steps
    assert step.speed_variation < 0.001


def test_cycle_spread_separated_into_gain_phase_and_noise(run, files):
    """Per-cycle gain and angle shift recovered cycle by cycle; the sensor noise itself."""
    result = analyse_rig_file(files["mdf"], cmap())
    for step in (s for s in result.steps if s.record is not None):
        meta = step.record.metadata
        assert float(meta["cycle_sensor_noise_valve_lift_mm"]) == pytest.approx(4e-3, rel=0.05)
        model = step.stats["valve_lift_mm"].model
        theta0 = run.theta(result.cycles.start_s[step.kept] + 1e-4)
        cycle = run.cycle_number(theta0)
        gain, phase = run.cycle_gain(cycle), run.cycle_jitter_deg(cycle)
        np.testing.assert_allclose(model.gain, gain - gain.mean(), atol=3e-4)
        np.testing.assert_allclose(model.phase_deg, phase - phase.mean(), atol=0.02)
        assert model.sensor_noise == pytest.approx(run.spec.lift_noise_um * 1e-3, rel=0.05)
        assert step.sensor_noise["valve_lift_mm"] == pytest.approx(4e-3, rel=0.05)
        tappet = step.stats["tappet_disp_mm"].model
        assert tappet.sensor_noise == pytest.approx(run.spec.tappet_noise_mm, rel=0.05)
        assert float(meta["cycle_gain_std_valve_lift_mm"]) == pytest.approx(
            np.std(gain, ddof=1), rel=0.1
        )
        assert float(meta["cycle_phase_std_deg_valve_lift_mm"]) == pytest.approx(
            np.std(phase, ddof=1), rel=0.2
        )
        assert float(meta["cycle_sensor_noise_valve_lift_mm"]) == model.sensor_noise
        # the old single "noise": the spread of resampled values, below the sensor noise
        assert float(meta["cycle_spread_valve_lift_mm"]) < model.sensor_noise


# --- 6. the index angle: the importer cannot know it, the record says what it used -------------


def test_index_angle_left_at_zero_is_recorded(run, files):
    result = analyse_rig_file(files["mdf"], cmap(angle_at_index_deg=0.0))
    rec = result.records[1]
    assert rec.metadata["angle_at_index_deg"] == "0.0"
    # every angle is INDEX_DEG (47) degrees off: the record is the truth shifted by it
    error = rec.channels["valve_lift_mm"] - daqsim.lift_mm(rec.cam_angle_deg + INDEX_DEG)
    assert np.sqrt(np.mean(error**2)) < 5e-3


# --- the command line --------------------------------------------------------------------------


def test_cli_names_the_gap_and_writes_every_step(gap_files, tmp_path, capsys):
    map_path = tmp_path / "map.toml"
    map_path.write_text(daqsim.channel_map())
    out = tmp_path / "records"
    assert main(["import", str(gap_files["mdf"]), "--map", str(map_path), "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert "gap: a gap of 20.02 ms at t = 4.49998" in captured.out
    assert "4 records" in captured.out and captured.err == ""
    assert len(list(out.glob("*.csv"))) == 4


def test_speed_channel_unit_checked_against_the_file(files):
    text = daqsim.channel_map("trigger_dyno")
    with pytest.raises(InputFileError, match="the file states unit 'rpm' but the channel map"):
        analyse_rig_file(
            files["mdf"], parse_channel_map(tomllib.loads(text.replace('"rpm"', '"Hz"')))
        )
    synonym = parse_channel_map(tomllib.loads(text.replace('"rpm"', '"1/min"')))
    assert len(analyse_rig_file(files["mdf"], synonym).records) == 3


def test_a_coarse_encoder_warns_where_its_angle_cannot_follow_the_speed(folder):
    """Too few pulses to measure the speed: warned; enough to measure it but too far apart
    for a strong high-order ripple: the implied angle error is warned about."""
    coarse = daqsim.simulate(encoder_ppr=16, steps_rpm=(1600.0,), step_revs=15)
    path = daqsim.write_mdf(folder / "ppr16.mf4", coarse)
    result = analyse_rig_file(path, cmap(pulses_per_rev=16))
    (warning,) = result.warnings
    assert "encoder (16 pulses a revolution) 'ENC_A'" in warning
    assert "cannot be measured" in warning and math.isnan(result.steps[0].speed_variation)
    strong = (daqsim.Ripple(8, 0.08, 30.0),)
    run = daqsim.simulate(encoder_ppr=36, ripple=strong, steps_rpm=(1600.0,), step_revs=15)
    path = daqsim.write_mdf(folder / "ppr36.mf4", run)
    result = analyse_rig_file(path, cmap(pulses_per_rev=36))
    (step,) = result.steps
    # (an 8 % ripple is smoothed as time per angle, a cosine there: its speed peaks higher)
    assert step.speed_variation == pytest.approx(run.speed_variation(), rel=0.15)
    # linear between pulses 10 degrees apart misses (a / k) (1 - cos(k d / 2)) of the angle
    expected = math.degrees(0.08 / 8 * (1 - math.cos(math.radians(8 * 5.0))))
    assert step.interpolation_error_deg == pytest.approx(expected, rel=0.1)
    (warning,) = result.warnings
    assert "implies an angle error of" in warning and "'ENC_A'" in warning


def test_a_crank_angle_is_tied_across_a_gap(folder, monkeypatch):
    """After a gap the next crank index may be either of the cam cycle's two: the speed
    before the gap says which. Without that tie some of these gaps put records 180 deg off."""
    results = {}
    for gap_s in (0.01, 0.02, 0.03, 0.04):  # gap ends 290 cam deg apart: both parities
        run = daqsim.simulate(
            step_revs=30, gaps=tuple(Gap(g, GAP_AT, gap_s) for g in daqsim.GROUPS)
        )
        path = daqsim.write_mdf(folder / f"crank_gap_{gap_s}.mf4", run)
        result = analyse_rig_file(path, cmap("crank"))
        assert len(result.angle) == 2 and not result.warnings
        assert_records_true(run, result)
        results[gap_s] = path
    from valveid.io.rig import timeline  # here: the module is new with the tie

    monkeypatch.setattr(timeline, "_tie_crank_phase", lambda before, after: (after, True))
    off = 0
    for path in results.values():
        for step in analyse_rig_file(path, cmap("crank")).steps:
            error = step.record.channels["valve_lift_mm"] - daqsim.lift_mm(
                step.record.cam_angle_deg
            )
            off += np.max(np.abs(error)) > 1.0  # mm: half a revolution off
    assert off > 0


def test_a_crank_angle_not_tied_across_a_long_gap_is_warned_about(folder):
    run = daqsim.simulate(step_revs=60, gaps=tuple(Gap(g, 1.5, 0.5) for g in daqsim.GROUPS))
    path = daqsim.write_mdf(folder / "crank_long_gap.mf4", run)
    result = analyse_rig_file(path, cmap("crank"))
    (warning,) = [w for w in result.warnings if w.startswith("crank angle")]
    assert "t = 2.0" in warning and "180 cam deg off" in warning
    assert "warning: crank angle after the gap" in result.summary()
