"""Reference solver: scipy's stiff implicit Radau method on the same right-hand side.

This is the yardstick the compiled solver is tested against. It calls the compiled form of
:func:`valveid.dynamics.model.rhs` (the same source the compiled integrator inlines) through
:func:`scipy.integrate.solve_ivp` with ``method="Radau"``, tight tolerances and the same
maximum step, revolution by revolution until the periodic steady state, exactly like the
compiled solver's :func:`~valveid.dynamics.solvers.compiled.solve_periodic`.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from valveid.dynamics.solvers.compiled import MAX_STEPS, NOT_SETTLED, OK, rhs_compiled


def solve_periodic_reference(
    y0: np.ndarray,
    p: np.ndarray,
    tab: np.ndarray,
    period: float,
    out_t: np.ndarray,
    *,
    rtol: float,
    atol: np.ndarray,
    max_step: float,
    max_revs: int,
    settle_tol: float,
    settle_w: np.ndarray,
    method: str = "Radau",
    rhs=None,
) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray]:
    """Same contract as the compiled ``solve_periodic``, returning the output array too.

    Parameters
    ----------
    method : str
        scipy ``solve_ivp`` method; ``"Radau"`` is the reference.
    rhs : callable, optional
        ``rhs(t, y, p, tab)``; default the compiled model right-hand side. Passing
        :func:`valveid.dynamics.model.rhs` gives the pure-Python path.
    """
    fun = rhs_compiled if rhs is None else rhs
    y = np.array(y0, dtype=float)
    out = np.empty((out_t.size, y.size))
    counts = np.zeros(2, dtype=np.int64)
    t_eval = np.append(out_t, period)
    for rev in range(max_revs):  # each revolution over [0, period]: the model is periodic
        sol = solve_ivp(
            lambda t, s: fun(t, s, p, tab),
            (0.0, period),
            y,
            method=method,
            rtol=rtol,
            atol=atol,
            max_step=max_step,
            t_eval=t_eval,
        )
        counts[1] += sol.nfev
        if not sol.success:
            return MAX_STEPS, rev + 1, counts, y, out
        out[:] = sol.y[:, :-1].T
        start, y = y, sol.y[:, -1].copy()
        if np.max(np.abs(y - start) * settle_w) <= settle_tol:
            return OK, rev + 1, counts, y, out
    return NOT_SETTLED, max_revs, counts, y, out
