"""Compiled adaptive Dormand-Prince 5(4) integrator (numba), one or many parameter sets.

The method is scipy's ``RK45`` tableau (Dormand and Prince 1980) with its quartic dense output
(Shampine 1986), here fully compiled together with the right-hand side of
:mod:`valveid.dynamics.model`, so a step costs a few hundred nanoseconds instead of scipy's tens
of microseconds. Error control is the usual mixed absolute/relative RMS norm with a
per-component ``atol``. Contacts closing and opening are located, not stepped over: where a
contact's indicator changes sign within a step, the step is cut back to end just past the switch
(found on the step's interpolant), because the error estimate of a step with the damper's force
jump inside it cannot be trusted (docs/model.md, section 6, shows the agreement this gives).
The switches are also the revolution's events: each contact's intervals without force, with
the largest gap of each, are logged as the solver meets them. ``max_step`` is a safety cap, and
``max_steps`` per revolution makes a pathological parameter set fail quickly instead of
hanging.

Revolutions are integrated one after another from the given start state, each over the same
times ``[0, period]`` (the model is periodic in cam angle, and the table lookup then never wraps
by more than one revolution), from the third on starting from an extrapolation of the periodic
state (:func:`solve_periodic`), until the state at the end of a revolution differs from the
state at its start by less than ``settle_tol`` (weighted by ``settle_w``): that revolution is
the periodic steady state and is the one written to the output. Status codes: :data:`OK`,
:data:`NOT_SETTLED` (result usable, flagged), :data:`MAX_STEPS`, :data:`STEP_UNDERFLOW`,
:data:`NONFINITE`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from valveid.dynamics.model import (
    DEL_CAM,
    EL_CAM,
    HLA,
    N_CONTACTS,
    ON_CAM,
    ON_SEAT,
    n_force,
    rhs,
    rhs_into,
)
from valveid.dynamics.numba_cache import drop_stale_cache

OK, NOT_SETTLED, MAX_STEPS, STEP_UNDERFLOW, NONFINITE = 0, 1, 2, 3, 4
SWITCH_TOL_S = 1e-10  # a step ends at most this long after a contact switch within it
ANDERSON_DEPTH = 2  # residual differences in the settling extrapolation (_anderson: 1 or 2)
ANDERSON_TRUST = 10.0  # largest extrapolation step, in units of the last revolution's change
# The event log of a revolution: per contact (cam, tappet, valve, seat) up to MAX_EVENTS
# intervals where it carried no force, each a row of EV_* columns: when it opened and closed
# (s into the revolution), its smallest elastic force (N; negative: the surfaces were apart by
# -EV_PEAK_EL / k) and when, the valve velocity at closing (m/s), and flags (EV_AT_START: open
# when the revolution began, EV_AT_END: still open when it ended).
MAX_EVENTS = 64
EV_OPEN_T, EV_CLOSE_T, EV_PEAK_EL, EV_PEAK_T, EV_VALVE_V, EV_FLAGS = range(6)
N_EVCOL = 6
EV_AT_START, EV_AT_END = 1.0, 2.0
STATUS_TEXT = {
    OK: "settled periodic solution",
    NOT_SETTLED: "did not settle to a periodic state within the revolution limit",
    MAX_STEPS: "step limit reached: try a larger max_steps or check the parameters",
    STEP_UNDERFLOW: "step size underflow: the equations are too stiff for these parameters",
    NONFINITE: "the state became non-finite: the parameters are unphysical",
}


# LLVM's fast-math flags for the integrator's hot loop (reciprocals, fused multiply-adds,
# reassociated sums, approximate ``pow``); they change only rounding, far inside the tolerances.
# Left out: the flags that assume no inf or nan (a blown-up state must still fail
# ``np.isfinite`` and be reported as NONFINITE), and "nsz", with which a freshly compiled solver
# and one loaded from numba's cache gave results that differ in the last bits.
# ``rhs_compiled`` and ``along`` stay strict IEEE: the reference solver and the output forces use
# them.
_FAST = {"arcp", "contract", "reassoc", "afn"}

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


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _dense_weights(h, x, w):
    """The 7 stage weights of the step's quartic interpolant at fraction ``x``, into ``w``."""
    x2 = x * x
    for m in range(7):
        w[m] = h * x * (_P[m, 0] + _P[m, 1] * x + _P[m, 2] * x2 + _P[m, 3] * x2 * x)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _dense(y, k, h, x, out, w):
    """The step's quartic interpolant at fraction ``x`` of the step, written into ``out``
    (``w``: work space for the 7 stage weights)."""
    _dense_weights(h, x, w)
    for i in range(y.size):
        acc = 0.0
        for m in range(7):
            acc += w[m] * k[m, i]
        out[i] = y[i] + acc


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _dense_columns(y, k, h, x, cols, out, w):
    """:func:`_dense` of the state columns ``cols`` only, ``out[c]`` receiving column
    ``cols[c]``: the output grid's interpolation costs by the columns a caller reads."""
    _dense_weights(h, x, w)
    for c in range(cols.size):
        i = cols[c]
        acc = 0.0
        for m in range(7):
            acc += w[m] * k[m, i]
        out[c] = y[i] + acc


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _switch(y, k, t, h, p, tab, on0, f, ytmp, scratch, w, counts, hyd):
    """Earliest contact switch within a step, as a fraction of the step.

    A contact switches where its indicator (``f[ON_CAM:ON_SEAT + 1]``, see
    ``model._contact_indicator``) changes sign: it closes (the damper's force jumps from nothing
    to the closing speed times its coefficient) or opens (the force's slope jumps). ``on0`` holds
    the indicators at the step's start, ``f`` the forces at its end. Returns 2.0 when no contact
    switches, else a fraction at or just past (within ``SWITCH_TOL_S``) the first crossing,
    found on the step's interpolant by the Illinois method. ``k[7]``, ``ytmp``, ``scratch`` and
    ``w`` are work space.
    """
    x_first = 2.0
    for c in range(ON_CAM, ON_SEAT + 1):
        closed = on0[c - ON_CAM] > 0.0
        if (f[c] > 0.0) == closed:
            continue
        a, fa, b, fb = 0.0, on0[c - ON_CAM], 1.0, f[c]
        side = 0
        for _ in range(100):
            if (b - a) * h <= SWITCH_TOL_S:
                break
            x = (a * fb - b * fa) / (fb - fa)
            x = min(max(x, a + 0.01 * (b - a)), b - 0.01 * (b - a))  # stay inside the bracket
            _dense(y, k, h, x, ytmp, w)
            rhs_into(t + x * h, ytmp, p, tab, scratch, k[7], False, hyd)
            counts[1] += 1
            fx = scratch[c]
            if (fx > 0.0) == closed:
                a, fa = x, fx
                if side == -1:
                    fb *= 0.5
                side = -1
            else:
                b, fb = x, fx
                if side == 1:
                    fa *= 0.5
                side = 1
        x_first = min(x_first, b)
    return x_first


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _hermite_min(a, ma, b, mb):
    """Smallest value on ``[0, 1]`` of the cubic with values ``a``, ``b`` and slopes ``ma``,
    ``mb`` at its ends, and where it is: ``(value, x)``."""
    best, at = (a, 0.0) if a <= b else (b, 1.0)
    qa = 6.0 * (a - b) + 3.0 * (ma + mb)  # the derivative, qa x^2 + qb x + qc
    qb = -6.0 * (a - b) - 4.0 * ma - 2.0 * mb
    qc = ma
    if qa == 0.0:
        roots = (-qc / qb if qb != 0.0 else -1.0, -1.0)
    else:
        disc = qb * qb - 4.0 * qa * qc
        if disc < 0.0:
            return best, at
        sq = np.sqrt(disc)
        roots = ((-qb - sq) / (2.0 * qa), (-qb + sq) / (2.0 * qa))
    for x in roots:
        if 0.0 < x < 1.0:
            x2 = x * x
            v = (2 * x2 * x - 3 * x2 + 1) * a + (x2 * x - 2 * x2 + x) * ma
            v += (3 * x2 - 2 * x2 * x) * b + (x2 * x - x2) * mb
            if v < best:
                best, at = v, x
    return best, at


