"""Solver robustness across the whole prior box: every set ends, none hangs, none raises.

Parameter sets are drawn uniformly over the identification box (the registry's fit bounds of
the damping coefficients and the tappet blend coefficients; contact stiffnesses log-uniform
over 0.3x to 3x their default; spring preload 150 to 600 N) with a seeded generator, and
solved in batches with :meth:`ForwardModel.solve_vectors` under a step cap at camshaft speeds
from 500 to 4500 rev/min. Each set must come back with a status code of
:mod:`valveid.dynamics.solvers.compiled` (finite states where it says OK), under a step cap
that ends a hopeless solve in MAX_STEPS rather than a hang (the wall time is printed, not
asserted: the machines are shared). The failure rate (MAX_STEPS, STEP_UNDERFLOW, NONFINITE)
is printed.
The MCMC target must answer ``-inf``, never raise, for every kind of failed solve.

The default run draws 360 sets; ``pytest -m slow`` runs the 2,700-set study.
"""

from __future__ import annotations

import collections
import math
import time

import numpy as np
import pytest

from valveid.dynamics.simulate import SolverSettings
from valveid.dynamics.solvers import compiled
from valveid.errors import ValveidError
from valveid.parameters import REGISTRY

UNIFORM = ("alpha", "beta", "c_cam", "c_tappet", "c_valve", "c_seat")
LOG_STIFFNESS = ("k_cam", "k_valve", "k_tappet")
PRELOAD_N = (150.0, 600.0)
SPEEDS = (500.0, 1000.0, 1500.0, 2000.0, 2500.0, 3000.0, 3500.0, 4000.0, 4500.0)
#: Step cap per revolution: a stiff corner of the box fails in well under a second.
CAP = SolverSettings(max_steps=20_000)
STATUS_NAMES = {
    compiled.OK: "OK",
    compiled.NOT_SETTLED: "NOT_SETTLED",
    compiled.MAX_STEPS: "MAX_STEPS",
    compiled.STEP_UNDERFLOW: "STEP_UNDERFLOW",
    compiled.NONFINITE: "NONFINITE",
}
USABLE = (compiled.OK, compiled.NOT_SETTLED)


def draw_sets(base: dict[str, float], n: int, rng: np.random.Generator) -> list[dict[str, float]]:
    """``n`` parameter sets uniform over the prior box described in the module docstring."""
    sets = []
    for _ in range(n):
        p = {}
        for name in UNIFORM:
            lo, hi = REGISTRY[name].fit_bounds
            p[name] = float(rng.uniform(lo, hi))
        for name in LOG_STIFFNESS:
            p[name] = float(base[name] * math.exp(rng.uniform(math.log(0.3), math.log(3.0))))
        p["spring_preload"] = float(rng.uniform(*PRELOAD_N))
        sets.append(p)
    return sets


def run_study(vt, n_sets: int, batch: int, seed: int, settings: SolverSettings = CAP) -> dict:
    """Solve ``n_sets`` drawn sets in batches, cycling through :data:`SPEEDS`."""
    fm = vt.forward_model
    rng = np.random.default_rng(seed)
    angles = vt.output_angles_rad(None, 1.0)
    counts: collections.Counter = collections.Counter()
    by_speed: dict[float, collections.Counter] = collections.defaultdict(collections.Counter)
    walls = []
    done = 0
    k = 0
    while done < n_sets:
        speed = SPEEDS[k % len(SPEEDS)]
        k += 1
        sets = draw_sets(fm.params, min(batch, n_sets - done), rng)
        pvecs, refused = [], 0
        for s in sets:
            try:
                pvecs.append(fm.vector(fm.resolve(s), speed))
            except ValveidError:  # a set without static equilibrium: refused, counted
                refused += 1
        counts["refused"] += refused
        t0 = time.perf_counter()
        states, status, revs = fm.solve_vectors(
            speed, np.array(pvecs), angle_rad=angles, settings=settings
        )
        walls.append(time.perf_counter() - t0)
        assert status.shape == (len(pvecs),) and states.shape[0] == len(pvecs)
        for st, y, rv in zip(status.tolist(), states, revs.tolist(), strict=True):
            assert st in STATUS_NAMES, f"unknown status {st}"
            if st == compiled.OK:
                assert np.all(np.isfinite(y)), "OK with non-finite states"
                assert 1 <= rv <= settings.max_revs
            counts[STATUS_NAMES[st]] += 1
            by_speed[speed][STATUS_NAMES[st]] += 1
        done += len(sets)
    failed = sum(counts[STATUS_NAMES[s]] for s in STATUS_NAMES if s not in USABLE)
    return {
        "n": n_sets,
        "counts": dict(counts),
        "failed": failed + counts["refused"],
        "rate": (failed + counts["refused"]) / n_sets,
        "wall_s": float(np.sum(walls)),
        "max_batch_s": float(np.max(walls)),
        "by_speed": {s: dict(c) for s, c in sorted(by_speed.items())},
    }


def _report(label: str, study: dict) -> None:
    print(
        f"\n{label}: {study['failed']} of {study['n']} sets failed "
        f"({100 * study['rate']:.1f} %), statuses {study['counts']}; solve wall time "
        f"{study['wall_s']:.1f} s (slowest batch {study['max_batch_s']:.1f} s)"
    )
    for speed, c in study["by_speed"].items():
        print(f"  camshaft {speed:.0f} rev/min: {c}")


