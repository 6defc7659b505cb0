"""The identification problem: records, a valve train, free parameters, priors and noise.

:class:`Problem` turns a parameter vector ``theta`` (free registry parameters first, then the
per-record nuisance terms) into model predictions at every record's angles, weighted
residuals, a Gaussian log-likelihood and a log-prior. It is the one objective shared by least
squares (:mod:`valveid.identification.least_squares`) and MCMC
(:mod:`valveid.identification.mcmc`).

How a batch of ``n`` parameter sets is evaluated:

1. each set's solver vector is built once (:func:`valveid.dynamics.model.build_vector`); the
   vectors for the other camshaft speeds differ only in the angular speed entry;
2. records are grouped by camshaft speed, and for each speed :meth:`ForwardModel.solve_vectors`
   is called *once* for all ``n`` sets (compiled, parallel over sets) on a uniform dense grid of
   0.25 cam degrees over one revolution;
3. the dense solution is interpolated to each record's angles shifted by its phase nuisance:
   cubic Hermite for displacements (the solver's velocities give the slopes, so the error is
   O(h^4), about 1e-7 mm), four-point cubic Lagrange for the valve velocity; an offset nuisance
   is then added.

A set whose solve fails (status other than ``OK`` / ``NOT_SETTLED``, a non-finite state, or a
parameter combination without static equilibrium) gets ``-inf`` log-likelihood and is counted
in :attr:`Problem.failures`; nothing is raised. :attr:`Problem.evaluations` counts parameter
sets evaluated through all camshaft speeds (one "forward solve" of the whole data set).

Examples
--------
>>> import numpy as np
>>> from valveid import Valvetrain
>>> from valveid.io.records import make_record
>>> vt = Valvetrain.default()
>>> res = vt.simulate(1500.0, angles_deg=np.arange(-60.0, 60.0, 2.0))
>>> rec = make_record(res.frame["cam_angle_deg"], 1500.0,
...                   {"valve_lift_mm": res.frame["valve_lift_mm"]})
>>> prob = Problem([rec], vt, free=["alpha", "c_cam"], noise={"valve_lift_mm": 0.002})
>>> prob.names
['alpha', 'c_cam']
>>> theta = prob.default_theta()[None, :]
>>> bool(prob.log_posterior(theta)[0] > -np.inf)
True
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from valveid.dynamics import model as m
from valveid.dynamics.simulate import SolverSettings
from valveid.dynamics.solvers.compiled import MAX_STEPS, NOT_SETTLED, OK, STEP_UNDERFLOW
from valveid.errors import ConfigError, ParameterError, ValveidError
from valveid.identification.fit_config import (
    NoiseSettings,
    NuisanceSettings,
    Prior,
    check_box,
)
from valveid.io.records import Record, make_record, read_record
from valveid.parameters import (
    HLA_PARAMETERS,
    REGISTRY,
    check_values,
    degenerate_pairs,
    spec,
    unused_parameters,
)
from valveid.valvetrain import Valvetrain

logger = logging.getLogger(__name__)

DEFAULT_FREE = ("alpha", "beta", "c_cam", "c_tappet", "c_valve")
#: The default free parameters with the hydraulic lash adjuster (``[tappet] hla``), whose own
#: physical parameters replace the paper's blend coefficients.
DEFAULT_FREE_HYDRAULIC = ("hla_air_fraction", "hla_clearance", "c_cam", "c_tappet", "c_valve")
DENSE_STEP_DEG = 0.25
#: Solver accuracy for identification. At rtol 1e-8 (the simulator's default) the adaptive
#: step sequence leaves a chi-square "roughness" of about 0.1 between nearby parameter sets
#: (0.3 at rtol 1e-7), comparable to the whole chi-square change of a weakly identified
#: damping coefficient across its box, which traps the optimiser in spurious local minima;
#: rtol 1e-9 brings it to about 0.01 for some 30-50 % more cost. Solves start from the static
#: equilibrium, so the objective is a pure function of theta. A smooth solve takes about 1,600
#: steps a revolution at rtol 1e-9; a set that hits the 20,000-step limit (a stiff corner of
#: the box where the explicit solver is stability-bound) is re-solved once with
#: :data:`FALLBACK_SETTINGS`, the simulator's default, rather than spending 200,000 steps at
#: the tighter tolerance.
FIT_SETTINGS = SolverSettings(rtol=1e-9, atol_m=1e-12, max_steps=20_000)
FALLBACK_SETTINGS = SolverSettings()
#: Solver accuracy for MCMC (:meth:`Problem.for_sampling`): the simulator's tolerances. Their
#: chi-square roughness of about 0.1 is 0.05 in log-likelihood, far below the posterior's own
#: scale (one standard deviation is 1 in chi-square); only an optimiser's finite differences
#: need the smoother FIT_SETTINGS. About 30 % fewer steps a revolution.
SAMPLE_SETTINGS = SolverSettings(max_steps=20_000)
#: Weighted residual given to every sample of a failed solve in :meth:`Problem.residuals`.
FAILED_RESIDUAL = 1e3
# channel -> (state column, is a velocity, factor to channel units); velocities follow the
# displacements in the state, so the valve velocity is column n_state // 2.
_CHANNEL = {
    "valve_lift_mm": (0, False, 1e3),
    "tappet_disp_mm": (1, False, 1e3),
    "valve_velocity_m_s": (0, True, 1.0),
}


class Problem:
    """A joint fit of records at one or several camshaft speeds.

    Parameters
    ----------
    records : list of Record
        Measured records; records at different speeds share the physical parameters.
    valvetrain : Valvetrain
        The model (its parameters are the defaults of everything not free).
    free : list of str, optional
        Free registry parameters; default :data:`DEFAULT_FREE`, or
        :data:`DEFAULT_FREE_HYDRAULIC` for a valve train with the hydraulic lash adjuster.
        Parameters of the other lash-adjuster variant
        (:data:`valveid.parameters.HLA_PARAMETERS`) are refused.
    fixed : dict, optional
        Registry overrides applied to every solve (SI); may not name a free parameter.
    noise : dict, optional
        Noise standard deviation per channel (channel units). Channels left out hold a rough
        guess (:data:`~valveid.identification.fit_config.NOISE_GUESS`) that
        :func:`~valveid.identification.least_squares.fit` replaces by an estimate.
    nuisance : bool or dict
        ``True`` adds per record ``phase_r<i>`` (cam deg, +/-2) and ``offset_<channel>_r<i>``
        (+/-0.2 channel units) for its displacement channels; a dict sets
        ``phase``, ``offset``, ``phase_bound_deg``, ``offset_bound``, ``offset_channels``.
    priors : dict, optional
        Per free name, ``{"dist": "uniform"|"normal"|"lognormal", ...}``
        (:mod:`valveid.identification.fit_config`). A uniform prior sets the box.
    bounds : dict, optional
        Per free name, ``(lower, upper)``; default the registry's ``fit_bounds``.
    settings : SolverSettings, optional
        Solver accuracy for every solve; default :data:`FIT_SETTINGS`.

    Raises
    ------
    ParameterError
        Unknown, duplicated or fixed-and-free names (the message lists the valid ones), or
        bounds outside the registry bounds.
    ConfigError
        No records, bad priors, noise or nuisance settings.
    """

    def __init__(
        self,
        records: Sequence[Record],
        valvetrain: Valvetrain,
        free: Sequence[str] | None = None,
        fixed: Mapping[str, float] | None = None,
        noise: Mapping[str, float] | None = None,
        nuisance: bool | Mapping[str, Any] = False,
        priors: Mapping[str, Mapping[str, Any]] | None = None,
        *,
        bounds: Mapping[str, Sequence[float]] | None = None,
        settings: SolverSettings | None = None,
        _noise_settings: NoiseSettings | None = None,
    ) -> None:
        self.records = list(records)
        if not self.records:
            raise ConfigError("an identification problem needs at least one record")
        self.valvetrain = valvetrain
        self.settings = settings or FIT_SETTINGS
        self.fixed = check_values(dict(fixed or {}), context="fixed")
        default = DEFAULT_FREE if valvetrain.hla == "paper" else DEFAULT_FREE_HYDRAULIC
        self.names_physical = self._check_free(list(default if free is None else free))
        self.nuisance = NuisanceSettings.from_arg(nuisance)
        self.names_nuisance, self._nuis_index = self._nuisance_names()
        self.names: list[str] = [*self.names_physical, *self.names_nuisance]
        self.priors, self.bounds = self._priors_and_bounds(priors or {}, bounds or {})
        self.channels = sorted(
            {c for r in self.records for c in r.channels}, key=list(_CHANNEL).index
        )
        self.noise = _noise_settings or NoiseSettings.from_arg(noise, self.channels)
        self.failures = 0
        self.evaluations = 0
        self.retries = 0  # solves repeated with FALLBACK_SETTINGS
        self._starts: dict[float, np.ndarray] = {}  # camshaft rpm -> start state (for_sampling)
        self._setup_model()

    # ----------------------------------------------------------------- construction
    def _check_free(self, free: list[str]) -> list[str]:
        for name in free:
            if name not in REGISTRY:
                raise ParameterError(
                    f"unknown free parameter '{name}'; valid: {', '.join(REGISTRY)}"
                )
        unused = [n for n in free if n in unused_parameters(self.valvetrain.hla)]
        if unused:
            raise ParameterError(
                f"free parameter(s) {', '.join(unused)} do not enter the model with the "
                f"'{self.valvetrain.hla}' lash adjuster ([tappet] hla); its own: "
                f"{', '.join(HLA_PARAMETERS[self.valvetrain.hla])}"
            )
        dup = sorted({n for n in free if free.count(n) > 1})
        if dup:
            raise ParameterError(f"free parameter(s) listed twice: {', '.join(dup)}")
        both = [n for n in free if n in self.fixed]
        if both:
            raise ParameterError(f"parameter(s) both free and fixed: {', '.join(both)}")
        if not free:
            raise ParameterError(f"no free parameter; choose from: {', '.join(REGISTRY)}")
        for a, b, what in degenerate_pairs(free):
            raise ParameterError(
                f"free parameters '{a}' and '{b}' enter the model only as their product ({what}):"
                f" the data cannot tell them apart; free one of them and fix the other"
            )
        return free

    def _nuisance_names(self) -> tuple[list[str], list[dict[str, int]]]:
        names: list[str] = []
        index: list[dict[str, int]] = []
        k = len(self.names_physical)

        def column(name: str) -> int:
            if name not in names:
                names.append(name)
            return k + names.index(name)

        for i, rec in enumerate(self.records):
            tag = "shared" if self.nuisance.shared else f"r{i}"
            idx: dict[str, int] = {}
            if self.nuisance.offset:
                for c in rec.channels:
                    if c in self.nuisance.offset_channels:
                        idx[c] = column(f"offset_{c}_{tag}")
            if self.nuisance.phase:
                idx["phase"] = column(f"phase_{tag}")
            index.append(idx)
        return names, index

    def nuisance_columns(self, record_index: int) -> dict[str, int]:
        """Columns of ``theta`` holding a record's nuisance terms: ``"phase"`` and channels."""
        return dict(self._nuis_index[record_index])

    def _priors_and_bounds(
        self, priors: Mapping[str, Any], bounds: Mapping[str, Any]
    ) -> tuple[dict[str, Prior], np.ndarray]:
        for what, table in (("prior", priors), ("bounds", bounds)):
            bad = [n for n in table if n not in self.names]
            if bad:
                raise ParameterError(
                    f"{what} for unknown or non-free name(s) {', '.join(bad)};"
                    f" free names: {', '.join(self.names)}"
                )
        out_priors: dict[str, Prior] = {}
        box = np.empty((len(self.names), 2))
        for j, name in enumerate(self.names):
            if name in REGISTRY:
                reg = (spec(name).lower, spec(name).upper)
                default = spec(name).fit_bounds
            else:
                half = (
                    self.nuisance.phase_bound_deg
                    if name.startswith("phase_")
                    else self.nuisance.offset_bound
                )
                reg, default = (-math.inf, math.inf), (-half, half)
            prior = Prior.from_dict(name, priors[name]) if name in priors else None
            if name in bounds:
                lo, hi = check_box(name, tuple(bounds[name]), reg)
            elif prior is not None and prior.dist == "uniform":
                lo, hi = check_box(name, (prior.a, prior.b), reg)
            else:
                lo, hi = default
            if prior is not None and prior.dist == "lognormal" and lo <= 0.0:
                lo = min(hi, 1e-12 * max(1.0, hi)) if lo == 0.0 else lo
                if lo <= 0.0:
                    raise ParameterError(f"lognormal prior for {name} needs a positive box")
            box[j] = lo, hi
            out_priors[name] = prior if prior is not None else Prior("uniform", lo, hi)
        return out_priors, box

    def _setup_model(self) -> None:
        fm = self.valvetrain.forward_model
        self._fm = fm
        self._grid = self.valvetrain.output_angles_rad(None, DENSE_STEP_DEG)
        self._g0 = float(self._grid[0])
        self._h = math.radians(DENSE_STEP_DEG)
        self._base = fm.resolve(self.fixed)
        self.speeds = sorted({float(r.cam_rpm) for r in self.records})
        self._rec_speed = [self.speeds.index(float(r.cam_rpm)) for r in self.records]
        self._slices: list[dict[str, slice]] = []
        sig: list[np.ndarray] = []
        data: list[np.ndarray] = []
        start = 0
        for rec in self.records:
            sl: dict[str, slice] = {}
            for c, values in rec.channels.items():
                sl[c] = slice(start, start + values.size)
                start += values.size
                data.append(np.asarray(values, dtype=float))
                sig.append(np.full(values.size, self.noise.sigma[c]))
            self._slices.append(sl)
        self.ndata = start
        self._data = np.concatenate(data)
        self._sigma = np.concatenate(sig)
        self._lognorm = float(
            np.sum(np.log(self._sigma)) + 0.5 * self.ndata * math.log(2 * math.pi)
        )

    def __repr__(self) -> str:
        speeds = ", ".join(f"{s:g}" for s in self.speeds)
        return (
            f"Problem({len(self.records)} records at {speeds} cam rpm, {self.ndata} samples, "
            f"free {self.names_physical}, {len(self.names_nuisance)} nuisance, "
            f"noise {self.noise.sigma})"
        )

    # ----------------------------------------------------------------- basic helpers
    @property
    def k(self) -> int:
        """Number of free parameters."""
        return len(self.names)

    @property
    def width(self) -> np.ndarray:
        """Box widths ``upper - lower``, the scale of each parameter."""
        return self.bounds[:, 1] - self.bounds[:, 0]

    def default_theta(self) -> np.ndarray:
        """Valve-train (registry) values of the free parameters clipped into the box; nuisance 0."""
        x = np.array([self._base[n] if n in REGISTRY else 0.0 for n in self.names])
        return np.clip(x, self.bounds[:, 0], self.bounds[:, 1])

    def values(self, theta: Sequence[float]) -> dict[str, float]:
        """``{name: value}`` for one parameter vector."""
        return {
            n: float(v) for n, v in zip(self.names, np.asarray(theta, dtype=float), strict=True)
        }

    def _replace(
        self, *, settings: SolverSettings | None = None, noise: NoiseSettings | None = None
    ) -> Problem:
        """A copy of this problem with other solver settings or noise."""
        return Problem(
            self.records,
            self.valvetrain,
            self.names_physical,
            self.fixed,
            nuisance=self.nuisance.to_dict() if self.nuisance.enabled else False,
            priors={n: p.to_dict() for n, p in self.priors.items()},
            bounds={n: tuple(b) for n, b in zip(self.names, self.bounds.tolist(), strict=True)},
            settings=settings or self.settings,
            _noise_settings=noise or self.noise,
        )

    def with_noise(self, sigma: Mapping[str, float]) -> Problem:
        """The same problem with the noise of the channels not given by the user replaced."""
        given = {c: self.noise.sigma[c] for c in self.noise.given}
        est = {c: float(v) for c, v in sigma.items() if c not in given}
        return self._replace(noise=NoiseSettings.from_arg(given, self.channels, est))

    def for_sampling(self, theta: Sequence[float]) -> Problem:
        """The same problem set up for MCMC around ``theta`` (the least-squares estimate).

        Solves use :data:`SAMPLE_SETTINGS`, and at each camshaft speed they start from the
        periodic state at ``theta`` instead of the static equilibrium. Every walker sits close
        to that state, so a solve settles in fewer revolutions (34 instead of 48 for 8 walkers
        near the truth in ``tests/identification/test_problem.py``), and the result is the same
        periodic state within the settling tolerance. The start states depend on ``theta`` alone,
        never on the chain's history, so the likelihood stays a pure function of the walker's
        position and a resumed chain continues exactly.
        """
        new = self._replace(settings=SAMPLE_SETTINGS)
        values = self._physical_values(np.asarray(theta, dtype=float))
        for speed in self.speeds:
            p = self._fm.vector(values, speed)[None, :]
            _, status, _, y_end = self._fm.solve_vectors(
                speed, p, angle_rad=self._grid, settings=new.settings, return_end=True
            )
            if status[0] == OK:
                new._starts[speed] = y_end[0]
        return new

    def _as_batch(self, theta: np.ndarray) -> np.ndarray:
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        if theta.ndim != 2 or theta.shape[1] != self.k:
            raise ParameterError(
                f"theta must have shape (n, {self.k}) for {self.names}, got {theta.shape}"
            )
        return theta

    # ----------------------------------------------------------------- priors
    def log_prior(self, theta: np.ndarray) -> np.ndarray:
        """Log prior density, ``(n, k) -> (n,)``; ``-inf`` outside the box."""
        theta = self._as_batch(theta)
        inside = np.all((theta >= self.bounds[:, 0]) & (theta <= self.bounds[:, 1]), axis=1)
        inside &= np.all(np.isfinite(theta), axis=1)
        out = np.zeros(theta.shape[0])
        for j, name in enumerate(self.names):
            out += self.priors[name].log_density(np.where(inside, theta[:, j], self.bounds[j, 0]))
        return np.where(inside, out, -np.inf)

    # ----------------------------------------------------------------- forward model
    def _physical_values(self, theta: np.ndarray) -> dict[str, float]:
        """Every registry value for one parameter vector (its physical part; nuisance terms
        that follow are ignored)."""
        values = dict(self._base)
        k = len(self.names_physical)
        values.update(zip(self.names_physical, theta[:k].tolist(), strict=True))
        return values

    def _solve(self, phys: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """Dense solutions per speed ``(n, n_grid, n_state)`` and a success flag per set."""
        n = phys.shape[0]
        ok = np.ones(n, dtype=bool)
        speed0 = self.speeds[0]
        base_vec = self._fm.vector(self._base, speed0)
        pvecs = np.empty((n, base_vec.size))
        for s in range(n):
            try:
                pvecs[s] = self._fm.vector(self._physical_values(phys[s]), speed0)
            except (ValveidError, ValueError, ZeroDivisionError, FloatingPointError):
                ok[s] = False
                pvecs[s] = base_vec
        dense = []
        for speed in self.speeds:
            pv = pvecs.copy()
            pv[:, m.OMEGA] = 2 * math.pi * speed / 60.0
            start = self._starts.get(speed)
            y0 = None if start is None else np.tile(start, (n, 1))
            states, status, _ = self._fm.solve_vectors(
                speed, pv, angle_rad=self._grid, settings=self.settings, y0=y0
            )
            retry = np.flatnonzero(((status == MAX_STEPS) | (status == STEP_UNDERFLOW)) & ok)
            if retry.size and self.settings != FALLBACK_SETTINGS:
                st2, status2, _ = self._fm.solve_vectors(
                    speed,
                    pv[retry],
                    angle_rad=self._grid,
                    settings=FALLBACK_SETTINGS,
                    y0=None if y0 is None else y0[retry],
                )
                states[retry], status[retry] = st2, status2
                self.retries += int(retry.size)
            ok &= (status == OK) | (status == NOT_SETTLED)
            half = states.shape[2] // 2
            ok &= np.all(np.isfinite(states[:, :, [0, 1, half, half + 1]]), axis=(1, 2))
            dense.append(states)
        self.evaluations += n
        self.failures += int(np.count_nonzero(~ok))
        return dense, ok

    def _channel(
        self,
        states: np.ndarray,
        rows: np.ndarray,
        phase_rad: np.ndarray,
        angles: np.ndarray,
        channel: str,
        omega: float,
    ) -> np.ndarray:
        """Interpolate one channel of ``states[rows]`` to ``angles + phase``: ``(n, m)``."""
        col, is_velocity, factor = _CHANNEL[channel]
        ngrid, half = states.shape[1], states.shape[2] // 2
        u = (np.mod(angles[None, :] + phase_rad[:, None] - self._g0, 2 * math.pi)) / self._h
        fl = np.floor(u)
        s = u - fl
        i0 = fl.astype(np.int64) % ngrid
        i1 = (i0 + 1) % ngrid
        r = rows[:, None]
        if not is_velocity:
            dcol = col + half
            v0, v1 = states[r, i0, col], states[r, i1, col]
            d0 = states[r, i0, dcol] * (self._h / omega)
            d1 = states[r, i1, dcol] * (self._h / omega)
            s2, s3 = s * s, s * s * s
            value = (
                (2 * s3 - 3 * s2 + 1) * v0
                + (s3 - 2 * s2 + s) * d0
                + (3 * s2 - 2 * s3) * v1
                + (s3 - s2) * d1
            )
        else:
            col = col + half
            im, i2 = (i0 - 1) % ngrid, (i0 + 2) % ngrid
            value = (
                -s * (s - 1) * (s - 2) / 6 * states[r, im, col]
                + (s + 1) * (s - 1) * (s - 2) / 2 * states[r, i0, col]
                - (s + 1) * s * (s - 2) / 2 * states[r, i1, col]
                + (s + 1) * s * (s - 1) / 6 * states[r, i2, col]
            )
        return value * factor

    def _model(
        self, dense: list[np.ndarray], rows: np.ndarray, theta: np.ndarray, record_index: int
    ) -> dict[str, np.ndarray]:
        """Model channels of one record, ``(n, m)`` each, for dense rows and nuisance theta."""
        rec = self.records[record_index]
        idx = self._nuis_index[record_index]
        speed = self.speeds[self._rec_speed[record_index]]
        omega = 2 * math.pi * speed / 60.0
        phase = np.radians(theta[:, idx["phase"]]) if "phase" in idx else np.zeros(theta.shape[0])
        states = dense[self._rec_speed[record_index]]
        out = {}
        for c in rec.channels:
            value = self._channel(states, rows, phase, rec.cam_angle_rad, c, omega)
            if c in idx:
                value = value + theta[:, idx[c]][:, None]
            out[c] = value
        return out

    def _weighted(self, dense: list[np.ndarray], rows: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Weighted residuals ``(model - data) / sigma``, ``(n, ndata)``."""
        out = np.empty((theta.shape[0], self.ndata))
        for i in range(len(self.records)):
            for c, value in self._model(dense, rows, theta, i).items():
                sl = self._slices[i][c]
                out[:, sl] = (value - self._data[sl]) / self._sigma[sl]
        return out

    def residuals_batch(self, theta: np.ndarray) -> np.ndarray:
        """Weighted residuals, ``(n, k) -> (n, ndata)``; NaN rows where a solve failed."""
        theta = self._as_batch(theta)
        dense, ok = self._solve(theta[:, : len(self.names_physical)])
        res = self._weighted(dense, np.arange(theta.shape[0]), theta)
        res[~ok] = np.nan
        return res

    def residuals(self, theta: Sequence[float]) -> np.ndarray:
        """Weighted residual vector ``(model - data) / sigma`` over all records and channels.

        A failed solve gives :data:`FAILED_RESIDUAL` everywhere (a huge, finite cost that an
        optimiser rejects) and is counted in :attr:`failures`.
        """
        res = self.residuals_batch(np.asarray(theta, dtype=float)[None, :])[0]
        return res if np.all(np.isfinite(res)) else np.full(self.ndata, FAILED_RESIDUAL)

    def chi_square(self, theta: np.ndarray) -> np.ndarray:
        """Sum of squared weighted residuals, ``(n, k) -> (n,)``; ``inf`` where a solve failed."""
        res = self.residuals_batch(theta)
        chi2 = np.sum(res * res, axis=1)
        return np.where(np.isfinite(chi2), chi2, np.inf)

    def log_likelihood(self, theta: np.ndarray) -> np.ndarray:
        """Gaussian log-likelihood, ``(n, k) -> (n,)``; ``-inf`` where a solve failed."""
        return -0.5 * self.chi_square(theta) - self._lognorm

    def log_posterior(self, theta: np.ndarray) -> np.ndarray:
        """Log prior plus log-likelihood, ``(n, k) -> (n,)``; no solve outside the prior."""
        theta = self._as_batch(theta)
        lp = self.log_prior(theta)
        good = np.isfinite(lp)
        if np.any(good):
            lp[good] = lp[good] + self.log_likelihood(theta[good])
        return lp

    def predict(self, theta: Sequence[float], record_index: int) -> dict[str, np.ndarray]:
        """Model channels at a record's angles (with its nuisance terms) for one theta.

        Raises
        ------
        SolverError
            If the solve fails.
        """
        from valveid.errors import SolverError

        if not 0 <= record_index < len(self.records):
            raise ParameterError(
                f"record_index must be in [0, {len(self.records)}), got {record_index}"
            )
        theta2 = self._as_batch(np.asarray(theta, dtype=float)[None, :])
        dense, ok = self._solve(theta2[:, : len(self.names_physical)])
        if not ok[0]:
            raise SolverError(f"forward solve failed for {self.values(theta2[0])}", "failed")
        return {
            c: v[0]
            for c, v in self._model(
                dense, np.zeros(1, dtype=np.int64), theta2, record_index
            ).items()
        }

    def jacobian(
        self, theta: Sequence[float], *, rel_step: float = 1e-2, central: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Weighted residuals and their finite-difference Jacobian at one theta.

        Steps are ``rel_step`` times each box width (the compiled solver's adaptive step
        sequence makes derivatives from much smaller steps noisy); physical parameters are
        perturbed in one parallel batch per speed, nuisance terms reuse the base solution.

        Returns
        -------
        residuals : numpy.ndarray
            ``(ndata,)`` at theta (:data:`FAILED_RESIDUAL` if it failed).
        jac : numpy.ndarray
            ``(ndata, k)`` derivatives in physical units; zero columns where no step could be
            solved.
        """
        x = np.asarray(theta, dtype=float)
        kp, k = len(self.names_physical), self.k
        h = rel_step * self.width
        up = np.where(x + h <= self.bounds[:, 1], h, -h)  # step inwards at the upper bound
        steps = [up] if not central else [h, -h]
        rows = [x]
        for st in steps:
            for j in range(k):
                xj = x.copy()
                xj[j] = np.clip(x[j] + st[j], self.bounds[j, 0], self.bounds[j, 1])
                rows.append(xj)
        thetas = np.array(rows)
        sets = [0] + [1 + i * k + j for i in range(len(steps)) for j in range(kp)]
        dense, ok_sets = self._solve(thetas[sets, :kp])
        row_map = np.zeros(thetas.shape[0], dtype=np.int64)
        row_map[sets] = np.arange(len(sets))
        res = self._weighted(dense, row_map, thetas)
        ok = ok_sets[row_map]
        if not ok[0]:
            return np.full(self.ndata, FAILED_RESIDUAL), np.zeros((self.ndata, k))
        jac = np.zeros((self.ndata, k))
        dx = thetas[1:] - x
        for j in range(k):
            if central:
                a, b = 1 + j, 1 + k + j
                if ok[a] and ok[b] and dx[a - 1, j] != dx[b - 1, j]:
                    jac[:, j] = (res[a] - res[b]) / (dx[a - 1, j] - dx[b - 1, j])
                    continue
                a = a if ok[a] else b
            else:
                a = 1 + j
            if ok[a] and dx[a - 1, j] != 0.0:
                jac[:, j] = (res[a] - res[0]) / dx[a - 1, j]
        return res[0], jac

    # ----------------------------------------------------------------- diagnostics
    def raw_residuals(self, theta: Sequence[float]) -> list[dict[str, np.ndarray]]:
        """Unweighted residuals ``model - data`` (channel units) per record and channel."""
        res = self.residuals_batch(np.asarray(theta, dtype=float)[None, :])[0] * self._sigma
        return [{c: res[sl] for c, sl in sl_rec.items()} for sl_rec in self._slices]

    # ----------------------------------------------------------------- serialisation
    def to_dict(self, base_dir: str | os.PathLike[str] | None = None) -> dict[str, Any]:
        """JSON-able definition; paths relative to ``base_dir`` when given, else absolute.

        Records without a file are stored inline (angles, speed, channels, metadata).
        """
        vt = self.valvetrain
        source = vt.config.source
        lift_table = None
        if vt.cam.name != Valvetrain._load_cam(vt.config).name:
            lift_table = _rel(vt.cam.name, base_dir)
        records = []
        for rec in self.records:
            if rec.path is not None:
                records.append({"path": _rel(rec.path, base_dir)})
            else:
                records.append(
                    {
                        "inline": {
                            "cam_rpm": rec.cam_rpm,
                            "cam_angle_deg": rec.cam_angle_deg.tolist(),
                            "channels": {c: v.tolist() for c, v in rec.channels.items()},
                            "metadata": dict(rec.metadata),
                        }
                    }
                )
        return {
            "format": "valveid-problem/1",
            "records": records,
            "valvetrain": {
                "file": source if source == "default" else _rel(source, base_dir),
                "lift_table": lift_table,
                "hla": vt.hla,
            },
            "free": list(self.names_physical),
            "names": list(self.names),
            "bounds": {
                n: [float(lo), float(hi)]
                for n, (lo, hi) in zip(self.names, self.bounds, strict=True)
            },
            "priors": {n: p.to_dict() for n, p in self.priors.items()},
            "noise": {"sigma": dict(self.noise.sigma), "given": sorted(self.noise.given)},
            "nuisance": self.nuisance.to_dict(),
            "fixed": dict(self.fixed),
            "settings": dataclasses.asdict(self.settings),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], base_dir: Path | None = None) -> Problem:
        """Rebuild a problem from :meth:`to_dict` output; relative paths against ``base_dir``.

        Raises
        ------
        ConfigError
            If a required key is missing.
        """
        try:
            base = Path(base_dir) if base_dir is not None else None
            records = []
            for item in d["records"]:
                if "path" in item:
                    records.append(read_record(_abs(item["path"], base)))
                else:
                    r = item["inline"]
                    records.append(
                        make_record(
                            r["cam_angle_deg"], r["cam_rpm"], r["channels"], r.get("metadata")
                        )
                    )
            vt_def = d["valvetrain"]
            vt = (
                Valvetrain.default()
                if vt_def["file"] == "default"
                else Valvetrain.from_toml(_abs(vt_def["file"], base))
            )
            if vt_def.get("lift_table"):
                vt = vt.with_cam(_abs(vt_def["lift_table"], base))
            if vt_def.get("hla", vt.hla) != vt.hla:  # a variant chosen in code, not in the file
                vt = vt.with_hla(vt_def["hla"])
            noise_d = d["noise"]
            noise = NoiseSettings.from_arg(
                {c: noise_d["sigma"][c] for c in noise_d.get("given", [])},
                sorted({c for r in records for c in r.channels}),
                noise_d["sigma"],
            )
            nuis = d.get("nuisance", {})
            return cls(
                records,
                vt,
                d["free"],
                d.get("fixed"),
                nuisance=nuis if nuis.get("phase") or nuis.get("offset") else False,
                priors=d.get("priors"),
                bounds=d.get("bounds"),
                settings=SolverSettings(**d.get("settings", {})),
                _noise_settings=noise,
            )
        except KeyError as exc:
            raise ConfigError(f"problem definition: missing key '{exc.args[0]}'") from None


def rebase_paths(d: Mapping[str, Any], base_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """A copy of a :meth:`Problem.to_dict` definition with absolute paths made relative.

    Used when the definition is written next to other files (a fit result), so that the
    directory can be moved as a whole.
    """
    out = dict(d)
    out["records"] = [
        {"path": _rel(r["path"], base_dir)} if "path" in r and Path(r["path"]).is_absolute() else r
        for r in d["records"]
    ]
    vt = dict(d["valvetrain"])
    for key in ("file", "lift_table"):
        if vt.get(key) and vt[key] != "default" and Path(vt[key]).is_absolute():
            vt[key] = _rel(vt[key], base_dir)
    out["valvetrain"] = vt
    return out


def _rel(path: str, base_dir: str | os.PathLike[str] | None) -> str:
    """``path`` relative to ``base_dir``, or absolute when there is none."""
    if base_dir is None:
        return str(Path(path).resolve())
    try:
        return os.path.relpath(Path(path).resolve(), Path(base_dir).resolve())
    except ValueError:  # another drive on Windows
        return str(Path(path).resolve())


def _abs(path: str, base_dir: Path | None) -> Path:
    p = Path(path)
    return p if p.is_absolute() or base_dir is None else base_dir / p
