"""Tests of the identification problem: names, bounds, priors, prediction, failures, round trips.

Synthetic records are made by the simulator itself (labelled synthetic), so the problem's
predictions can be compared with an independent solve at the records' own angles.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from valveid import defaults
from valveid.dynamics.simulate import ForwardModel
from valveid.dynamics.solvers.compiled import NONFINITE
from valveid.errors import ConfigError, ParameterError
from valveid.identification.problem import Problem, rebase_paths
from valveid.io.records import make_record, write_record

TRUTH = {"alpha": 0.6, "beta": 0.4, "c_cam": 250.0, "c_valve": 120.0, "c_tappet": 90.0}
NOISE = {"valve_lift_mm": 0.002, "tappet_disp_mm": 0.0005}


def synthetic(vt, rpm, *, step=4.0, phase_deg=0.0, offset_mm=0.0, start=-180.0):
    """Noise-free record of valve lift and tappet displacement made by the model."""
    angles = np.arange(start, start + 360.0, step)
    frame = vt.simulate(rpm, params=TRUTH, angles_deg=angles + phase_deg).frame
    channels = {
        "valve_lift_mm": frame["valve_lift_mm"].to_numpy() + offset_mm,
        "tappet_disp_mm": frame["tappet_disp_mm"].to_numpy(),
    }
    return make_record(angles, rpm, channels, {"source": "synthetic (valveid model)"})


@pytest.fixture(scope="module")
def records(default_vt):
    return [synthetic(default_vt, 1000.0), synthetic(default_vt, 2500.0)]


@pytest.fixture()
def problem(default_vt, records):
    return Problem(records, default_vt, noise=NOISE)


@pytest.fixture
def revolutions(monkeypatch):
    """The revolutions of every batch solve from now on (summed over its sets), one entry per
    ``ForwardModel.solve_vectors`` call."""
    counts = []
    original = ForwardModel.solve_vectors

    def counting(self, *args, **kwargs):
        out = original(self, *args, **kwargs)
        counts.append(int(out[2].sum()))
        return out

    monkeypatch.setattr(ForwardModel, "solve_vectors", counting)
    return counts


def truth_theta(prob):
    return np.array([TRUTH.get(n, 0.0) for n in prob.names])


def test_default_free_names_and_bounds(problem):
    from valveid.parameters import REGISTRY

    assert problem.names == list(defaults.FREE)
    for name, (lo, hi) in zip(problem.names, problem.bounds, strict=True):
        assert (lo, hi) == REGISTRY[name].fit_bounds
    assert problem.speeds == [1000.0, 2500.0]
    assert problem.ndata == 2 * 2 * 90


def test_unknown_names_are_rejected_with_the_valid_ones(default_vt, records):
    with pytest.raises(ParameterError, match="valid: .*c_seat"):
        Problem(records, default_vt, free=["alpha", "c_camm"])
    with pytest.raises(ParameterError, match="both free and fixed"):
        Problem(records, default_vt, free=["alpha"], fixed={"alpha": 0.5})
    with pytest.raises(ParameterError, match="outside its bounds"):
        Problem(records, default_vt, free=["alpha"], fixed={"beta": 2.0})
    with pytest.raises(ParameterError, match="leave the registry bounds"):
        Problem(records, default_vt, free=["alpha"], bounds={"alpha": (-0.5, 0.9)})
    with pytest.raises(ParameterError, match="free names: alpha"):
        Problem(
            records,
            default_vt,
            free=["alpha"],
            priors={"beta": {"dist": "uniform", "lower": 0, "upper": 1}},
        )
    with pytest.raises(ConfigError, match="unknown dist 'gamma'"):
        Problem(records, default_vt, free=["alpha"], priors={"alpha": {"dist": "gamma"}})
    with pytest.raises(ConfigError, match="valid: phase, offset"):
        Problem(records, default_vt, free=["alpha"], nuisance={"shift": True})
    with pytest.raises(ConfigError, match="unknown channel"):
        Problem(records, default_vt, free=["alpha"], noise={"valve_lift": 0.1})


def test_nuisance_names_follow_registry_names(default_vt, records):
    prob = Problem(records, default_vt, free=["alpha", "beta"], nuisance=True, noise=NOISE)
    assert prob.names == [
        "alpha",
        "beta",
        "offset_valve_lift_mm_r0",
        "offset_tappet_disp_mm_r0",
        "phase_r0",
        "offset_valve_lift_mm_r1",
        "offset_tappet_disp_mm_r1",
        "phase_r1",
    ]
    bounds = dict(zip(prob.names, prob.bounds.tolist(), strict=True))
    assert bounds["phase_r1"] == [-2.0, 2.0]
    assert bounds["offset_tappet_disp_mm_r0"] == [-0.2, 0.2]


def test_predict_matches_an_independent_solve(default_vt, records, problem):
    """Dense 0.25 deg solve + Hermite interpolation agrees with a solve at the angles."""
    theta = truth_theta(problem)
    for i, rec in enumerate(records):
        pred = problem.predict(theta, i)
        for c, data in rec.channels.items():
            assert np.max(np.abs(pred[c] - data)) < 2e-4, c  # mm; noise is 2e-3 / 5e-4


def test_phase_and_offset_nuisance_reproduce_a_shifted_record(default_vt):
    rec = synthetic(default_vt, 1500.0, step=3.0, phase_deg=0.7, offset_mm=0.05, start=-150.3)
    prob = Problem(
        [rec],
        default_vt,
        free=["alpha"],
        fixed={k: v for k, v in TRUTH.items() if k != "alpha"},
        nuisance={"phase": True, "offset": True, "offset_channels": ["valve_lift_mm"]},
        noise=NOISE,
    )
    assert prob.names == ["alpha", "offset_valve_lift_mm_r0", "phase_r0"]
    pred = prob.predict([0.6, 0.05, 0.7], 0)
    assert np.max(np.abs(pred["valve_lift_mm"] - rec.channels["valve_lift_mm"])) < 2e-4
    unshifted = prob.predict([0.6, 0.0, 0.0], 0)
    assert np.max(np.abs(unshifted["valve_lift_mm"] - rec.channels["valve_lift_mm"])) > 0.04


def test_log_likelihood_peaks_at_the_truth_and_batches(problem):
    theta = truth_theta(problem)
    batch = np.array([theta, theta * [1.1, 1, 1, 1, 1], theta * [1, 0.9, 1, 1, 1]])
    ll = problem.log_likelihood(batch)
    assert ll.shape == (3,)
    assert ll[0] > ll[1] and ll[0] > ll[2]
    single = problem.log_likelihood(theta[None, :])[0]
    assert single == pytest.approx(ll[0], rel=1e-12, abs=1e-9)
    # chi-square of noise-free data at the truth is tiny (interpolation error only), so the
    # Gaussian log-likelihood with the given sigmas is its normalisation, -sum log(sigma
    # sqrt(2 pi)) over every sample, within half that chi-square
    chi2 = problem.chi_square(theta[None, :])[0]
    assert chi2 < 1.0
    n_per_channel = sum(r.cam_angle_deg.size for r in problem.records)
    norm = -n_per_channel * sum(np.log(s * np.sqrt(2 * np.pi)) for s in NOISE.values())  # mm
    assert abs(ll[0] - norm) <= 0.5 * chi2 + 1e-6
    assert problem.evaluations == 5  # parameter sets, each through both speeds


def test_log_posterior_outside_the_box_is_minus_inf_without_solving(problem):
    theta = truth_theta(problem)
    outside = np.array([theta, theta, theta])
    outside[0, 0] = 1.5  # alpha above its box
    outside[1, 2] = -1.0  # c_cam below zero
    outside[2, 4] = np.nan
    before = problem.evaluations
    lp = problem.log_posterior(outside)
    assert np.all(lp == -np.inf)
    assert problem.evaluations == before
    mixed = np.vstack([outside[:1], theta[None, :]])
    lp = problem.log_posterior(mixed)
    assert lp[0] == -np.inf and np.isfinite(lp[1])
    assert problem.evaluations == before + 1


def test_priors_normal_lognormal_and_uniform(default_vt, records):
    prob = Problem(
        records,
        default_vt,
        free=["alpha", "c_cam", "beta"],
        noise=NOISE,
        priors={
            "alpha": {"dist": "normal", "mu": 0.5, "sigma": 0.1},
            "c_cam": {"dist": "lognormal", "mu": float(np.log(200.0)), "sigma": 0.5},
            "beta": {"dist": "uniform", "lower": 0.2, "upper": 0.7},
        },
    )
    assert prob.bounds[2].tolist() == [0.2, 0.7]
    lp = prob.log_prior(np.array([[0.5, 200.0, 0.3], [0.6, 200.0, 0.3], [0.5, 200.0, 0.8]]))
    assert lp[0] - lp[1] == pytest.approx(0.5)  # one sigma in alpha
    assert lp[2] == -np.inf  # beta outside its uniform prior
    expected = (
        -np.log(0.1 * np.sqrt(2 * np.pi)) - np.log(200.0 * 0.5 * np.sqrt(2 * np.pi)) - np.log(0.5)
    )
    assert lp[0] == pytest.approx(expected)


def test_log_posterior_is_log_likelihood_plus_the_stated_prior(default_vt, records):
    """Under a normal prior on alpha, the box-flat defaults on beta (uniform) and c_cam
    (log-uniform on its log scale): log_posterior - log_likelihood is scipy's log density of
    those distributions, to 1e-9, at points spread over the box."""
    from scipy import stats

    from valveid.parameters import REGISTRY

    prob = Problem(
        records,
        default_vt,
        free=["alpha", "beta", "c_cam"],
        noise=NOISE,
        priors={"alpha": {"dist": "normal", "mu": 0.55, "sigma": 0.1}},
    )
    (b_lo, b_hi), (c_lo, c_hi) = REGISTRY["beta"].fit_bounds, REGISTRY["c_cam"].fit_bounds
    assert prob.scales.kinds[2] == "log"
    rng = np.random.default_rng(3)
    theta = np.column_stack(
        [
            rng.uniform(0.35, 0.75, 4),
            rng.uniform(b_lo, b_hi, 4),
            np.exp(rng.uniform(np.log(c_lo), np.log(c_hi), 4)),
        ]
    )
    expected = (
        stats.norm(0.55, 0.1).logpdf(theta[:, 0])
        + stats.uniform(b_lo, b_hi - b_lo).logpdf(theta[:, 1])
        + stats.loguniform(c_lo, c_hi).logpdf(theta[:, 2])
    )
    difference = prob.log_posterior(theta) - prob.log_likelihood(theta)
    np.testing.assert_allclose(difference, expected, rtol=1e-9)
    assert np.ptp(expected) > 1.0  # the prior varies over these points


def test_failed_solves_give_minus_inf_and_are_counted(problem, monkeypatch):
    theta = truth_theta(problem)
    original = ForwardModel.solve_vectors

    def failing(self, *args, **kwargs):
        states, status, revs = original(self, *args, **kwargs)
        status = status.copy()
        status[0] = NONFINITE  # the first set of every batch fails
        return states, status, revs

    monkeypatch.setattr(ForwardModel, "solve_vectors", failing)
    before = problem.failures
    ll = problem.log_likelihood(np.array([theta, theta]))
    assert ll[0] == -np.inf and np.isfinite(ll[1])
    assert problem.failures == before + 1
    assert np.all(problem.residuals(theta) == 1e3)  # large finite cost for optimisers
    assert problem.failures == before + 2


def test_to_dict_from_dict_round_trip_with_files(default_vt, records, tmp_path):
    paths = []
    for i, rec in enumerate(records):
        path = tmp_path / "data" / f"rec{i}.csv"
        path.parent.mkdir(exist_ok=True)
        write_record(path, rec)
        paths.append(path)
    from valveid.io.records import read_record

    recs = [read_record(p) for p in paths]
    prob = Problem(
        recs,
        default_vt,
        free=["alpha", "beta", "c_cam"],
        nuisance=True,
        noise=NOISE,
        fixed={"c_seat": 700.0},
        priors={"alpha": {"dist": "normal", "mu": 0.6, "sigma": 0.2}},
    )
    d = prob.to_dict(base_dir=tmp_path)
    assert [r["path"] for r in d["records"]] == ["data/rec0.csv", "data/rec1.csv"]
    assert [r["sha256"] for r in d["records"]] == [  # the files fitted, checked on reading
        hashlib.sha256(p.read_bytes()).hexdigest() for p in paths
    ]
    assert d["valvetrain"]["file"] == "default"
    text = json.dumps(d)  # JSON-able
    again = Problem.from_dict(json.loads(text), base_dir=tmp_path)
    assert again.names == prob.names
    np.testing.assert_array_equal(again.bounds, prob.bounds)
    theta = truth_theta(prob)
    theta[prob.names.index("phase_r1")] = 0.3
    batch = np.array([theta, np.clip(theta * 1.05, prob.bounds[:, 0], prob.bounds[:, 1])])
    np.testing.assert_array_equal(again.log_posterior(batch), prob.log_posterior(batch))
    # without a base directory paths are absolute; rebase_paths makes them relative again
    absolute = prob.to_dict()
    assert Path(absolute["records"][0]["path"]).is_absolute()
    assert rebase_paths(absolute, tmp_path)["records"] == d["records"]


def test_in_memory_records_are_stored_inline(problem):
    d = problem.to_dict()
    assert "inline" in d["records"][0]
    again = Problem.from_dict(json.loads(json.dumps(d)))
    theta = truth_theta(problem)[None, :]
    assert again.log_likelihood(theta)[0] == problem.log_likelihood(theta)[0]
    np.testing.assert_array_equal(again.noise.sigma, problem.noise.sigma)
    np.testing.assert_array_equal(again.noise.given, problem.noise.given)


def test_valve_velocity_channel_is_interpolated(default_vt):
    angles = np.arange(-100.0, 100.0, 1.3)
    frame = default_vt.simulate(2000.0, params=TRUTH, angles_deg=angles).frame
    rec = make_record(angles, 2000.0, {"valve_velocity_m_s": frame["valve_velocity_m_s"]})
    prob = Problem(
        [rec],
        default_vt,
        free=["alpha"],
        noise={"valve_velocity_m_s": 0.01},
        fixed={k: v for k, v in TRUTH.items() if k != "alpha"},
    )
    pred = prob.predict([0.6], 0)["valve_velocity_m_s"]
    data = rec.channels["valve_velocity_m_s"]
    assert np.max(np.abs(pred - data)) < 0.01 * np.max(np.abs(data))
    assert np.sqrt(np.mean((pred - data) ** 2)) < 1e-3  # m/s


def test_shared_nuisance_is_one_phase_and_one_offset_per_channel_for_all_records():
    """One rig, one encoder, the same probes: shared nuisance adds one phase and one offset per
    channel, and every record reads the same columns."""
    import valveid
    from valveid.identification.problem import Problem
    from valveid.pipeline.demo import demo_dataset_dir

    records = [valveid.read_record(p) for p in sorted(demo_dataset_dir().glob("rec_*.csv"))[:3]]
    shared = Problem(
        records,
        valveid.Valvetrain.default(),
        free=["alpha"],
        nuisance={"phase": True, "offset": True, "shared": True},
    )
    assert shared.names == [
        "alpha",
        "offset_valve_lift_mm_shared",
        "offset_tappet_disp_mm_shared",
        "phase_shared",
    ]
    assert all(shared.nuisance_columns(i) == shared.nuisance_columns(0) for i in range(3))
    separate = Problem(records, valveid.Valvetrain.default(), free=["alpha"], nuisance=True)
    assert len(separate.names) == 1 + 3 * 3
    rebuilt = Problem.from_dict(shared.to_dict())
    assert rebuilt.names == shared.names


def wald_problem(vt):
    """A problem at 2400 and 3000 camshaft rpm, its truth and the Wald standard errors there."""
    problem = Problem([synthetic(vt, 2400.0), synthetic(vt, 3000.0)], vt, noise=NOISE)
    theta = truth_theta(problem)
    _, jac = problem.jacobian(theta)
    return problem, theta, np.sqrt(np.diag(np.linalg.pinv(jac.T @ jac)))


def posterior_like(problem, theta, se, n, rng):
    """Sets around ``theta``: normal within the standard errors, log-uniform over the box where
    the records do not identify a parameter (its error wider than the box)."""
    from valveid.identification.scales import Scales

    lo, hi = problem.bounds[:, 0], problem.bounds[:, 1]
    scales = Scales(problem.scales.kinds)
    box = scales.box(problem.bounds)
    wide = se > hi - lo
    u = scales.to_internal(np.clip(theta + se * rng.standard_normal((n, problem.k)), lo, hi))
    u[:, wide] = rng.uniform(box[wide, 0], box[wide, 1], (n, int(wide.sum())))
    return scales.to_physical(u)


def test_sampling_problem_predicts_start_states_that_settle_sooner_and_agree_with_cold_starts(
    default_vt, revolutions
):
    """The sampler's start states (the periodic state at the estimate, or the quadratic model
    of it given standard errors) save revolutions on posterior-like sets, are a pure function
    of the set, and leave the likelihood where cold starts put it."""
    from valveid.identification.problem import SAMPLE_SETTINGS
    from valveid.identification.scales import Scales

    problem, theta, se = wald_problem(default_vt)
    warm = problem.for_sampling(theta, se)
    assert warm.settings == SAMPLE_SETTINGS and warm.names == problem.names
    constant = problem.for_sampling(theta)
    cold = problem._replace(settings=SAMPLE_SETTINGS)
    batch = posterior_like(problem, theta, se, 16, np.random.default_rng(5))
    u = Scales(problem.scales.kinds).to_internal(batch)
    again = problem.for_sampling(theta, se)
    for speed in problem.speeds:  # a pure function of the set: the same start states each time
        np.testing.assert_array_equal(warm._starts.states(speed, u), again._starts.states(speed, u))
    ll, revs = {}, {}
    for name, prob in (("cold", cold), ("constant", constant), ("model", warm)):
        revolutions.clear()
        ll[name] = prob.log_likelihood(batch)
        revs[name] = sum(revolutions)
    # the same periodic state within the settling tolerance: the log-likelihoods agree far
    # inside the posterior's scale (a 1-sigma step changes them by 0.5)
    gaps = {n: float(np.max(np.abs(ll[n] - ll["cold"]))) for n in ("constant", "model")}
    print(f"\nrevolutions {revs}; max |dlogL| against cold starts {gaps}")
    assert max(gaps.values()) < 0.02, gaps
    assert revs["constant"] < 0.8 * revs["cold"], revs
    assert revs["model"] < 0.85 * revs["constant"], revs


def test_start_states_refitted_to_the_walkers_settle_sooner_and_depend_on_them_alone(
    default_vt, revolutions
):
    """Refitted to a cloud of walkers (:meth:`Problem.adapt`), the start states save
    revolutions on other sets from the same cloud against the node model, leave the
    likelihood where cold starts put it, depend on the last cloud alone (not on an earlier
    refit) and not on a set's batch; a problem not set up for sampling is not changed."""
    from valveid.identification.problem import SAMPLE_SETTINGS
    from valveid.identification.warm_start import QuadraticStart

    problem, theta, se = wald_problem(default_vt)
    rng = np.random.default_rng(8)
    walkers, other, batch = (posterior_like(problem, theta, se, n, rng) for n in (64, 64, 16))
    node = problem.for_sampling(theta, se)
    refit = problem.for_sampling(theta, se)
    refit.adapt(walkers)
    assert all(isinstance(v, QuadraticStart) for v in refit._starts.speeds.values())
    again = problem.for_sampling(theta, se)
    again.adapt(other)
    again.adapt(walkers)
    cold = problem._replace(settings=SAMPLE_SETTINGS)
    ll, revs = {}, {}
    for name, prob in (("cold", cold), ("node", node), ("refit", refit), ("again", again)):
        revolutions.clear()
        ll[name] = prob.log_likelihood(batch)
        revs[name] = sum(revolutions)
    print(f"\nrevolutions {revs}")
    assert float(np.max(np.abs(ll["refit"] - ll["cold"]))) < 0.02
    assert revs["refit"] < 0.9 * revs["node"], revs
    np.testing.assert_array_equal(ll["again"], ll["refit"])
    alone = np.array([refit.log_likelihood(row[None, :])[0] for row in batch[:3]])
    np.testing.assert_array_equal(alone, ll["refit"][:3])
    problem.adapt(walkers)
    assert problem._starts is None


