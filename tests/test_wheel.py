"""The wheel a user installs: built from this tree, installed into a fresh virtual environment
(not editable, outside the source tree), and its demo run there on the quick setting.

It checks the wheel's metadata (one version, the SPDX license, classifiers) and contents (the
bundled datasets), that ``valveid demo`` works from it with its default folder
``./valveid-demo/`` in the current directory, and that nothing is written inside the installed
package except Python's and numba's caches in ``__pycache__``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def _run(cmd, **kwargs) -> subprocess.CompletedProcess:
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=900, **kwargs)
    assert done.returncode == 0, f"{cmd[:3]} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built from a copy of what a source distribution holds (so that the build
    writes nothing into this tree)."""
    source = tmp_path_factory.mktemp("source")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, source / name)
    shutil.copytree(
        ROOT / "src", source / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info")
    )
    out = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(source)])
    (found,) = out.glob("valveid-*.whl")
    return found


def test_the_wheel_carries_the_data_and_the_metadata(wheel):
    version = PYPROJECT["project"]["version"]
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        (meta,) = [n for n in names if n.endswith(".dist-info/METADATA")]
        metadata = z.read(meta).decode("utf-8")
    for dataset in ("rig_synthetic_A", "model_synthetic_B"):
        records = [n for n in names if n.startswith(f"valveid/datasets/{dataset}/rec_")]
        assert len(records) == 4, dataset
        assert f"valveid/datasets/{dataset}/README.md" in names
    assert {"valveid/datasets/truth.json", "valveid/datasets/default_cam.csv"} <= names
    assert "valveid/py.typed" in names
    assert f"\nVersion: {version}\n" in metadata
    assert "\nLicense-Expression: MIT\n" in metadata
    assert "Classifier: Typing :: Typed" in metadata
    assert any(n.endswith("licenses/LICENSE") for n in names)


def test_one_version_and_extras_that_reuse_each_other():
    """The version is written once (pyproject.toml) and read from the metadata; the test extra
    names the other extras instead of repeating their requirements."""
    import importlib.metadata

    import valveid

    assert valveid.__version__ == importlib.metadata.version("valveid")
    assert valveid.__version__ == PYPROJECT["project"]["version"]
    init = (ROOT / "src" / "valveid" / "__init__.py").read_text(encoding="utf-8")
    assert PYPROJECT["project"]["version"] not in init
    extras = PYPROJECT["project"]["optional-dependencies"]
    own = {r for name, reqs in extras.items() if name not in ("test", "dev") for r in reqs}
    assert not own & set(extras["test"]), "the test extra repeats another extra's requirement"
    assert isinstance(PYPROJECT["project"]["license"], str)


def _package_files(site: Path) -> dict[str, int]:
    return {
        str(p.relative_to(site)): p.stat().st_mtime_ns
        for p in (site / "valveid").rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }


@pytest.mark.slow
def test_the_installed_wheel_runs_the_demo_into_the_current_directory(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    _run([str(python), "-m", "pip", "install", "-q", str(wheel)])
    site = Path(
        _run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]
        ).stdout.strip()
    )
    assert (site / "valveid" / "datasets" / "rig_synthetic_A").is_dir()
    before = _package_files(site)
    work = tmp_path / "work"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    done = _run([str(env_dir / "bin" / "valveid"), "demo", "--quick"], cwd=work, env=env)
    out = work / "valveid-demo"
    assert str(out) in done.stderr, "the demo must say where it writes"
    for name in ("report.html", "report.pdf", "summary.json", "fit.json", "posterior.h5"):
        assert (out / name).is_file(), name
    check = "from valveid.reporting.report import report_is_complete as c; print(c('valveid-demo'))"
    assert _run([str(python), "-c", check], cwd=work, env=env).stdout.strip() == "True"
    assert _package_files(site) == before, "the demo wrote inside the installed package"
    refused = subprocess.run(
        [str(env_dir / "bin" / "valveid"), "demo", "--quick", "-o", str(site / "valveid" / "x")],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert refused.returncode == 2 and "inside the installed valveid package" in refused.stderr
