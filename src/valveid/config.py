"""The valve-train file: one TOML file that defines everything the model needs.

:data:`SCHEMA` is the single description of the file: each key's section, unit suffix, SI
conversion, sign rule, default (the paper's valve train) and comment. The reader checks a
file against it (unknown sections and keys, missing keys, wrong types and signs are refused
with the key named) and :func:`template` writes the default file, commented, from the same
table. Lengths in the file are in mm and friends as their key names say; inside valveid
everything is SI.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from valveid.errors import ConfigError, did_you_mean
from valveid.io.schema import is_number
from valveid.io.toml_file import read_toml
from valveid.limits import MAX_SPRING_MASSES
from valveid.parameters import REGISTRY, check_values, unknown_parameter_message


@dataclass(frozen=True)
class Key:
    """One key of the valve-train file; an ``optional`` key (one added after files were
    written without it) takes its default when a file leaves it out."""

    default: float | str
    to_si: float
    rule: str
    comment: str
    choices: tuple[str, ...] = ()
    optional: bool = False


MM, UM = 1e-3, 1e-6
_POS, _NONNEG, _ANY, _FRAC, _TEXT = "positive", "non-negative", "any", "fraction", "text"
_INT = "spring masses"  # the only integer key: 1 to MAX_SPRING_MASSES

SCHEMA: dict[str, dict[str, Key]] = {
    "cam": {
        "lift_table": Key(
            "default",
            1.0,
            _TEXT,
            "flat-follower lift CSV (cam_angle_deg, cam_lift_mm), path relative "
            'to this file, or "default" for the built-in cam',
        ),
        "base_circle_radius_mm": Key(18.0, MM, _POS, "cam base-circle radius Rc"),
    },
    "geometry": {
        "pivot_x_mm": Key(
            -18.28, MM, _ANY, "pivot (tappet ball centre) x; cam centre is the origin"
        ),
        "pivot_y_mm": Key(45.99, MM, _ANY, "pivot y; y points from the cam to the follower"),
        "pad_radius_mm": Key(27.26, MM, _POS, "radius of the follower's circular pad Rf"),
        "pad_arm_mm": Key(21.87, MM, _POS, "pivot to pad centre of curvature Rr"),
        "valve_end_x_mm": Key(10.68, MM, _ANY, "centre of the follower's valve end, base pose"),
        "valve_end_y_mm": Key(45.99, MM, _ANY, "centre of the follower's valve end, base pose"),
        "valve_end_radius_mm": Key(10.0, MM, _POS, "radius of the cylindrical valve end"),
        "mass_center_x_mm": Key(-11.31, MM, _ANY, "follower mass centre, base pose"),
        "mass_center_y_mm": Key(45.99, MM, _ANY, "follower mass centre, base pose"),
    },
    "masses": {
        "valve_kg": Key(0.08544, 1.0, _POS, "equivalent valve mass Mv (paper, measured)"),
        "follower_kg": Key(0.05981, 1.0, _POS, "follower mass Mf (paper, measured)"),
        "follower_inertia_kg_m2": Key(
            1.1527e-5, 1.0, _POS, "follower inertia If about its mass centre"
        ),
        "tappet_kg": Key(0.0284, 1.0, _POS, "equivalent plunger mass Mt"),
    },
    "spring": {
        "rate_N_per_m": Key(35000.0, 1.0, _POS, "static rate K0 (paper)"),
        "f0_Hz": Key(504.46, 1.0, _POS, "fundamental natural frequency (paper)"),
        "zeta": Key(0.04, 1.0, _NONNEG, "proportional damping ratio (paper: 4 %)"),
        "installed_force_N": Key(300.0, 1.0, _POS, "installed (preload) force F0"),
        "masses": Key(
            2.0,
            1.0,
            _INT,
            "2: the paper's two-mass spring; more: a uniform chain of "
            "that many masses (a richer spring)",
        ),
    },
    "tappet": {
        "hla": Key(
            "paper",
            1.0,
            _TEXT,
            '"paper": the paper\'s blend of its two limits (alpha, beta below); "hydraulic": '
            "a chamber with a pressure state, leak-down, check valve and aeration ([hydraulic])",
            choices=("paper", "hydraulic"),
            optional=True,
        ),
        "plunger_radius_mm": Key(4.5, MM, _POS, "plunger radius Rp"),
        "chamber_length_mm": Key(5.0, MM, _POS, "length of the compressed oil chamber He"),
        "leak_length_mm": Key(8.0, MM, _POS, "plunger length along the leak gap L"),
        "clearance_um": Key(25.0, UM, _POS, "effective radial plunger-cylinder clearance h"),
        "oil_viscosity_Pa_s": Key(0.006, 1.0, _POS, "oil dynamic viscosity mu (hot engine oil)"),
        "oil_bulk_modulus_Pa": Key(4.65e8, 1.0, _POS, "effective bulk modulus E of aerated oil"),
        "supply_pressure_Pa": Key(3.0e5, 1.0, _NONNEG, "oil gallery pressure behind the plunger"),
        "plunger_spring_rate_N_per_m": Key(2000.0, 1.0, _NONNEG, "soft inner plunger spring Ks"),
        "plunger_spring_preload_N": Key(5.0, 1.0, _NONNEG, "plunger-spring force at the base pose"),
        "refill_ratio": Key(
            0.2, 1.0, _FRAC, "leak damping while extending (check valve open) / Ct"
        ),
        "alpha": Key(0.8, 1.0, _FRAC, "blend coefficient on Ke (Eq. 6), to be identified"),
        "beta": Key(0.3, 1.0, _FRAC, "blend coefficient on Ct (Eq. 6), to be identified"),
    },
    "hydraulic": {
        "plunger_stroke_mm": Key(
            1.0, MM, _POS, "plunger extension beyond its working position to its retaining ring"
        ),
        "plunger_clearance_um": Key(
            8.0, UM, _POS, "radial plunger-body clearance h (the real fit, not [tappet]'s)"
        ),
        "eccentricity": Key(0.5, 1.0, _FRAC, "plunger eccentricity over the clearance, e"),
        "oil_temperature_C": Key(90.0, 1.0, _ANY, "oil temperature at the lash adjuster"),
        "oil_viscosity_40C_mm2_per_s": Key(
            60.0, 1.0, _POS, "kinematic viscosity at 40 C (oil datasheet; default SAE 5W-30)"
        ),
        "oil_viscosity_100C_mm2_per_s": Key(
            10.0, 1.0, _POS, "kinematic viscosity at 100 C (oil datasheet; default SAE 5W-30)"
        ),
        "oil_density_kg_per_m3": Key(830.0, 1.0, _POS, "oil density at the oil temperature"),
        "air_free_bulk_modulus_Pa": Key(1.6e9, 1.0, _POS, "bulk modulus of the air-free oil E_l"),
        "air_fraction": Key(
            0.01, 1.0, _FRAC, "free-air volume fraction of the oil at atmospheric pressure"
        ),
        "polytropic_index": Key(
            1.0, 1.0, _POS, "free air's polytropic exponent (1 isothermal, 1.4 adiabatic)"
        ),
        "check_open_pressure_Pa": Key(
            1e4, 1.0, _NONNEG, "check valve's opening pressure (supply over chamber)"
        ),
        "check_full_open_Pa": Key(
            5e4, 1.0, _POS, "pressure beyond the opening pressure that lifts the ball fully"
        ),
        "check_flow_area_mm2": Key(
            0.6, MM * MM, _POS, "check valve's discharge coefficient times area, fully lifted"
        ),
        "check_delay_ms": Key(
            0.2, 1e-3, _POS, "check valve's lag (closing delay: 95 % shut after 3 of them)"
        ),
    },
    "contacts": {
        "values": Key(
            "table2",
            1.0,
            _TEXT,
            '"table2": the paper\'s stated contact stiffnesses and dampings (Table 2); "derived": '
            "Hertz stiffness from the dimensions below, damping from damping_ratio",
            choices=("table2", "derived"),
        ),
        "damping_ratio": Key(0.06, 1.0, _NONNEG, "contact damping ratio of critical (paper)"),
        "youngs_modulus_Pa": Key(
            2.1e11, 1.0, _POS, "Young's modulus of all contact bodies (steel)"
        ),
        "poisson_ratio": Key(0.3, 1.0, _FRAC, "Poisson's ratio of all contact bodies"),
        "cam_pad_width_mm": Key(
            2.36,
            MM,
            _POS,
            "effective lumped cam-pad contact length (not a drawing dimension): with "
            '"derived", Hertz gives Table 2\'s Kcf = 8.37e7 N/m',
        ),
        "cam_force_min_N": Key(50.0, 1.0, _POS, "Hertz fit force range, cam contact"),
        "cam_force_max_N": Key(1200.0, 1.0, _POS, "Hertz fit force range, cam contact"),
        "tappet_ball_radius_mm": Key(4.0, MM, _POS, "tappet ball radius"),
        "tappet_socket_radius_mm": Key(
            6.76,
            MM,
            _POS,
            'effective lumped socket radius: with "derived", Hertz gives Table 2\'s '
            "Ktf = 5.52e7 N/m",
        ),
        "tappet_force_min_N": Key(20.0, 1.0, _POS, "Hertz fit force range, tappet contact"),
        "tappet_force_max_N": Key(500.0, 1.0, _POS, "Hertz fit force range, tappet contact"),
        "valve_end_width_mm": Key(
            0.84,
            MM,
            _POS,
            "effective lumped valve-end contact length: with "
            '"derived", Hertz gives Kvf = 4.31e7 N/m against Table 2\'s 4.33e7',
        ),
        "valve_tip_depth_mm": Key(
            3.0, MM, _POS, "reference depth of the flat valve tip (stem radius)"
        ),
        "valve_force_min_N": Key(50.0, 1.0, _POS, "Hertz fit force range, valve contact"),
        "valve_force_max_N": Key(900.0, 1.0, _POS, "Hertz fit force range, valve contact"),
        "seat_stiffness_N_per_m": Key(
            1.31e7,
            1.0,
            _POS,
            "valve-seat stiffness Kse (paper Table 2: 1.31e7, which with Cse gives the seat "
            "damping ratio 0.30 of Chan and Pisano)",
        ),
        "seat_damping_N_s_per_m": Key(634.77, 1.0, _NONNEG, "valve-seat damping (paper Table 2)"),
    },
    "events": {
        "bounce_lift_um": Key(
            2.0, UM, _POS, "re-lift off the seat that counts as a valve bounce (docs/model.md)"
        ),
        "separation_gap_um": Key(
            1.0, UM, _POS, "contact gap that counts as a separation, and at the cam as jump"
        ),
    },
}

_HEADER = """\
# valveid valve-train definition (TOML). The default is the paper's finger-follower valve train
# (Kim, Jeon and Park, KSME Journal 4(1), 1990) with the values the paper's OCR lost chosen as
# documented in docs/model.md. Units are in the key names; valveid converts to SI.
# Frame: cam centre at the origin, y from the cam towards the follower (valve-opening
# direction), x from the follower pivot towards the valve.
"""
_PARAM_NOTE = """\
# Optional overrides of model parameters by registry name, SI units (`valveid params` lists them),
# e.g. c_cam = 150.0. They win over the values derived from the sections above.
"""


@dataclass(frozen=True)
class ValvetrainConfig:
    """A checked valve-train definition in SI units.

    Attributes
    ----------
    sections : dict
        ``sections[section][key]`` in SI (lengths in m) or text; key names keep their unit
        suffix as written in the file.
    parameters : dict
        ``[parameters]`` overrides, checked against the registry.
    base_dir : pathlib.Path or None
        Directory that relative paths are resolved against.
    source : str
        The file it came from, or ``"default"``.
    """

    sections: dict[str, dict[str, Any]]
    parameters: dict[str, float]
    base_dir: Path | None
    source: str

    #: File keys changed from the file's own values by :meth:`changed` (``"section.key"`` ->
    #: the value as a file writes it), so that a variant can be written down and rebuilt.
    changes: dict[str, Any] = field(default_factory=dict)

    def get(self, section: str, key: str) -> Any:
        """SI value of ``section.key``."""
        return self.sections[section][key]

    def changed(self, changes: Mapping[str, Any]) -> ValvetrainConfig:
        """The same definition with some keys set anew, in the file's units (``{"spring.masses":
        8}``), checked as the file's keys are.

        Raises
        ------
        ConfigError
            Unknown section or key, or a value the key refuses.
        """
        sections = {sec: dict(keys) for sec, keys in self.sections.items()}
        for name, raw in changes.items():
            sec, _, key = str(name).partition(".")
            if sec not in SCHEMA:
                raise _unknown("section", sec, list(SCHEMA), self.source)
            if key not in SCHEMA[sec]:
                raise _unknown("key", name, [f"{sec}.{k}" for k in SCHEMA[sec]], self.source)
            sections[sec][key] = _check_value(self.source, name, SCHEMA[sec][key], raw)
        merged = {**self.changes, **dict(changes)}
        return ValvetrainConfig(sections, dict(self.parameters), self.base_dir, self.source, merged)


#: Sections added after files were written without them: a file may leave one out whole (its
#: keys take their defaults), but a section that is there must have every key.
OPTIONAL_SECTIONS = ("hydraulic",)


def _si_default(key: Key) -> float | str:
    return key.default if key.rule == _TEXT else key.default * key.to_si


def default_config() -> ValvetrainConfig:
    """The paper's valve train."""
    sections = {
        sec: {k: _si_default(key) for k, key in keys.items()} for sec, keys in SCHEMA.items()
    }
    return ValvetrainConfig(sections, {}, None, "default")


