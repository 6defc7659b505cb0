"""Make the bundled synthetic rig datasets (run from the repository root).

    python datasets/make_datasets.py

It writes the package's data, ``src/valveid/datasets/`` (shipped in the wheel and read with
:mod:`valveid.datasets`). Everything is seeded; running it again rewrites identical files on
the same CPU (on another, the compiled solver's fast-math rounds the values differently, by
up to about 1e-10 mm). Two datasets:

* ``rig_synthetic_A``: SYNTHETIC rig records from a truth model richer than the fitted one (an
  8-mass valve spring instead of the paper's 2-mass one, and a 2 micrometre cam grinding
  error) with sensor effects: white noise, a constant offset per probe, a finite sample rate
  (20 kHz in time, so the cam-angle spacing grows with speed) and a 0.3 deg cam-angle phase
  error of the encoder.
* ``model_synthetic_B``: SYNTHETIC records from the fitted model itself (2-mass spring,
  nominal cam), white noise only, every cam degree: its truth must be recovered.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import valveid
from valveid.config import default_config
from valveid.io.atomic import atomic_write_text
from valveid.io.records import make_record, write_record
from valveid.kinematics.cam import CamProfile

SEED = 20261213
SPEEDS_CAM_RPM = (800.0, 1600.0, 2400.0, 3000.0)
TRUTH = {"alpha": 0.65, "beta": 0.45, "c_cam": 240.0, "c_tappet": 100.0, "c_valve": 120.0}
NOISE_MM = {"valve_lift_mm": 0.003, "tappet_disp_mm": 0.001}
OFFSET_MM = {"valve_lift_mm": 0.005, "tappet_disp_mm": -0.002}
SAMPLE_RATE_HZ = 20_000.0
PHASE_ERROR_DEG = 0.3
GRINDING_ERROR_MM = 0.002
SPRING_MASSES_A = 8
#: The package's data folder in this source tree (never the installed package's).
HERE = Path(__file__).resolve().parents[1] / "src" / "valveid" / "datasets"


def _truth_valvetrain(spring_masses: int, grinding_mm: float) -> valveid.Valvetrain:
    config = default_config()
    config.sections["spring"]["masses"] = float(spring_masses)
    nominal = valveid.Valvetrain(config).cam
    lift = nominal.lift_m + grinding_mm * 1e-3 * np.sin(7.0 * nominal.angle_rad) * (
        nominal.lift_m / nominal.peak_lift_m
    )
    cam = CamProfile(
        nominal.angle_rad,
        lift,
        nominal.base_circle_radius_m,
        name=f"built-in cam with {grinding_mm * 1e3:.0f} um grinding error",
    )
    return valveid.Valvetrain(config, cam)


def _write(
    folder: Path, name: str, angles: np.ndarray, speed: float, channels: dict, metadata: dict
) -> None:
    record = make_record(angles, speed, channels, metadata)
    write_record(folder / name, record)


def write_rig_records(
    folder: Path,
    vt: valveid.Valvetrain,
    params: dict,
    rng: np.random.Generator,
    *,
    speeds: tuple[float, ...] = SPEEDS_CAM_RPM,
    metadata: dict | None = None,
) -> None:
    """Records of ``vt`` at ``params`` as dataset A's rig makes them: sampled at
    :data:`SAMPLE_RATE_HZ` in time over one revolution, each probe's offset and white noise added,
    the encoder's angle :data:`PHASE_ERROR_DEG` ahead of the true one."""
    folder.mkdir(parents=True, exist_ok=True)
    for speed in speeds:
        step = 6.0 * speed / SAMPLE_RATE_HZ
        true_angle = -180.0 + step * np.arange(int(np.floor(360.0 / step)))
        res = vt.simulate(speed, params=params, angles_deg=true_angle)
        channels = {
            ch: res.frame[ch].to_numpy()
            + OFFSET_MM[ch]
            + rng.normal(0.0, NOISE_MM[ch], true_angle.size)
            for ch in NOISE_MM
        }
        meta = {
            "synthetic": True,
            **(metadata or {}),
            "sample_rate_hz": SAMPLE_RATE_HZ,
            "noise_mm": NOISE_MM["valve_lift_mm"],
            **{f"truth_{k}": v for k, v in params.items()},
        }
        _write(
            folder, f"rec_{speed:04.0f}.csv", true_angle + PHASE_ERROR_DEG, speed, channels, meta
        )


def make_dataset_a(rng: np.random.Generator) -> None:
    metadata = {
        "seed": SEED,
        "source": "datasets/make_datasets.py",
        "description": "SYNTHETIC rig record, richer truth model (8-mass spring, cam grinding "
        "error), noise, probe offsets, 20 kHz sampling, 0.3 deg phase error",
    }
    vt = _truth_valvetrain(SPRING_MASSES_A, GRINDING_ERROR_MM)
    write_rig_records(HERE / "rig_synthetic_A", vt, TRUTH, rng, metadata=metadata)


def make_dataset_b(rng: np.random.Generator) -> None:
    folder = HERE / "model_synthetic_B"
    folder.mkdir(exist_ok=True)
    vt = valveid.Valvetrain.default()
    angle = np.arange(-180.0, 180.0, 1.0)
    for speed in SPEEDS_CAM_RPM:
        res = vt.simulate(speed, params=TRUTH, angles_deg=angle)
        channels = {
            ch: res.frame[ch].to_numpy() + rng.normal(0.0, NOISE_MM[ch], angle.size)
            for ch in NOISE_MM
        }
        meta = {
            "synthetic": True,
            "seed": SEED,
            "source": "datasets/make_datasets.py",
            "description": "SYNTHETIC record from the fitted model itself, white noise only",
            "noise_mm": NOISE_MM["valve_lift_mm"],
            **{f"truth_{k}": v for k, v in TRUTH.items()},
        }
        _write(folder, f"rec_{speed:04.0f}.csv", angle, speed, channels, meta)


def write_truth() -> None:
    truth = {
        "seed": SEED,
        "speeds_cam_rpm": list(SPEEDS_CAM_RPM),
        "parameters": TRUTH,
        "noise_mm": NOISE_MM,
        "rig_synthetic_A": {
            "offset_mm": OFFSET_MM,
            "sample_rate_hz": SAMPLE_RATE_HZ,
            "phase_error_deg": PHASE_ERROR_DEG,
            "spring_masses": SPRING_MASSES_A,
            "cam_grinding_error_mm": GRINDING_ERROR_MM,
        },
        "model_synthetic_B": {"offset_mm": 0.0, "phase_error_deg": 0.0, "spring_masses": 2},
    }
    atomic_write_text(HERE / "truth.json", json.dumps(truth, indent=2) + "\n")


def main() -> None:
    rng = np.random.default_rng(SEED)
    make_dataset_a(rng)
    make_dataset_b(rng)
    write_truth()


if __name__ == "__main__":
    main()
