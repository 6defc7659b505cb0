"""Model choice on the bundled datasets: the candidate that made the records wins.

``rig_synthetic_A`` was made with an 8-mass valve spring (and a cam grinding error),
``model_synthetic_B`` with the fitted 2-mass model itself. Fitted with a 2-mass and an 8-mass
spring, the criteria of :mod:`valveid.identification.criteria` (the records' log likelihood,
not a chi-square of re-estimated noise) and the leave-one-speed-out score of
:mod:`valveid.identification.holdout` prefer the spring that made the data, and the residual
diagnostics of :mod:`valveid.identification.adequacy` flag the wrong one on A, naming the
tappet channel at the higher speeds.
"""

from __future__ import annotations

import numpy as np
import pytest

from valveid import datasets
from valveid.errors import ConfigError
from valveid.identification.criteria import criteria, likelihood_ratio
from valveid.identification.fit_file import FitConfig, ModelsConfig, parse_fit_config
from valveid.io.records import make_record, read_record
from valveid.pipeline.identify import fit_candidates, select
from valveid.valvetrain import Valvetrain

FREE = ("alpha", "beta", "c_cam", "c_tappet", "c_valve")
SHARED = {"phase": True, "offset": True, "shared": True}


def fitted(dataset: str) -> dict:
    """Candidates by spring masses (``"cam"``: the cam-error candidate, if any; ``"steps"``:
    the score test's steps); the cam-error terms are the default, ``"auto"``."""
    records = [read_record(p) for p in datasets.records(dataset)[1:]]
    config = FitConfig(free=list(FREE), models=ModelsConfig(spring_masses=(2, 8)))
    cands, steps = fit_candidates(
        records, Valvetrain.default(), config, free=FREE, nuisance=SHARED, starts=1, rng=1
    )
    out = {c.changes["spring.masses"]: c for c in cands if not c.cam_error}
    cam = [c for c in cands if c.cam_error]
    return {**out, "cam": cam[0] if cam else None, "steps": steps}


@pytest.fixture(scope="module")
def on_a():
    return fitted("rig_synthetic_A")


@pytest.fixture(scope="module")
def on_b():
    return fitted("model_synthetic_B")


def test_the_richer_spring_wins_on_data_it_made(on_a):
    """On A (8-mass truth) the 8-mass candidate has the higher log likelihood by far (the same
    parameters, the discrepancies' two hyperparameters per record channel among them, whatever
    their estimates), the lower AIC and BIC, the better held-out score at every speed, and
    selection by either rule picks it; its estimate of beta is closer to the truth 0.45."""
    two, eight = on_a[2], on_a[8]
    assert two.criteria.k == eight.criteria.k
    assert eight.criteria.log_likelihood > two.criteria.log_likelihood + 20
    assert eight.criteria.bic < two.criteria.bic and eight.criteria.aic < two.criteria.aic
    assert all(e.log_score > t.log_score for e, t in zip(eight.held_out, two.held_out, strict=True))
    assert select([two, eight], "loso") is eight and select([two, eight], "bic") is eight
    assert abs(eight.fit.values["beta"] - 0.45) < abs(two.fit.values["beta"] - 0.45)


def test_the_cam_error_of_a_is_found_and_measured(on_a):
    """A's truth carries a 2 um cam grinding error at 7 per revolution (a sine, weighted by
    lift over peak lift, as the terms are). The score test on the selected 8-mass candidate
    proposes harmonic 7 and nothing else; the candidate with its two amplitudes estimates
    the sine amplitude within 3 standard errors of 2 um and the cosine one within 3 of zero,
    has the higher log likelihood by more than the test's threshold, the lower BIC and the
    better held-out score, and is selected by either rule."""
    steps, cam, eight = on_a["steps"], on_a["cam"], on_a[8]
    assert [s.harmonic for s in steps if s.proposed] == [7]
    assert cam is not None and cam.cam_error == (7,) and cam.changes == eight.changes
    v, se = cam.fit.values, cam.fit.stderr
    assert abs(v["cam_error_sin_7"] - 2e-6) < 3 * se["cam_error_sin_7"] < 1e-6
    assert abs(v["cam_error_cos_7"]) < 3 * se["cam_error_cos_7"] < 1e-6
    gain = cam.criteria.log_likelihood - eight.criteria.log_likelihood
    assert gain > steps[0].threshold / 2
    assert cam.criteria.bic < eight.criteria.bic
    assert cam.held_out_score > eight.held_out_score
    every = [on_a[2], eight, cam]
    assert select(every, "loso") is cam and select(every, "bic") is cam


def test_no_cam_error_is_proposed_on_model_data(on_b):
    """Negative control: B has no cam error; the score test proposes no harmonic, and no
    cam-error candidate is fitted."""
    steps = on_b["steps"]
    assert steps and not any(s.proposed for s in steps)
    assert steps[0].drop < steps[0].threshold and on_b["cam"] is None


def test_the_fitted_model_wins_on_its_own_data(on_b):
    """Negative control: on B (2-mass model data) the 2-mass candidate wins by both rules."""
    two, eight = on_b[2], on_b[8]
    assert two.criteria.log_likelihood > eight.criteria.log_likelihood
    assert select([two, eight], "loso") is two and select([two, eight], "bic") is two