def test_every_set_ends_with_a_status(default_vt):
    study = run_study(default_vt, n_sets=360, batch=40, seed=11)
    _report("solver robustness (default run)", study)
    assert study["rate"] < 0.5, "most of the prior box fails to solve"
    for speed, counts in study["by_speed"].items():
        assert counts.get("OK", 0) > 0, f"no set of the box solves at {speed} rpm"


@pytest.mark.slow
@pytest.mark.parametrize("which", ["simulator tolerances, 20k-step cap", "FIT_SETTINGS"])
def test_robustness_study_over_the_prior_box(default_vt, which):
    from valveid.identification.problem import FIT_SETTINGS

    settings = FIT_SETTINGS if which == "FIT_SETTINGS" else CAP
    t0 = time.perf_counter()
    study = run_study(default_vt, n_sets=2700, batch=60, seed=12, settings=settings)
    _report(f"solver robustness study, {which} ({time.perf_counter() - t0:.0f} s in all)", study)
    assert study["rate"] < 0.5, "most of the prior box fails to solve"


def test_step_cap_turns_a_hopeless_solve_into_a_status(default_vt):
    """A tiny step cap ends the default set in MAX_STEPS, not a loop; the same set under the
    default cap settles (so the cap, not the parameters, ended it)."""
    fm = default_vt.forward_model
    pvec = fm.vector(fm.params, 3000.0)[None, :]
    angles = default_vt.output_angles_rad(None, 2)
    capped = fm.solve_vectors(3000.0, pvec, angle_rad=angles, settings=SolverSettings(max_steps=10))
    assert capped[1].tolist() == [compiled.MAX_STEPS]
    free = fm.solve_vectors(3000.0, pvec, angle_rad=angles, settings=SolverSettings())
    assert free[1].tolist() == [compiled.OK]


# --------------------------------------------------------------------------------------------
# the MCMC target
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def problem(default_vt):
    from valveid.identification.problem import Problem
    from valveid.io.records import make_record

    res = default_vt.simulate(2000.0, angles_deg=np.arange(-90.0, 90.0, 3.0))
    rec = make_record(
        res.frame["cam_angle_deg"], 2000.0, {"valve_lift_mm": res.frame["valve_lift_mm"]}
    )
    return Problem(
        [rec], default_vt, free=["alpha", "beta", "c_cam"], noise={"valve_lift_mm": 0.003}
    )


@pytest.mark.parametrize("code", [compiled.MAX_STEPS, compiled.STEP_UNDERFLOW, compiled.NONFINITE])
def test_log_posterior_is_minus_inf_for_failed_solves(problem, monkeypatch, code):
    real = compiled.solve_periodic_batch

    def failing(starts, pvecs, *args):
        status, revs, extra = real(starts, pvecs, *args)
        # the arguments end with: out, out_cols, y_end, evlog, evn, hyds
        out, y_end = args[-6], args[-4]
        # every other set of the batch fails with this code, and so does every set of the
        # Problem's retry with its fallback settings (MAX_STEPS and STEP_UNDERFLOW)
        bad = slice(1, None, 2) if pvecs.shape[0] == 4 else slice(None)
        out[bad] = np.nan
        y_end[bad] = np.nan
        status[bad] = code
        return status, revs, extra

    monkeypatch.setattr(compiled, "solve_periodic_batch", failing)
    theta = np.repeat(problem.default_theta()[None, :], 4, axis=0)
    failures = problem.failures
    lp = problem.log_posterior(theta)
    assert lp.shape == (4,)
    assert np.all(np.isfinite(lp[0::2])) and np.all(lp[1::2] == -np.inf)
    assert not np.any(np.isnan(lp))
    assert problem.failures - failures == 2


def test_log_posterior_is_minus_inf_outside_the_box_and_for_nan(problem):
    theta = np.repeat(problem.default_theta()[None, :], 4, axis=0)
    theta[0, 0] = np.nan
    theta[1, 0] = problem.bounds[0, 1] + 1.0
    theta[2, 1] = -np.inf
    lp = problem.log_posterior(theta)
    assert lp[:3].tolist() == [-np.inf] * 3 and np.isfinite(lp[3])


def test_log_posterior_is_minus_inf_when_the_vector_cannot_be_built(problem, monkeypatch):
    """A parameter combination without static equilibrium (the vector raises) is a failure."""
    fm = problem._fm
    real = fm.vector
    calls = collections.Counter()

    def vector(values, speed):
        calls["n"] += 1
        if calls["n"] == 3:  # the second set of the batch (the first call is the base vector)
            raise ValueError("no static equilibrium (simulated)")
        return real(values, speed)

    monkeypatch.setattr(fm, "vector", vector)
    lp = problem.log_posterior(np.repeat(problem.default_theta()[None, :], 3, axis=0))
    assert np.isfinite(lp[0]) and lp[1] == -np.inf and np.isfinite(lp[2])


def test_log_posterior_survives_a_real_failure_in_the_box_corner(problem):
    """Extreme corners of the box, solved for real: finite or -inf, never nan or an error."""
    lo, hi = problem.bounds[:, 0], problem.bounds[:, 1]
    corners = np.array(
        [[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])]
    )
    lp = problem.log_posterior(corners)
    assert lp.shape == (8,) and not np.any(np.isnan(lp))
    assert np.all(np.isfinite(lp) | (lp == -np.inf))
