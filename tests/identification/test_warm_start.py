"""Tests of the sampler's predicted start states, against a known state function.

The fake solver returns an exact separable quadratic (plus a fixed state) of the offsets, so
the model built from its nodes must reproduce it wherever no offset is clipped, and the node
placement must stay inside the box however close the estimate is to a bound.
"""

from __future__ import annotations

import numpy as np
import pytest

from valveid.identification.warm_start import QuadraticStart, StartStates, node_offsets

BOX = np.array([[-1.0, 1.0], [0.0, 4.0], [10.0, 20.0]])
CENTRE = np.array([0.0, 4.0, 12.0])  # the second at its upper bound
STEP = np.array([0.2, 0.5, 1.0])
Y0 = np.array([1.0, -2.0, 0.5, 3.0])
SLOPE = np.array([[0.3, 0.0, -1.0, 2.0], [0.1, 0.2, 0.0, -0.5], [0.0, -0.4, 0.2, 0.1]])
CURV = np.array([[1.0, -2.0, 0.0, 0.5], [0.0, 0.3, -0.6, 0.0], [0.2, 0.0, 0.0, -1.0]])


def exact(du):
    return Y0 + du @ SLOPE + 0.5 * (du * du) @ CURV


def fake_solver(fail_speed=None, fail_row=None):
    calls = []

    def solve(speed, du, y0):
        calls.append((speed, du.copy(), None if y0 is None else y0.copy()))
        ok = np.full(du.shape[0], speed != fail_speed)
        if fail_row is not None and du.shape[0] > 1:
            ok[fail_row] = False
        return ok, exact(du)

    return solve, calls


def test_nodes_lie_in_the_box_distinct_and_one_sided_at_a_bound():
    a, b = node_offsets(CENTRE, BOX, STEP)
    np.testing.assert_allclose(a, [-0.2, -0.5, -1.0])
    np.testing.assert_allclose(b, [0.2, -1.0, 1.0])  # second: both below the upper bound
    for lo_hi, c, x, y in zip(BOX, CENTRE, a, b, strict=True):
        assert lo_hi[0] < c + x < lo_hi[1] and lo_hi[0] < c + y < lo_hi[1]
        assert x != 0.0 and y != 0.0 and x != y
    # a step longer than the room: one-sided, shortened to 0.45 and 0.9 of the larger side
    a, b = node_offsets(np.array([0.9]), np.array([[-1.0, 1.0]]), np.array([5.0]))
    np.testing.assert_allclose([a[0], b[0]], [-0.855, -1.71])
    # less room than a step on both sides, but half a step: symmetric, inside the box
    a, b = node_offsets(np.array([0.0]), np.array([[-0.3, 0.4]]), np.array([0.5]))
    np.testing.assert_allclose([a[0], b[0]], [-0.27, 0.27])
    # no room at all, or no step: left out
    a, b = node_offsets(
        np.array([1.0, 0.0]), np.array([[1.0, 1.0], [-1.0, 1.0]]), np.array([0.1, 0.0])
    )
    assert np.all(np.isnan(a)) and np.all(np.isnan(b))


def test_the_model_reproduces_a_separable_quadratic_and_clips_far_offsets():
    solve, calls = fake_solver()
    starts = StartStates.build(solve, [1000.0, 2000.0], CENTRE, BOX, STEP)
    assert sorted(starts.speeds) == [1000.0, 2000.0]
    assert calls[0][2] is None  # the estimate from the static equilibrium
    np.testing.assert_array_equal(calls[1][2], Y0)  # the nodes from the estimate's state
    rng = np.random.default_rng(3)
    du = rng.uniform(-1, 1, (50, 3)) * STEP  # within one step: inside every clip range
    np.testing.assert_allclose(starts.states(1000.0, CENTRE + du), exact(du), atol=1e-12)
    model = starts.speeds[1000.0]
    np.testing.assert_allclose(model.lower, [-0.4, -1.5, -2.0])
    np.testing.assert_allclose(model.upper, [0.4, 0.5, 2.0])
    far = np.array([[5.0, -9.0, 0.0]])
    np.testing.assert_allclose(
        starts.states(1000.0, CENTRE + far), exact(np.array([[0.4, -1.5, 0.0]])), atol=1e-12
    )
    assert np.all(np.isfinite(starts.states(1000.0, np.array([[np.nan, np.inf, 12.0]]))))


