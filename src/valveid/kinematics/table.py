"""Per-cam-angle kinematic quantities: rocker ratios, force transmission, the follower's pose.

With the pivot fixed and every contact rigid, the follower's rotation ``phi(theta)`` from the
contact search fixes everything else:

* the kinematic valve lift ``Lv``, the vertical travel of the valve-end contact;
* the **rocker ratio** ``i = (E_x - P_x) / (K_x - P_x)``, the ratio of the horizontal lever
  arms about the pivot ``P`` of the valve end ``E`` and the contact point ``K``: the paper's
  geometric quantity, with the paper's exact definition ``|E - P| / (K_x - P_x)`` beside it;
* the **transmission ratio** ``i_n = (E_x - P_x) / d_c``, valve velocity over the cam's normal
  approach velocity at the contact, where ``d_c`` is the perpendicular distance from the pivot
  to the contact normal. The pad is a circle, so the cam's normal force acts along the common
  normal through the pad centre; by virtual work (the follower rigid, the pivot fixed) the cam's
  normal force over the valve force is ``i_n``, not ``i``, and ``dLv/dtheta = i_n v_n`` with
  ``v_n = S'(psi)`` the cam surface's normal velocity per unit cam angle at the contact normal
  angle ``psi``. The dynamics is built on these (docs/model.md, section 3).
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
        Flat-follower lift ``S`` of the table at each cam angle.
    valve_lift_m : numpy.ndarray
        Kinematic valve lift (rigid train, fixed pivot).
    rocker_ratio : numpy.ndarray
        The geometric rocker ratio as horizontal levers, ``(E_x - P_x) / (K_x - P_x)``.
    rocker_ratio_paper : numpy.ndarray
        The paper's definition, total follower length over the horizontal pivot-contact
        distance, ``|E - P| / (K_x - P_x)``.
    transmission_ratio : numpy.ndarray
        ``(E_x - P_x) / d_c``: valve velocity over the cam's normal approach velocity, and the
        quasi-static cam normal force over the valve force.
    normal_arm_m : numpy.ndarray
        ``d_c``: the cam normal force's lever arm about the pivot (perpendicular distance from
        the pivot to the common normal through the pad centre).
    valve_arm_m : numpy.ndarray
        ``E_x - P_x``: the valve force's lever arm about the pivot.
    cam_normal_velocity_m_per_rad : numpy.ndarray
        ``v_n = S'(psi)``: the cam surface's velocity along the common normal at the contact,
        per unit cam angle.
    """

    contact: ContactSolution
    cam_lift_m: np.ndarray
    valve_lift_m: np.ndarray
    rocker_ratio: np.ndarray
    rocker_ratio_paper: np.ndarray
    transmission_ratio: np.ndarray
    normal_arm_m: np.ndarray
    valve_arm_m: np.ndarray
    cam_normal_velocity_m_per_rad: np.ndarray

    @property
    def cam_angle_rad(self) -> np.ndarray:
        """Cam angles of the table."""
        return self.contact.cam_angle_rad

    @property
    def normal_tilt_rad(self) -> np.ndarray:
        """Angle from ``+y`` to the common normal, counterclockwise (``psi - theta``)."""
        return self.contact.normal_angle_rad - self.contact.cam_angle_rad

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
                "rocker_ratio_paper": self.rocker_ratio_paper,
                "transmission_ratio": self.transmission_ratio,
                "normal_arm_mm": self.normal_arm_m * 1e3,
                "valve_arm_mm": self.valve_arm_m * 1e3,
                "cam_normal_velocity_mm_per_rad": self.cam_normal_velocity_m_per_rad * 1e3,
                "kinematic_valve_lift_mm": self.valve_lift_m * 1e3,
            }
        )


def compute_kinematics(
    cam: CamProfile, geometry: FollowerGeometry, cam_angle_rad: np.ndarray
) -> KinematicsTable:
    """Solve the contact at each cam angle and derive ratios, lever arms and valve lift.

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
    px, py = geometry.pivot_x_m, geometry.pivot_y_m
    ex, ey = geometry.rotate(np.array([geometry.valve_end_x_m, geometry.valve_end_y_m]), phi)
    valve_arm = ex - px
    normal_arm = (contact.pad_center_x_m - px) * contact.normal_y - (
        contact.pad_center_y_m - py
    ) * contact.normal_x
    horizontal = contact.contact_x_m - px
    return KinematicsTable(
        contact=contact,
        cam_lift_m=cam.lift(contact.cam_angle_rad),
        valve_lift_m=ey - geometry.valve_end_y_m,
        rocker_ratio=valve_arm / horizontal,
        rocker_ratio_paper=np.hypot(ex - px, ey - py) / horizontal,
        transmission_ratio=valve_arm / normal_arm,
        normal_arm_m=normal_arm,
        valve_arm_m=valve_arm,
        cam_normal_velocity_m_per_rad=cam.lift(contact.normal_angle_rad, 1),
    )
