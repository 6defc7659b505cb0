"""The parameter registry: every model parameter's name, unit, bounds and source.

Every layer uses this one table: the valve-train file's ``[parameters]`` overrides, the
``--set NAME=VALUE`` option, the simulator's ``params={...}``, the estimator's free
parameters and priors, and the reports. Values are SI. A parameter's *default* is its value
for the paper's valve train, :meth:`valveid.Valvetrain.default`; for those derived from the
physical description (contact stiffness from Hertz theory, damping from a damping ratio,
tappet constants from its dimensions and oil) the default is computed, and ``derived`` says
from what.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from valveid.errors import ParameterError, did_you_mean


@dataclass(frozen=True)
class ParameterSpec:
    """One model parameter.

    Attributes
    ----------
    name : str
        Registry name, used everywhere (``--set``, TOML, fit results).
    unit : str
        SI unit.
    lower, upper : float
        Physically admissible bounds (inclusive); values outside are refused before a solve.
    description : str
        What it is.
    source : str
        Where the default came from.
    scale : str
        ``"linear"`` or ``"log"``: the coordinate in which least squares and MCMC move it
        when it is free (:mod:`valveid.identification.scales`; a problem may override it).
    fit_lower, fit_upper : float or None
        Default prior/search box for identification when narrower than the bounds.
    derived : str or None
        What the default is computed from, when it is computed.
    """

    name: str
    unit: str
    lower: float
    upper: float
    description: str
    source: str
    scale: str = "linear"
    fit_lower: float | None = None
    fit_upper: float | None = None
    derived: str | None = None

    @property
    def fit_bounds(self) -> tuple[float, float]:
        """The default identification box."""
        lo = self.lower if self.fit_lower is None else self.fit_lower
        hi = self.upper if self.fit_upper is None else self.fit_upper
        return lo, hi


_P = ParameterSpec
_TABLE2 = (
    'paper Table 2 (stated); with [contacts] values = "derived": Hertz theory, least-squares '
    "line over the stated force range (paper 2.1)"
)
_TABLE2_ZETA = (
    'paper Table 2 (stated); with [contacts] values = "derived": damping ratio 0.06 of '
    "critical, Eq. 1 with the equivalent masses (paper 2.1)"
)

#: Harmonics of the cam-profile error the registry carries: ``cam_error_sin_<k>`` and
#: ``cam_error_cos_<k>`` for k = 1 to this.
CAM_ERROR_HARMONICS = 12
#: Half-width of a cam-error amplitude's identification box, m.
CAM_ERROR_FIT_BOUND_M = 2e-5


def cam_error_names(harmonics: int | list[int] | tuple[int, ...]) -> list[str]:
    """The registry names of the cam-profile error's sine and cosine amplitudes of
    ``harmonics`` (one harmonic or several), in that order.

    Raises
    ------
    ParameterError
        A harmonic outside 1 to :data:`CAM_ERROR_HARMONICS`.
    """
    ks = [harmonics] if isinstance(harmonics, int) else list(harmonics)
    for k in ks:
        if not isinstance(k, int) or isinstance(k, bool) or not 1 <= k <= CAM_ERROR_HARMONICS:
            raise ParameterError(
                f"cam-error harmonic {k!r}: must be a whole number from 1 to "
                f"{CAM_ERROR_HARMONICS} (per camshaft revolution)"
            )
    return [f"cam_error_{kind}_{k}" for k in ks for kind in ("sin", "cos")]


#: Every cam-error amplitude's name, harmonic by harmonic (sine, then cosine).
CAM_ERROR_NAMES: tuple[str, ...] = tuple(cam_error_names(list(range(1, CAM_ERROR_HARMONICS + 1))))


def _cam_error_specs() -> list[ParameterSpec]:
    return [
        ParameterSpec(
            name,
            "m",
            -1e-4,
            1e-4,
            f"cam-profile error: {name.split('_')[2]}e amplitude of harmonic "
            f"{name.split('_')[3]} of the lift error (per camshaft revolution, in the lift "
            "table's cam angle), weighted by lift / peak lift (zero on the base circle)",
            "choice: 0 (the lift table is exact); free it to identify a grinding or measuring "
            "error of the cam ([models] cam_error)",
            fit_lower=-CAM_ERROR_FIT_BOUND_M,
            fit_upper=CAM_ERROR_FIT_BOUND_M,
        )
        for name in CAM_ERROR_NAMES
    ]


REGISTRY: dict[str, ParameterSpec] = {
    p.name: p
    for p in (
        _P(
            "valve_mass",
            "kg",
            1e-3,
            1.0,
            "equivalent valve mass Mv (valve, retainer, keys)",
            "paper Table 2 (measured)",
        ),
        _P("follower_mass", "kg", 1e-3, 1.0, "finger-follower mass Mf", "paper Table 2 (measured)"),
        _P(
            "follower_inertia",
            "kg m^2",
            1e-8,
            1e-3,
            "follower moment of inertia If about its mass centre",
            "paper Table 2 as read from the OCR (1.1527e-5), consistent with the damping values",
        ),
        _P(
            "tappet_mass",
            "kg",
            1e-3,
            1.0,
            "equivalent hydraulic-tappet plunger mass Mt",
            "reconstructed: the mass that, with Table 2's Ktf and Ctf, gives zeta = 0.06",
        ),
        _P("spring_rate", "N/m", 1e3, 2e5, "valve-spring static rate K0", "paper 2.2 (35 kN/m)"),
        _P(
            "spring_f0",
            "Hz",
            50.0,
            3000.0,
            "valve-spring fundamental frequency f0",
            "paper 2.2 (504.46 Hz)",
        ),
        _P(
            "spring_zeta",
            "1",
            0.0,
            0.5,
            "valve-spring proportional damping ratio",
            "paper 2.2 (4 %)",
            fit_upper=0.2,
        ),
        _P(
            "spring_preload",
            "N",
            0.0,
            3000.0,
            "valve-spring installed force F0",
            "choice: production-like installed force keeping the default train on the cam to "
            "above 3000 camshaft rpm (docs/model.md)",
        ),
        _P(
            "k_cam",
            "N/m",
            1e5,
            1e10,
            "cam-follower contact stiffness Kcf (along the common normal)",
            _TABLE2,
            scale="log",
            derived="cam and pad radii, pad width, materials (derived contacts)",
        ),
        _P(
            "k_tappet",
            "N/m",
            1e5,
            1e10,
            "tappet-follower contact stiffness Ktf",
            _TABLE2,
            scale="log",
            derived="ball and socket radii, materials (derived contacts)",
        ),
        _P(
            "k_valve",
            "N/m",
            1e5,
            1e10,
            "follower-valve contact stiffness Kvf",
            _TABLE2,
            scale="log",
            derived="valve-end radius and width, materials (derived contacts)",
        ),
        _P(
            "k_seat",
            "N/m",
            1e5,
            1e10,
            "valve-seat stiffness Kse",
            "paper Table 2 (Chan and Pisano 1987), 1.31e7: checked, with Cse it gives their "
            "seat damping ratio 0.30 to five figures",
            scale="log",
        ),
        _P(
            "c_cam",
            "N s/m",
            0.0,
            5000.0,
            "cam-follower contact damping Ccf",
            _TABLE2_ZETA,
            scale="log",
            fit_lower=10.0,
            fit_upper=1000.0,
            derived="contact damping ratio, follower equivalent mass (derived contacts)",
        ),
        _P(
            "c_tappet",
            "N s/m",
            0.0,
            5000.0,
            "tappet-follower contact damping Ctf",
            _TABLE2_ZETA,
            scale="log",
            fit_lower=10.0,
            fit_upper=1000.0,
            derived="contact damping ratio, tappet and follower masses (derived contacts)",
        ),
        _P(
            "c_valve",
            "N s/m",
            0.0,
            5000.0,
            "follower-valve contact damping Cvf",
            _TABLE2_ZETA,
            scale="log",
            fit_lower=10.0,
            fit_upper=1000.0,
            derived="contact damping ratio, valve and follower masses (derived contacts)",
        ),
        _P(
            "c_seat",
            "N s/m",
            0.0,
            10000.0,
            "valve-seat damping Cse",
            "paper Table 2 (634.77, Chan and Pisano 1987)",
            fit_upper=3000.0,
        ),
        _P(
            "tappet_ke",
            "N/m",
            1e4,
            1e9,
            "oil-chamber stiffness Ke = E Ae / He (Eq. 4)",
            "paper Eq. 4 from the tappet dimensions and oil",
            scale="log",
            derived="effective bulk modulus, plunger radius, chamber length",
        ),
        _P(
            "tappet_ct",
            "N s/m",
            0.0,
            1e7,
            "leakage damping Ct = 6 pi mu L Rp^3 / h^3 (Eq. 5)",
            "Poiseuille flow through the plunger clearance (textbook form of Eq. 5); the bound "
            "admits a real plunger fit (4 um in viscous oil)",
            derived="oil viscosity, leak length, plunger radius, clearance",
        ),
        _P(
            "alpha",
            "1",
            0.0,
            1.0,
            "blend coefficient on the oil-chamber stiffness (Eq. 6)",
            "to be identified (paper: tuned against records); default 0.8 keeps the plunger's "
            "travel within the paper's 'at most about 0.1 mm'",
            fit_lower=0.05,
        ),
        _P(
            "beta",
            "1",
            0.0,
            1.0,
            "blend coefficient on the leakage damping (Eq. 6)",
            "to be identified (paper: tuned against records); default 0.3, a plunger time "
            "constant of about 0.3 ms",
        ),
        _P(
            "tappet_refill_ratio",
            "1",
            0.0,
            1.0,
            "leakage damping while the plunger extends (check valve open), as a fraction of Ct",
            "choice: check valve open, refill flow nearly unrestricted",
        ),
        _P(
            "tappet_spring_rate",
            "N/m",
            0.0,
            1e5,
            "rate of the plunger's soft inner spring Ks",
            "choice: typical lash-adjuster plunger spring",
        ),
        _P(
            "tappet_spring_preload",
            "N",
            0.0,
            100.0,
            "part of the lash adjuster's static force from its plunger spring (the rest is the "
            "oil supply pressure on the plunger)",
            "choice: typical lash-adjuster plunger spring",
        ),
        _P(
            "tappet_preload",
            "N",
            0.0,
            500.0,
            "static force of the lash adjuster on the follower (plunger spring and oil pressure)",
            "oil supply pressure on the plunger area plus the plunger spring's preload (choice: "
            "3 bar, 5 N)",
            derived="supply pressure times plunger area plus plunger-spring preload",
        ),
        # The hydraulic lash adjuster (hla = "hydraulic", valveid.dynamics.hla).
        _P(
            "hla_plunger_radius",
            "m",
            1e-3,
            2e-2,
            "hydraulic HLA: plunger radius Rp (pressed area Ae = pi Rp^2)",
            "choice (paper Table 1 lost): [tappet] plunger_radius_mm, as for Ke",
        ),
        _P(
            "hla_chamber_length",
            "m",
            1e-4,
            5e-2,
            "hydraulic HLA: high-pressure chamber's volume at rest over the plunger area, He",
            "choice (paper Table 1 lost): [tappet] chamber_length_mm, as for Ke",
        ),
        _P(
            "hla_leak_length",
            "m",
            1e-3,
            5e-2,
            "hydraulic HLA: length of the plunger-body leak gap L",
            "choice (paper Table 1 lost): [tappet] leak_length_mm, as for Ct",
        ),
        _P(
            "hla_plunger_stroke",
            "m",
            1e-4,
            1e-2,
            "hydraulic HLA: plunger extension beyond its working position to its retaining ring",
            "choice: 1 mm",
        ),
        _P(
            "hla_clearance",
            "m",
            1e-6,
            5e-5,
            "hydraulic HLA: radial plunger-body clearance h (the real fit)",
            "choice: 8 um, a typical lash-adjuster plunger fit (5 to 15 um)",
            scale="log",
            fit_lower=4e-6,
            fit_upper=2e-5,
        ),
        _P(
            "hla_eccentricity",
            "1",
            0.0,
            1.0,
            "hydraulic HLA: plunger eccentricity in its bore over the clearance, e (the leak "
            "grows as 1 + 1.5 e^2)",
            "choice: 0.5, halfway between concentric and touching",
        ),
        _P(
            "hla_oil_viscosity",
            "Pa s",
            1e-4,
            1.0,
            "hydraulic HLA: oil dynamic viscosity at the oil temperature",
            "Walther's law (ASTM D341) through the oil's datasheet viscosities at 40 and "
            "100 C, at the oil temperature, times its density (default: 10.4 mPa s at 90 C)",
            scale="log",
            derived="[hydraulic] oil temperature, viscosities at 40 and 100 C, density",
        ),
        _P(
            "hla_oil_density",
            "kg/m^3",
            600.0,
            1100.0,
            "hydraulic HLA: oil density at the oil temperature (check-valve orifice)",
            "choice: engine oil near 90 C",
        ),
        _P(
            "hla_oil_bulk_modulus",
            "Pa",
            5e8,
            3e9,
            "hydraulic HLA: bulk modulus of the air-free oil E_l",
            "choice: 1.6 GPa, mineral engine oil (1.5 to 1.8 GPa)",
            scale="log",
        ),
        _P(
            "hla_air_fraction",
            "1",
            0.0,
            0.2,
            "hydraulic HLA: free-air volume fraction of the oil at atmospheric pressure",
            "choice: 1 %, entrained air of running engine oil (0 to 5 %)",
            fit_upper=0.05,
        ),
        _P(
            "hla_polytropic_index",
            "1",
            1.0,
            1.4,
            "hydraulic HLA: polytropic exponent of the free air (1 isothermal, 1.4 adiabatic)",
            "choice: 1, small bubbles exchange their heat within an event (Gholizadeh et al. 2012)",
        ),
        _P(
            "hla_supply_pressure",
            "Pa",
            0.0,
            1e6,
            "hydraulic HLA: oil gallery gauge pressure behind the check valve",
            "choice: 3 bar, [tappet] supply_pressure_Pa (also the paper's tappet_preload)",
        ),
        _P(
            "hla_check_open_pressure",
            "Pa",
            0.0,
            2e5,
            "hydraulic HLA: check valve's opening pressure (supply over chamber)",
            "choice: 0.1 bar, a lightly sprung ball",
            fit_upper=1e5,
        ),
        _P(
            "hla_check_full_open",
            "Pa",
            1e2,
            1e6,
            "hydraulic HLA: pressure difference beyond the opening pressure that lifts the ball "
            "to its stop",
            "choice: 0.5 bar",
            scale="log",
        ),
        _P(
            "hla_check_flow_area",
            "m^2",
            1e-9,
            1e-5,
            "hydraulic HLA: check valve's discharge coefficient times flow area, fully lifted",
            "choice: 0.6 mm^2 (Cd 0.6 on 1 mm^2)",
            scale="log",
        ),
        _P(
            "hla_check_delay",
            "s",
            1e-5,
            1e-2,
            "hydraulic HLA: check valve's lag time constant (closing delay: 95 % shut 3 of them "
            "after the pressure difference falls below the opening pressure)",
            "choice: 0.2 ms, a ball of a few milligrams on a light spring",
            scale="log",
        ),
        *_cam_error_specs(),
    )
}

#: The registry parameters only one lash-adjuster variant uses (``[tappet] hla``); every other
#: parameter enters both. ``tappet_spring_rate`` and ``tappet_spring_preload`` (the plunger
#: spring) are shared.
HLA_PARAMETERS: dict[str, tuple[str, ...]] = {
    "paper": ("tappet_ke", "tappet_ct", "alpha", "beta", "tappet_refill_ratio", "tappet_preload"),
    "hydraulic": tuple(name for name in REGISTRY if name.startswith("hla_")),
}


def unused_parameters(hla_variant: str) -> tuple[str, ...]:
    """Registry parameters that do not enter the model with the lash adjuster ``hla_variant``."""
    return tuple(
        name
        for variant, names in HLA_PARAMETERS.items()
        if variant != hla_variant
        for name in names
    )


#: Parameters that enter the model only through their product: freeing both of a pair in an
#: identification is exactly degenerate (any change of one is undone by the other), so the
#: estimator refuses it. Name, name, and what the product is.
_LEAK = ("hla_clearance", "hla_eccentricity", "hla_oil_viscosity", "hla_leak_length")
EXACT_PRODUCTS: tuple[tuple[str, str, str], ...] = (
    ("alpha", "tappet_ke", "the oil chamber's blended stiffness alpha Ke"),
    ("beta", "tappet_ct", "the leakage damping beta Ct"),
    *(
        (a, b, "the plunger clearance's leak conductance h^3 (1 + 1.5 e^2) / (mu L)")
        for i, a in enumerate(_LEAK)
        for b in _LEAK[i + 1 :]
    ),
    ("hla_check_flow_area", "hla_oil_density", "the check valve's flow law Cd A sqrt(2 / rho)"),
)


def degenerate_pairs(names: list[str] | tuple[str, ...]) -> list[tuple[str, str, str]]:
    """The :data:`EXACT_PRODUCTS` pairs whose both names are in ``names``."""
    return [(a, b, what) for a, b, what in EXACT_PRODUCTS if a in names and b in names]


def spec(name: str) -> ParameterSpec:
    """Return the registry entry for ``name``.

    Raises
    ------
    ParameterError
        If the name is not in the registry; the message lists close matches and all names.
    """
    try:
        return REGISTRY[name]
    except KeyError:
        raise ParameterError(unknown_parameter_message(name)) from None


def unknown_parameter_message(name: str) -> str:
    """Error text for an unknown parameter name, with suggestions and the valid names."""
    hint = did_you_mean(name, REGISTRY, n=3)
    return f"unknown parameter '{name}'{hint}; valid names: {', '.join(REGISTRY)}"


def check_values(values: Mapping[str, float], *, context: str = "parameter") -> dict[str, float]:
    """Validate names and bounds; return the values as floats.

    Parameters
    ----------
    values : mapping
        Parameter name to value (SI).
    context : str
        Word used in messages, e.g. ``"--set"``.

    Raises
    ------
    ParameterError
        Unknown name, non-finite value, or value outside the registry bounds.
    """
    out: dict[str, float] = {}
    for name, raw in values.items():
        s = spec(name)
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise ParameterError(f"{context} {name}: '{raw}' is not a number") from None
        if not math.isfinite(value):
            raise ParameterError(f"{context} {name}: value must be finite, got {value}")
        if not s.lower <= value <= s.upper:
            unit = "" if s.unit == "1" else f" {s.unit}"
            raise ParameterError(
                f"{context} {name} = {value:g}{unit} is outside its bounds "
                f"[{s.lower:g}, {s.upper:g}]{unit}"
            )
        out[name] = value
    return out
