"""The channel map is checked strictly: unknown, missing and bad keys are named."""

from __future__ import annotations

import tomllib

import pytest
from rigsim import MDF_MAP

from valveid.errors import ConfigError, InputFileError, MissingFileError
from valveid.io.rig.channel_map import normalise_unit, parse_channel_map, read_channel_map


def table(text: str = MDF_MAP) -> dict:
    return tomllib.loads(text)


def test_reads_the_example_map(tmp_path):
    path = tmp_path / "map.toml"
    path.write_text(MDF_MAP)
    cmap = read_channel_map(path)
    lift = cmap.channels["valve_lift_mm"]
    assert (lift.name, lift.unit, lift.sign, lift.factor) == ("LVDT_valve", "um", 1, 1e-3)
    assert cmap.channels["tappet_disp_mm"].factor == -1.0
    assert cmap.angle.kind == "encoder" and cmap.angle.pulses_per_rev == 360
    assert cmap.angle.cam_deg_per_index == 360.0
    assert cmap.grid_start_deg == cmap.angle.angle_at_index_deg == 37.0
    assert (cmap.speed_tolerance, cmap.grid_step_deg, cmap.min_cycles) == (0.005, 0.5, 5)
    assert cmap.gap_tolerance == 0.5
    assert cmap.file_channels == ("LVDT_valve", "HLA_disp", "ENC_A", "ENC_Z")


def test_crank_encoder_halves_the_cam_angle_per_index():
    raw = table(MDF_MAP.replace('encoder_on = "camshaft"', 'encoder_on = "crankshaft"'))
    assert parse_channel_map(raw).angle.cam_deg_per_index == 180.0


@pytest.mark.parametrize(
    ("edit", "needles"),
    [
        (
            lambda t: t.update(speed_tolerence=0.01),
            ["unknown key 'speed_tolerence'", "did you mean 'speed_tolerance'", "valid:"],
        ),
        (
            lambda t: t["channels"].update(valve_lift=t["channels"]["valve_lift_mm"]),
            ["unknown channel 'valve_lift'", "valve_lift_mm"],
        ),
        (
            lambda t: t["channels"]["valve_lift_mm"].update(gain=2.0),
            ["[channels.valve_lift_mm] unknown key 'gain'", "name, unit, sign, scale"],
        ),
        (
            lambda t: t["channels"]["valve_lift_mm"].update(unit="inch"),
            ["unit = 'inch'", "valid: mm, um, m, cm"],
        ),
        (lambda t: t["channels"]["valve_lift_mm"].update(sign=2), ["sign = 2", "1 or -1"]),
        (
            lambda t: t["channels"]["valve_lift_mm"].pop("unit"),
            ["missing key [channels.valve_lift_mm] 'unit'"],
        ),
        (lambda t: t["angle"].update(kind="resolver"), ["kind = 'resolver'", "encoder, trigger"]),
        (lambda t: t["angle"].pop("index_channel"), ["missing key [angle] 'index_channel'"]),
        (lambda t: t["angle"].update(pulses_per_rev=0), ["'pulses_per_rev'", "integer >= 1"]),
        (lambda t: t["angle"].update(encoder_on="cam"), ["encoder_on = 'cam'"]),
        (lambda t: t.update(grid_step_deg=0.7), ["grid_step_deg = 0.7", "divides 360"]),
        (lambda t: t.update(min_cycles=1), ["'min_cycles'", ">= 2"]),
        (lambda t: t.pop("angle"), ["missing key 'angle'"]),
        (lambda t: t.update(gap_tolerance=0.0), ["gap_tolerance = 0.0", "fraction of the sample"]),
        (lambda t: t.update(speed_tolerance=0.5), ["speed_tolerance = 0.5", "e.g. 0.005"]),
    ],
)
def test_bad_maps_name_the_key(edit, needles):
    raw = table()
    edit(raw)
    with pytest.raises(ConfigError) as info:
        parse_channel_map(raw, "rig3.toml")
    message = str(info.value)
    assert message.startswith("rig3.toml:")
    for needle in needles:
        assert needle in message


def test_trigger_rejects_encoder_keys():
    raw = table()
    raw["angle"] = {
        "kind": "trigger",
        "channel": "TRG",
        "angle_at_index_deg": 0.0,
        "pulses_per_rev": 1,
    }
    with pytest.raises(ConfigError, match="'pulses_per_rev' is not used with kind = 'trigger'"):
        parse_channel_map(raw)


TRIGGER = {"kind": "trigger", "channel": "TRG", "angle_at_index_deg": 0.0}


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ({"speed_unit": "rpm"}, "[angle] 'speed_unit' needs 'speed_channel'"),
        ({"speed_channel": "N"}, "missing key [angle] 'speed_unit'"),
        ({"speed_channel": "N", "speed_unit": "kph"}, "speed_unit = 'kph': expected one of rpm"),
        ({"speed_channel": "N", "speed_unit": "rpm", "speed_on": "cam"}, "speed_on = 'cam'"),
    ],
)
def test_trigger_speed_channel_keys(extra, needle):
    raw = table()
    raw["angle"] = {**TRIGGER, **extra}
    with pytest.raises(ConfigError) as info:
        parse_channel_map(raw)
    assert needle in str(info.value)


def test_trigger_speed_channel_converts_to_cam_degrees_per_second():
    raw = table()
    raw["angle"] = {**TRIGGER, "speed_channel": "N", "speed_unit": "rpm", "speed_on": "crankshaft"}
    angle = parse_channel_map(raw).angle
    assert angle.speed_factor == 3.0 and angle.file_channels == ("TRG", "N")


def test_file_errors(tmp_path):
    with pytest.raises(MissingFileError):
        read_channel_map(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[angle\n")
    with pytest.raises(InputFileError, match="not valid TOML"):
        read_channel_map(bad)


def test_units_normalise_micro_signs():
    assert normalise_unit(" \u00b5m ") == normalise_unit("\u03bcm") == "um"
    assert normalise_unit("mm / s") == "mm/s"
