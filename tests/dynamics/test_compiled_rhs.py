"""The compiled right-hand side is the plain-Python one, and numba's cache never hides an edit.

:mod:`valveid.dynamics.model` is written once in plain Python and compiled by numba into
:mod:`valveid.dynamics.solvers.compiled`. The compiled functions are compared here with the
same source run as Python, at random states (contacts open and closed, the valve off and on its
seat) and cam angles between the table's knots, for the paper's two-mass spring, a richer chain
and the hydraulic lash adjuster. numba's cache stamps only ``compiled.py``;
:mod:`valveid.dynamics.numba_cache` must renew it when ``model.py`` changes, which is checked
on a copy of the package in a subprocess: an edit to ``model.py`` under a warm cache must show
in the compiled result.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import valveid
from valveid.dynamics import model as m
from valveid.dynamics.numba_cache import inlined_sources
from valveid.dynamics.simulate import ForwardModel
from valveid.dynamics.solvers import compiled

N_STATES = 400


@pytest.fixture(
    scope="module",
    params=[(2, "paper"), (5, "paper"), (2, "hydraulic")],
    ids=["two-mass", "five-mass", "hydraulic-lash-adjuster"],
)
def forward(request, default_vt, hydraulic_vt) -> ForwardModel:
    masses, variant = request.param
    base = (hydraulic_vt if variant == "hydraulic" else default_vt).forward_model
    return ForwardModel(
        base.kinematics,
        base.cam,
        base.geometry,
        base.params,
        base.theta_start,
        spring_masses=masses,
        hla_variant=variant,
    )


def random_states(fm: ForwardModel, cam_rpm: float, seed: int):
    """Times at cam angles strictly between the table's knots, and states scattered about the
    train's kinematic position there (follower angle and valve lift from the contact search):
    tens of micrometres and a few milliradians off it, so contacts are open and closed,
    velocities of metres per second."""
    rng = np.random.default_rng(seed)
    p = fm.vector(fm.resolve({}), cam_rpm)
    knot = rng.integers(0, fm.tab.shape[0], N_STATES)
    theta = p[m.GRID0] + (knot + rng.uniform(0.05, 0.95, N_STATES)) * p[m.DGRID]
    t = np.mod(theta - p[m.THETA0], 2 * np.pi) / p[m.OMEGA]
    kin = fm.kinematics
    period = (kin.cam_angle_rad[0], 2 * np.pi)
    at = np.mod(theta - period[0], period[1]) + period[0]
    phi = np.interp(at, kin.cam_angle_rad, kin.contact.follower_angle_rad, period=period[1])
    lift = np.interp(at, kin.cam_angle_rad, kin.valve_lift_m, period=period[1])
    nq = fm.n_state // 2
    y = np.zeros((N_STATES, fm.n_state))
    y[:, :nq] = rng.normal(0.0, 3e-5, (N_STATES, nq))
    y[:, 0] += lift
    y[:, 3] = phi + rng.normal(0.0, 2e-3, N_STATES)
    y[:, nq:] = rng.normal(0.0, 2.0, (N_STATES, nq))
    if fm.hla_variant == "hydraulic":  # chamber gauge pressure and check-valve opening
        y[:, nq - 1] = fm.params["hla_supply_pressure"] * rng.uniform(0.0, 5.0, N_STATES)
        y[:, -1] = rng.uniform(0.0, 1.0, N_STATES)
    return t, y, p


@pytest.mark.parametrize("cam_rpm", [700.0, 3100.0])
def test_compiled_rhs_is_the_python_rhs(forward, cam_rpm):
    """``rhs_compiled`` and ``along`` agree with ``model.rhs`` / ``model.rhs_into`` run as
    Python to 1e-12 of each component's scale, states and forces alike; the states cover open
    and closed contacts, so both branches of the contact law are compared (with the hydraulic
    lash adjuster also chamber pressures up to five times the supply, the check valve shut to
    open)."""
    t, y, p = random_states(forward, cam_rpm, seed=int(cam_rpm) + forward.n_state)
    tab, hyd = forward.tab, m.hydraulic_block(p)
    u = (p[m.THETA0] + p[m.OMEGA] * t - p[m.GRID0]) / p[m.DGRID]
    assert np.all(np.abs(u - np.round(u)) > 0.01)  # off the knots
    nf = m.n_force(p)
    python_dydt = np.empty_like(y)
    python_f = np.empty((t.size, nf))
    for j in range(t.size):
        m.rhs_into(t[j], y[j], p, tab, python_f[j], python_dydt[j], True, hyd)
    compiled_f, compiled_dydt = compiled.along(t, y, p, tab, hyd)
    single = np.array([compiled.rhs_compiled(t[j], y[j], p, tab, hyd) for j in range(t.size)])
    scale = np.max(np.abs(python_dydt), axis=0) + 1e-300
    for got in (compiled_dydt, single):
        assert np.all(np.abs(got - python_dydt) <= 1e-12 * scale)
    fscale = np.max(np.abs(python_f), axis=0) + 1e-300
    assert np.all(np.abs(compiled_f - python_f) <= 1e-12 * fscale)
    for col in (m.F_CAM, m.F_VALVE, m.F_SEAT):
        carried = python_f[:, col] > 0.0
        assert 0.05 < carried.mean() < 0.95, col  # both branches of the contact law


def test_the_guard_hashes_every_module_the_compiled_code_calls():
    """The modules the guard finds by walking the compiled functions' calls are compiled.py and
    every valveid module whose source defines a ``register_jitable`` function (found here by
    reading the sources): today model.py, the right-hand side."""
    from numba.core.registry import CPUDispatcher

    package = Path(valveid.__file__).parent
    cached = [v for v in vars(compiled).values() if isinstance(v, CPUDispatcher)]
    found = {p.relative_to(package).as_posix() for p in inlined_sources(cached)}
    jitable = {
        p.relative_to(package).as_posix()
        for p in package.rglob("*.py")
        if "@register_jitable" in p.read_text()
    }
    assert "dynamics/model.py" in jitable
    assert found == jitable | {"dynamics/solvers/compiled.py"}


PROBE = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import valveid
    from valveid.dynamics import model as m
    from valveid.dynamics.solvers import compiled

    fm = valveid.Valvetrain.default().forward_model
    p = fm.vector(fm.resolve({}), 1500.0)
    tab = fm.tab
    y = np.zeros(fm.n_state)  # the static state on the base circle: the valve on its seat
    out = compiled.rhs_compiled(0.0, y, p, tab)
    assert m.rhs_into  # plain Python here, numba-compiled inside rhs_compiled
    print(json.dumps({
        "file": valveid.__file__,
        "compiled": out.tolist(),
        "python": m.rhs(0.0, y, p, tab).tolist(),
        "hits": sum(compiled.rhs_compiled.stats.cache_hits.values()),
    }))
    """
)


