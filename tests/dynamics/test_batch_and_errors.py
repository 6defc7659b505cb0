"""Batch solves equal one-by-one solves; bad parameters are refused before any solve."""

from __future__ import annotations

import numpy as np
import pytest

from valveid.dynamics.solvers import compiled
from valveid.errors import GeometryError, ParameterError
from valveid.parameters import REGISTRY

BATCH_RPM = 3000.0
SETS = [
    dict(alpha=a, beta=b)
    for a, b in [(0.8, 0.3), (0.2, 0.3), (1.0, 0.05), (0.5, 0.9), (0.3, 0.6), (0.95, 1.0)]
]


def test_batch_equals_one_by_one(default_vt):
    """simulate_batch over six (alpha, beta) sets: every set solves (status OK) and its states
    equal the one-by-one compiled simulate result within 1e-12 (same code path, parallel
    threads must not share scratch memory); the sets really differ from each other."""
    states, status, revs = default_vt.simulate_batch(BATCH_RPM, SETS, step_deg=0.5)
    assert states.shape[0] == len(SETS)
    np.testing.assert_array_equal(status, compiled.OK)
    for k, params in enumerate(SETS):
        single = default_vt.simulate(BATCH_RPM, params=params, step_deg=0.5)
        f = single.frame
        assert single.success and single.revolutions == revs[k]
        np.testing.assert_allclose(states[k, :, 0], f["valve_lift_mm"] * 1e-3, rtol=0, atol=1e-12)
        np.testing.assert_allclose(states[k, :, 1], f["tappet_disp_mm"] * 1e-3, rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            np.degrees(states[k, :, 3]), f["follower_angle_deg"], rtol=0, atol=1e-10
        )
        nq = states.shape[2] // 2
        np.testing.assert_allclose(states[k, :, nq], f["valve_velocity_m_s"], rtol=0, atol=1e-9)
    tappet = states[:, :, 1]
    assert np.ptp(tappet.max(axis=1)) > 1e-5  # alpha and beta change the plunger travel


def test_chosen_columns_are_the_full_solves_columns(default_vt):
    """``solve_vectors(columns=...)`` interpolates only the columns asked for, in their order:
    each is the full solve's column to the bit, and the same periodic state is reached."""
    from valveid.dynamics.simulate import SolverSettings

    fm = default_vt.forward_model
    pvecs = np.array([fm.vector(fm.resolve(s), BATCH_RPM) for s in SETS[:3]])
    angles = default_vt.output_angles_rad(None, 0.5)
    nq = fm.n_state // 2
    cols = np.array([nq + 1, 0, 3, nq])
    kwargs = dict(angle_rad=angles, settings=SolverSettings(), return_end=True)
    full, status, revs, end = fm.solve_vectors(BATCH_RPM, pvecs, **kwargs)
    part, status2, revs2, end2 = fm.solve_vectors(BATCH_RPM, pvecs, columns=cols, **kwargs)
    assert part.shape == (3, angles.size, cols.size)
    np.testing.assert_array_equal(part, full[:, :, cols])
    np.testing.assert_array_equal(status2, status)
    np.testing.assert_array_equal(revs2, revs)
    np.testing.assert_array_equal(end2, end)
    with pytest.raises(ValueError, match="state columns 0 to"):
        fm.solve_vectors(BATCH_RPM, pvecs, columns=[0, fm.n_state], **kwargs)


def test_unknown_parameter_lists_valid_names(default_vt):
    with pytest.raises(ParameterError, match="unknown parameter 'nope'") as info:
        default_vt.simulate(1000.0, params={"nope": 1.0})
    message = str(info.value)
    assert all(name in message for name in REGISTRY)


def test_close_misspelling_is_suggested(default_vt):
    with pytest.raises(ParameterError, match="did you mean.*k_cam"):
        default_vt.simulate(1000.0, params={"k_cma": 1e8})


@pytest.mark.parametrize(
    ("name", "value"),
    [("alpha", 1.5), ("beta", -0.1), ("k_cam", 1e12), ("valve_mass", float("nan"))],
)
def test_out_of_bounds_is_refused_before_solving(default_vt, monkeypatch, name, value):
    """Out of bounds (or non-finite) values raise ParameterError naming the parameter, and no
    solver is ever called (the compiled entry points are replaced by tripwires)."""

    def tripwire(*args, **kwargs):
        raise AssertionError("a solver ran before the parameters were checked")

    monkeypatch.setattr(compiled, "solve_periodic", tripwire)
    monkeypatch.setattr(compiled, "solve_periodic_batch", tripwire)
    with pytest.raises(ParameterError, match=name):
        default_vt.simulate(1000.0, params={name: value})
    with pytest.raises(ParameterError, match=name):
        default_vt.simulate_batch(1000.0, [{}, {name: value}])


def test_spring_preload_below_follower_push_is_refused(default_vt):
    """A valve spring weaker than the follower's static push on the valve (~51 N) leaves no
    equilibrium on the base circle (the valve would never close): GeometryError."""
    with pytest.raises(GeometryError, match="no static equilibrium"):
        default_vt.simulate(1000.0, params={"spring_preload": 10.0})
    default_vt.simulate(1000.0, params={"spring_preload": 80.0})  # above the push: fine


@pytest.mark.parametrize("speed", [0.0, -100.0, float("inf")])
def test_bad_speed_is_refused(default_vt, speed):
    with pytest.raises(ParameterError):
        default_vt.simulate(speed)


def test_a_hydraulic_vector_without_its_block_is_refused(default_vt, hydraulic_vt):
    """The compiled solver is specialised on the hydraulic block's presence: handing it a
    hydraulic lash adjuster's vector without the block (which would integrate the paper's
    lash adjuster with it) is refused, and a batch may not mix the variants."""
    from valveid.dynamics import model as m
    from valveid.dynamics.simulate import SolverSettings

    fm = hydraulic_vt.forward_model
    p = fm.vector(fm.resolve(None), 1000.0)
    period, max_step, w = fm._limits(1000.0, SolverSettings())
    with pytest.raises(ValueError, match="needs its block"):
        compiled.solve_periodic(
            np.zeros(fm.n_state),
            p,
            fm.tab,
            period,
            np.empty(0),
            *fm._compiled_options(max_step, w, SolverSettings()),
            np.empty((0, fm.n_state)),
            fm.all_columns,
            *fm._event_arrays(()),
        )
    paper = default_vt.forward_model.vector(default_vt.forward_model.resolve(None), 1000.0)
    assert m.hydraulic_block(paper) is None
    assert m.hydraulic_block(p).shape == (m.hla.N_HYD,)
    with pytest.raises(ParameterError, match="mixes the lash-adjuster variants"):
        m.hydraulic_block(np.array([p, paper]))
