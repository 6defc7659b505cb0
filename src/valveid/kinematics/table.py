"""Per-cam-angle kinematic quantities the dynamics needs: rocker ratio and lever arms.

With the pivot fixed and every contact rigid, the follower's rotation ``phi(theta)`` from the
contact search fixes everything else. The lumped model (valveid.dynamics) treats the follower as
a rigid body moving vertically (``Yf``, its mass centre) and rotating (``theta_f``); the vertical
contact forces act at horizontal lever arms from the mass centre:

* ``arm_tappet`` to the pivot (tappet ball), ``arm_cam`` to the cam contact, ``arm_valve`` to
  the valve-end contact, all signed (positive towards the valve);
* the instantaneous rocker ratio ``i = (x_valve - x_pivot) / (x_cam - x_pivot)``, the ratio of the
  horizontal lever arms about the pivot, which is the ratio of valve lift rate to the rate of
  vertical lift at the cam contact;
* the kinematic valve lift, the vertical travel of the valve-end contact;
* the *effective cam lift* ``e = valve_lift / i``: the vertical displacement the cam imposes at
  the contact in the lumped model, chosen so that the model's rigid limit reproduces the exact
  kinematic valve lift (docs/model.md, "cam input").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from valveid.kinematics.cam import CamProfile
from valveid.kinematics.contact import ContactSolution, solve_contact
from valveid.kinematics.follower import FollowerGeometry


@dataclass(frozen=True)
class KinematicsTable:
    """Kinematics over one camshaft revolution (SI units).

    Attributes
    ----------
    contact : ContactSolution
        The raw contact search.
    cam_lift_m : numpy.ndarray
        Flat-follower lift ``S`` of the table at each angle.
    valve_lift_m : numpy.ndarray
        Kinematic valve lift (rigid train, fixed pivot).
    rocker_ratio : numpy.ndarray
        Instantaneous rocker ratio.
    arm_tappet_m, arm_cam_m, arm_valve_m : numpy.ndarray
        Signed horizontal lever arms from the follower mass centre.
    effective_cam_lift_m : numpy.ndarray
        ``valve_lift / rocker_ratio``, the lumped model's cam input.
    """

    contact: ContactSolution
    cam_lift_m: np.ndarray
    valve_lift_m: np.ndarray
    rocker_ratio: np.ndarray
    arm_tappet_m: np.ndarray
    arm_cam_m: np.ndarray
    arm_valve_m: np.ndarray
    effective_cam_lift_m: np.ndarray

    @property
    def cam_angle_rad(self) -> np.ndarray:
        """Cam angles of the table."""
        return self.contact.cam_angle_rad

    def to_pandas(self) -> pd.DataFrame:
        """The table with units in the column names (mm, degrees)."""
        c = self.contact
        return pd.DataFrame(
            {
                "cam_angle_deg": np.degrees(c.cam_angle_rad),
                "cam_lift_mm": self.cam_lift_m * 1e3,
                "follower_angle_deg": np.degrees(c.follower_angle_rad),
                "contact_x_mm": c.contact_x_m * 1e3,
                "contact_y_mm": c.contact_y_m * 1e3,
                "pressure_angle_deg": np.degrees(np.arctan2(c.normal_x, c.normal_y)),
                "rocker_ratio": self.rocker_ratio,
                "kinematic_valve_lift_mm": self.valve_lift_m * 1e3,
                "effective_cam_lift_mm": self.effective_cam_lift_m * 1e3,
                "arm_tappet_mm": self.arm_tappet_m * 1e3,
                "arm_cam_mm": self.arm_cam_m * 1e3,
                "arm_valve_mm": self.arm_valve_m * 1e3,
            }
        )


def compute_kinematics(
    cam: CamProfile, geometry: FollowerGeometry, cam_angle_rad: np.ndarray
) -> KinematicsTable:
    """Solve the contact at each cam angle and derive lever arms and rocker ratio.

    Parameters
    ----------
    cam : CamProfile
    geometry : FollowerGeometry
    cam_angle_rad : numpy.ndarray
        Cam angles, radians.

    Returns
    -------
    KinematicsTable
    """
    contact = solve_contact(cam, geometry, cam_angle_rad)
    phi = contact.follower_angle_rad
    ex, ey = geometry.rotate(np.array([geometry.valve_end_x_m, geometry.valve_end_y_m]), phi)
    gx, _ = geometry.rotate(np.array([geometry.mass_center_x_m, geometry.mass_center_y_m]), phi)
    valve_lift = ey - geometry.valve_end_y_m
    ratio = (ex - geometry.pivot_x_m) / (contact.contact_x_m - geometry.pivot_x_m)
    return KinematicsTable(
        contact=contact,
        cam_lift_m=cam.lift(contact.cam_angle_rad),
        valve_lift_m=valve_lift,
        rocker_ratio=ratio,
        arm_tappet_m=geometry.pivot_x_m - gx,
        arm_cam_m=contact.contact_x_m - gx,
        arm_valve_m=ex - gx,
        effective_cam_lift_m=valve_lift / ratio,
    )