def test_failed_solves_leave_a_speed_or_a_parameter_out():
    solve, _ = fake_solver(fail_speed=2000.0, fail_row=2)  # row 2: the second parameter's a
    starts = StartStates.build(solve, [1000.0, 2000.0], CENTRE, BOX, STEP)
    assert starts.states(2000.0, CENTRE[None, :]) is None
    model = starts.speeds[1000.0]
    assert not np.any(model.slope[1]) and not np.any(model.curvature[1])
    np.testing.assert_allclose(model.slope[[0, 2]], SLOPE[[0, 2]], atol=1e-12)


def test_without_steps_every_set_starts_at_the_estimates_state():
    solve, calls = fake_solver()
    starts = StartStates.build(solve, [1000.0], CENTRE, BOX, None)
    assert len(calls) == 1
    du = np.array([[0.1, -0.2, 0.5]])
    np.testing.assert_array_equal(starts.states(1000.0, CENTRE + du), Y0[None, :])


@pytest.mark.parametrize("centre", [BOX[:, 0], BOX[:, 1]])
def test_an_estimate_at_any_bound_still_gets_a_full_model(centre):
    solve, _ = fake_solver()
    model = StartStates.build(solve, [1000.0], centre, BOX, STEP).speeds[1000.0]
    np.testing.assert_allclose(model.slope, SLOPE, atol=1e-12)
    np.testing.assert_allclose(model.curvature, CURV, atol=1e-12)


CROSS = np.array([[0.7, 0.0, -0.3, 0.0], [0.0, 0.5, 0.0, 0.2], [-0.4, 0.0, 0.1, 0.0]])


def coupled(du):
    """A state function with products of two coordinates, which no separable model holds."""
    pairs = np.column_stack([du[:, 0] * du[:, 1], du[:, 1] * du[:, 2], du[:, 0] * du[:, 2]])
    return exact(du) + pairs @ CROSS


def solved(model, u, states, ok=None):
    """A refit's solver that gives ``states`` (those of ``ok``, default all, settled) at 1000
    camshaft rpm and nothing settled at any other speed; it checks that it is asked to start
    from ``model``'s own start states."""

    def solve(speed, y0):
        np.testing.assert_array_equal(y0, model.states(speed, u))
        if speed != 1000.0:
            return np.zeros(len(u), bool), np.full((len(u), Y0.size), np.nan)
        return (np.ones(len(u), bool) if ok is None else ok), states

    return solve


def test_the_refit_holds_products_of_coordinates_where_the_nodes_cannot():
    """Known answer: the full quadratic fitted to states at scattered sets reproduces a state
    function with cross terms inside the sets' range (to rounding), where the separable node
    model is off by the cross terms; it is clipped at half the sets' span beyond their range,
    and a set with a non-finite coordinate gets a finite state."""
    solve, _ = fake_solver()
    starts = StartStates.build(solve, [1000.0, 2000.0], CENTRE, BOX, STEP)
    rng = np.random.default_rng(4)
    walkers = rng.normal(0.0, 1.0, (60, 3)) * STEP
    refit = starts.refit(CENTRE + walkers, solved(starts, CENTRE + walkers, coupled(walkers)))
    assert isinstance(refit.speeds[1000.0], QuadraticStart)
    assert refit.speeds[2000.0] is starts.speeds[2000.0]  # none settled: kept
    du = rng.uniform(-1, 1, (40, 3)) * STEP
    np.testing.assert_allclose(refit.states(1000.0, CENTRE + du), coupled(du), atol=1e-10)
    gap = np.abs(starts.states(1000.0, CENTRE + du) - coupled(du)).max()
    assert gap > 0.01
    quad = refit.speeds[1000.0]
    z = (walkers - quad.mean) / quad.spread
    span = z.max(axis=0) - z.min(axis=0)
    np.testing.assert_allclose(quad.upper, z.max(axis=0) + 0.5 * span)
    far = np.array([[50.0, -90.0, 0.0]])
    edge = (np.clip((far - quad.mean) / quad.spread, quad.lower, quad.upper)) * quad.spread
    np.testing.assert_allclose(
        refit.states(1000.0, CENTRE + far), coupled(edge + quad.mean), atol=1e-9
    )
    assert np.all(np.isfinite(refit.states(1000.0, np.array([[np.nan, np.inf, 12.0]]))))


