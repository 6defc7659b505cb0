"""Rig files with known truth (rigsim): angle, speed, mean record, noise and bad files."""

from __future__ import annotations

import hashlib
import sys

import numpy as np
import pytest
import rigsim
from rigsim import ANGLE_AT_INDEX, MDF_MAP, NOISE_MM, TAPPET_NOISE_MM, WOBBLE_DEG

from valveid.errors import ConfigError, InputFileError
from valveid.io.records import read_record
from valveid.io.rig import RigDependencyError, analyse_rig_file, import_rig_file
from valveid.io.rig.channel_map import read_channel_map
from valveid.io.rig.importer import read_rig_file, write_records
from valveid.io.rig.mdf import read_mdf
from valveid.io.rig.timeline import angle_base

STEPS = (1000.0, 2000.0, 3000.0)
TRUTH = {
    "valve_lift_mm": (rigsim.lift_mm, NOISE_MM),
    "tappet_disp_mm": (rigsim.tappet_mm, TAPPET_NOISE_MM),
}
FS_ENC = 199_993.0


@pytest.fixture(params=["mdf", "tdms"], scope="module")
def case(request):
    """The rig file and its map; only the format's own library is needed (or the case skips)."""
    return request.getfixturevalue(f"{request.param}_file"), request.getfixturevalue(
        f"{request.param}_map"
    )


@pytest.fixture(scope="module")
def result(case):
    return analyse_rig_file(*case)


def test_angle_of_every_sample_within_a_tenth_of_a_degree(case, rig):
    path, map_path = case
    cmap = read_channel_map(map_path)
    base = angle_base(read_rig_file(path, cmap), cmap)
    assigned = base.angle_at(rig.t_lift)
    inside = np.isfinite(assigned)
    assert inside.mean() > 0.9
    error = assigned[inside] - rig.phi_lift[inside]
    assert np.max(np.abs(error)) < 0.1  # measured: 0.059 deg max, 0.013 deg rms
    assert abs(np.mean(error)) < 0.005


def test_three_speed_steps_within_a_tenth_of_a_percent(result):
    kept = [s for s in result.steps if s.record is not None]
    assert [round(s.nominal_rpm) for s in kept] == [1000, 2000, 3000]
    for step, truth in zip(kept, STEPS, strict=True):
        assert step.cam_rpm == pytest.approx(truth, rel=1e-3)
        assert step.record.cam_rpm == step.cam_rpm


def test_ramp_cycles_are_transitions_and_glitch_dropped(result, rig):
    assert [s.kept.size for s in result.steps] == [20, 19, 20]
    assert [s.dropped.size for s in result.steps] == [0, 1, 0]  # the +5 % glitch at 2000 rpm
    assert not result.skipped
    assert result.transitions.size == 2 * rig.ramp_cycles
    assert len(result.cycles) == 3 * rig.cycles_per_step + 2 * rig.ramp_cycles


def _assert_matches_truth(record, kept: int) -> None:
    """Every channel of ``record`` against the truth at the record's own angles.

    Within 4 noise / sqrt(cycles), plus the slope times the encoder's half-sample bound: where
    the encoder's sample clock is commensurate with a step's speed, each edge's quantisation
    error (at most half a sample) repeats every cycle and does not average out; the second
    term bounds that bias.
    """
    angles = record.cam_angle_deg
    assert angles[0] == ANGLE_AT_INDEX and angles.size == 720
    quantum_deg = 6.0 * record.cam_rpm * 0.5 / FS_ENC
    for channel, (truth, noise) in TRUTH.items():
        slope = np.abs(truth(angles + 0.01) - truth(angles - 0.01)) / 0.02
        tolerance = 4.0 * noise / np.sqrt(kept) + slope * quantum_deg
        error = record.channels[channel] - truth(angles)
        assert np.all(np.abs(error) <= tolerance), (channel, record.cam_rpm)


def test_mean_record_matches_the_truth(result):
    for step in (s for s in result.steps if s.record is not None):
        _assert_matches_truth(step.record, step.kept.size)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_written_records_match_the_truth(result, suffix, tmp_path):
    """The same after a write/read round trip: the file's own angle column, not the grid."""
    if suffix == ".parquet":
        pytest.importorskip("pyarrow")
    paths = write_records(result, tmp_path, suffix=suffix)
    kept = [s for s in result.steps if s.record is not None]
    assert len(paths) == len(kept) == 3
    for path, step in zip(paths, kept, strict=True):
        _assert_matches_truth(read_record(path), step.kept.size)