def _unknown(kind: str, name: str, valid: list[str], where: str) -> ConfigError:
    hint = did_you_mean(name, valid, n=2)
    return ConfigError(f"{where}: unknown {kind} '{name}'{hint}; valid: {', '.join(valid)}")


def _check_value(where: str, name: str, key: Key, raw: Any) -> Any:
    if key.rule == _TEXT:
        if not isinstance(raw, str):
            raise ConfigError(f"{where}: key '{name}' must be a string, got {raw!r}")
        if key.choices and raw not in key.choices:
            raise _unknown(f"value of '{name}'", raw, list(key.choices), where)
        return raw
    if not is_number(raw):
        raise ConfigError(f"{where}: key '{name}' must be a number, got {raw!r}")
    value = float(raw)
    si = value * key.to_si
    problems = {
        _INT: not (1.0 <= value <= MAX_SPRING_MASSES and value.is_integer()),
        _POS: not (value > 0.0 and si > 0.0),  # a subnormal in the file can vanish in SI
        _NONNEG: not value >= 0.0,
        _FRAC: not 0.0 <= value <= 1.0,
        _ANY: False,
    }
    if not math.isfinite(value) or not math.isfinite(si) or problems[key.rule]:
        expected = {
            _POS: "> 0",
            _NONNEG: ">= 0",
            _FRAC: "in [0, 1]",
            _ANY: "finite",
            _INT: f"an integer from 1 to {MAX_SPRING_MASSES} (valveid.limits)",
        }[key.rule]
        raise ConfigError(f"{where}: key '{name}' = {raw!r} must be {expected}")
    return si