def test_the_refit_keeps_the_node_model_without_enough_settled_sets_or_a_better_fit():
    """Fewer settled sets than twice the full quadratic's terms leave out the products of two
    coordinates; fewer than twice those that remain, or states the node model predicts better
    than the quadratic does with each set left out of its fit, keep the node model; a
    coordinate that does not vary among the sets gets no terms."""
    solve, _ = fake_solver()
    starts = StartStates.build(solve, [1000.0], CENTRE, BOX, STEP)
    rng = np.random.default_rng(5)
    walkers = rng.normal(0.0, 1.0, (60, 3)) * STEP
    ok = np.zeros(60, bool)
    ok[:13] = True  # the 7 terms without products need 14 sets
    refit = starts.refit(CENTRE + walkers, solved(starts, CENTRE + walkers, exact(walkers), ok))
    assert refit.speeds[1000.0] is starts.speeds[1000.0]
    for settled, terms in ((14, 7), (19, 7), (20, 10)):  # all 10 terms need 20 sets
        quad, _ = QuadraticStart.fit(walkers[:settled], exact(walkers[:settled]))
        assert len(quad.pairs) == terms
    # without products, fitted to the sets together: where the walkers went beyond the node
    # model's clip range, it holds the separable state function there exactly
    far = (3.0 + 0.3 * rng.standard_normal((60, 3))) * STEP
    ok[13] = True
    refit = starts.refit(CENTRE + far, solved(starts, CENTRE + far, exact(far), ok))
    assert isinstance(refit.speeds[1000.0], QuadraticStart)
    assert len(refit.speeds[1000.0].pairs) == 7
    np.testing.assert_allclose(refit.states(1000.0, CENTRE + far[:5]), exact(far[:5]), atol=1e-9)
    assert np.abs(starts.states(1000.0, CENTRE + far[:5]) - exact(far[:5])).max() > 0.1
    # states that scatter about the node model's: the quadratic would fit the scatter
    inside = rng.uniform(-1.0, 1.0, (60, 3)) * STEP  # where no node offset is clipped
    noisy = exact(inside) + rng.normal(0.0, 0.1, (60, Y0.size))
    refit = starts.refit(CENTRE + inside, solved(starts, CENTRE + inside, noisy))
    assert refit.speeds[1000.0] is starts.speeds[1000.0]
    flat = walkers.copy()
    flat[:, 2] = 0.0
    quad, loo = QuadraticStart.fit(flat, coupled(flat))
    assert len(quad.pairs) == 6 and loo < 1e-20  # 1 + 2 linear + 3 products of the two that vary
    np.testing.assert_allclose(quad.predict(flat), coupled(flat), atol=1e-10)


def brute_force_loo(x, y):
    """Each row predicted by the least-squares fit to the others (numpy's lstsq)."""
    out = np.empty_like(y)
    for i in range(len(x)):
        others = np.arange(len(x)) != i
        coef = np.linalg.lstsq(x[others], y[others], rcond=None)[0]
        out[i] = y[i] - x[i] @ coef
    return out


def test_the_refits_least_squares_match_lapack_and_a_brute_force_leave_one_out():
    """Brute-force reference: the compiled fit's coefficients equal numpy's lstsq and its
    leave-one-out residuals refitting without each row, also when a column repeats another
    (left out: the same fitted values and leave-one-out residuals as the fit without it)."""
    from valveid.identification.warm_start import _least_squares

    rng = np.random.default_rng(6)
    x = np.column_stack([np.ones(40), rng.normal(size=(40, 4))])
    y = x @ rng.normal(size=(5, 3)) + 0.1 * rng.normal(size=(40, 3))
    coef, loo = _least_squares(x, y)
    np.testing.assert_allclose(coef, np.linalg.lstsq(x, y, rcond=None)[0], rtol=1e-9)
    np.testing.assert_allclose(loo, brute_force_loo(x, y), rtol=1e-8)
    twice = np.column_stack([x, 2.0 * x[:, 2]])  # dependent on the earlier columns
    coef2, loo2 = _least_squares(twice, y)
    assert not np.any(coef2[-1])
    np.testing.assert_allclose(coef2[:-1], coef, rtol=1e-9)
    np.testing.assert_allclose(loo2, loo, rtol=1e-8)
