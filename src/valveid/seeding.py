"""Randomness: every function that draws random numbers takes ``rng`` and passes it here.

``rng`` is an ``int`` seed, a :class:`numpy.random.Generator` or ``None`` (fresh entropy), as
:func:`numpy.random.default_rng` takes it; :func:`generator` also returns the integer seed that
reproduces the draws, so results can record it. The global ``numpy.random`` state is never
used.
"""

from __future__ import annotations

import numpy as np

from valveid.errors import ConfigError

__all__ = ["generator"]


def generator(
    rng: int | np.random.Generator | None, *, record_fresh: bool = False
) -> tuple[np.random.Generator, int | None]:
    """The generator for ``rng`` and the seed that reproduces it.

    Parameters
    ----------
    rng : int, numpy.random.Generator or None
        A non-negative seed, a generator (used as it is) or ``None`` (fresh entropy).
    record_fresh : bool, default False
        With ``rng=None``, draw a fresh seed and return it (so that a result made from fresh
        entropy can still be reproduced), instead of ``None``.

    Returns
    -------
    generator : numpy.random.Generator
    seed : int or None
        The seed, when there is one to record.

    Raises
    ------
    ConfigError
        If ``rng`` is a negative number, a bool or not a seed at all.

    Examples
    --------
    >>> g, seed = generator(5)
    >>> seed, bool(g.random() == np.random.default_rng(5).random())
    (5, True)
    >>> generator(np.random.default_rng(5))[1] is None
    True
    """
    if isinstance(rng, np.random.Generator):
        return rng, None
    if rng is None:
        if not record_fresh:
            return np.random.default_rng(), None
        rng = int(np.random.SeedSequence().entropy % (2**63))
    if isinstance(rng, bool) or not isinstance(rng, int | np.integer) or rng < 0:
        raise ConfigError(
            f"rng must be a non-negative int seed, a numpy Generator or None, got {rng!r}"
        )
    return np.random.default_rng(int(rng)), int(rng)
