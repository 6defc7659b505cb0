"""Session fixtures: the simulated rig of :mod:`rigsim`, written once as MDF4 and TDMS."""

from __future__ import annotations

from pathlib import Path

import pytest
from rigsim import MDF_MAP, TDMS_MAP, Rig, simulate_rig, write_mdf, write_tdms


@pytest.fixture(scope="session")
def rig() -> Rig:
    return simulate_rig()


@pytest.fixture(scope="session")
def rig_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("rig")


@pytest.fixture(scope="session")
def mdf_file(rig, rig_dir) -> Path:
    return write_mdf(rig_dir / "run01.mf4", rig)


@pytest.fixture(scope="session")
def tdms_file(rig, rig_dir) -> Path:
    return write_tdms(rig_dir / "run01.tdms", rig)


@pytest.fixture(scope="session")
def mdf_map(rig_dir) -> Path:
    path = rig_dir / "mdf_map.toml"
    path.write_text(MDF_MAP)
    return path


@pytest.fixture(scope="session")
def tdms_map(rig_dir) -> Path:
    path = rig_dir / "tdms_map.toml"
    path.write_text(TDMS_MAP)
    return path