def test_adequacy_flags_the_wrong_spring_where_it_misfits(on_a, on_b):
    """The 2-mass fit of A is a misfit in the tappet channel at 2400 and 3000 camshaft rpm,
    within the lift event's cam angles; the 8-mass fit of A and the 2-mass fit of B are
    adequate in every record channel, their residual RMS equal to the noise estimated from the
    records' base circles within three standard errors of the ratio (the estimate's degrees of
    freedom and the residuals')."""
    bad = [c for c in on_a[2].adequacy.channels if c.verdict == "misfit"]
    assert {(c.cam_rpm, c.channel) for c in bad} >= {(3000.0, "tappet_disp_mm")}
    assert all(c.channel == "tappet_disp_mm" and c.cam_rpm >= 2400.0 for c in bad)
    for c in bad:
        assert all(-80.0 < a < b < 90.0 for a, b in c.misfit_ranges_deg)
    assert "3000 camshaft rpm" in on_a[2].adequacy.verdict
    for good in (on_a[8].adequacy, on_b[2].adequacy):
        assert good.adequate, good.verdict
        for c in good.channels:
            tol = 3.0 * np.sqrt(0.5 / c.noise_dof + 0.5 / c.n)
            assert c.rms_ratio == pytest.approx(1.0, abs=tol), (c.record, c.channel)


def test_held_out_speeds_are_covered_at_their_level_on_model_data(on_b):
    """Leaving each speed of B out in turn, the other two predict it: 80 to 97 % of its
    samples inside the 90 % band (the band is right when the model is)."""
    for h in on_b[2].held_out:
        assert 0.8 <= h.coverage <= 0.97, (h.cam_rpm, h.coverage)


def test_likelihood_ratio_rejects_a_wrong_fixed_value_and_keeps_a_right_one(default_vt):
    """Nested models on one record: beta fixed at its default 0.3 against beta free. On data
    made with beta 0.45 the test rejects the smaller model (p < 1e-6); on data made with
    beta 0.3 it does not (p > 0.01)."""
    from valveid.identification.least_squares import minimize
    from valveid.identification.problem import Problem

    rng = np.random.default_rng(4)
    angles = np.arange(-150.0, 150.0, 1.0)
    p_values = {}
    for beta in (0.45, 0.3):
        frame = default_vt.simulate(2400.0, params={"beta": beta}, angles_deg=angles).frame
        channels = {
            "valve_lift_mm": frame["valve_lift_mm"].to_numpy() + rng.normal(0, 0.003, angles.size),
            "tappet_disp_mm": frame["tappet_disp_mm"].to_numpy()
            + rng.normal(0, 0.001, angles.size),
        }
        rec = make_record(angles, 2400.0, channels)
        crit = {}
        for free in (["alpha"], ["alpha", "beta"]):
            problem = Problem([rec], default_vt, free=free)
            fit = minimize(problem, starts=1, rng=0)
            final = problem.with_noise(fit.channel_sigma())
            crit[len(free)] = criteria(final, [fit.values[n] for n in final.names])
        p_values[beta] = likelihood_ratio(crit[1], crit[2])[2]
    assert p_values[0.45] < 1e-6
    assert p_values[0.3] > 0.01


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ([0], "harmonic 0"),
        ([3, 13], "harmonic 13"),
        ([2.0], "harmonic 2.0"),
        ([], "none"),
        ("sometimes", "valid: auto, none"),
    ],
)
def test_a_bad_cam_error_setting_is_refused_by_its_key(value, message):
    """``[models] cam_error``: "auto", "none" or whole harmonics from 1 to 12, else an error
    that names the key."""
    with pytest.raises(ConfigError, match="models.cam_error") as err:
        parse_fit_config({"models": {"cam_error": value}}, "fit.toml")
    assert message in str(err.value)
    assert parse_fit_config({"models": {"cam_error": [7, 3, 7]}}).models.cam_error == (3, 7)


def test_the_score_test_weighs_each_record_by_its_own_noise(monkeypatch):
    """The cam-error score test's residuals are in noise units record by record: a sigma that
    grows with speed (a rig's tappet probe at 3000 camshaft rpm) is the fit's own sigma of that
    record and channel, not the records' pooled one, under which the drop is no longer
    chi-square with 2 degrees of freedom."""
    from types import SimpleNamespace

    from valveid.identification import cam_error
    from valveid.identification.problem import Problem
    from valveid.pipeline.identify import cam_error_harmonics

    vt = Valvetrain.default()
    angles = np.arange(-180.0, 180.0, 3.0)
    zeros = {c: np.zeros(angles.size) for c in ("valve_lift_mm", "tappet_disp_mm")}
    records = [make_record(angles, rpm, zeros) for rpm in (1600.0, 3000.0)]
    fitted_problem = Problem(records, vt, free=["alpha", "beta"])
    sigma = np.array([0.002, 0.0005, 0.006, 0.002])  # by group: record, then channel
    noise = fitted_problem.noise.with_sigma(sigma).to_dict()
    assert [(g.record, g.channel) for g in fitted_problem.noise_groups] == [
        (0, "valve_lift_mm"),
        (0, "tappet_disp_mm"),
        (1, "valve_lift_mm"),
        (1, "tappet_disp_mm"),
    ]
    fit = SimpleNamespace(noise=noise, values={"alpha": 0.65, "beta": 0.45})
    fit.channel_sigma = lambda: {"valve_lift_mm": 0.0045, "tappet_disp_mm": 0.0015}
    cand = SimpleNamespace(changes={}, free=["alpha", "beta"], fit=fit)
    seen = []
    monkeypatch.setattr(
        cam_error, "propose_harmonics", lambda problem, theta: seen.append(problem) or []
    )
    cam_error_harmonics(records, vt, FitConfig(), cand, nuisance=False)
    (problem,) = seen
    np.testing.assert_array_equal(problem.noise.sigma, sigma)
