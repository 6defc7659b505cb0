"""Proposal moves: emcee's ensemble moves, each kept within one of several independent ensembles.

A chain of valveid holds ``ensembles`` independent emcee ensembles side by side (consecutive
blocks of walkers in one :class:`emcee.EnsembleSampler`, so that every step evaluates all of
them in one batched call and one checkpoint holds them). :class:`WithinEnsembles` applies an
emcee red-blue move (differential evolution, snooker, stretch) to each ensemble separately: a
walker's proposal is built from walkers of its own ensemble only, so the ensembles never
exchange information and their agreement (R-hat across them,
:mod:`valveid.identification.diagnostics`) is evidence of convergence. With one ensemble the
move draws the same random numbers in the same order as the emcee move it wraps, so the chain
is emcee's own.
"""

from __future__ import annotations

import emcee
import numpy as np

from valveid import defaults
from valveid.errors import ConfigError

__all__ = ["MOVES", "SnookerMove", "WithinEnsembles", "moves"]


class SnookerMove(emcee.moves.DESnookerMove):
    """The differential-evolution snooker update of ter Braak and Vrugt (2008), correctly.

    emcee 3.1.6's :class:`emcee.moves.DESnookerMove` divides the difference vector by the
    square root of its norm instead of its norm, and takes half the Jacobian term of the
    acceptance ratio; the chain then samples a distribution narrower than the target (a
    Student-t posterior's tails come out too light, ``tests/identification/test_moves.py``).
    Fixed upstream after that release (emcee pull request 531); this is the fixed proposal,
    drawing the same random numbers in the same order.
    """

    def get_proposal(self, s, c, random):
        """Project the difference of two complementary walkers on the line through the walker
        and a third one; the acceptance factor is ``(d - 1) log(|q - z| / |s - z|)``."""
        ns, ndim = s.shape
        nc = [len(part) for part in c]
        q = np.empty_like(s)
        metropolis = np.empty(ns, dtype=np.float64)
        for i in range(ns):
            w = np.array([c[j][random.randint(nc[j])] for j in range(3)])
            random.shuffle(w)
            z, z1, z2 = w
            delta = s[i] - z
            norm = np.linalg.norm(delta)
            u = delta / norm
            q[i] = s[i] + u * self.gammas * (np.dot(u, z1) - np.dot(u, z2))
            metropolis[i] = np.log(np.linalg.norm(q[i] - z)) - np.log(norm)
        return q, (ndim - 1.0) * metropolis


def _de_moves() -> list[tuple[emcee.moves.RedBlueMove, float]]:
    return [(emcee.moves.DEMove(), 0.8), (SnookerMove(), 0.2)]


def _stretch_moves() -> list[tuple[emcee.moves.RedBlueMove, float]]:
    return [(emcee.moves.StretchMove(), 1.0)]


#: Proposal moves by name (:data:`valveid.defaults.MOVE_NAMES`). ``"de"``: emcee's
#: differential-evolution move, with one step in five a snooker update (ter Braak and Vrugt
#: 2008, :class:`SnookerMove`), which samples valveid posteriors (alpha and beta tightly
#: correlated, dampings spread against the box) in fewer walker-steps than the stretch move
#: (benchmarks/README.md).
#: ``"stretch"``: emcee's affine-invariant stretch move (Goodman and Weare 2010), emcee's own
#: default.
MOVES = dict(zip(defaults.MOVE_NAMES, (_de_moves, _stretch_moves), strict=True))


class WithinEnsembles(emcee.moves.Move):
    """An emcee red-blue move applied to each of ``ensembles`` blocks of walkers on its own.

    Parameters
    ----------
    move : emcee.moves.RedBlueMove
        The move (its ``nsplits``, ``randomize_split`` and ``get_proposal`` are used).
    ensembles : int
        Consecutive blocks of walkers of equal size.
    """

    def __init__(self, move: emcee.moves.RedBlueMove, ensembles: int) -> None:
        self.move = move
        self.ensembles = int(ensembles)

    def propose(self, model, state: emcee.State) -> tuple[emcee.State, np.ndarray]:
        """emcee's ``RedBlueMove.propose`` with each split drawn inside each ensemble; the
        proposals of all ensembles are evaluated in one call of the log density."""
        move, nens = self.move, self.ensembles
        nwalkers, ndim = state.coords.shape
        size = nwalkers // nens
        if size < 2 * ndim and not move.live_dangerously:
            raise RuntimeError(
                "It is unadvisable to use a red-blue move with fewer walkers than twice the "
                "number of dimensions in an ensemble."
            )
        move.setup(state.coords)
        accepted = np.zeros(nwalkers, dtype=bool)
        all_inds = np.arange(nwalkers)
        inds = np.empty(nwalkers, dtype=np.int64)
        for e in range(nens):
            block = np.arange(size) % move.nsplits
            if move.randomize_split:
                model.random.shuffle(block)
            inds[e * size : (e + 1) * size] = block
        for split in range(move.nsplits):
            subset = inds == split
            proposals, factors = [], []
            for e in range(nens):
                coords, own = (
                    state.coords[e * size : (e + 1) * size],
                    inds[e * size : (e + 1) * size],
                )
                sets = [coords[own == j] for j in range(move.nsplits)]
                q, f = move.get_proposal(
                    sets[split], sets[:split] + sets[split + 1 :], model.random
                )
                proposals.append(q)
                factors.append(f)
            q = np.concatenate(proposals)
            new_log_probs, new_blobs = model.compute_log_prob_fn(q)
            for j, f, nlp in zip(
                all_inds[subset], np.concatenate(factors), new_log_probs, strict=True
            ):
                if f + nlp - state.log_prob[j] > np.log(model.random.rand()):
                    accepted[j] = True
            new_state = emcee.State(q, log_prob=new_log_probs, blobs=new_blobs)
            state = self.update(state, new_state, accepted, subset)
        return state, accepted


def moves(name: str, ensembles: int) -> list[tuple[emcee.moves.Move, float]]:
    """Fresh moves of a name of :data:`MOVES`, each kept within ``ensembles`` ensembles.

    Raises
    ------
    ConfigError
        For an unknown name (the valid ones listed).
    """
    if name not in MOVES:
        raise ConfigError(f"unknown moves {name!r}; valid: {', '.join(MOVES)}")
    return [(WithinEnsembles(m, ensembles), w) for m, w in MOVES[name]()]
