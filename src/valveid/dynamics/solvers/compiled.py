"""Compiled adaptive Dormand-Prince 5(4) integrator (numba), one or many parameter sets.

The method is scipy's ``RK45`` tableau (Dormand and Prince 1980) with its quartic dense output
(Shampine 1986), here fully compiled together with the right-hand side of
:mod:`valveid.dynamics.model`, so a step costs a few hundred nanoseconds instead of scipy's tens
of microseconds. Error control is the usual mixed absolute/relative RMS norm with a
per-component ``atol``, which also catches contacts opening and closing (the right-hand side's
kinks raise the error estimate); ``max_step`` is a safety cap, and ``max_steps`` per
revolution makes a pathological parameter set fail quickly instead of hanging.

Revolutions are integrated one after another from the given start state, each over the same
times ``[0, period]`` (the model is periodic in cam angle, and the table lookup then never wraps
by more than one revolution), until the state at the end of a revolution differs from the state
at its start by less than ``settle_tol`` (weighted by ``settle_w``): that revolution is the
periodic steady state and is the one written to the output. Status codes: :data:`OK`,
:data:`NOT_SETTLED` (result usable, flagged), :data:`MAX_STEPS`, :data:`STEP_UNDERFLOW`,
:data:`NONFINITE`.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from numba import njit, prange

from valveid.dynamics.model import n_force, rhs, rhs_into

OK, NOT_SETTLED, MAX_STEPS, STEP_UNDERFLOW, NONFINITE = 0, 1, 2, 3, 4
STATUS_TEXT = {
    OK: "settled periodic solution",
    NOT_SETTLED: "did not settle to a periodic state within the revolution limit",
    MAX_STEPS: "step limit reached: try a larger max_steps or check the parameters",
    STEP_UNDERFLOW: "step size underflow: the equations are too stiff for these parameters",
    NONFINITE: "the state became non-finite: the parameters are unphysical",
}


def _drop_stale_cache() -> None:
    """Delete this module's numba cache when the model source it inlines has changed.

    numba keys a cached function on its own file only; the right-hand side compiled into these
    functions lives in ``valveid/dynamics/model.py``, so an edit there must invalidate them.
    """
    cache = Path(__file__).with_name("__pycache__")
    model_src = Path(__file__).parents[1] / "model.py"
    try:
        digest = hashlib.sha256(model_src.read_bytes()).hexdigest()
        stamp = cache / "model.sha256"
        if stamp.is_file() and stamp.read_text() == digest:
            return
        cache.mkdir(exist_ok=True)
        for stale in (*cache.glob("compiled.*.nbi"), *cache.glob("compiled.*.nbc")):
            stale.unlink()
        stamp.write_text(digest)
    except OSError:
        return  # read-only install: numba falls back to its own cache directory


_drop_stale_cache()

_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_A = np.array(
    [
        [0, 0, 0, 0, 0],
        [1 / 5, 0, 0, 0, 0],
        [3 / 40, 9 / 40, 0, 0, 0],
        [44 / 45, -56 / 15, 32 / 9, 0, 0],
        [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0],
        [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
    ]
)
_B = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E = np.array([-71 / 57600, 0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
_P = np.array(
    [
        [1, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
        [0, 0, 0, 0],
        [0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
        [0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
        [0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
        [0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
        [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
    ]
)


@njit(cache=True, error_model="numpy")
def _revolution(y, t0, t1, p, tab, out_t, out, rtol, atol, h, max_step, max_steps, counts):
    """Integrate one revolution from ``t0`` to ``t1`` in place; return (status, last step)."""
    n = y.size
    k = np.empty((7, n))
    ytmp = np.empty(n)
    ynew = np.empty(n)
    f = np.empty(n_force(p))
    rhs_into(t0, y, p, tab, f, k[0])
    counts[1] += 1
    t = t0
    j = 0
    n_out = out_t.size
    rejected = False
    steps = 0
    while t < t1:
        if steps >= max_steps:
            return 2, h
        h = min(h, max_step, t1 - t)
        if h < 1e-14 * max(1.0, abs(t)):
            return 3, h
        for s in range(1, 6):
            for i in range(n):
                acc = 0.0
                for m in range(s):
                    acc += _A[s, m] * k[m, i]
                ytmp[i] = y[i] + h * acc
            rhs_into(t + _C[s] * h, ytmp, p, tab, f, k[s])
        for i in range(n):
            acc = 0.0
            for m in range(6):
                acc += _B[m] * k[m, i]
            ynew[i] = y[i] + h * acc
        rhs_into(t + h, ynew, p, tab, f, k[6])
        counts[1] += 6
        err = 0.0
        for i in range(n):
            e = 0.0
            for m in range(7):
                e += _E[m] * k[m, i]
            sc = atol[i] + rtol * max(abs(y[i]), abs(ynew[i]))
            r = h * e / sc
            err += r * r
        err = np.sqrt(err / n)
        if not np.isfinite(err):
            return 4, h
        steps += 1
        if err <= 1.0:
            t_new = t + h
            while j < n_out and t0 + out_t[j] <= t_new:
                x = (t0 + out_t[j] - t) / h
                x2 = x * x
                x3 = x2 * x
                x4 = x3 * x
                for i in range(n):
                    acc = 0.0
                    for m in range(7):
                        acc += k[m, i] * (
                            _P[m, 0] * x + _P[m, 1] * x2 + _P[m, 2] * x3 + _P[m, 3] * x4
                        )
                    out[j, i] = y[i] + h * acc
                j += 1
            t = t_new
            for i in range(n):
                y[i] = ynew[i]
                k[0, i] = k[6, i]
            counts[0] += 1
            factor = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err**-0.2))
            if rejected:
                factor = min(factor, 1.0)
            h = h * factor
            rejected = False
        else:
            h = h * max(0.2, 0.9 * err**-0.2)
            rejected = True
    return 0, h


@njit(cache=True, error_model="numpy")
def solve_periodic(
    y0, p, tab, period, out_t, rtol, atol, max_step, max_steps, max_revs, settle_tol, settle_w, out
):
    """Integrate revolutions until periodic; fill ``out`` for the last one.

    Returns
    -------
    status : int
    revolutions : int
        Revolutions integrated (the last one is the output).
    counts : numpy.ndarray
        ``[accepted steps, right-hand-side evaluations]``.
    y_end : numpy.ndarray
        State at the end of the last revolution.
    """
    y = y0.copy()
    counts = np.zeros(2, dtype=np.int64)
    h = max_step * 0.1
    start = np.empty(y.size)
    for rev in range(max_revs):
        for i in range(y.size):
            start[i] = y[i]
        status, h = _revolution(  # every revolution over [0, period]: the model is periodic
            y,
            0.0,
            period,
            p,
            tab,
            out_t,
            out,
            rtol,
            atol,
            h,
            max_step,
            max_steps,
            counts,
        )
        if status != 0:
            return status, rev + 1, counts, y
        change = 0.0
        for i in range(y.size):
            change = max(change, abs(y[i] - start[i]) * settle_w[i])
        if change <= settle_tol:
            return 0, rev + 1, counts, y
    return 1, max_revs, counts, y


@njit(cache=True, error_model="numpy")
def rhs_compiled(t, y, p, tab):
    """Compiled :func:`valveid.dynamics.model.rhs`, for scipy's integrators."""
    return rhs(t, y, p, tab)