def _probe(tree: Path, cache: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_CACHE_DIR": str(cache)}
    env.pop("NUMBA_DISABLE_JIT", None)
    done = subprocess.run(
        [sys.executable, "-c", PROBE], cwd=tree, env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_an_edit_to_the_model_renews_a_warm_cache(tmp_path):
    """On a copy of valveid with its own NUMBA_CACHE_DIR: the second run loads the compiled
    right-hand side from the cache (so the cache is in play); after the seat force in model.py
    is doubled, the compiled result doubles with it and equals the edited Python one."""
    tree = tmp_path / "tree"
    shutil.copytree(
        Path(valveid.__file__).parent,
        tree / "valveid",
        ignore=shutil.ignore_patterns("__pycache__"),
    )
    cache = tmp_path / "numba-cache"
    first = _probe(tree, cache)
    assert Path(first["file"]).is_relative_to(tree)
    second = _probe(tree, cache)
    assert second["hits"] >= 1 and first["hits"] == 0
    assert second["compiled"] == first["compiled"] == first["python"]

    model_py = tree / "valveid" / "dynamics" / "model.py"
    source = model_py.read_text()
    seat = "fs = _compression_force(on_s, el_s, d_s)"
    assert source.count(seat) == 1, "the probe's edit no longer applies to model.py"
    model_py.write_text(source.replace(seat, f"{seat} * 2.0"))
    edited = _probe(tree, cache)
    assert edited["python"] != first["python"]
    assert edited["compiled"] == edited["python"]
