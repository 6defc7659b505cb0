"""A workspace of real artefacts for the hostile-input tests, built once per session.

The published example (``reports/demo``: ``fit.json``, ``posterior.h5`` and the records they
name) is copied, not rebuilt, so the tests need no fit or chain of their own; a lift table, a
valve-train file naming it, an identification config and a channel map are written next to it.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

DEMO = Path(__file__).resolve().parents[2] / "reports" / "demo"

CHANNEL_MAP = (
    "[channels.valve_lift_mm]\n"
    'name = "LVDT"\n'
    'unit = "mm"\n'
    "[angle]\n"
    'kind = "trigger"\n'
    'channel = "ENC_Z"\n'
    'encoder_on = "camshaft"\n'
    "angle_at_index_deg = 0.0\n"
)


@pytest.fixture(scope="session")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with ``fit.json``, ``posterior.h5``, ``records/``, ``lift.csv``, ``vt.toml``
    (whose cam is ``lift.csv``), ``cfg.toml`` and ``map.toml``."""
    from valveid.config import template
    from valveid.io.lift_table import write_lift_table
    from valveid.kinematics.default_cam import default_lift_table

    ws = tmp_path_factory.mktemp("hostile")
    for name in ("fit.json", "posterior.h5"):
        shutil.copyfile(DEMO / name, ws / name)
    shutil.copytree(DEMO / "records", ws / "records")
    write_lift_table(ws / "lift.csv", *default_lift_table())
    (ws / "vt.toml").write_text(
        template().replace('lift_table = "default"', 'lift_table = "lift.csv"', 1)
    )
    (ws / "cfg.toml").write_text("[fit]\nstarts = 2\n")
    (ws / "map.toml").write_text(CHANNEL_MAP)
    return ws