@njit(cache=True, error_model="numpy")
def along(t, y, p, tab):
    """Internal forces (columns as ``model.rhs_into`` writes them) and state derivatives at
    each time ``t[j]`` and state ``y[j]``.

    Returns
    -------
    forces : numpy.ndarray
        ``(t.size, n_force(p))``.
    dydt : numpy.ndarray
        ``(t.size, y.shape[1])``.
    """
    forces = np.empty((t.size, n_force(p)))
    dydt = np.empty((t.size, y.shape[1]))
    for j in range(t.size):
        rhs_into(t[j], y[j], p, tab, forces[j], dydt[j])
    return forces, dydt


@njit(cache=True, parallel=True, error_model="numpy")
def solve_periodic_batch(
    y0s,
    pvecs,
    tab,
    period,
    out_t,
    rtol,
    atol,
    max_step,
    max_steps,
    max_revs,
    settle_tol,
    settle_w,
    out,
    y_end,
):
    """:func:`solve_periodic` for each row of ``pvecs`` from the start state ``y0s[s]``, in
    parallel; ``out`` is 3-D and ``y_end`` receives each set's final state."""
    n_sets = pvecs.shape[0]
    status = np.empty(n_sets, dtype=np.int64)
    revs = np.empty(n_sets, dtype=np.int64)
    counts = np.empty((n_sets, 2), dtype=np.int64)
    for s in prange(n_sets):
        st, rv, ct, ye = solve_periodic(
            y0s[s],
            pvecs[s],
            tab,
            period,
            out_t,
            rtol,
            atol,
            max_step,
            max_steps,
            max_revs,
            settle_tol,
            settle_w,
            out[s],
        )
        status[s] = st
        revs[s] = rv
        counts[s, 0] = ct[0]
        counts[s, 1] = ct[1]
        for i in range(ye.size):
            y_end[s, i] = ye[i]
    return status, revs, counts
