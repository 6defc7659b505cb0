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


def test_candidates_of_both_variants_free_their_own_parameters(default_vt):
    """Each lash-adjuster variant listed in [models] is a candidate with every spring model;
    the paper's alpha and beta become the chamber's parameters on the hydraulic one, the
    dampings stay; an unknown variant is refused by name."""
    from valveid.errors import ConfigError
    from valveid.identification.fit_file import parse_fit_config
    from valveid.pipeline.identify import candidate_changes, candidate_free

    config = parse_fit_config(
        {"models": {"spring_masses": [2, 8], "lash_adjuster": ["paper", "hydraulic"]}}
    )
    assert candidate_changes(config, default_vt) == [
        {"spring.masses": m, "tappet.hla": v} for v in ("paper", "hydraulic") for m in (2, 8)
    ]
    hydraulic = default_vt.variant({"tappet.hla": "hydraulic"})
    free = ["alpha", "beta", "c_cam"]
    assert candidate_free(free, default_vt) == free
    assert candidate_free(free, hydraulic) == ["hla_air_fraction", "hla_clearance", "c_cam"]
    with pytest.raises(ConfigError, match="models.lash_adjuster"):
        parse_fit_config({"models": {"lash_adjuster": ["paper", "hydro"]}})


@pytest.mark.slow
def test_the_hydraulic_candidate_wins_on_records_it_made(default_vt, records):
    """[models] lash_adjuster = ["paper", "hydraulic"]: both variants are fitted as candidates
    of one identification (the hydraulic one with its chamber parameters in place of alpha and
    beta), and on records the hydraulic model made (1 um noise added) it has the higher log
    likelihood and the lower BIC."""
    from valveid.identification.fit_file import parse_fit_config
    from valveid.pipeline.identify import fit_candidates, select

    rng = np.random.default_rng(4)
    noisy = [
        make_record(
            r.cam_angle_deg,
            r.cam_rpm,
            {c: v + rng.normal(0.0, 0.001, v.size) for c, v in r.channels.items()},
            r.metadata,
        )
        for r in records
    ]
    config = parse_fit_config(
        {
            "models": {
                "spring_masses": [2],
                "lash_adjuster": ["paper", "hydraulic"],
                "cam_error": "none",
            }
        }
    )
    cands, _ = fit_candidates(
        noisy, default_vt, config, free=["alpha", "beta"], nuisance=False, starts=1, rng=1
    )
    by_variant = {c.changes["tappet.hla"]: c for c in cands}
    assert set(by_variant) == {"paper", "hydraulic"}
    assert by_variant["paper"].fit.names == ["alpha", "beta"]
    assert by_variant["hydraulic"].fit.names == ["hla_air_fraction", "hla_clearance"]
    paper, hydraulic = by_variant["paper"].criteria, by_variant["hydraulic"].criteria
    assert hydraulic.log_likelihood > paper.log_likelihood and hydraulic.bic < paper.bic
    assert select(cands, "bic") is by_variant["hydraulic"]
