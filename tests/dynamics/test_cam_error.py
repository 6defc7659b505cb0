"""The cam-profile error terms against a brute-force reference: the same error written into the
lift table itself (a new cam, its own kinematics and Eq. 7 shape), simulated as a valve train
of its own."""

import numpy as np
import pytest

import valveid
from valveid.errors import ParameterError
from valveid.kinematics.cam import CamProfile
from valveid.parameters import CAM_ERROR_HARMONICS, REGISTRY, cam_error_names


def _with_error_in_table(amplitudes: dict[str, float]) -> valveid.Valvetrain:
    """The default valve train whose lift table carries the error ``sum a w sin|cos(k psi)``,
    ``w`` = lift / peak lift."""
    nominal = valveid.Valvetrain.default()
    cam = nominal.cam
    weight = cam.lift_m / cam.peak_lift_m
    error = np.zeros_like(cam.lift_m)
    for name, a in amplitudes.items():
        _, _, kind, k = name.split("_")
        wave = np.sin if kind == "sin" else np.cos
        error += a * wave(int(k) * cam.angle_rad) * weight
    table = CamProfile(cam.angle_rad, cam.lift_m + error, cam.base_circle_radius_m, name="ref")
    return valveid.Valvetrain(nominal.config, table)


CASES = [
    {"cam_error_sin_7": 2e-6},
    {"cam_error_cos_1": 4e-6, "cam_error_cos_3": 3e-6, "cam_error_sin_12": -1.5e-6},
]


@pytest.mark.parametrize("amplitudes", CASES, ids=["sin7", "cos1+cos3+sin12"])
@pytest.mark.parametrize("cam_rpm", [1000.0, 3200.0])
def test_the_error_terms_move_the_train_as_the_same_error_in_the_lift_table(amplitudes, cam_rpm):
    """Valve lift, plunger travel and cam force with the amplitudes as parameters agree with the
    reference train to 1 % of the error's own effect (which is micrometres and newtons:
    a term that did nothing, or the wrong harmonic or phase, fails)."""
    nominal = valveid.Valvetrain.default()
    ref = _with_error_in_table(amplitudes).simulate(cam_rpm).frame
    terms = nominal.simulate(cam_rpm, params=amplitudes).frame
    plain = nominal.simulate(cam_rpm).frame
    for column in ("valve_lift_mm", "tappet_disp_mm", "force_cam_N"):
        effect = np.abs(ref[column] - plain[column]).max()
        miss = np.abs(ref[column] - terms[column]).max()
        assert effect > {"valve_lift_mm": 1e-3, "tappet_disp_mm": 1e-5, "force_cam_N": 0.1}[column]
        assert miss < 0.01 * effect, (column, miss, effect)


def test_zero_amplitudes_change_nothing():
    """Amplitudes of zero give the nominal solution bit for bit (the sum is skipped)."""
    nominal = valveid.Valvetrain.default()
    zero = dict.fromkeys(cam_error_names(list(range(1, CAM_ERROR_HARMONICS + 1))), 0.0)
    a = nominal.simulate(3000.0).frame
    b = nominal.simulate(3000.0, params=zero).frame
    assert np.array_equal(a.to_numpy(), b.to_numpy())


def test_the_error_is_zero_on_the_base_circle():
    """The weight lift / peak lift keeps even a large error off the base circle: where the
    table's lift is zero the valve differs from the train without it only by the decaying
    vibration of a changed seating (under 1 % of the difference in the lift event, which is
    tens of micrometres)."""
    nominal = valveid.Valvetrain.default()
    big = {"cam_error_cos_1": 5e-5, "cam_error_sin_2": 5e-5}
    a = nominal.simulate(1000.0, params=big).frame
    b = nominal.simulate(1000.0).frame
    cam = nominal.cam
    lift = np.interp(
        np.radians(a["cam_angle_deg"].to_numpy()), cam.angle_rad, cam.lift_m, period=2 * np.pi
    )
    diff = np.abs(a["valve_lift_mm"].to_numpy() - b["valve_lift_mm"].to_numpy())
    base = lift == 0.0
    assert base.sum() > 100
    assert diff.max() > 0.02 and diff[base].max() < 0.01 * diff.max()


def test_names_and_registry():
    """Every harmonic has a sine and a cosine amplitude in the registry, zero by default, in
    metres; a harmonic outside the range is refused by name."""
    names = cam_error_names([1, CAM_ERROR_HARMONICS])
    assert names == [
        "cam_error_sin_1",
        "cam_error_cos_1",
        f"cam_error_sin_{CAM_ERROR_HARMONICS}",
        f"cam_error_cos_{CAM_ERROR_HARMONICS}",
    ]
    assert all(REGISTRY[n].unit == "m" for n in names)
    params = valveid.Valvetrain.default().parameters
    assert all(params[n] == 0.0 for n in cam_error_names(list(range(1, 13))))
    for bad in (0, CAM_ERROR_HARMONICS + 1, 2.0, True):
        with pytest.raises(ParameterError, match="cam-error harmonic"):
            cam_error_names([bad])