@njit(cache=True, error_model="numpy")
def _log_open(evlog, evn, c, t, el, flags):
    """Start contact ``c``'s next open interval at ``t``."""
    if evn[c] < MAX_EVENTS:
        row = evlog[c, evn[c]]
        row[EV_OPEN_T] = t
        row[EV_CLOSE_T] = t
        row[EV_PEAK_EL] = el
        row[EV_PEAK_T] = t
        row[EV_VALVE_V] = 0.0
        row[EV_FLAGS] = flags


@njit(cache=True, error_model="numpy")
def _log_close(evlog, evn, c, t, valve_v, flags):
    """End contact ``c``'s open interval at ``t``."""
    if evn[c] < MAX_EVENTS:
        row = evlog[c, evn[c]]
        row[EV_CLOSE_T] = t
        row[EV_VALVE_V] = valve_v
        row[EV_FLAGS] += flags
    evn[c] += 1


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _revolution(
    y,
    t0,
    t1,
    p,
    tab,
    out_t,
    out,
    out_cols,
    rtol,
    atol,
    h,
    max_step,
    max_steps,
    counts,
    evlog,
    evn,
    hyd,
):
    """Integrate one revolution from ``t0`` to ``t1`` in place; return (status, last step).

    A step within which a contact closes or opens is cut back to end just past the switch (see
    :func:`_switch`), so that no step carries the force's jump or kink inside it, where the
    error estimate cannot be trusted; the step after the switch resumes at the size the
    controller had before it. The switches are the revolution's events: each contact's open
    intervals are written to ``evlog`` (``evn`` counts them), with the smallest elastic force
    of each, found on the cubic through each step's end values and rates, so that events do not
    depend on any output grid. ``out[j]`` receives the state columns ``out_cols`` at ``out_t[j]``.
    """
    n = y.size
    nq = n // 2
    k = np.empty((8, n))  # the 7 stages, and a scratch row for the switch search
    ytmp = np.empty(n)
    ynew = np.empty(n)
    f = np.empty(n_force(p))
    scratch = np.empty(n_force(p))
    w = np.empty(7)
    on0 = np.empty(N_CONTACTS)  # contact indicators at the step's start
    el0 = np.empty(N_CONTACTS)  # elastic forces at the step's start
    del0 = np.empty(N_CONTACTS)  # and their rates
    rhs_into(t0, y, p, tab, f, k[0], False, hyd)
    for c in range(N_CONTACTS):
        on0[c] = f[ON_CAM + c]
        el0[c] = f[EL_CAM + c]
        del0[c] = f[DEL_CAM + c]
        evn[c] = 0
        if on0[c] <= 0.0:
            _log_open(evlog, evn, c, 0.0, el0[c], EV_AT_START)
    counts[1] += 1
    t = t0
    j = 0
    n_out = out_t.size
    rejected = False
    h_resume = 0.0  # > 0 while steps are cut back to a switch: the step size to resume at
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
            rhs_into(t + _C[s] * h, ytmp, p, tab, f, k[s], False, hyd)
        for i in range(n):
            acc = 0.0
            for m in range(6):
                acc += _B[m] * k[m, i]
            ynew[i] = y[i] + h * acc
        rhs_into(t + h, ynew, p, tab, f, k[6], False, hyd)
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
        x_switch = 2.0
        for c in range(N_CONTACTS):  # the search only when a sign changed: calls cost
            if (f[ON_CAM + c] > 0.0) != (on0[c] > 0.0):
                x_switch = _switch(y, k, t, h, p, tab, on0, f, ytmp, scratch, w, counts, hyd)
                break
        if x_switch < 1.0 and (1.0 - x_switch) * h > SWITCH_TOL_S:
            if h_resume == 0.0:
                h_resume = h
            h = x_switch * h
            rejected = True
            continue
        if err <= 1.0:
            t_new = t + h
            while j < n_out and t0 + out_t[j] <= t_new:
                _dense_columns(y, k, h, (t0 + out_t[j] - t) / h, out_cols, out[j], w)
                j += 1
            for c in range(N_CONTACTS):
                on1 = f[ON_CAM + c]
                if on0[c] <= 0.0 and evn[c] < MAX_EVENTS:  # open over the step: its deepest gap
                    low, x = _hermite_min(el0[c], h * del0[c], f[EL_CAM + c], h * f[DEL_CAM + c])
                    row = evlog[c, evn[c]]
                    if low < row[EV_PEAK_EL]:
                        row[EV_PEAK_EL] = low
                        row[EV_PEAK_T] = t + x * h
                if on0[c] <= 0.0 < on1:
                    _log_close(evlog, evn, c, t_new, ynew[nq], 0.0)
                elif on1 <= 0.0 < on0[c]:
                    _log_open(evlog, evn, c, t_new, f[EL_CAM + c], 0.0)
                on0[c] = on1
                el0[c] = f[EL_CAM + c]
                del0[c] = f[DEL_CAM + c]
            t = t_new
            for i in range(n):
                y[i] = ynew[i]
                k[0, i] = k[6, i]
            counts[0] += 1
            if x_switch <= 1.0 and h_resume > 0.0:  # just past a switch: resume the step size
                h = h_resume
                h_resume = 0.0
            else:
                factor = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err**-0.2))
                if rejected:
                    factor = min(factor, 1.0)
                h = h * factor
            rejected = False
        else:
            h = h * max(0.2, 0.9 * err**-0.2)
            rejected = True
    for c in range(N_CONTACTS):
        if on0[c] <= 0.0:
            _log_close(evlog, evn, c, t1 - t0, y[nq], EV_AT_END)
    return 0, h


