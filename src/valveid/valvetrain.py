"""A valve train: its definition, kinematics and forward simulation in one object."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from valveid.config import ValvetrainConfig, default_config, read_config
from valveid.dynamics.derive import derive_parameters
from valveid.dynamics.events import EventThresholds
from valveid.dynamics.model import BasePose
from valveid.dynamics.simulate import ForwardModel, SimulationResult, SolverSettings
from valveid.errors import ConfigError, GeometryError, ParameterError
from valveid.io.lift_table import read_lift_table
from valveid.kinematics.cam import CamProfile
from valveid.kinematics.default_cam import default_lift_table
from valveid.kinematics.follower import FollowerGeometry
from valveid.kinematics.table import KinematicsTable, compute_kinematics
from valveid.limits import MAX_CAM_RPM, MIN_STEP_DEG
from valveid.parameters import check_values

DYNAMICS_GRID_DEG = 0.25
#: The name of the cam of the built-in lift table (no file).
BUILT_IN_CAM = "built-in cam"


@contextmanager
def _named(config: ValvetrainConfig) -> Iterator[None]:
    """Name the valve-train file in geometry and parameter errors raised while using it, and
    turn numerical breakdowns of extreme (finite) values into a clear error."""
    try:
        yield
    except (GeometryError, ParameterError) as exc:
        if config.source == "default" or str(exc).startswith(config.source):
            raise
        raise type(exc)(f"{config.source}: {exc}") from None
    except (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError, OverflowError) as exc:
        raise ConfigError(
            f"{config.source}: these valve-train values give no usable model "
            f"({type(exc).__name__}: {exc}); check for extreme values"
        ) from None


def camshaft_rpm(cam_rpm: float | None = None, engine_rpm: float | None = None) -> float:
    """Camshaft speed from exactly one of camshaft or engine (crankshaft) speed, rev/min.

    Raises
    ------
    ParameterError
        If neither or both are given, or the speed is not positive or above
        :data:`valveid.limits.MAX_CAM_RPM`.
    """
    if (cam_rpm is None) == (engine_rpm is None):
        raise ParameterError("give exactly one of cam_rpm (camshaft) or engine_rpm (crankshaft)")
    speed = float(cam_rpm) if cam_rpm is not None else float(engine_rpm) / 2.0
    if not np.isfinite(speed) or speed <= 0.0:
        raise ParameterError(f"camshaft speed must be positive, got {speed} rev/min")
    if speed > MAX_CAM_RPM:
        raise ParameterError(
            f"camshaft speed {speed:g} rev/min is above the limit {MAX_CAM_RPM:g} (valveid.limits)"
        )
    return speed


class Valvetrain:
    """A finger-follower valve train with a hydraulic lash adjuster.

    Parameters
    ----------
    config : ValvetrainConfig
        Checked definition (see :mod:`valveid.config`).
    cam : CamProfile, optional
        Overrides the definition's lift table.

    Examples
    --------
    >>> vt = Valvetrain.default()
    >>> kin = vt.kinematics()
    >>> round(float(kin["rocker_ratio"].iloc[0]), 2)
    1.47
    """

    def __init__(self, config: ValvetrainConfig, cam: CamProfile | None = None) -> None:
        self.config = config
        #: Whether the cam replaces the definition's own lift table (:meth:`with_cam`).
        self.cam_replaced = cam is not None
        with _named(config):
            self.cam = cam if cam is not None else self._load_cam(config)

    @classmethod
    def default(cls) -> Valvetrain:
        """The paper's valve train with the built-in cam."""
        return cls(default_config())

    @classmethod
    def from_toml(cls, path: str | Path) -> Valvetrain:
        """Read a valve-train file (``valveid init`` writes a commented template)."""
        return cls(read_config(path))

    @property
    def input_files(self) -> list[tuple[str, str]]:
        """The files this valve train was read from, each with what it is: the valve-train
        file and the cam lift table, where they are files (for
        :func:`valveid.io.file_checks.check_outputs`)."""
        files = []
        if self.config.source != "default":
            files.append((self.config.source, "valve-train file"))
        if self.cam.name != BUILT_IN_CAM:
            files.append((self.cam.name, "cam lift table"))
        return files

    def with_cam(self, lift_table: str | Path) -> Valvetrain:
        """The same valve train on another cam lift table (CSV)."""
        return Valvetrain(self.config, self._cam_from_table(Path(lift_table)))

    @property
    def hla(self) -> str:
        """The lash-adjuster variant, ``[tappet] hla``: ``"paper"`` or ``"hydraulic"``."""
        return str(self.config.get("tappet", "hla"))

    def with_hla(self, variant: str) -> Valvetrain:
        """The same valve train (and cam) with another lash-adjuster variant.

        Parameters
        ----------
        variant : {"paper", "hydraulic"}
            The paper's blend of its two limits (``alpha``, ``beta``, ``tappet_ke``,
            ``tappet_ct``) or the chamber with a pressure state (the ``hla_*`` parameters,
            :data:`valveid.parameters.HLA_PARAMETERS`).

        Raises
        ------
        ConfigError
            If the variant is not one of those.
        """
        return self.variant({"tappet.hla": variant})

    def variant(self, changes: Mapping[str, Any]) -> Valvetrain:
        """The same valve train (its cam too) with some file keys set anew, in the file's units,
        e.g. ``{"spring.masses": 8}``: a candidate model. ``config.changes`` keeps them."""
        return Valvetrain(self.config.changed(changes), self.cam if self.cam_replaced else None)

    def _cam_from_table(self, path: Path) -> CamProfile:
        angle_deg, lift_mm = read_lift_table(path)
        return CamProfile(
            np.radians(angle_deg),
            lift_mm * 1e-3,
            self.config.get("cam", "base_circle_radius_mm"),
            name=str(path),
        )

    @staticmethod
    def _load_cam(config: ValvetrainConfig) -> CamProfile:
        table = config.get("cam", "lift_table")
        rc = config.get("cam", "base_circle_radius_mm")
        if table == "default":
            angle_deg, lift_mm = default_lift_table()
            return CamProfile(np.radians(angle_deg), lift_mm * 1e-3, rc, name=BUILT_IN_CAM)
        path = Path(table)
        if not path.is_absolute() and config.base_dir is not None:
            path = config.base_dir / path
        angle_deg, lift_mm = read_lift_table(path)
        return CamProfile(np.radians(angle_deg), lift_mm * 1e-3, rc, name=str(path))

    @cached_property
    def geometry(self) -> FollowerGeometry:
        """Follower dimensions in SI."""
        g = self.config.sections["geometry"]
        return FollowerGeometry(**{k[:-3] + "_m": v for k, v in g.items()})

    def kinematics_table(self, step_deg: float = 0.5) -> KinematicsTable:
        """Kinematics (SI) on a uniform grid from the lift table's first angle."""
        if not MIN_STEP_DEG <= step_deg <= 10.0 or not np.isclose(
            360.0 / step_deg, round(360.0 / step_deg)
        ):
            raise ParameterError(
                f"kinematics step must divide 360 deg and be in [{MIN_STEP_DEG:g}, 10] deg, "
                f"got {step_deg}"
            )
        n = int(round(360.0 / step_deg))
        theta = self.cam.angle_rad[0] + np.radians(step_deg) * np.arange(n)
        with _named(self.config):
            return compute_kinematics(self.cam, self.geometry, theta)

    def kinematics(self, step_deg: float = 0.5) -> pd.DataFrame:
        """Kinematics over one revolution as a table with units in the column names.

        Columns include ``cam_angle_deg``, ``cam_lift_mm``, ``follower_angle_deg``,
        ``contact_x_mm``, ``contact_y_mm``, ``rocker_ratio``, ``kinematic_valve_lift_mm``
        and the lever arms.
        """
        return self.kinematics_table(step_deg).to_pandas()

    @cached_property
    def forward_model(self) -> ForwardModel:
        """The solver-ready model (kinematics table on a 0.25 deg grid, base values, event
        thresholds)."""
        kin = self.kinematics_table(DYNAMICS_GRID_DEG)
        start = self.cam.base_circle_middle_rad()
        pose = BasePose.from_kinematics(kin, self.geometry, start)
        events = self.config.sections["events"]
        thresholds = EventThresholds(events["bounce_lift_um"], events["separation_gap_um"])
        with _named(self.config):
            params = derive_parameters(self.config, self.cam, pose)
            params.update(self.config.parameters)
            check_values(params, context="derived parameter")
            return ForwardModel(
                kin,
                self.cam,
                self.geometry,
                params,
                start,
                spring_masses=int(self.config.get("spring", "masses")),
                hla_variant=self.hla,
                thresholds=thresholds,
            )

    @property
    def parameters(self) -> dict[str, float]:
        """Every registry parameter's value for this valve train (SI)."""
        return dict(self.forward_model.params)

    def output_angles_rad(self, angles_deg: Sequence[float] | None, step_deg: float) -> np.ndarray:
        """Requested output angles, or a uniform revolution from the lift table's first angle."""
        if angles_deg is None:
            if not MIN_STEP_DEG <= step_deg <= 10.0:
                raise ParameterError(
                    f"output step must be in [{MIN_STEP_DEG:g}, 10] deg, got {step_deg}"
                )
            n = int(round(360.0 / step_deg))
            return self.cam.angle_rad[0] + np.radians(step_deg) * np.arange(n)
        angles = np.radians(np.asarray(angles_deg, dtype=float))
        if angles.ndim != 1 or angles.size == 0 or not np.all(np.isfinite(angles)):
            raise ParameterError("output angles must be a non-empty 1-D array of finite degrees")
        return angles

    def simulate(
        self,
        cam_rpm: float | None = None,
        *,
        engine_rpm: float | None = None,
        params: Mapping[str, float] | None = None,
        solver: str = "compiled",
        angles_deg: Sequence[float] | None = None,
        step_deg: float = 0.5,
        settings: SolverSettings | None = None,
    ) -> SimulationResult:
        """Simulate one settled revolution at a camshaft (or engine) speed.

        Parameters
        ----------
        cam_rpm, engine_rpm : float
            Exactly one: camshaft speed, or engine (crankshaft) speed = 2 x camshaft speed.
        params : mapping, optional
            Registry overrides, SI (checked against names and bounds before any solve).
        solver : {"compiled", "reference", "python"}
            The compiled Dormand-Prince solver, scipy's Radau reference, or scipy's LSODA on
            the pure-Python right-hand side (the benchmark's hand-written path).
        angles_deg : sequence of float, optional
            Output cam angles; default every ``step_deg`` over one revolution.
        settings : SolverSettings, optional

        Returns
        -------
        SimulationResult
        """
        speed = camshaft_rpm(cam_rpm, engine_rpm)
        return self.forward_model.solve(
            speed,
            params,
            angle_rad=self.output_angles_rad(angles_deg, step_deg),
            solver=solver,
            settings=settings,
        )

    def sweep(
        self,
        speeds_cam_rpm: Sequence[float],
        *,
        params: Mapping[str, float] | None = None,
        solver: str = "compiled",
        resolution_rpm: float = 10.0,
        progress=None,
    ):
        """Speed sweep, no-follow speed refined by bisection (:mod:`valveid.dynamics.sweep`)."""
        from valveid.dynamics.sweep import sweep

        return sweep(
            self,
            np.asarray(speeds_cam_rpm, dtype=float),
            params=params,
            solver=solver,
            resolution_rpm=resolution_rpm,
            progress=progress,
        )

    def simulate_batch(
        self,
        cam_rpm: float,
        param_sets: Sequence[Mapping[str, float]],
        *,
        angles_deg: Sequence[float] | None = None,
        step_deg: float = 0.5,
        settings: SolverSettings | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Compiled solves for many parameter sets at one speed, in parallel.

        Returns
        -------
        tuple
            ``(states, status, revolutions)`` as :meth:`ForwardModel.solve_batch`.
        """
        if len(param_sets) == 0:
            raise ConfigError("simulate_batch needs at least one parameter set")
        return self.forward_model.solve_batch(
            camshaft_rpm(cam_rpm),
            param_sets,
            angle_rad=self.output_angles_rad(angles_deg, step_deg),
            settings=settings,
        )