def parse_config(data: dict[str, Any], source: str, base_dir: Path | None) -> ValvetrainConfig:
    """Check a parsed TOML document against :data:`SCHEMA`.

    Raises
    ------
    ConfigError
        Unknown section or key, missing key, wrong type or sign; the key is named.
    """
    valid_sections = [*SCHEMA, "parameters"]
    for sec in data:
        if sec not in valid_sections:
            raise _unknown("section", sec, valid_sections, source)
    sections: dict[str, dict[str, Any]] = {}
    for sec, keys in SCHEMA.items():
        table = data.get(sec, {} if sec in OPTIONAL_SECTIONS else None)
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: missing section [{sec}]")
        for name in table:
            if name not in keys:
                raise _unknown("key", f"{sec}.{name}", [f"{sec}.{k}" for k in keys], source)
        sections[sec] = {}
        for name, key in keys.items():
            if name not in table and (key.optional or not table):
                sections[sec][name] = _si_default(key)
                continue
            if name not in table:
                raise ConfigError(f"{source}: missing key '{sec}.{name}' ({key.comment})")
            sections[sec][name] = _check_value(source, f"{sec}.{name}", key, table[name])
    overrides = data.get("parameters", {})
    if not isinstance(overrides, dict):
        raise ConfigError(f"{source}: [parameters] must be a table")
    for name, raw in overrides.items():
        if name not in REGISTRY:
            raise ConfigError(f"{source}: [parameters] {unknown_parameter_message(name)}")
        if not is_number(raw):
            raise ConfigError(f"{source}: [parameters] {name}: {raw!r} is not a number")
    try:
        params = check_values(overrides, context=f"{source}: [parameters]")
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    return ValvetrainConfig(sections, params, base_dir, source)


def read_config(path: str | Path) -> ValvetrainConfig:
    """Read and check a valve-train TOML file.

    Raises
    ------
    MissingFileError
        If the file does not exist.
    InputFileError
        If it is not valid TOML.
    ConfigError
        If it does not match the schema.
    """
    path = Path(path)
    data = read_toml(path, "valve-train file")
    return parse_config(data, str(path), path.parent)


def _format(value: float | str) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    return repr(float(value)) if abs(value) < 1e5 else f"{value:.6g}"


def template() -> str:
    """The default valve-train file, with a comment on every key."""
    lines = [_HEADER]
    for sec, keys in SCHEMA.items():
        lines.append(f"[{sec}]")
        width = max(len(k) for k in keys) + len(" = ") + 10
        for name, key in keys.items():
            lines.append(f"{f'{name} = {_format(key.default)}':<{width}}# {key.comment}")
        lines.append("")
    lines += [_PARAM_NOTE.rstrip(), "[parameters]", ""]
    return "\n".join(lines)
