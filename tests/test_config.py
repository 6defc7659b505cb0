"""The valve-train file: the template round-trips, and every malformed file is refused with the
right error naming the key (or file) at fault."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from valveid.config import SCHEMA, default_config, parse_config, read_config, template
from valveid.errors import ConfigError, InputFileError, MissingFileError, ValveidError
from valveid.io.lift_table import write_lift_table
from valveid.kinematics.default_cam import default_lift_table
from valveid.valvetrain import Valvetrain


def write(tmp_path: Path, text: str, name: str = "valvetrain.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def set_line(text: str, key: str, value: str) -> str:
    """Replace the value of the first ``key = ...`` line (its comment goes too)."""
    new, n = re.subn(rf"(?m)^{re.escape(key)}\s*=.*$", f"{key} = {value}", text, count=1)
    assert n == 1, key
    return new


def drop_line(text: str, key: str) -> str:
    new, n = re.subn(rf"(?m)^{re.escape(key)}\s*=.*\n", "", text, count=1)
    assert n == 1, key
    return new


def test_template_parses_back_to_the_default_config(tmp_path):
    """Every section and key of the template reads back to exactly the default (SI) values."""
    cfg = read_config(write(tmp_path, template()))
    default = default_config()
    assert set(cfg.sections) == set(SCHEMA) == set(default.sections)
    for section, values in default.sections.items():
        assert cfg.sections[section] == values, section
    assert cfg.parameters == {}
    assert cfg.base_dir == tmp_path


def test_template_file_gives_the_default_parameters(tmp_path, default_vt):
    """A valve train read from the template has exactly the default registry values."""
    vt = Valvetrain.from_toml(write(tmp_path, template()))
    assert vt.parameters == default_vt.parameters


def test_every_schema_key_is_in_the_template_with_a_comment():
    data = tomllib.loads(template())
    for section, keys in SCHEMA.items():
        assert set(data[section]) == set(keys), section
    for line in template().splitlines():
        if re.match(r"^\w+\s*=", line):
            assert "#" in line, line


def test_parameter_overrides_are_applied(tmp_path):
    text = template() + "c_cam = 150.0\nalpha = 0.5\n"
    vt = Valvetrain.from_toml(write(tmp_path, text))
    assert vt.parameters["c_cam"] == 150.0
    assert vt.parameters["alpha"] == 0.5


def test_section_value_changes_reach_the_parameters(tmp_path, default_vt):
    """A changed section value is not ignored: installed force -> spring_preload (SI),
    plunger radius in mm -> the derived oil-chamber stiffness scales with its square."""
    text = set_line(template(), "installed_force_N", "350.0")
    text = set_line(text, "plunger_radius_mm", "9.0")
    p = Valvetrain.from_toml(write(tmp_path, text)).parameters
    assert p["spring_preload"] == 350.0
    assert p["tappet_ke"] == pytest.approx(4.0 * default_vt.parameters["tappet_ke"], rel=1e-12)


def test_relative_lift_table_is_read_next_to_the_file(tmp_path, default_vt):
    angle, lift = default_lift_table()
    write_lift_table(tmp_path / "cam.csv", angle, lift)
    text = set_line(template(), "lift_table", '"cam.csv"')
    vt = Valvetrain.from_toml(write(tmp_path, text))
    np.testing.assert_allclose(vt.cam.lift_m, default_vt.cam.lift_m, rtol=0, atol=1e-12)


BAD = {
    "unknown section": (
        lambda t: t + "\n[geometri]\npad_radius_mm = 3.0\n",
        ConfigError,
        ["geometri", "did you mean geometry"],
    ),
    "unknown key": (
        lambda t: t.replace("pad_radius_mm =", "pad_radus_mm ="),
        ConfigError,
        ["geometry.pad_radus_mm", "did you mean geometry.pad_radius_mm"],
    ),
    "missing key": (
        lambda t: drop_line(t, "pad_arm_mm"),
        ConfigError,
        ["missing key", "geometry.pad_arm_mm"],
    ),
    "missing section": (
        lambda t: re.sub(r"(?ms)^\[masses\].*?(?=^\[)", "", t),
        ConfigError,
        ["missing section", "masses"],
    ),
    "negative mass": (
        lambda t: set_line(t, "valve_kg", "-0.08"),
        ConfigError,
        ["masses.valve_kg", "> 0"],
    ),
    "zero radius": (
        lambda t: set_line(t, "pad_radius_mm", "0.0"),
        ConfigError,
        ["geometry.pad_radius_mm", "> 0"],
    ),
    "string for number": (
        lambda t: set_line(t, "valve_kg", '"heavy"'),
        ConfigError,
        ["masses.valve_kg", "must be a number"],
    ),
    "bool for number": (
        lambda t: set_line(t, "rate_N_per_m", "true"),
        ConfigError,
        ["spring.rate_N_per_m", "must be a number"],
    ),
    "number for text": (
        lambda t: set_line(t, "lift_table", "3"),
        ConfigError,
        ["cam.lift_table", "must be a string"],
    ),
    "alpha above 1": (
        lambda t: set_line(t, "alpha", "1.5"),
        ConfigError,
        ["tappet.alpha", "[0, 1]"],
    ),
    "negative damping ratio": (
        lambda t: set_line(t, "damping_ratio", "-0.06"),
        ConfigError,
        ["contacts.damping_ratio", ">= 0"],
    ),
    "parameters unknown name": (
        lambda t: t + "k_cma = 1e8\n",
        ConfigError,
        ["[parameters]", "k_cma", "did you mean", "k_cam"],
    ),
    "parameters out of bounds": (
        lambda t: t + "alpha = 2.0\n",
        ConfigError,
        ["[parameters]", "alpha", "outside its bounds"],
    ),
    "parameters not a number": (
        lambda t: t + 'k_cam = "stiff"\n',
        ConfigError,
        ["[parameters]", "k_cam", "not a number"],
    ),
    "parameters a bool": (
        lambda t: t + "alpha = true\n",
        ConfigError,
        ["[parameters]", "alpha", "True is not a number"],
    ),
    "parameters a quoted number": (
        lambda t: t + 'alpha = "0.5"\n',
        ConfigError,
        ["[parameters]", "alpha", "'0.5' is not a number"],
    ),
    "unknown lash-adjuster variant": (
        lambda t: set_line(t, "hla", '"hydro"'),
        ConfigError,
        ["tappet.hla", "hydro", "paper", "hydraulic"],
    ),
    "hydraulic section without a key": (
        lambda t: drop_line(t, "plunger_clearance_um"),
        ConfigError,
        ["missing key", "hydraulic.plunger_clearance_um"],
    ),
    "air fraction above 1": (
        lambda t: set_line(t, "air_fraction", "1.5"),
        ConfigError,
        ["hydraulic.air_fraction", "[0, 1]"],
    ),
    "hydraulic parameter out of bounds": (
        lambda t: t + "hla_air_fraction = 0.5\n",
        ConfigError,
        ["[parameters]", "hla_air_fraction", "outside its bounds"],
    ),
    "invalid TOML": (
        lambda t: set_line(t, "pad_arm_mm", "= 3"),
        InputFileError,
        ["not valid TOML"],
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_malformed_file_is_refused_naming_the_fault(tmp_path, case):
    mutate, error, fragments = BAD[case]
    path = write(tmp_path, mutate(template()))
    with pytest.raises(error) as info:
        read_config(path)
    assert isinstance(info.value, ValveidError) and isinstance(info.value, ValueError)
    message = str(info.value)
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, (fragment, message)


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.toml"
    with pytest.raises(MissingFileError) as info:
        Valvetrain.from_toml(path)
    assert isinstance(info.value, FileNotFoundError)
    assert str(path) in str(info.value)


def test_parameters_section_must_be_a_table():
    data = tomllib.loads(template().replace("[parameters]\n", ""))
    data["parameters"] = 3
    with pytest.raises(ConfigError, match=r"\[parameters\] must be a table"):
        parse_config(data, "inline", None)


def test_non_integer_spring_masses_is_refused(tmp_path):
    path = write(tmp_path, set_line(template(), "masses", "2.5"))
    with pytest.raises(ConfigError, match="spring.masses"):
        read_config(path)


def test_a_file_from_before_the_hydraulic_lash_adjuster_reads_as_the_paper_variant(
    tmp_path, default_vt
):
    """A file without ``[tappet] hla`` and without the ``[hydraulic]`` section (every file
    written before them) reads as the paper's variant with the default hydraulic values; with
    ``hla = "hydraulic"`` the valve train has the chamber's two states."""
    old = re.sub(r"(?ms)^\[hydraulic\].*?(?=^\[)", "", drop_line(template(), "hla"))
    assert "[hydraulic]" not in old and "hla =" not in old
    vt = Valvetrain.from_toml(write(tmp_path, old))
    assert vt.hla == "paper"
    assert vt.parameters == default_vt.parameters
    assert vt.forward_model.n_state == 12
    hydraulic = Valvetrain.from_toml(write(tmp_path, set_line(template(), "hla", '"hydraulic"')))
    assert hydraulic.hla == "hydraulic" and hydraulic.forward_model.n_state == 14


