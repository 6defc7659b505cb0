"""ArviZ export: emcee (steps, walkers, k) -> (chain, draw) and a netCDF round trip."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from valveid.errors import ConfigError

with warnings.catch_warnings():
    warnings.simplefilter("ignore", FutureWarning)  # ArviZ 0.x announces its refactor
    pytest.importorskip("arviz")

from valveid.io.arviz_export import read_netcdf, to_inference_data, write_netcdf  # noqa: E402

STEPS, WALKERS, K, POINTS = 30, 6, 3, 12
NAMES = ["k_valve_spring", "c_valve", "lash_mm"]


@pytest.fixture
def fake():
    rng = np.random.default_rng(42)
    chain = rng.normal(size=(STEPS, WALKERS, K)) + np.arange(K)
    log_prob = rng.normal(size=(STEPS, WALKERS))
    predictive = {"valve_lift_mm": rng.normal(size=(10, WALKERS, POINTS))}
    observed = {"valve_lift_mm": rng.normal(size=POINTS)}
    return chain, log_prob, predictive, observed


def test_netcdf_round_trip(fake, tmp_path):
    chain, log_prob, predictive, observed = fake
    angles = np.arange(POINTS) * 30.0
    obj = to_inference_data(
        chain,
        NAMES,
        log_prob,
        posterior_predictive=predictive,
        observed=observed,
        coords={"valve_lift_mm_point": angles},
        attrs={"valveid_version": "0.1.0"},
    )
    path = write_netcdf(obj, tmp_path / "posterior.nc")
    assert path.exists() and not list(tmp_path.glob(".*.tmp"))
    back = read_netcdf(path)
    post = back["posterior"]
    assert sorted(post.data_vars) == sorted(NAMES)
    for j, name in enumerate(NAMES):
        assert post[name].dims == ("chain", "draw")
        assert post[name].shape == (WALKERS, STEPS)
        np.testing.assert_array_equal(post[name].values, chain[:, :, j].T)
    np.testing.assert_array_equal(back["sample_stats"]["lp"].values, log_prob.T)
    pp = back["posterior_predictive"]["valve_lift_mm"]
    assert pp.shape == (WALKERS, 10, POINTS)
    np.testing.assert_array_equal(pp.values[2, 4], predictive["valve_lift_mm"][4, 2])
    obs = back["observed_data"]["valve_lift_mm"]
    np.testing.assert_array_equal(obs["valve_lift_mm_point"].values, angles)
    for group in ("posterior", "sample_stats", "posterior_predictive", "observed_data"):
        assert back[group].attrs["valveid_version"] == "0.1.0"


def test_overwrites_atomically(fake, tmp_path):
    chain, log_prob, *_ = fake
    path = tmp_path / "p.nc"
    write_netcdf(to_inference_data(chain, NAMES, log_prob), path)
    write_netcdf(to_inference_data(chain[:8], NAMES, log_prob[:8]), path)
    assert read_netcdf(path)["posterior"][NAMES[0]].shape == (WALKERS, 8)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"names": NAMES[:2]}, "2 names for 3 parameters"),
        ({"log_prob": np.zeros((STEPS, WALKERS + 1))}, "log_prob has shape"),
        ({"posterior_predictive": {"y": np.zeros((4, WALKERS + 1, 3))}}, "walkers"),
        ({"observed": {"y": np.zeros((2, 2))}}, "expected \\(n_points,\\)"),
    ],
)
def test_shape_errors(fake, kwargs, match):
    chain, log_prob, *_ = fake
    args = {"names": NAMES, "log_prob": log_prob, **kwargs}
    with pytest.raises(ConfigError, match=match):
        to_inference_data(chain, args.pop("names"), args.pop("log_prob"), **args)


def test_from_posterior_unflattens_emcee_order(fake, tmp_path):
    from types import SimpleNamespace

    from valveid.io.arviz_export import from_posterior

    chain, log_prob, *_ = fake
    post = SimpleNamespace(
        names=tuple(NAMES),
        walkers=WALKERS,
        samples=chain.reshape(-1, K),  # Posterior's flat (steps * walkers, k)
        log_prob=log_prob.reshape(-1),
        path=tmp_path / "posterior.h5",
        burn_in=10,
        thin=2,
        converged=True,
        seed=None,
    )
    back = read_netcdf(write_netcdf(from_posterior(post), tmp_path / "p.nc"))
    np.testing.assert_array_equal(back["posterior"][NAMES[1]].values, chain[:, :, 1].T)
    attrs = back["posterior"].attrs
    assert attrs["valveid_burn_in"] == 10 and attrs["valveid_converged"] == 1
    assert attrs["valveid_path"].endswith("posterior.h5")