def test_noise_estimates(result):
    for step in (s for s in result.steps if s.record is not None):
        for channel, (_, noise) in TRUTH.items():
            # raw samples: the sensor noise itself
            assert step.sensor_noise[channel] == pytest.approx(noise, rel=0.05)
            # resampled values: interpolating between two samples averages them, so the
            # cycle spread is about sqrt(2/3) of the sensor noise
            assert 0.7 * noise < step.stats[channel].spread < 0.9 * noise
            # the cycle model takes that averaging out again
            assert step.stats[channel].model.sensor_noise == pytest.approx(noise, rel=0.05)


def test_within_revolution_speed_variation(result):
    wobble = 2.0 * np.radians(WOBBLE_DEG)  # relative speed amplitude of the angle wobble
    for step in result.steps:
        assert step.speed_variation == pytest.approx(wobble, rel=0.03)


def test_import_writes_records_with_provenance(case, tmp_path):
    path, map_path = case
    written = import_rig_file(path, map_path, tmp_path / "out")
    assert [p.name for p in written] == [
        f"run01_step{n:02d}_{rpm}rpm.csv" for n, rpm in ((1, 1000), (2, 2000), (3, 3000))
    ]
    rec = read_record(written[1])
    meta = rec.metadata
    assert meta["source_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert meta["source"] == str(path) and meta["synthetic"] == "true"
    assert (meta["cycles_kept"], meta["cycles_dropped"], meta["steps_skipped"]) == ("19", "1", "0")
    assert meta["cycles_between_steps"] == "8" and meta["speed_step"] == "2 of 3"
    assert float(meta["cycle_spread_valve_lift_mm"]) == pytest.approx(0.8 * NOISE_MM, rel=0.15)
    assert float(meta["sensor_noise_valve_lift_mm"]) == pytest.approx(NOISE_MM, rel=0.05)
    assert "speed_variation_within_rev" in meta and "valve_lift_mm = " in meta["source_channels"]
    assert rec.cam_rpm == pytest.approx(2000.0, rel=1e-3)
    assert set(rec.channels) == {"valve_lift_mm", "tappet_disp_mm"}


def test_trigger_only_at_constant_speed(tmp_path):
    rig = rigsim.simulate_rig(
        11, steps=(1500.0,), cycles=12, ramp=0, glitch_factor=None, wobble_deg=0.0
    )
    path = rigsim.write_mdf(tmp_path / "trig.mf4", rig, synthetic=False)
    map_path = tmp_path / "trig.toml"
    map_path.write_text(
        '[channels.valve_lift_mm]\nname = "LVDT_valve"\nunit = "um"\n'
        f'[angle]\nkind = "trigger"\nchannel = "ENC_Z"\nangle_at_index_deg = {ANGLE_AT_INDEX}\n'
    )
    cmap = read_channel_map(map_path)
    base = angle_base(read_rig_file(path, cmap), cmap)
    assigned = base.angle_at(rig.t_lift)
    inside = np.isfinite(assigned)
    assert np.max(np.abs(assigned[inside] - rig.phi_lift[inside])) < 0.1
    result = analyse_rig_file(path, cmap)
    (step,) = result.steps
    assert step.kept.size == 12 and step.cam_rpm == pytest.approx(1500.0, rel=1e-3)
    assert np.isnan(step.speed_variation)
    error = step.record.channels["valve_lift_mm"] - rigsim.lift_mm(step.record.cam_angle_deg)
    assert np.max(np.abs(error)) < 4 * NOISE_MM / np.sqrt(12) + 0.3 * 9000 * 0.5 / FS_ENC
    assert step.record.metadata["synthetic"] == "false"
    assert "speed_variation_within_rev" not in step.record.metadata


# --- bad files and maps -------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_rig():
    return rigsim.simulate_rig(5, steps=(1500.0,), cycles=6, ramp=0, glitch_factor=None)


def _map(tmp_path, text=MDF_MAP, **replace):
    for old, new in replace.items():
        text = text.replace(old, new)
    path = tmp_path / "map.toml"
    path.write_text(text)
    return path


def test_missing_channel_lists_the_available_ones(mdf_file, tmp_path):
    bad = _map(tmp_path, MDF_MAP.replace('"LVDT_valve"', '"LVDT_X"'))
    with pytest.raises(InputFileError) as info:
        analyse_rig_file(mdf_file, bad)
    message = str(info.value)
    assert str(mdf_file) in message and "no channel 'LVDT_X'" in message
    assert "ENC_A" in message and "LVDT_valve" in message


def test_tdms_missing_group(tdms_file, tmp_path):
    from rigsim import TDMS_MAP

    with pytest.raises(InputFileError, match="no group 'bench'.*groups: rig"):
        analyse_rig_file(tdms_file, _map(tmp_path, TDMS_MAP.replace('"rig"', '"bench"')))


def test_unit_mismatch_names_channel_and_units(mdf_file, tmp_path):
    bad = _map(tmp_path, MDF_MAP.replace('unit = "um"', 'unit = "mm"'))
    with pytest.raises(InputFileError) as info:
        analyse_rig_file(mdf_file, bad)
    message = str(info.value)
    assert str(mdf_file) in message
    assert "channel 'LVDT_valve' (group 'displacements') (valve_lift_mm)" in message
    assert "the file states unit 'um' but the channel map says 'mm'" in message


def test_no_index_pulse(small_rig, tmp_path):
    path = rigsim.write_mdf(tmp_path / "noindex.mf4", small_rig, index=False)
    with pytest.raises(InputFileError, match="index channel 'ENC_Z': no index pulse") as info:
        analyse_rig_file(path, _map(tmp_path))
    assert str(path) in str(info.value)


def test_missing_encoder_pulses(small_rig, tmp_path):
    rig = rigsim.simulate_rig(5, steps=(1500.0,), cycles=6, ramp=0, glitch_factor=None)
    t = rig.t_enc
    rig.enc_a[(t > 0.05) & (t < 0.05 + 1.5 / 9000.0)] = 0  # lose a pulse
    path = rigsim.write_mdf(tmp_path / "gap.mf4", rig)
    with pytest.raises(InputFileError, match="channel 'ENC_A': 359 pulses between the index"):
        analyse_rig_file(path, _map(tmp_path))


def test_too_few_cycles(small_rig, tmp_path):
    path = rigsim.write_mdf(tmp_path / "short.mf4", small_rig)
    with pytest.raises(InputFileError, match="no 8 consecutive revolutions") as info:
        import_rig_file(
            path, _map(tmp_path, **{"min_cycles = 5": "min_cycles = 8"}), tmp_path / "out"
        )
    assert "the longest: 6 at 1499.9 cam rpm" in str(info.value)
    assert not (tmp_path / "out").exists()


def test_bad_map_is_a_config_error(mdf_file, tmp_path):
    with pytest.raises(ConfigError, match="unknown key 'grid_step'"):
        analyse_rig_file(mdf_file, _map(tmp_path, **{"grid_step_deg": "grid_step"}))


def test_unknown_suffix(tmp_path, mdf_map):
    path = tmp_path / "run.csv"
    path.write_text("x")
    with pytest.raises(InputFileError, match="unknown rig-file suffix '.csv'"):
        analyse_rig_file(path, mdf_map)


def test_missing_library_gives_the_install_hint(mdf_file, monkeypatch):
    monkeypatch.setitem(sys.modules, "asammdf", None)
    with pytest.raises(RigDependencyError, match=r"pip install valveid\[rig\]"):
        read_mdf(mdf_file, ["ENC_A"])


def test_crankshaft_encoder(tmp_path):
    """360 pulses per crank revolution, an index per crank revolution: 0.5 cam deg a pulse."""
    rig = rigsim.simulate_rig(
        13, steps=(1200.0,), cycles=8, ramp=0, glitch_factor=None, ppr=720, index_every=360
    )
    path = rigsim.write_mdf(tmp_path / "crank.mf4", rig)
    map_path = _map(tmp_path, **{'encoder_on = "camshaft"': 'encoder_on = "crankshaft"'})
    cmap = read_channel_map(map_path)
    base = angle_base(read_rig_file(path, cmap), cmap)
    assert base.deg_per_pulse == 0.5
    assigned = base.angle_at(rig.t_lift)
    inside = np.isfinite(assigned)
    assert np.max(np.abs(assigned[inside] - rig.phi_lift[inside])) < 0.1
    (step,) = analyse_rig_file(path, cmap).steps
    assert step.kept.size == 8 and step.cam_rpm == pytest.approx(1200.0, rel=1e-3)
