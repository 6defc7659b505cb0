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
   0.25 cam degrees over one revolution, for the state columns the channels read (the valve's
   and the tappet's displacements and velocities);
3. the dense solution is interpolated to each record's angles shifted by its phase nuisance
   (:func:`~valveid.identification.dense_grid.interpolate_rows`): cubic Hermite for
   displacements (the solver's velocities give the slopes, so the error is O(h^4)), four-point
   cubic Lagrange for the valve velocity; an offset nuisance is then added.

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
import hashlib
import logging
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from valveid import defaults
from valveid.dynamics import model as m
from valveid.dynamics.simulate import SolverSettings
from valveid.dynamics.solvers.compiled import MAX_STEPS, NOT_SETTLED, OK, STEP_UNDERFLOW
from valveid.errors import ConfigError, ParameterError, SolverError, ValveidError
from valveid.identification.dense_grid import interpolate_rows
from valveid.identification.discrepancy import DiscrepancyLikelihood
from valveid.identification.fit_config import BOX_PRIORS, NuisanceSettings, Prior, check_box
from valveid.identification.likelihood import Likelihood, NoiseGroup, NoiseModel
from valveid.identification.scales import Scales
from valveid.identification.warm_start import BOX_FRACTION, NODE_SE, StartStates
from valveid.io.file_checks import MAX_RECORD_BYTES, read_input_bytes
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

DENSE_STEP_DEG = 0.25
#: Step limit of one revolution in identification, far above a smooth solve's steps; a set
#: that reaches it is in a stiff corner of the box where the explicit solver is stability-bound.
IDENTIFICATION_MAX_STEPS = 20_000
#: Solver accuracy for least squares. At the simulator's tolerances the adaptive step sequence
#: leaves a chi-square "roughness" between nearby parameter sets comparable to the whole
#: chi-square change of a weakly identified damping coefficient across its box, which traps
#: the optimiser in spurious local minima; rtol 1e-9 makes it smaller for a modest extra cost
#: (``benchmarks/settings.py`` measures both). Solves start from the
#: static equilibrium, so the objective is a pure function of theta. A set that reaches the
#: step limit is re-solved once with :data:`FALLBACK_SETTINGS`, the simulator's default, rather
#: than spending the simulator's much larger step limit at the tighter tolerance.
FIT_SETTINGS = SolverSettings(rtol=1e-9, atol_m=1e-12, max_steps=IDENTIFICATION_MAX_STEPS)
FALLBACK_SETTINGS = SolverSettings()
#: Solver accuracy for MCMC (:meth:`Problem.for_sampling`): the simulator's tolerances. Their
#: chi-square roughness is a small fraction of the posterior's own scale (one standard
#: deviation is 1 in chi-square); only an optimiser's finite differences need the smoother
#: FIT_SETTINGS, which take more steps a revolution (``benchmarks/settings.py``).
SAMPLE_SETTINGS = SolverSettings(max_steps=IDENTIFICATION_MAX_STEPS)
#: Weighted residual given to every sample of a failed solve in :meth:`Problem.residuals`.
FAILED_RESIDUAL = 1e3
#: Retries of a finite-difference step whose solve failed, each :data:`JACOBIAN_SHRINK` times
#: shorter, before the derivative is reported as unavailable (NaN).
JACOBIAN_RETRIES = 2
JACOBIAN_SHRINK = 0.25
# channel -> (displacement's state column, is its velocity, factor to channel units); the
# velocities follow the displacements in the state (the valve's at n_state // 2). The dense
# solutions hold these displacement columns and then their velocities (Problem._columns).
_CHANNEL = {
    "valve_lift_mm": (0, False, 1e3),
    "tappet_disp_mm": (1, False, 1e3),
    "valve_velocity_m_s": (0, True, 1.0),
}
_DISPLACEMENTS = sorted({col for col, _, _ in _CHANNEL.values()})


class Problem:
    """A joint fit of records at one or several camshaft speeds.

    Parameters
    ----------
    records : list of Record
        Measured records; records at different speeds share the physical parameters.
    valvetrain : Valvetrain
        The model (its parameters are the defaults of everything not free).
    free : list of str, optional
        Free registry parameters; default :data:`valveid.defaults.FREE`, or
        :data:`valveid.defaults.FREE_HYDRAULIC` for a valve train with the hydraulic lash
        adjuster. Parameters of the other lash-adjuster variant
        (:data:`valveid.parameters.HLA_PARAMETERS`) are refused.
    fixed : dict, optional
        Registry overrides applied to every solve (SI); may not name a free parameter.
    noise : dict or NoiseModel, optional
        The noise table (:meth:`NoiseModel.build
        <valveid.identification.likelihood.NoiseModel.build>`): given sigma per channel
        (channel units), and optionally ``kind`` (``"white"`` or ``"student_t"``) and ``nu``.
        Every record's channel has its own sigma (:mod:`valveid.identification.likelihood`);
        those of channels left out are estimated (least squares iterates them, MCMC
        integrates them out). A :class:`~valveid.identification.likelihood.NoiseModel` of
        these records is used as it is.
    nuisance : bool or dict
        ``True`` adds per record ``phase_r<i>`` (cam deg, +/-2) and ``offset_<channel>_r<i>``
        (+/-0.2 channel units) for its displacement channels; a dict sets
        ``phase``, ``offset``, ``phase_bound_deg``, ``offset_bound``, ``offset_channels``.
    priors : dict, optional
        Per free name, ``{"dist": "uniform"|"loguniform"|"normal"|"lognormal", ...}``
        (:mod:`valveid.identification.fit_config`). A uniform or log-uniform prior sets the
        box. Default: flat on the box in the parameter's coordinate (log-uniform for a
        log-scale parameter).
    bounds : dict, optional
        Per free name, ``(lower, upper)``; default the registry's ``fit_bounds``.
    scales : dict, optional
        Per free registry name, ``"linear"`` or ``"log"``: the coordinate in which the
        optimiser and the sampler move it (:mod:`valveid.identification.scales`); default the
        registry's ``scale``. Nuisance terms are linear. A log scale needs a positive box.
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
        *,
        free: Sequence[str] | None = None,
        fixed: Mapping[str, float] | None = None,
        noise: Mapping[str, Any] | NoiseModel | None = None,
        nuisance: bool | Mapping[str, Any] = False,
        priors: Mapping[str, Mapping[str, Any]] | None = None,
        bounds: Mapping[str, Sequence[float]] | None = None,
        scales: Mapping[str, str] | None = None,
        settings: SolverSettings | None = None,
    ) -> None:
        self.records = list(records)
        if not self.records:
            raise ConfigError("an identification problem needs at least one record")
        self.valvetrain = valvetrain
        self.settings = settings or FIT_SETTINGS
        self.fixed = check_values(dict(fixed or {}), context="fixed")
        default = defaults.FREE if valvetrain.hla == "paper" else defaults.FREE_HYDRAULIC
        self.names_physical = self._check_free(list(default if free is None else free))
        self.nuisance = NuisanceSettings.from_arg(nuisance)
        self.names_nuisance, self._nuis_index = self._nuisance_names()
        self.names: list[str] = [*self.names_physical, *self.names_nuisance]
        self.priors, self.bounds = self._priors_and_bounds(priors or {}, bounds or {})
        self.channels = sorted(
            {c for r in self.records for c in r.channels}, key=list(_CHANNEL).index
        )
        self.scales = self._scales(scales or {})
        self._default_priors()
        self.failures = 0
        self.evaluations = 0
        self.retries = 0  # solves repeated with FALLBACK_SETTINGS
        self._starts: StartStates | None = None  # predicted start states (for_sampling)
        self._node_starts: StartStates | None = None  # the model before any refit (adapt)
        self._setup_model()
        self.noise = NoiseModel.build(self.noise_groups, noise)
        #: What the MCMC log-likelihood is computed by: the noise model, or a term wrapping it
        #: (:meth:`with_likelihood`).
        self.likelihood: Likelihood = self.noise
        self._scale = self.noise.scale()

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
        """The priors given and every free name's box (the others: :meth:`_default_priors`)."""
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
            elif prior is not None and prior.dist in BOX_PRIORS:
                lo, hi = check_box(name, (prior.a, prior.b), reg)
            else:
                lo, hi = default
            if prior is not None and prior.dist == "lognormal" and lo <= 0.0:
                lo = min(hi, 1e-12 * max(1.0, hi)) if lo == 0.0 else lo
                if lo <= 0.0:
                    raise ParameterError(f"lognormal prior for {name} needs a positive box")
            box[j] = lo, hi
            if prior is not None:
                out_priors[name] = prior
        return out_priors, box

    def _scales(self, scales: Mapping[str, str]) -> Scales:
        bad = [n for n in scales if n not in self.names_physical]
        if bad:
            raise ParameterError(
                f"scales for unknown or non-free name(s) {', '.join(bad)}; free registry names: "
                f"{', '.join(self.names_physical)}"
            )
        out = Scales(
            tuple(scales.get(n, spec(n).scale) if n in REGISTRY else "linear" for n in self.names)
        )
        out.check_box(self.names, self.bounds)
        return out

    def _default_priors(self) -> None:
        """Flat on the box in each parameter's coordinate where no prior is given: uniform,
        or log-uniform on a log scale."""
        given = self.priors
        self.priors = {}
        for name, kind, (lo, hi) in zip(self.names, self.scales.kinds, self.bounds, strict=True):
            dist = "loguniform" if kind == "log" else "uniform"
            self.priors[name] = given.get(name, Prior(dist, float(lo), float(hi)))

    def _setup_model(self) -> None:
        fm = self.valvetrain.forward_model
        self._fm = fm
        half = fm.n_state // 2
        # the state columns the channels read (_CHANNEL), in the dense solutions' order: the
        # displacements, then their velocities
        self._columns = np.array([*_DISPLACEMENTS, *(c + half for c in _DISPLACEMENTS)])
        self._grid = self.valvetrain.output_angles_rad(None, DENSE_STEP_DEG)
        self._g0 = float(self._grid[0])
        self._h = math.radians(DENSE_STEP_DEG)
        self._base = fm.resolve(self.fixed)
        self.speeds = sorted({float(r.cam_rpm) for r in self.records})
        self._rec_speed = [self.speeds.index(float(r.cam_rpm)) for r in self.records]
        self._slices: list[dict[str, slice]] = []
        groups: list[NoiseGroup] = []
        data: list[np.ndarray] = []
        start = 0
        for i, rec in enumerate(self.records):
            sl: dict[str, slice] = {}
            for c, values in rec.channels.items():
                sl[c] = slice(start, start + values.size)
                groups.append(NoiseGroup(i, c, start, start + values.size))
                start += values.size
                data.append(np.asarray(values, dtype=float))
            self._slices.append(sl)
        self.ndata = start
        self.noise_groups: tuple[NoiseGroup, ...] = tuple(groups)
        self._data = np.concatenate(data)

    def __repr__(self) -> str:
        speeds = ", ".join(f"{s:g}" for s in self.speeds)
        return (
            f"Problem({len(self.records)} records at {speeds} cam rpm, {self.ndata} samples, "
            f"free {self.names_physical}, {len(self.names_nuisance)} nuisance, "
            f"{self.noise.kind} noise {self.noise.channel_sigma()})"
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
        self,
        *,
        records: Sequence[Record] | None = None,
        settings: SolverSettings | None = None,
        noise: NoiseModel | Mapping[str, Any] | None = None,
    ) -> Problem:
        """A copy of this problem with other records, solver settings or noise (a likelihood
        set by :meth:`with_likelihood` is kept)."""
        new = Problem(
            self.records if records is None else records,
            self.valvetrain,
            free=self.names_physical,
            fixed=self.fixed,
            noise=noise or self.noise,
            nuisance=self.nuisance.to_dict() if self.nuisance.enabled else False,
            priors={n: p.to_dict() for n, p in self.priors.items()},
            bounds={n: tuple(b) for n, b in zip(self.names, self.bounds.tolist(), strict=True)},
            scales=self._scale_dict(),
            settings=settings or self.settings,
        )
        if self.likelihood is not self.noise:
            new.likelihood = self.likelihood
        return new

    def with_records(self, records: Sequence[Record]) -> Problem:
        """The same problem (free names, priors, box, nuisance terms, noise settings) of other
        records; their sigmas start again from the noise settings."""
        new = self._replace(records=records, noise=NoiseModel.settings_of(self.noise.to_dict()))
        if new.names != self.names:
            raise ConfigError("the records have other nuisance terms than this problem's")
        return new

    def with_likelihood(self, likelihood: Likelihood) -> Problem:
        """A copy whose MCMC log-likelihood is ``likelihood.log_likelihood(raw)``.

        ``likelihood`` gets the raw residuals ``(n_sets, ndata)`` of a batch
        (:class:`~valveid.identification.likelihood.Likelihood`); it typically wraps
        :attr:`noise` and adds a term that couples its groups. Least squares still weights by
        :attr:`noise`.
        """
        new = self._replace()
        new.likelihood = likelihood
        return new

    def _scale_dict(self) -> dict[str, str]:
        return {
            n: kind
            for n, kind in zip(self.names, self.scales.kinds, strict=True)
            if n in self.names_physical
        }

    def with_noise(self, noise: NoiseModel) -> Problem:
        """The same problem with another noise model of its groups (new sigmas or weights)."""
        return self._replace(noise=NoiseModel.build(self.noise_groups, noise))

    def for_sampling(
        self, theta: Sequence[float], stderr: Sequence[float] | None = None
    ) -> Problem:
        """The same problem set up for MCMC around ``theta`` (the least-squares estimate).

        Solves use :data:`SAMPLE_SETTINGS`, and at each camshaft speed they start from a
        predicted periodic state instead of the static equilibrium
        (:class:`~valveid.identification.warm_start.StartStates`): with ``stderr`` (the
        estimate's standard errors, NaN where there is none), a separable quadratic in the
        parameters fitted to solves at nodes :data:`~valveid.identification.warm_start.NODE_SE`
        standard errors away; without, the periodic state at ``theta`` for every set. Every
        walker sits close to the estimate, so a solve settles in fewer revolutions
        (``tests/identification/test_problem.py`` counts them), and the result is the same
        periodic state within the settling tolerance. The start states depend on the walker's
        position alone, never on the chain's history or on the other sets of a batch, so the
        likelihood stays a pure function of it and a resumed chain continues exactly.
        """
        new = self._replace(settings=SAMPLE_SETTINGS)
        kp = len(self.names_physical)
        theta = np.asarray(theta, dtype=float)
        physical = self._physical_scales
        centre = physical.to_internal(theta[:kp])
        box = physical.box(self.bounds[:kp])
        step = None
        if stderr is not None:
            se = physical.spread(theta[:kp], np.asarray(stderr, dtype=float)[:kp])
            width = box[:, 1] - box[:, 0]
            usable = np.isfinite(se) & (se > 0.0) & (se < width)
            step = np.where(usable, NODE_SE * se, BOX_FRACTION * width)
        nodes = dataclasses.replace(
            SAMPLE_SETTINGS,
            settle_tol_m=0.1 * SAMPLE_SETTINGS.settle_tol_m,
            max_revs=2 * SAMPLE_SETTINGS.max_revs,
        )

        def solve(speed: float, du: np.ndarray, y0: np.ndarray | None) -> tuple[np.ndarray, ...]:
            p, ok = self._vectors(physical.to_physical(centre + du), speed)
            starts = None if y0 is None else np.tile(y0, (len(p), 1))
            _, status, _, y_end = self._at_speed(p, speed, starts, nodes, return_end=True)
            # the nodes must settle to their tolerance; the estimate's state, after twice the
            # sampler's revolutions, is a start at least as good as the sampler's own solve
            settled = (status == OK) | ((status == NOT_SETTLED) & (y0 is None))
            return ok & settled & np.all(np.isfinite(y_end), axis=1), y_end

        new._starts = StartStates.build(solve, list(self.speeds), centre, box, step)
        new._node_starts = new._starts
        return new

    def adapt(self, theta: np.ndarray) -> None:
        """Refit the sampler's start states to the periodic states at ``theta`` (``(n, k)``:
        the walkers at a convergence check; :meth:`StartStates.refit
        <valveid.identification.warm_start.StartStates.refit>`).

        The states are solved from the model :meth:`for_sampling` built, with the sampler's
        settings, so the refitted model depends on ``theta`` alone, never on an earlier refit:
        a resumed chain that refits to the walkers of its last check continues exactly. A
        problem not set up for sampling is left as it is.
        """
        if self._node_starts is None:
            return
        theta = self._as_batch(theta)
        phys = theta[:, : len(self.names_physical)]
        u = self._physical_scales.to_internal(phys)
        pvecs, built = self._vectors(phys, self.speeds[0])

        def solve(speed: float, y0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            _, status, _, y_end = self._at_speed(pvecs, speed, y0, self.settings, return_end=True)
            return built & (status == OK) & np.all(np.isfinite(y_end), axis=1), y_end

        self._starts = self._node_starts.refit(u, solve)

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

    def prior_residuals(self, theta: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """The Gaussian priors (normal, lognormal; those of measured inputs among them) as
        residuals of least squares: their standardised deviations ``z`` at ``theta``, ``(m,)``,
        and ``dz / dtheta``, ``(m, k)`` (:meth:`Prior.deviation
        <valveid.identification.fit_config.Prior.deviation>`). Adding ``z`` to the weighted
        residuals makes the chi-square ``-2`` times the log posterior up to a constant (the
        flat priors set the box and add nothing)."""
        theta = np.asarray(theta, dtype=float)
        z, dz = [], []
        for j, name in enumerate(self.names):
            dev = self.priors[name].deviation(float(theta[j]))
            if dev is not None:
                z.append(dev[0])
                row = np.zeros(self.k)
                row[j] = dev[1]
                dz.append(row)
        return np.asarray(z, dtype=float), np.asarray(dz, dtype=float).reshape(len(z), self.k)

    # ----------------------------------------------------------------- forward model
    def _physical_values(self, theta: np.ndarray) -> dict[str, float]:
        """Every registry value for one parameter vector (its physical part; nuisance terms
        that follow are ignored)."""
        values = dict(self._base)
        k = len(self.names_physical)
        values.update(zip(self.names_physical, theta[:k].tolist(), strict=True))
        return values

    @property
    def _physical_scales(self) -> Scales:
        """The scales of the physical parameters (the first of :attr:`names`)."""
        return Scales(self.scales.kinds[: len(self.names_physical)])

    def _vectors(self, phys: np.ndarray, speed: float) -> tuple[np.ndarray, np.ndarray]:
        """Solver vectors of physical parameter sets ``(n, k_physical)`` at a speed, and which
        could be built (a set without static equilibrium gets the base values' vector)."""
        base = self._fm.vector(self._base, speed)
        pvecs = np.tile(base, (phys.shape[0], 1))
        ok = np.ones(phys.shape[0], dtype=bool)
        for s, x in enumerate(phys):
            try:
                pvecs[s] = self._fm.vector(self._physical_values(x), speed)
            except (ValveidError, ValueError, ZeroDivisionError, FloatingPointError):
                ok[s] = False
        return pvecs, ok

    def _at_speed(
        self,
        pvecs: np.ndarray,
        speed: float,
        y0: np.ndarray | None,
        settings: SolverSettings,
        *,
        return_end: bool = False,
    ) -> tuple[np.ndarray, ...]:
        """Periodic solves (``ForwardModel.solve_vectors``) of solver vectors ``pvecs`` (built
        at any speed) at ``speed``, on the records' grid, for the state columns the channels
        read."""
        pv = pvecs.copy()
        pv[:, m.OMEGA] = 2 * math.pi * speed / 60.0
        return self._fm.solve_vectors(
            speed,
            pv,
            angle_rad=self._grid,
            settings=settings,
            y0=y0,
            columns=self._columns,
            return_end=return_end,
        )

    def _solve(self, phys: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """Dense solutions per speed, ``(n, n_grid, 4)`` (the state columns the channels read),
        and a success flag per set."""
        n = phys.shape[0]
        speed0 = self.speeds[0]
        u = None if self._starts is None else self._physical_scales.to_internal(phys)
        pvecs, ok = self._vectors(phys, speed0)
        dense = []
        for speed in self.speeds:
            y0 = None if self._starts is None else self._starts.states(speed, u)
            states, status, _ = self._at_speed(pvecs, speed, y0, self.settings)
            retry = np.flatnonzero(((status == MAX_STEPS) | (status == STEP_UNDERFLOW)) & ok)
            if retry.size and self.settings != FALLBACK_SETTINGS:
                st2, status2, _ = self._at_speed(
                    pvecs[retry], speed, None if y0 is None else y0[retry], FALLBACK_SETTINGS
                )
                states[retry], status[retry] = st2, status2
                self.retries += int(retry.size)
            ok &= (status == OK) | (status == NOT_SETTLED)
            ok &= np.all(np.isfinite(states), axis=(1, 2))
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
        return interpolate_rows(
            states,
            rows,
            angles,
            phase_rad,
            g0=self._g0,
            h=self._h,
            col=_DISPLACEMENTS.index(col),
            velocity=is_velocity,
            omega=omega,
            factor=factor,
        )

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

    def _raw(self, dense: list[np.ndarray], rows: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Raw residuals ``model - data`` (channel units), ``(n, ndata)``."""
        out = np.empty((theta.shape[0], self.ndata))
        for i in range(len(self.records)):
            for c, value in self._model(dense, rows, theta, i).items():
                sl = self._slices[i][c]
                out[:, sl] = value - self._data[sl]
        return out

    def raw_residuals_batch(self, theta: np.ndarray) -> np.ndarray:
        """Raw residuals ``model - data``, ``(n, k) -> (n, ndata)``; NaN rows where a solve
        failed. The groups' index ranges are :attr:`noise_groups`."""
        theta = self._as_batch(theta)
        dense, ok = self._solve(theta[:, : len(self.names_physical)])
        res = self._raw(dense, np.arange(theta.shape[0]), theta)
        res[~ok] = np.nan
        return res

    def residuals_batch(self, theta: np.ndarray) -> np.ndarray:
        """Weighted residuals ``(model - data) / scale`` (:meth:`NoiseModel.scale
        <valveid.identification.likelihood.NoiseModel.scale>`), ``(n, k) -> (n, ndata)``; NaN
        rows where a solve failed."""
        return self.raw_residuals_batch(theta) / self._scale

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
        """The log-likelihood of :attr:`likelihood` (the noise model: estimated sigmas
        integrated out), ``(n, k) -> (n,)``; ``-inf`` where a solve failed."""
        return self.likelihood.log_likelihood(self.raw_residuals_batch(theta))

    def profile_log_likelihood(self, theta: np.ndarray) -> np.ndarray:
        """The noise model's log-likelihood with every estimated sigma at its maximum,
        ``(n, k) -> (n,)`` (:meth:`NoiseModel.profile_log_likelihood
        <valveid.identification.likelihood.NoiseModel.profile_log_likelihood>`)."""
        return self.noise.profile_log_likelihood(self.raw_residuals_batch(theta))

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
        if not 0 <= record_index < len(self.records):
            raise ParameterError(
                f"record_index must be in [0, {len(self.records)}), got {record_index}"
            )
        theta2 = self._as_batch(np.asarray(theta, dtype=float)[None, :])
        return {c: v[0] for c, v in self.predict_batch(theta2)[record_index].items()}

    def predict_batch(self, theta: np.ndarray) -> list[dict[str, np.ndarray]]:
        """Model channels at every record's angles (with its nuisance terms) for many thetas.

        One batched solve per camshaft speed for all rows, as :meth:`log_posterior` does.

        Parameters
        ----------
        theta : numpy.ndarray
            ``(n, k)`` parameter vectors.

        Returns
        -------
        list of dict
            Per record, channel name -> ``(n, m)`` model values at the record's ``m`` angles.

        Raises
        ------
        SolverError
            If the solve of any row fails (naming the first such row's values).
        """
        theta = self._as_batch(theta)
        dense, ok = self._solve(theta[:, : len(self.names_physical)])
        if not np.all(ok):
            first = int(np.flatnonzero(~ok)[0])
            raise SolverError(f"forward solve failed for {self.values(theta[first])}", "failed")
        rows = np.arange(theta.shape[0])
        return [self._model(dense, rows, theta, i) for i in range(len(self.records))]

    def jacobian(
        self, theta: Sequence[float], *, rel_step: float = 1e-2, central: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Weighted residuals and their finite-difference Jacobian at one theta.

        Steps are ``rel_step`` times each box width in the parameter's coordinate (its log for
        a log-scale parameter, :attr:`scales`; the compiled solver's adaptive step sequence
        makes derivatives from much smaller steps noisy); physical parameters are perturbed in
        one parallel batch per speed, nuisance terms reuse the base solution. The derivatives
        are with respect to the values themselves. A step whose solve fails is retried
        :data:`JACOBIAN_RETRIES` times, each :data:`JACOBIAN_SHRINK` times shorter (a central
        difference falls back to the side that solves); a derivative that no step gives is a
        column of NaN, logged as a warning, never a zero.

        Returns
        -------
        residuals : numpy.ndarray
            ``(ndata,)`` at theta (:data:`FAILED_RESIDUAL` if it failed).
        jac : numpy.ndarray
            ``(ndata, k)`` derivatives in physical units; NaN columns where no step could be
            solved (all NaN when theta itself fails).
        """
        x = np.asarray(theta, dtype=float)
        kp, k = len(self.names_physical), self.k
        u, box = self.scales.to_internal(x), self.scales.box(self.bounds)
        h = rel_step * (box[:, 1] - box[:, 0])
        sides = (1.0,) if not central else (1.0, -1.0)
        diffs: dict[tuple[float, int], tuple[np.ndarray, float]] = {}
        pending = [(side, j) for side in sides for j in range(k)]
        res0 = None
        for attempt in range(1 + JACOBIAN_RETRIES):
            rows, keys = ([x], [None]) if attempt == 0 else ([], [])
            for side, j in pending:
                step = side * h[j] * JACOBIAN_SHRINK**attempt
                if not central and not box[j, 0] <= u[j] + step <= box[j, 1]:
                    step = -step  # a forward difference steps inwards at a bound
                uj = u.copy()
                uj[j] = np.clip(u[j] + step, box[j, 0], box[j, 1])
                if uj[j] != u[j]:
                    rows.append(self.scales.to_physical(uj))
                    keys.append((side, j))
            if not rows:
                break
            # nuisance steps reuse the base solution (row 0 of the first batch; a retry, of a
            # physical step, solves every row)
            solve = np.array([attempt > 0 or key is None or key[1] < kp for key in keys])
            res = self._weighted_rows(np.array(rows), solve)
            if attempt == 0:
                res0 = res[0]
                if not np.all(np.isfinite(res0)):
                    return np.full(self.ndata, FAILED_RESIDUAL), np.full((self.ndata, k), np.nan)
            for key, r, row in zip(keys, res, rows, strict=True):
                if key is not None and np.all(np.isfinite(r)):
                    diffs[key] = (r, float(row[key[1]] - x[key[1]]))
            pending = [key for key in keys if key is not None and key not in diffs]
            if not pending:
                break
        jac = np.full((self.ndata, k), np.nan)
        for j in range(k):
            got = [diffs[(side, j)] for side in sides if (side, j) in diffs]
            if len(got) == 2:
                jac[:, j] = (got[0][0] - got[1][0]) / (got[0][1] - got[1][1])
            elif got:
                jac[:, j] = (got[0][0] - res0) / got[0][1]
            else:
                logger.warning(
                    "the derivative of %s at %s could not be computed: every perturbed solve "
                    "failed, also with %d shorter steps",
                    self.names[j],
                    self.values(x),
                    JACOBIAN_RETRIES,
                )
        return res0, jac

    def _weighted_rows(self, thetas: np.ndarray, solve: np.ndarray) -> np.ndarray:
        """Weighted residuals of the rows of ``thetas``, NaN where a solve failed: rows with
        ``solve`` are solved in one batch, the others (nuisance changes only) reuse the
        solution of the first row."""
        kp = len(self.names_physical)
        sets = np.flatnonzero(solve)
        dense, ok_sets = self._solve(thetas[sets, :kp])
        rows = np.zeros(len(thetas), dtype=np.int64)
        rows[sets] = np.arange(sets.size)
        res = self._raw(dense, rows, thetas) / self._scale
        res[~ok_sets[rows]] = np.nan
        return res

    # ----------------------------------------------------------------- diagnostics
    def raw_residuals(self, theta: Sequence[float]) -> list[dict[str, np.ndarray]]:
        """Unweighted residuals ``model - data`` (channel units) per record and channel."""
        res = self.raw_residuals_batch(np.asarray(theta, dtype=float)[None, :])[0]
        return [{c: res[sl] for c, sl in sl_rec.items()} for sl_rec in self._slices]

    # ----------------------------------------------------------------- serialisation
    def to_dict(self, base_dir: str | os.PathLike[str] | None = None) -> dict[str, Any]:
        """JSON-able definition; paths relative to ``base_dir`` when given, else absolute.

        Records without a file are stored inline (angles, speed, channels, metadata).
        """
        vt = self.valvetrain
        source = vt.config.source
        lift_table = None
        if vt.cam_replaced:
            lift_table = _rel(vt.cam.name, base_dir)
        records = []
        for rec in self.records:
            if rec.path is not None:
                records.append({"path": _rel(rec.path, base_dir), "sha256": file_sha256(rec.path)})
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
                "changes": dict(vt.config.changes),
            },
            "free": list(self.names_physical),
            "names": list(self.names),
            "bounds": {
                n: [float(lo), float(hi)]
                for n, (lo, hi) in zip(self.names, self.bounds, strict=True)
            },
            "priors": {n: p.to_dict() for n, p in self.priors.items()},
            "noise": self.noise.to_dict(),
            "nuisance": self.nuisance.to_dict(),
            "scales": self._scale_dict(),
            "fixed": dict(self.fixed),
            "settings": dataclasses.asdict(self.settings),
            **(
                {"discrepancy": self.likelihood.to_dict()}
                if isinstance(self.likelihood, DiscrepancyLikelihood)
                else {}
            ),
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
                    path = _abs(item["path"], base)
                    _check_unchanged(path, item.get("sha256"))
                    records.append(read_record(path))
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
            if vt_def.get("changes"):
                vt = vt.variant(vt_def["changes"])
            noise_d = d["noise"]
            nuis = d.get("nuisance", {})
            problem = cls(
                records,
                vt,
                free=d["free"],
                fixed=d.get("fixed"),
                noise=NoiseModel.settings_of(noise_d),
                nuisance=nuis if nuis.get("phase") or nuis.get("offset") else False,
                priors=d.get("priors"),
                bounds=d.get("bounds"),
                scales=d.get("scales"),  # definitions before scales: the registry's
                settings=SolverSettings(**d.get("settings", {})),
            )
            problem = problem.with_noise(NoiseModel.from_dict(problem.noise_groups, noise_d))
            if "discrepancy" in d:
                term = DiscrepancyLikelihood.from_dict(problem, d["discrepancy"])
                problem = problem.with_likelihood(term)
            return problem
        except KeyError as exc:
            raise ConfigError(f"problem definition: missing key '{exc.args[0]}'") from None


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a record file (within its size limit), stored with the problem."""
    return hashlib.sha256(read_input_bytes(path, "record file", MAX_RECORD_BYTES)).hexdigest()


def _check_unchanged(path: Path, digest: str | None) -> None:
    """A record stored with its SHA-256 must still be the file the problem was fitted to."""
    if digest is not None and file_sha256(path) != digest:
        raise ConfigError(
            f"record {path} is not the file that was fitted (its SHA-256 differs from the one "
            "stored with the fit): restore it, or fit the records again"
        )


def rebase_paths(d: Mapping[str, Any], base_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """A copy of a :meth:`Problem.to_dict` definition with absolute paths made relative.

    Used when the definition is written next to other files (a fit result), so that the
    directory can be moved as a whole.
    """
    out = dict(d)
    out["records"] = [
        {**r, "path": _rel(r["path"], base_dir)}
        if "path" in r and Path(r["path"]).is_absolute()
        else r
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