@njit(cache=True, error_model="numpy")
def _anderson(starts, ends, kept, w, y):
    """Anderson's extrapolation of a fixed point of the revolution map, written into ``y``.

    ``ends[i]`` is the state one revolution after ``starts[i]`` (oldest first; the first
    ``kept``, 2 or 3, are used).
    With the residuals ``r_i = ends[i] - starts[i]`` (weighted by ``w``) and their differences
    ``d_j = r_{j+1} - r_j``, the coefficients ``g`` minimise ``|r_last - sum_j g_j d_j|``, and
    the next start is ``ends[-1] - sum_j g_j (ends[j+1] - ends[j])`` (Walker and Ni 2011,
    "Anderson acceleration for fixed-point iterations", SIAM J. Numer. Anal. 49, eq. 1.1, in
    difference form). The one or two normal equations are summed and solved in closed form,
    without ``np.linalg`` or ``np.dot``, which make the first compile much slower for a 2 x 2
    system. The step beyond ``ends[-1]`` is cut back to at most :data:`ANDERSON_TRUST` times
    the last residual (weighted, largest component): a geometric series with a contraction of
    0.9 per revolution needs 9 times, and a drift that is not geometric (a lash adjuster pumping
    up towards a saturation) is not thrown far past where it saturates.
    """
    m = kept - 1
    a11 = a12 = a22 = b1 = b2 = 0.0  # the normal equations
    residual = 0.0
    for i in range(y.size):
        r = (ends[m, i] - starts[m, i]) * w[i]
        residual = max(residual, abs(r))
        d1 = ((ends[1, i] - starts[1, i]) - (ends[0, i] - starts[0, i])) * w[i]
        d2 = r - (ends[1, i] - starts[1, i]) * w[i] if m == 2 else 0.0
        a11 += d1 * d1
        a12 += d1 * d2
        a22 += d2 * d2
        b1 += d1 * r
        b2 += d2 * r
    a11 = a11 * (1.0 + 1e-12) + 1e-300  # a whisker of ridge: nearly equal residuals still solve
    a22 = a22 * (1.0 + 1e-12) + 1e-300
    if m == 1:
        g1, g2 = b1 / a11, 0.0
    else:
        det = a11 * a22 - a12 * a12
        g1, g2 = (b1 * a22 - b2 * a12) / det, (a11 * b2 - a12 * b1) / det
    step = 0.0
    for i in range(y.size):
        y[i] = ends[m, i] - g1 * (ends[1, i] - ends[0, i])
        if m == 2:
            y[i] -= g2 * (ends[2, i] - ends[1, i])
        step = max(step, abs(y[i] - ends[m, i]) * w[i])
    reach = ANDERSON_TRUST * residual
    if step > reach:  # a trust region: a drift that is not linear is not extrapolated far
        for i in range(y.size):
            y[i] = ends[m, i] + (y[i] - ends[m, i]) * (reach / step)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def solve_periodic(
    y0,
    p,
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
    out_cols,
    evlog,
    evn,
    hyd=None,
):
    """Integrate revolutions until periodic; fill ``out`` and the event log for the last one.

    From the third revolution on, each starts from Anderson's extrapolation of the periodic
    state (:func:`_anderson`) instead of the previous revolution's end: the slowest transient,
    spring surge, decays only about tenfold per revolution at high speed, and the extrapolation
    removes it in fewer revolutions (docs/model.md, section 6). A revolution whose change grew
    starts the extrapolation afresh. Settling is judged, as without it, on a whole revolution
    integrated from its start state, and the last revolution is never followed by an
    extrapolation, so ``y_end`` is always an integrated state. The hydraulic lash adjuster's
    slow modes (a pump-up leaking away through the clearance, a drift towards pump-up) are
    handled by the same extrapolation, bounded by its trust region (docs/model.md, section 6).
    ``out[j]`` receives the state columns ``out_cols`` (all: ``np.arange(y0.size)``) at
    ``out_t[j]``; ``evlog`` and ``evn`` the event log of the last revolution
    (:data:`EV_OPEN_T` ...).
    ``hyd`` is the hydraulic lash adjuster's block of ``p`` (``model.hydraulic_block``), None
    for the paper's variant; a hydraulic vector without it is refused.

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
    if hyd is None and p[HLA] != 0.0:
        raise ValueError("a hydraulic lash adjuster's vector needs its block (hyd)")
    n = y0.size
    y = y0.copy()
    counts = np.zeros(2, dtype=np.int64)
    h = max_step * 0.1
    starts = np.empty((ANDERSON_DEPTH + 1, n))  # the latest revolutions' start states
    ends = np.empty((ANDERSON_DEPTH + 1, n))  # and their end states
    kept = 0
    last_change = np.inf
    for rev in range(max_revs):
        if kept == ANDERSON_DEPTH + 1:  # drop the oldest pair
            for r in range(ANDERSON_DEPTH):
                for i in range(n):
                    starts[r, i] = starts[r + 1, i]
                    ends[r, i] = ends[r + 1, i]
            kept -= 1
        for i in range(n):
            starts[kept, i] = y[i]
        status, h = _revolution(  # every revolution over [0, period]: the model is periodic
            y,
            0.0,
            period,
            p,
            tab,
            out_t,
            out,
            out_cols,
            rtol,
            atol,
            h,
            max_step,
            max_steps,
            counts,
            evlog,
            evn,
            hyd,
        )
        if status != 0:
            return status, rev + 1, counts, y
        change = 0.0
        for i in range(n):
            ends[kept, i] = y[i]
            change = max(change, abs(y[i] - starts[kept, i]) * settle_w[i])
        if change <= settle_tol:
            return 0, rev + 1, counts, y
        if change > last_change:  # not contracting here: restart from plain revolutions
            for i in range(n):
                starts[0, i] = starts[kept, i]
                ends[0, i] = ends[kept, i]
            kept = 0
        last_change = change
        kept += 1
        if kept > 1 and rev + 1 < max_revs:
            _anderson(starts, ends, kept, settle_w, y)
    return 1, max_revs, counts, y


@njit(cache=True, error_model="numpy")
def rhs_compiled(t, y, p, tab, hyd=None):
    """Compiled :func:`valveid.dynamics.model.rhs`, for scipy's integrators."""
    return rhs(t, y, p, tab, hyd)


