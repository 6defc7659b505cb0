"""Scale-out: batches of fits and sweeps give the same numbers on every executor.

A serial loop, a local process pool of 2 and a real local Dask cluster of 2 worker processes
must write identical fit results (every number of the JSON), because each group's seed comes
from the base seed and its name and each worker builds its own problem from the files.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from valveid.errors import ConfigError, MissingFileError
from valveid.scaleout import (
    fit_many,
    group_records,
    job_seed,
    make_executor,
    predict_sweep_many,
)

ALPHAS = {"engineA": 0.6, "engineB": 0.75, "engineC": 0.9}


@pytest.fixture(scope="module")
def records(tmp_path_factory, default_vt) -> Path:
    """Three engines, one record each (2 deg, 1500 rev/min), in subfolders."""
    from valveid.io.records import make_record, write_record

    root = tmp_path_factory.mktemp("scaleout") / "records"
    rng = np.random.default_rng(3)
    for i, (engine, alpha) in enumerate(ALPHAS.items()):
        res = default_vt.simulate(1500.0 + 250.0 * i, params={"alpha": alpha}, step_deg=2.0)
        lift = res.frame["valve_lift_mm"].to_numpy() + rng.normal(0, 0.003, len(res.frame))
        rec = make_record(
            res.frame["cam_angle_deg"],
            res.cam_rpm,
            {"valve_lift_mm": lift},
            {"engine": engine, "cylinder": 1 + i % 2},
        )
        (root / engine).mkdir(parents=True)
        write_record(root / engine / "rec.csv", rec)
    return root


def _numbers(path: Path) -> dict:
    d = json.loads(path.read_text())
    d.pop("version", None)
    return d


def test_group_records_by_subfolder_and_metadata(records):
    by_folder = group_records(records)
    assert list(by_folder) == sorted(ALPHAS)
    assert all(len(v) == 1 and v[0].is_file() for v in by_folder.values())
    by_meta = group_records(records, by="metadata:engine")
    assert by_meta == by_folder
    by_cyl = group_records(records, by="metadata:cylinder")
    assert {k: len(v) for k, v in by_cyl.items()} == {"1": 2, "2": 1}
    with pytest.raises(ConfigError, match="no metadata key 'bank'"):
        group_records(records, by="metadata:bank")
    with pytest.raises(ConfigError, match="unknown grouping"):
        group_records(records, by="folder")
    with pytest.raises(MissingFileError):
        group_records(records / "nope")


def test_job_seed_depends_on_base_seed_and_name_only():
    seeds = [job_seed(7, n) for n in ("a", "b", "c")]
    assert seeds == [job_seed(7, n) for n in ("a", "b", "c")]
    assert len(set(seeds)) == 3 and job_seed(8, "a") != seeds[0]
    with pytest.raises(ConfigError):
        job_seed(-1, "a")


@pytest.mark.parametrize("kind", ["process", "dask"])
def test_fit_results_do_not_depend_on_the_executor(records, tmp_path, kind):
    if kind == "dask":
        pytest.importorskip("dask.distributed")
    groups = group_records(records)
    options = dict(free=["alpha", "beta"], starts=2, rng=11)
    serial = fit_many(
        groups, out_dir=tmp_path / "serial", executor=make_executor("serial"), **options
    )
    with make_executor(kind, workers=2) as ex:
        # reversed order: results must not depend on the order of the jobs either
        other = fit_many(
            dict(reversed(list(groups.items()))), out_dir=tmp_path / kind, executor=ex, **options
        )
    assert all(r.error is None and r.success for r in serial), [r.error for r in serial]
    by_name = {r.name: r for r in other}
    for r in serial:
        o = by_name[r.name]
        assert o.seed == r.seed == job_seed(11, r.name)
        assert o.values == r.values and o.chi_square == r.chi_square
        assert _numbers(o.path) == _numbers(r.path)
    for r in serial:  # the fits found each engine's alpha
        assert abs(r.values["alpha"] - ALPHAS[r.name]) < 0.05
    index = json.loads((tmp_path / "serial" / "fit_many.json").read_text())
    assert [g["name"] for g in index["groups"]] == sorted(ALPHAS)


def test_a_bad_group_does_not_stop_the_others(records, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("cam_angle_deg,valve_lift_mm\n0,1\n")
    groups = {"good": [records / "engineA" / "rec.csv"], "bad": [bad]}
    out = fit_many(
        groups,
        out_dir=tmp_path / "out",
        free=["alpha"],
        starts=1,
        rng=0,
        executor=make_executor("serial"),
    )
    good, broken = out
    assert good.error is None and good.path.is_file()
    assert broken.error.startswith("InputFileError") and str(bad) in broken.error
    assert not broken.path.exists()


def test_fit_many_refuses_bad_batches(tmp_path):
    with pytest.raises(ConfigError, match="at least one group"):
        fit_many([], out_dir=tmp_path)
    with pytest.raises(ConfigError, match="no record files"):
        fit_many({"a": []}, out_dir=tmp_path)
    with pytest.raises(ConfigError, match="both give the output name"):
        fit_many({"a b": ["x.csv"], "a_b": ["y.csv"]}, out_dir=tmp_path)
    for name in ("fit_many", "FIT_MANY", "fit many"):  # its file would be the index
        with pytest.raises(ConfigError, match="fit_many.json, the index"):
            fit_many({name: ["x.csv"], "eng2": ["y.csv"]}, out_dir=tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_make_executor_options():
    with pytest.raises(ConfigError, match="unknown executor kind"):
        make_executor("threads")
    with pytest.raises(ConfigError, match="workers must be"):
        make_executor("process", workers=0)
    with make_executor("serial") as ex:
        assert list(ex.map(pow, [2, 3], [3, 2])) == [8, 9]
        with pytest.raises(ZeroDivisionError):
            ex.submit(divmod, 1, 0).result()
    with pytest.raises(ConfigError, match="closed"):
        ex.submit(abs, 1)


def test_missing_dask_gives_the_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    with pytest.raises(ConfigError, match=r"pip install valveid\[dask\]"):
        make_executor("dask", workers=1)


def test_unreachable_scheduler_is_a_config_error():
    pytest.importorskip("dask.distributed")
    with pytest.raises(ConfigError, match="cannot reach the Dask scheduler"):
        make_executor(scheduler="tcp://127.0.0.1:9", connect_timeout_s=1.0)
    with pytest.raises(ConfigError, match="not both"):
        make_executor(scheduler="tcp://127.0.0.1:9", workers=2)


def test_chunked_sweep_equals_predict_sweep(records, tmp_path):
    """One posterior split into draw chunks gives predict_sweep's table and speeds exactly."""
    from valveid.identification.posterior import Posterior
    from valveid.identification.predict import predict_sweep
    from valveid.pipeline import sample

    fit = fit_many(
        {"engineA": [records / "engineA" / "rec.csv"]},
        out_dir=tmp_path,
        free=["alpha", "beta"],
        starts=1,
        rng=0,
        executor=make_executor("serial"),
    )[0]
    post_path = tmp_path / "post.h5"
    sample(fit.path, post_path, walkers=4, max_steps=12, check_every=6, rng=2)
    speeds = [2500.0, 3500.0, 4500.0]
    with make_executor("serial") as ex:
        chunked = predict_sweep_many(
            [post_path], speeds, draws=5, rng=4, chunks=2, executor=ex, out_dir=tmp_path / "sweeps"
        )[0]
    post = Posterior.load(post_path)
    problem = post.problem()
    table, no_follow = predict_sweep(
        problem.valvetrain, post.names, post.draws(5, rng=4), speeds, fixed=problem.fixed
    )
    assert chunked.draws == 5
    assert chunked.table.equals(table) and chunked.to_pandas().equals(table)
    assert np.array_equal(chunked.no_follow.lower, no_follow.lower)
    assert np.array_equal(chunked.no_follow.upper, no_follow.upper)
    assert (tmp_path / "sweeps" / "post_sweep.csv").is_file()
