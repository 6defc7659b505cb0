"""The proposal moves: independent ensembles that never mix, and a snooker move that samples
its target (emcee 3.1.6's does not: a negative control).
"""

from __future__ import annotations

import emcee
import numpy as np
import pytest
from scipy import stats

from valveid.identification import diagnostics
from valveid.identification.moves import MOVES, SnookerMove, WithinEnsembles, moves


def _standard_normal(x: np.ndarray) -> np.ndarray:
    return -0.5 * np.sum(x**2, axis=1)


def _run(move_list, walkers: int, steps: int, start: np.ndarray, log_prob=_standard_normal):
    sampler = emcee.EnsembleSampler(
        walkers, start.shape[1], log_prob, vectorize=True, moves=move_list
    )
    sampler.random_state = np.random.RandomState(3).get_state()
    sampler.run_mcmc(start, steps, progress=False)
    return sampler.get_chain()


@pytest.mark.parametrize("name", list(MOVES))
def test_one_ensemble_is_emcees_own_chain(name):
    start = np.random.default_rng(1).standard_normal((12, 3))
    plain = _run(MOVES[name](), 12, 60, start)
    wrapped = _run(moves(name, 1), 12, 60, start)
    np.testing.assert_array_equal(plain, wrapped)


def test_ensembles_never_exchange_walkers():
    """Two modes 40 sd apart: each ensemble, started in one, stays there, and R-hat across
    them reports it; the walkers of one ensemble only ever see their own ensemble."""

    def two_modes(x):
        a = -0.5 * np.sum((x - 20.0) ** 2, axis=1)
        b = -0.5 * np.sum((x + 20.0) ** 2, axis=1)
        return np.logaddexp(a, b)

    rng = np.random.default_rng(2)
    start = np.concatenate([20 + rng.standard_normal((8, 2)), -20 + rng.standard_normal((8, 2))])
    apart = _run(moves("de", 2), 16, 800, start, two_modes)
    assert np.all(apart[:, :8] > 10) and np.all(apart[:, 8:] < -10)
    d = diagnostics.chain_diagnostics(apart, 2)
    assert np.all(d.rhat > 1.5)  # rank-normalised R-hat of 2 disjoint chains is at most 1.83
    # no proposal was built from the other ensemble: a difference of walkers in different
    # modes would be 40 long, and no walker ever moved even a quarter of that
    steps = np.abs(np.diff(apart, axis=0)).max()
    assert steps < 10.0


def test_too_small_ensembles_are_refused():
    with pytest.raises(RuntimeError, match="twice the number of dimensions in an ensemble"):
        _run(moves("stretch", 4), 16, 2, np.random.default_rng(3).standard_normal((16, 3)))


@pytest.mark.parametrize(
    ("move", "honest"), [(SnookerMove(), True), (emcee.moves.DESnookerMove(), False)]
)
def test_snooker_samples_a_standard_normal(move, honest):
    """Snooker updates alone on a 3-D standard normal: the corrected move recovers sd 1, the
    move of emcee 3.1.6 gives a narrower distribution (about 0.88)."""
    start = np.random.default_rng(4).standard_normal((32, 3))
    chain = _run([(WithinEnsembles(move, 1), 1.0)], 32, 4000, start)[500::20].reshape(-1, 3)
    p = min(stats.kstest(chain[:, j], "norm").pvalue for j in range(3))
    sd = chain.std(axis=0)
    if honest:
        assert p > 0.001 and np.all(np.abs(sd - 1.0) < 0.04), (p, sd)
    else:
        assert p < 1e-4 and np.all(sd < 0.95), (p, sd)