@njit(cache=True, error_model="numpy")
def along(t, y, p, tab, hyd=None):
    """Internal forces (columns as ``model.rhs_into`` writes them) and state derivatives at
    each time ``t[j]`` and state ``y[j]`` (``hyd`` as for :func:`solve_periodic`).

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
        rhs_into(t[j], y[j], p, tab, forces[j], dydt[j], True, hyd)
    return forces, dydt


@njit(cache=True, parallel=True, error_model="numpy", fastmath=_FAST)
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
    out_cols,
    y_end,
    evlog,
    evn,
    hyds=None,
):
    """:func:`solve_periodic` for each row of ``pvecs`` from the start state ``y0s[s]``, in
    parallel, every set's output of the columns ``out_cols``; ``out``, ``evlog`` and ``evn``
    have a leading set axis and ``y_end`` receives
    each set's final state. ``hyds``: the sets' hydraulic blocks, or None (paper variant)."""
    n_sets = pvecs.shape[0]
    status = np.empty(n_sets, dtype=np.int64)
    revs = np.empty(n_sets, dtype=np.int64)
    counts = np.empty((n_sets, 2), dtype=np.int64)
    settings = (period, out_t, rtol, atol, max_step, max_steps, max_revs, settle_tol, settle_w)
    if hyds is None:
        for s in prange(n_sets):
            st, rv, ct, ye = solve_periodic(
                y0s[s], pvecs[s], tab, *settings, out[s], out_cols, evlog[s], evn[s]
            )
            _store(s, st, rv, ct, ye, status, revs, counts, y_end)
    else:
        for s in prange(n_sets):
            st, rv, ct, ye = solve_periodic(
                y0s[s], pvecs[s], tab, *settings, out[s], out_cols, evlog[s], evn[s], hyds[s]
            )
            _store(s, st, rv, ct, ye, status, revs, counts, y_end)
    return status, revs, counts


@njit(cache=True)
def _store(s, st, rv, ct, ye, status, revs, counts, y_end):
    """One set's results into the batch's arrays."""
    status[s] = st
    revs[s] = rv
    counts[s, 0] = ct[0]
    counts[s, 1] = ct[1]
    for i in range(ye.size):
        y_end[s, i] = ye[i]


# numba watches only this file; the model it inlines must renew the cache too
drop_stale_cache(globals())
