"""Reference solver: scipy's stiff implicit Radau method on the same right-hand side.

This is the yardstick the compiled solver is tested against. It calls the compiled form of
:func:`valveid.dynamics.model.rhs` (the same source the compiled integrator inlines) through
:func:`scipy.integrate.solve_ivp` with ``method="Radau"``, tight tolerances and the same
maximum step, revolution by revolution until the periodic steady state, exactly like the
compiled solver's :func:`~valveid.dynamics.solvers.compiled.solve_periodic`. Its events are
located by ``solve_ivp``'s own root finding on the contact indicators, and each open interval's
deepest gap on the zeros of the elastic forces' rates, into the compiled solver's event-log
layout.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from valveid.dynamics import model as m
from valveid.dynamics.solvers.compiled import (
    EV_AT_END,
    EV_AT_START,
    MAX_EVENTS,
    MAX_STEPS,
    N_EVCOL,
    NOT_SETTLED,
    OK,
    along,
    rhs_compiled,
)


class _Forces:
    """The force vector at ``(t, y)``, computed once for the several event functions that
    scipy calls at the same point."""

    def __init__(self, p: np.ndarray, tab: np.ndarray, python: bool) -> None:
        self.p, self.tab, self.python = p, tab, python
        self.hyd = m.hydraulic_block(p)
        self.key: tuple | None = None
        self.value = np.empty(m.n_force(p))

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        key = (t, y.tobytes())
        if key != self.key:
            if self.python:
                m.rhs_into(t, y, self.p, self.tab, self.value, np.empty(y.size), True, self.hyd)
            else:
                self.value = along(np.array([t]), y[None, :], self.p, self.tab, self.hyd)[0][0]
            self.key = key
        return self.value


def _event_functions(forces: _Forces) -> list:
    def column(col: int):
        return lambda t, y: forces(t, y)[col]

    return [column(m.ON_CAM + c) for c in range(m.N_CONTACTS)] + [
        column(m.DEL_CAM + c) for c in range(m.N_CONTACTS)
    ]


def _event_log(sol, forces: _Forces, y0: np.ndarray, period: float):
    """The revolution's open intervals per contact from ``solve_ivp``'s located events."""
    nq = y0.size // 2
    evlog = np.zeros((m.N_CONTACTS, MAX_EVENTS, N_EVCOL))
    evn = np.zeros(m.N_CONTACTS, dtype=np.int64)
    for c in range(m.N_CONTACTS):
        f0 = forces(0.0, y0)
        marks = [(t, y, "switch") for t, y in zip(sol.t_events[c], sol.y_events[c], strict=True)]
        marks += [
            (t, y, "turn")
            for t, y in zip(
                sol.t_events[m.N_CONTACTS + c], sol.y_events[m.N_CONTACTS + c], strict=True
            )
        ]
        marks.sort(key=lambda mark: mark[0])
        row = None
        if f0[m.ON_CAM + c] <= 0.0:
            row = [0.0, 0.0, f0[m.EL_CAM + c], 0.0, 0.0, EV_AT_START]
        for t, y, kind in marks:
            el = forces(t, y)[m.EL_CAM + c]
            if kind == "turn":
                if row is not None and el < row[2]:
                    row[2], row[3] = el, t
                continue
            if row is None:  # the indicator fell through zero: the contact opens
                row = [t, t, el, t, 0.0, 0.0]
            else:
                row[1], row[2], row[4] = t, min(row[2], el), y[nq]
                if evn[c] < MAX_EVENTS:
                    evlog[c, evn[c]] = row
                evn[c] += 1
                row = None
        if row is not None:
            row[1], row[4], row[5] = period, sol.y[nq, -1], row[5] + EV_AT_END
            if evn[c] < MAX_EVENTS:
                evlog[c, evn[c]] = row
            evn[c] += 1
    return evlog, evn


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
) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Same contract as the compiled ``solve_periodic``, returning the output and the event
    log (``evlog``, ``evn``) too.

    Parameters
    ----------
    method : str
        scipy ``solve_ivp`` method; ``"Radau"`` is the reference.
    rhs : callable, optional
        ``rhs(t, y, p, tab, hyd)``; default the compiled model right-hand side. Passing
        :func:`valveid.dynamics.model.rhs` gives the pure-Python path.
    """
    fun = rhs_compiled if rhs is None else rhs
    hyd = m.hydraulic_block(p)
    forces = _Forces(p, tab, python=rhs is not None)
    events = _event_functions(forces)
    y = np.array(y0, dtype=float)
    out = np.empty((out_t.size, y.size))
    counts = np.zeros(2, dtype=np.int64)
    t_eval = np.append(out_t, period)
    evlog = np.zeros((m.N_CONTACTS, MAX_EVENTS, N_EVCOL))
    evn = np.zeros(m.N_CONTACTS, dtype=np.int64)
    for rev in range(max_revs):  # each revolution over [0, period]: the model is periodic
        sol = solve_ivp(
            lambda t, s: fun(t, s, p, tab, hyd),
            (0.0, period),
            y,
            method=method,
            rtol=rtol,
            atol=atol,
            max_step=max_step,
            t_eval=t_eval,
            events=events,
        )
        counts[1] += sol.nfev
        if not sol.success:
            return MAX_STEPS, rev + 1, counts, y, out, evlog, evn
        out[:] = sol.y[:, :-1].T
        evlog, evn = _event_log(sol, forces, y, period)
        start, y = y, sol.y[:, -1].copy()
        if np.max(np.abs(y - start) * settle_w) <= settle_tol:
            return OK, rev + 1, counts, y, out, evlog, evn
    return NOT_SETTLED, max_revs, counts, y, out, evlog, evn
