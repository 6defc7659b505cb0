"""Identification with the hydraulic lash adjuster (issue 15): its physical parameters are freed
like any other, the other variant's are refused, and least squares recovers them from records
the hydraulic model made (labelled synthetic).
"""

from __future__ import annotations

import numpy as np
import pytest

from valveid.defaults import FREE_HYDRAULIC
from valveid.errors import ParameterError
from valveid.identification.least_squares import minimize
from valveid.identification.problem import Problem
from valveid.io.records import make_record

TRUTH = {"hla_air_fraction": 0.02, "hla_clearance": 10e-6, "hla_check_open_pressure": 3e4}
NOISE = {"valve_lift_mm": 0.003, "tappet_disp_mm": 0.001}


def synthetic(vt, rpm, step=2.0):
    """Noise-free valve-lift and tappet records of the hydraulic model at the truth."""
    angles = np.arange(-180.0, 180.0, step)
    frame = vt.simulate(rpm, params=TRUTH, angles_deg=angles).frame
    channels = {c: frame[c].to_numpy() for c in NOISE}
    return make_record(angles, rpm, channels, {"source": "synthetic (valveid hydraulic model)"})


@pytest.fixture(scope="module")
def records(hydraulic_vt):
    return [synthetic(hydraulic_vt, 800.0), synthetic(hydraulic_vt, 2400.0)]


def test_hydraulic_problem_frees_its_own_parameters_and_predicts_the_records(hydraulic_vt, records):
    """The default free parameters are the hydraulic ones; at the truth the problem's
    predictions (dense solve, interpolated) match the records within 0.05 um."""
    prob = Problem(records, hydraulic_vt, noise=NOISE)
    assert prob.names == list(FREE_HYDRAULIC)
    prob = Problem(records, hydraulic_vt, free=list(TRUTH), noise=NOISE)
    theta = np.array([TRUTH[n] for n in prob.names])
    for i, rec in enumerate(records):
        model = prob.predict(theta, i)
        for channel, values in rec.channels.items():
            assert np.max(np.abs(model[channel] - values)) < 5e-5, channel


def test_parameters_of_the_other_variant_are_refused(default_vt, hydraulic_vt, records):
    """Freeing the paper's alpha with the hydraulic lash adjuster, or the hydraulic clearance
    with the paper's, is refused naming the variant and its own parameters; so is freeing two
    parameters that enter only through the clearance's leak conductance."""
    with pytest.raises(ParameterError, match="'hydraulic' lash adjuster.*hla_air_fraction"):
        Problem(records, hydraulic_vt, free=["alpha", "hla_clearance"])
    with pytest.raises(ParameterError, match="'paper' lash adjuster.*alpha"):
        Problem(records, default_vt, free=["hla_clearance"])
    with pytest.raises(ParameterError, match="leak conductance"):
        Problem(records, hydraulic_vt, free=["hla_clearance", "hla_oil_viscosity"])


def test_problem_definition_keeps_the_variant(hydraulic_vt, records):
    """A problem on the default valve train switched to the hydraulic variant in code is
    rebuilt from its definition with that variant (same residuals)."""
    prob = Problem(records, hydraulic_vt, free=list(TRUTH), noise=NOISE)
    again = Problem.from_dict(prob.to_dict())
    assert again.valvetrain.hla == "hydraulic"
    theta = np.array([TRUTH[n] for n in prob.names]) * 1.1
    np.testing.assert_allclose(again.residuals(theta), prob.residuals(theta), rtol=0, atol=1e-9)


def test_least_squares_recovers_air_and_clearance(hydraulic_vt, records):
    """From noise-free records at 800 and 2400 rpm, least squares started away from the truth
    recovers the air fraction and the clearance within 2 % (the records are the model's own:
    only the solver's step-sequence noise separates the optimum from the truth)."""
    prob = Problem(
        records,
        hydraulic_vt,
        free=["hla_air_fraction", "hla_clearance"],
        fixed={"hla_check_open_pressure": TRUTH["hla_check_open_pressure"]},
        noise=NOISE,
    )
    result = minimize(prob, starts=2, rng=3)
    for name in ("hla_air_fraction", "hla_clearance"):
        assert result.values[name] == pytest.approx(TRUTH[name], rel=2e-2), name