@pytest.mark.parametrize(("a", "b"), [("alpha", "tappet_ke"), ("beta", "tappet_ct")])
def test_exact_product_pairs_are_degenerate_and_refused(default_vt, a, b):
    """Doubling one of a declared pair and halving the other leaves every state of a settled
    revolution unchanged to rounding (the pair really enters only as its product), and a
    problem freeing both is refused with both names in the message."""
    from valveid.errors import ParameterError
    from valveid.io.records import make_record

    p = default_vt.parameters
    base = default_vt.simulate(3000.0, step_deg=1.0).frame
    swapped = default_vt.simulate(3000.0, params={a: 0.5 * p[a], b: 2.0 * p[b]}, step_deg=1.0).frame
    for column in ("valve_lift_mm", "tappet_disp_mm", "force_cam_N"):
        np.testing.assert_allclose(swapped[column], base[column], rtol=1e-9, atol=1e-12)
    changed = default_vt.simulate(3000.0, params={a: 0.5 * p[a]}, step_deg=1.0).frame
    assert np.max(np.abs(changed["tappet_disp_mm"] - base["tappet_disp_mm"])) > 1e-3
    rec = make_record(base["cam_angle_deg"], 3000.0, {"tappet_disp_mm": base["tappet_disp_mm"]})
    with pytest.raises(ParameterError, match=f"'{a}' and '{b}'"):
        Problem([rec], default_vt, free=[a, b], noise={"tappet_disp_mm": 0.001})


