"""Forward simulation: one camshaft speed, one or many parameter sets, a settled revolution.

:class:`ForwardModel` holds what does not change between solves (the kinematics table, the
base-circle lever arms, the start angle) and turns registry values into the solver's vector.
Each solve starts from the static equilibrium on the base circle at the cam angle farthest from
the lift event, integrates revolution after revolution (the compiled solver extrapolating the
start state from the third on) until the state returns to itself within ``settle_tol`` (the
periodic steady state), and reports that last revolution.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import pandas as pd

from valveid.dynamics import hla
from valveid.dynamics import model as m
from valveid.dynamics.events import Events, EventThresholds, find_events
from valveid.dynamics.solvers import compiled
from valveid.dynamics.solvers.reference import solve_periodic_reference
from valveid.errors import ParameterError, SolverError
from valveid.interrupts import deferred
from valveid.parameters import check_values

SOLVERS = ("compiled", "reference", "python")
_FRAME_COLUMNS = pd.Index(
    [
        "cam_angle_deg",
        "time_s",
        "valve_lift_mm",
        "valve_velocity_m_s",
        "valve_accel_m_s2",
        "tappet_disp_mm",
        "follower_angle_deg",
        "kinematic_valve_lift_mm",
        "force_cam_N",
        "force_valve_N",
        "force_tappet_N",
        "force_seat_N",
        "force_spring_N",
        "force_ball_horizontal_N",
    ]
)
#: Columns the hydraulic lash adjuster adds: chamber gauge pressure, leak flow out of the
#: chamber, check-valve flow into it, check-valve opening (0 shut, 1 fully lifted).
HYDRAULIC_COLUMNS = (
    "hla_pressure_bar",
    "hla_leak_flow_mm3_s",
    "hla_check_flow_mm3_s",
    "hla_check_opening",
)
#: Check-valve opening that counts as one metre in the settling criterion and the tolerances
#: (a full opening weighs as 0.1 mm of plunger travel).
CHECK_OPENING_M = 1e-4


@dataclass(frozen=True)
class SolverSettings:
    """Accuracy and safety limits shared by every solver.

    Attributes
    ----------
    rtol : float
        Relative tolerance.
    atol_m : float
        Absolute tolerance on displacements (m); velocities get ``atol_m`` per 10 microseconds.
    max_step_deg : float
        Largest step in cam degrees, a safety cap; at the default 2 deg it practically never
        binds (error control sets the step; contacts opening and closing are located).
    max_steps : int
        Step limit per revolution (a failed solve instead of a hang).
    max_revs : int
        Revolutions allowed to reach the periodic state.
    settle_tol_m : float
        Largest change of any displacement (and of any velocity times ``1 / (2 pi 500 Hz)``,
        the amplitude of a spring-surge vibration of that velocity) over the last revolution
        for it to count as periodic, m.
    """

    rtol: float = 1e-8
    atol_m: float = 1e-11
    max_step_deg: float = 2.0
    max_steps: int = 200_000
    max_revs: int = 8
    settle_tol_m: float = 1e-8

    @classmethod
    def reference(cls) -> SolverSettings:
        """Tight settings for the reference solver."""
        return cls(rtol=1e-10, atol_m=1e-12, max_step_deg=0.1)

    def atol(self, n_state: int = m.NSTATE) -> np.ndarray:
        """Per-component absolute tolerance for a state of size ``n_state``."""
        lever = 0.02
        pos = np.full(n_state // 2, self.atol_m)
        pos[3] = self.atol_m / lever
        return np.concatenate([pos, pos / 1e-5])


@dataclass(frozen=True)
class SimulationResult:
    """One settled revolution at one camshaft speed.

    Attributes
    ----------
    cam_rpm : float
        Camshaft speed, rev/min.
    frame : pandas.DataFrame
        Per output angle: ``cam_angle_deg``, ``time_s``, ``valve_lift_mm``,
        ``valve_velocity_m_s``, ``valve_accel_m_s2``, ``tappet_disp_mm``,
        ``follower_angle_deg`` (the follower's rotation about its ball from the base pose),
        ``kinematic_valve_lift_mm``, ``force_cam_N`` (the normal contact force),
        ``force_valve_N``, ``force_tappet_N``, ``force_seat_N``, ``force_spring_N``,
        ``force_ball_horizontal_N`` (the lash-adjuster ball's horizontal reaction on the
        follower); with the hydraulic lash adjuster also :data:`HYDRAULIC_COLUMNS`
        (``hla_pressure_bar`` gauge, the leak and check-valve flows in mm^3/s, the valve's
        opening).
    events : Events
        Separation, seating, bounce.
    params : dict
        Every registry parameter used.
    solver : str
    success : bool
    status : int
    message : str
    revolutions : int
        Revolutions integrated to reach the periodic state (the last is reported).
    nfev, nsteps : int
        Right-hand-side evaluations and accepted steps (``-1`` where unknown).
    wall_s : float
    """

    cam_rpm: float
    frame: pd.DataFrame
    events: Events
    params: dict[str, float]
    solver: str
    success: bool
    status: int
    message: str
    revolutions: int
    nfev: int
    nsteps: int
    start_angle_deg: float = 0.0
    wall_s: float = field(default=0.0, compare=False)

    def to_pandas(self) -> pd.DataFrame:
        """The per-angle table."""
        return self.frame

    def lift_event_mask(self) -> np.ndarray:
        """Rows of :attr:`frame` between the valve leaving the seat and its first seating."""
        opened = self.events.valve_open
        if opened is None:
            return np.zeros(len(self.frame), dtype=bool)
        unwrapped = self.start_angle_deg + 6.0 * self.cam_rpm * self.frame["time_s"].to_numpy()
        return (unwrapped >= opened.start_deg) & (unwrapped <= opened.end_deg)

    @property
    def seating_velocity_m_s(self) -> float | None:
        """Valve velocity at the first seat impact (negative, closing)."""
        return self.events.seating_velocity_m_s


def _in_angle_order(out: np.ndarray, order: np.ndarray, axis: int) -> np.ndarray:
    """Solver output in time order along ``axis`` put back in the order of the requested
    angles (:meth:`ForwardModel.output_times`'s ``order``); ``out`` itself where the angles
    were in time order already, as a revolution's grid from its start angle is."""
    if np.all(order[1:] > order[:-1]):
        return out
    states = np.empty_like(out)
    index = [slice(None)] * out.ndim
    index[axis] = order
    states[tuple(index)] = out
    return states


class ForwardModel:
    """Everything a solve needs that does not depend on the parameters or the speed.

    Parameters
    ----------
    kinematics : valveid.kinematics.table.KinematicsTable
        On a uniform one-revolution grid.
    cam : valveid.kinematics.cam.CamProfile
        The cam (its lift is tabulated against the normal angle for the exact cam contact).
    geometry : valveid.kinematics.follower.FollowerGeometry
        The follower.
    params : mapping
        Base registry values (all of them).
    theta_start : float
        Cam angle where every solve starts (on the base circle), rad.
    spring_masses : int
        Valve-spring masses: 2, the paper's model, or a richer uniform chain.
    hla_variant : {"paper", "hydraulic"}
        The lash adjuster (:data:`valveid.dynamics.model.HLA_VARIANTS`).
    thresholds : EventThresholds, optional
        What counts as a bounce and a separation.
    """

    def __init__(
        self,
        kinematics,
        cam,
        geometry,
        params: Mapping[str, float],
        theta_start: float,
        *,
        spring_masses: int = 2,
        hla_variant: str = "paper",
        thresholds: EventThresholds | None = None,
    ) -> None:
        if hla_variant not in m.HLA_VARIANTS:
            raise ParameterError(
                f"unknown lash-adjuster variant '{hla_variant}'; valid: {', '.join(m.HLA_VARIANTS)}"
            )
        self.kinematics = kinematics
        self.cam = cam
        self.geometry = geometry
        self.spring_masses = int(spring_masses)
        self.hla_variant = hla_variant
        self.n_state = m.n_state(self.spring_masses, hla_variant)
        self.all_columns = np.arange(self.n_state)
        self.params = dict(params)
        self.theta_start = float(theta_start)
        self.thresholds = thresholds or EventThresholds()
        self.tab, self.grid0, self.dgrid = m.build_table(kinematics, cam)
        self._kinematic_lift = (  # closed over the revolution, for np.interp
            np.append(kinematics.cam_angle_rad, kinematics.cam_angle_rad[0] + 2 * np.pi),
            np.append(kinematics.valve_lift_m, kinematics.valve_lift_m[0]),
        )
        self.pose = m.BasePose.from_kinematics(kinematics, geometry, self.theta_start)

    def resolve(self, overrides: Mapping[str, float] | None) -> dict[str, float]:
        """Base values with checked overrides applied."""
        values = dict(self.params)
        values.update(check_values(overrides or {}))
        return values

    def vector(self, params: Mapping[str, float], cam_rpm: float) -> np.ndarray:
        """Solver parameter vector for full registry values at a camshaft speed."""
        if not np.isfinite(cam_rpm) or cam_rpm <= 0.0:
            raise ParameterError(
                f"camshaft speed must be a positive number of rev/min, got {cam_rpm}"
            )
        return m.build_vector(
            params,
            self.pose,
            self.geometry,
            self.cam.base_circle_radius_m,
            omega=2 * np.pi * cam_rpm / 60.0,
            theta_start=self.theta_start,
            grid0=self.grid0,
            dgrid=self.dgrid,
            ngrid=self.tab.shape[0],
            spring_masses=self.spring_masses,
            hla_variant=self.hla_variant,
            peak_lift_m=self.cam.peak_lift_m,
        )

    def output_times(self, angle_rad: np.ndarray, cam_rpm: float) -> tuple[np.ndarray, np.ndarray]:
        """Times within the revolution for output angles, and the order that sorts them."""
        rel = np.mod(np.asarray(angle_rad, dtype=float) - self.theta_start, 2 * np.pi)
        t = rel / (2 * np.pi * cam_rpm / 60.0)
        order = np.argsort(t, kind="stable")
        return t, order

    def settle_weights(self) -> np.ndarray:
        """Weights turning a state change into metres.

        Angles count at a 20 mm lever; velocities are multiplied by ``1 / (2 pi 500 Hz)``,
        the displacement amplitude of a spring-surge vibration of that velocity. The hydraulic
        lash adjuster's chamber pressure counts as the plunger travel that compresses the
        chamber's oil by that much (at the supply pressure and the base values), its check
        valve's opening at :data:`CHECK_OPENING_M` per unit.
        """
        nq = self.n_state // 2
        w = np.ones(self.n_state)
        w[3] = 0.02
        w[nq:] = w[:nq] / (2 * np.pi * 500.0)
        if self.hla_variant == "hydraulic":
            w[nq - 1], w[-1] = self._chamber_m_per_pa, CHECK_OPENING_M
        return w

    @cached_property
    def _chamber_m_per_pa(self) -> float:
        """Plunger travel per unit of chamber pressure at rest, ``He / E(P_s)`` (m/Pa)."""
        block = np.zeros(hla.N_HYD)
        hla.fill_block(self.params, block)
        return float(
            self.params["hla_chamber_length"]
            / hla.bulk_modulus(self.params["hla_supply_pressure"], block, 0)
        )

    def atol(self, settings: SolverSettings) -> np.ndarray:
        """Per-component absolute tolerance: ``settings.atol`` with the hydraulic lash
        adjuster's entries scaled as in :meth:`settle_weights`."""
        a = settings.atol(self.n_state)
        if self.hla_variant == "hydraulic":
            w = self.settle_weights()
            a[self.n_state // 2 - 1] = settings.atol_m / w[self.n_state // 2 - 1]
            a[-1] = settings.atol_m / w[-1]
        return a

    def _compiled_options(
        self, max_step: float, settle_w: np.ndarray, settings: SolverSettings
    ) -> tuple:
        """The accuracy and limit arguments the compiled solvers take, in their order."""
        return (
            settings.rtol,
            self.atol(settings),
            max_step,
            settings.max_steps,
            settings.max_revs,
            settings.settle_tol_m,
            settle_w,
        )

    def _limits(self, cam_rpm: float, settings: SolverSettings) -> tuple[float, float, np.ndarray]:
        omega = 2 * np.pi * cam_rpm / 60.0
        return 2 * np.pi / omega, np.radians(settings.max_step_deg) / omega, self.settle_weights()

    def solve(
        self,
        cam_rpm: float,
        params: Mapping[str, float] | None = None,
        *,
        angle_rad: np.ndarray,
        solver: str = "compiled",
        settings: SolverSettings | None = None,
    ) -> SimulationResult:
        """Simulate one settled revolution; see :meth:`valveid.Valvetrain.simulate`."""
        if solver not in SOLVERS:
            raise ParameterError(f"unknown solver '{solver}'; valid: {', '.join(SOLVERS)}")
        settings = settings or (
            SolverSettings.reference() if solver == "reference" else SolverSettings()
        )
        values = self.resolve(params)
        p = self.vector(values, cam_rpm)
        period, max_step, w = self._limits(cam_rpm, settings)
        t_out, order = self.output_times(angle_rad, cam_rpm)
        sorted_t = t_out[order]
        start = time.perf_counter()
        y0 = np.zeros(self.n_state)
        if solver == "compiled":
            out = np.empty((sorted_t.size, self.n_state))
            evlog, evn = self._event_arrays(())
            with deferred():  # a signal waits for the compiled solve (valveid.interrupts)
                status, revs, counts, _ = compiled.solve_periodic(
                    y0,
                    p,
                    self.tab,
                    period,
                    sorted_t,
                    *self._compiled_options(max_step, w, settings),
                    out,
                    self.all_columns,
                    evlog,
                    evn,
                    m.hydraulic_block(p),
                )
            nsteps = int(counts[0])
        else:
            status, revs, counts, _, out, evlog, evn = solve_periodic_reference(
                y0,
                p,
                self.tab,
                period,
                sorted_t,
                rtol=settings.rtol,
                atol=self.atol(settings),
                max_step=max_step,
                max_revs=settings.max_revs,
                settle_tol=settings.settle_tol_m,
                settle_w=w,
                method="Radau" if solver == "reference" else "LSODA",
                rhs=None if solver == "reference" else m.rhs,
            )
            nsteps = -1
        wall = time.perf_counter() - start
        states = _in_angle_order(out, order, axis=0)
        return self.result(
            cam_rpm,
            values,
            p,
            angle_rad,
            t_out,
            states,
            (evlog, evn),
            solver=solver,
            status=int(status),
            revolutions=int(revs),
            nfev=int(counts[1]),
            nsteps=nsteps,
            wall_s=wall,
        )

    def revolution(
        self,
        p: np.ndarray,
        cam_rpm: float,
        y: np.ndarray,
        settings: SolverSettings | None = None,
    ) -> tuple[int, np.ndarray]:
        """One revolution integrated from the start state ``y`` (the map whose fixed point
        the periodic solve finds): its status and end state. Plain revolutions, one after
        another, are the periodic solve without its extrapolation."""
        one = dataclasses.replace(settings or SolverSettings(), max_revs=1)
        period, max_step, w = self._limits(cam_rpm, one)
        status, _, _, y_end = compiled.solve_periodic(
            np.ascontiguousarray(y, dtype=float),
            p,
            self.tab,
            period,
            np.empty(0),
            *self._compiled_options(max_step, w, one),
            np.empty((0, self.n_state)),
            self.all_columns,
            *self._event_arrays(()),
            m.hydraulic_block(p),
        )
        return int(status), y_end

    def plain_revolutions(
        self, p: np.ndarray, cam_rpm: float, revolutions: int, y0: np.ndarray | None = None
    ) -> np.ndarray:
        """:meth:`revolution` one after another from ``y0`` (default the static state): the
        start state and every revolution's end, ``(revolutions + 1, n_state)``.

        Raises
        ------
        SolverError
            If a revolution fails (any status but OK or NOT_SETTLED).
        """
        states = np.empty((revolutions + 1, self.n_state))
        states[0] = np.zeros(self.n_state) if y0 is None else y0
        for k in range(revolutions):
            status, states[k + 1] = self.revolution(p, cam_rpm, states[k])
            if status not in (compiled.OK, compiled.NOT_SETTLED):
                raise SolverError(
                    f"revolution {k + 1} at {cam_rpm:g} rpm: {compiled.STATUS_TEXT[status]}",
                    "failed",
                )
        return states

    def solve_batch(
        self,
        cam_rpm: float,
        param_sets: Sequence[Mapping[str, float]],
        *,
        angle_rad: np.ndarray,
        settings: SolverSettings | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Compiled solves of many parameter sets in parallel (both cores).

        Returns
        -------
        states : numpy.ndarray
            ``(n_sets, n_angles, n_state)`` states at the requested angles.
        status : numpy.ndarray
            Solver status per set (:mod:`valveid.dynamics.solvers.compiled` codes).
        revolutions : numpy.ndarray
        """
        settings = settings or SolverSettings()
        pvecs = np.array([self.vector(self.resolve(ps), cam_rpm) for ps in param_sets])
        return self.solve_vectors(cam_rpm, pvecs, angle_rad=angle_rad, settings=settings)

    def solve_results(
        self,
        cam_rpm: float,
        param_sets: Sequence[Mapping[str, float]],
        *,
        angle_rad: np.ndarray,
        settings: SolverSettings | None = None,
    ) -> list[SimulationResult]:
        """Batch-solve many parameter sets and return a full result (forces, events) for each."""
        settings = settings or SolverSettings()
        values = [self.resolve(ps) for ps in param_sets]
        pvecs = np.array([self.vector(v, cam_rpm) for v in values])
        start = time.perf_counter()
        states, status, revs, evlog, evn = self.solve_vectors(
            cam_rpm, pvecs, angle_rad=angle_rad, settings=settings, return_events=True
        )
        wall = (time.perf_counter() - start) / max(len(values), 1)
        t_out, _ = self.output_times(angle_rad, cam_rpm)
        return [
            self.result(
                cam_rpm,
                v,
                p,
                angle_rad,
                t_out,
                y,
                (log, count),
                solver="compiled",
                status=int(st),
                revolutions=int(rv),
                nfev=-1,
                nsteps=-1,
                wall_s=wall,
            )
            for v, p, y, log, count, st, rv in zip(
                values, pvecs, states, evlog, evn, status, revs, strict=True
            )
        ]

    def solve_vectors(
        self,
        cam_rpm: float,
        pvecs: np.ndarray,
        *,
        angle_rad: np.ndarray,
        settings: SolverSettings,
        y0: np.ndarray | None = None,
        columns: np.ndarray | None = None,
        return_end: bool = False,
        return_events: bool = False,
    ) -> tuple[np.ndarray, ...]:
        """:meth:`solve_batch` on ready solver vectors (the estimator's fast path).

        Parameters
        ----------
        y0 : numpy.ndarray, optional
            ``(n_sets, n_state)`` start states at the start angle; default the static
            equilibrium. A periodic state of nearby parameters (a warm start) settles in fewer
            revolutions; the result is the same periodic state within ``settle_tol_m``.
        columns : numpy.ndarray, optional
            The state columns returned, in this order (default all): the output's
            interpolation costs by the columns, and a fit reads a few.
        return_end : bool
            Also return each set's final state (to warm-start the next call).
        return_events : bool
            Also return each set's event log and counts (last, after the end states).
        """
        period, max_step, w = self._limits(cam_rpm, settings)
        t_out, order = self.output_times(angle_rad, cam_rpm)
        n = pvecs.shape[0]
        cols = self.all_columns if columns is None else np.asarray(columns, dtype=np.int64)
        if cols.ndim != 1 or np.any((cols < 0) | (cols >= self.n_state)):
            raise ValueError(f"columns must be state columns 0 to {self.n_state - 1}, got {cols}")
        out = np.empty((n, t_out.size, cols.size))
        y_end = np.empty((n, self.n_state))
        starts = (
            np.zeros((n, self.n_state)) if y0 is None else np.ascontiguousarray(y0, dtype=float)
        )
        evlog, evn = self._event_arrays((n,))
        with deferred():
            status, revs, _ = compiled.solve_periodic_batch(
                starts,
                pvecs,
                self.tab,
                period,
                t_out[order],
                *self._compiled_options(max_step, w, settings),
                out,
                cols,
                y_end,
                evlog,
                evn,
                m.hydraulic_block(pvecs),
            )
        states = _in_angle_order(out, order, axis=1)
        result = (states, status, revs) + ((y_end,) if return_end else ())
        return result + ((evlog, evn) if return_events else ())

    @staticmethod
    def _event_arrays(sets: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Empty event logs and counts for the compiled solvers, with leading axes ``sets``."""
        return (
            np.zeros((*sets, m.N_CONTACTS, compiled.MAX_EVENTS, compiled.N_EVCOL)),
            np.zeros((*sets, m.N_CONTACTS), dtype=np.int64),
        )

    def result(
        self,
        cam_rpm: float,
        values: Mapping[str, float],
        p: np.ndarray,
        angle_rad: np.ndarray,
        t_out: np.ndarray,
        states: np.ndarray,
        event_log: tuple[np.ndarray, np.ndarray],
        *,
        solver: str,
        status: int,
        revolutions: int,
        nfev: int,
        nsteps: int,
        wall_s: float,
    ) -> SimulationResult:
        """Tabulate states and forces, find events, wrap it all in a result."""
        nq = self.n_state // 2
        with deferred():
            forces, dydt = compiled.along(t_out, states, p, self.tab, m.hydraulic_block(p))
        kin_lift = np.interp(
            np.mod(angle_rad - self.grid0, 2 * np.pi) + self.grid0, *self._kinematic_lift
        )
        columns = (
            np.degrees(angle_rad),
            t_out,
            states[:, 0] * 1e3,
            states[:, nq],
            dydt[:, nq],
            states[:, 1] * 1e3,
            np.degrees(states[:, 3]),
            kin_lift * 1e3,
            forces[:, m.F_CAM],
            forces[:, m.F_VALVE],
            forces[:, m.F_TAPPET],
            forces[:, m.F_SEAT],
            p[m.F0] + forces[:, m.F_SPRING1],
            forces[:, m.F_BALL_X],
        )
        names = _FRAME_COLUMNS
        if self.hla_variant == "hydraulic":
            columns += (
                forces[:, m.F_HLA_PRESSURE] * 1e-5,
                forces[:, m.F_HLA_LEAK] * 1e9,
                forces[:, m.F_HLA_VALVE] * 1e9,
                forces[:, m.F_HLA_OPEN],
            )
            names = names.append(pd.Index(HYDRAULIC_COLUMNS))
        # one float block from one array: a dict of columns is much slower in pandas
        frame = pd.DataFrame(np.column_stack(columns), columns=names, copy=False)
        events = find_events(
            *event_log,
            (p[m.KC], p[m.KT], p[m.KV], p[m.KS]),
            float(np.degrees(self.theta_start)),
            6.0 * cam_rpm,
            self.thresholds,
        )
        ok = status == compiled.OK
        return SimulationResult(
            cam_rpm=float(cam_rpm),
            frame=frame,
            events=events,
            params=dict(values),
            solver=solver,
            success=ok,
            status=status,
            message=compiled.STATUS_TEXT[status],
            revolutions=revolutions,
            nfev=nfev,
            nsteps=nsteps,
            start_angle_deg=float(np.degrees(self.theta_start)),
            wall_s=wall_s,
        )
