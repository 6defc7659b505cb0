"""The bundled SYNTHETIC datasets, shipped inside the package (read with importlib.resources).

* ``rig_synthetic_A``: rig-like records from a truth model richer than the fitted one (8-mass
  spring, cam grinding error) with noise, probe offsets and an encoder phase error; ``valveid
  demo`` fits these.
* ``model_synthetic_B``: records made with the fitted model itself, noise only.
* ``truth.json``: the truth values of both; ``default_cam.csv``: the built-in cam's lift table.

Each dataset folder has a README. ``datasets/make_datasets.py`` in the source tree remakes every
file here (fixed seed). Installed from a wheel, the files lie in the installed package: read
them, never write there.

Examples
--------
>>> from valveid import datasets
>>> [p.name for p in datasets.records("model_synthetic_B")]
['rec_0800.csv', 'rec_1600.csv', 'rec_2400.csv', 'rec_3000.csv']
>>> datasets.truth()["parameters"]["beta"]
0.45
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

from valveid.errors import ConfigError, did_you_mean

__all__ = ["NAMES", "default_cam_table", "folder", "path", "records", "truth"]

#: The bundled datasets, one folder each.
NAMES = ("rig_synthetic_A", "model_synthetic_B")


def folder() -> Path:
    """The folder of the bundled data inside the installed package."""
    return Path(str(resources.files(__name__)))


def path(name: str) -> Path:
    """The folder of one bundled dataset.

    Raises
    ------
    ConfigError
        If ``name`` is not one of :data:`NAMES`, or its folder is missing from the installation.
    """
    if name not in NAMES:
        hint = did_you_mean(name, NAMES, template="'{}'")
        raise ConfigError(f"unknown dataset {name!r}{hint}; valid: {', '.join(NAMES)}")
    found = folder() / name
    if not found.is_dir():
        raise ConfigError(
            f"the bundled dataset {name!r} is missing from {folder()}: reinstall valveid"
        )
    return found


def records(name: str) -> list[Path]:
    """The record files of one bundled dataset, in order of camshaft speed."""
    return sorted(path(name).glob("rec_*.csv"))


def truth() -> dict:
    """The truth values of the bundled datasets (``truth.json``)."""
    return json.loads((folder() / "truth.json").read_text(encoding="utf-8"))


def default_cam_table() -> Path:
    """The built-in cam's flat-follower lift table (``default_cam.csv``)."""
    return folder() / "default_cam.csv"