def test_a_sets_likelihood_does_not_depend_on_its_batch(default_vt):
    """The sampler's likelihood of a set is the same, bit for bit, alone or among others: the
    predicted start states are summed elementwise, never by a product whose rounding depends
    on the number of rows."""
    problem = Problem([synthetic(default_vt, 2400.0)], default_vt, noise=NOISE)
    theta = truth_theta(problem)
    _, jac = problem.jacobian(theta)
    warm = problem.for_sampling(theta, np.sqrt(np.diag(np.linalg.pinv(jac.T @ jac))))
    rng = np.random.default_rng(9)
    lo, hi = problem.bounds[:, 0], problem.bounds[:, 1]
    batch = np.clip(theta * (1 + 0.01 * rng.standard_normal((9, problem.k))), lo, hi)
    together = warm.log_likelihood(batch)
    alone = np.array([warm.log_likelihood(row[None, :])[0] for row in batch[:3]])
    np.testing.assert_array_equal(alone, together[:3])
    np.testing.assert_array_equal(warm.log_likelihood(batch[:5]), together[:5])


def test_start_states_keep_an_estimate_that_settles_only_loosely(problem, monkeypatch):
    """Where the estimate's solve does not reach the nodes' tolerance (a slowly settling
    lash adjuster), its state still starts every set, as before the model; the nodes, which
    must settle, are left out, and no speed falls back to the static equilibrium."""
    from valveid.dynamics.solvers.compiled import NOT_SETTLED

    original = ForwardModel.solve_vectors

    def loose(self, *args, **kwargs):
        out = original(self, *args, **kwargs)
        return (out[0], np.full_like(out[1], NOT_SETTLED), *out[2:])

    monkeypatch.setattr(ForwardModel, "solve_vectors", loose)
    theta = truth_theta(problem)
    warm = problem.for_sampling(theta, np.full(problem.k, 0.01))
    assert sorted(warm._starts.speeds) == problem.speeds
    for model in warm._starts.speeds.values():
        assert np.all(np.isfinite(model.state)) and np.any(model.state)
        assert not np.any(model.slope) and not np.any(model.curvature)