def test_hydraulic_section_reaches_the_parameters(tmp_path):
    """The [hydraulic] keys in their file units reach the hla_* registry values in SI, and the
    oil temperature sets the viscosity through Walther's law: at 40 and 100 C it returns the
    datasheet viscosities (times the density) to 1e-12, and the oil thins when it warms."""
    text = set_line(template(), "plunger_clearance_um", "12.0")
    text = set_line(text, "check_delay_ms", "0.5")
    p = Valvetrain.from_toml(write(tmp_path, text)).parameters
    assert p["hla_clearance"] == pytest.approx(12e-6, rel=1e-12)
    assert p["hla_check_delay"] == pytest.approx(5e-4, rel=1e-12)
    viscosity = {}
    for temperature in (40.0, 90.0, 100.0):
        t = set_line(template(), "oil_temperature_C", str(temperature))
        viscosity[temperature] = Valvetrain.from_toml(write(tmp_path, t)).parameters[
            "hla_oil_viscosity"
        ]
    assert viscosity[40.0] == pytest.approx(60e-6 * 830.0, rel=1e-12)
    assert viscosity[100.0] == pytest.approx(10e-6 * 830.0, rel=1e-12)
    assert viscosity[40.0] > viscosity[90.0] > viscosity[100.0]


def test_with_hla_switches_the_variant_and_refuses_an_unknown_one(default_vt):
    """``Valvetrain.with_hla`` keeps the cam and every other value, and names the valid
    variants when given another."""
    hydraulic = default_vt.with_hla("hydraulic")
    assert hydraulic.hla == "hydraulic"
    assert np.array_equal(hydraulic.cam.lift_m, default_vt.cam.lift_m)
    assert np.array_equal(hydraulic.cam.angle_rad, default_vt.cam.angle_rad)
    assert hydraulic.parameters == default_vt.parameters
    assert default_vt.hla == "paper"
    with pytest.raises(ConfigError, match="valid: paper, hydraulic"):
        default_vt.with_hla("hydro")
