"""``valveid demo``'s folder: never inside the installed package, never one holding other files,
and a rerun accepts what an earlier (perhaps killed) demo left there."""

from __future__ import annotations

from pathlib import Path

import pytest

import valveid
from valveid.cli import main
from valveid.errors import ConfigError
from valveid.pipeline.demo import DEMO_OUTPUT, check_demo_folder, run_demo

PACKAGE = Path(valveid.__file__).resolve().parent


def test_the_default_folder_is_valveid_demo_in_the_current_directory():
    assert DEMO_OUTPUT == Path("valveid-demo") and not DEMO_OUTPUT.is_absolute()


@pytest.mark.parametrize("inside", [PACKAGE, PACKAGE / "datasets" / "out"])
def test_the_installed_package_is_refused(inside, capsys):
    with pytest.raises(ConfigError, match="inside the installed valveid package"):
        run_demo(inside, quick=True)
    assert main(["demo", "--quick", "-o", str(inside)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "choose a folder of your own" in err[0]
    assert not (PACKAGE / "datasets" / "out").exists()


def test_a_folder_with_other_files_is_refused(tmp_path):
    (tmp_path / "thesis.docx").write_text("mine")
    with pytest.raises(ConfigError, match=r"thesis\.docx"):
        run_demo(tmp_path, quick=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis.docx"]
    (tmp_path / "file.txt").write_text("")
    with pytest.raises(ConfigError, match="exists and is not a folder"):
        check_demo_folder(tmp_path / "file.txt")


def test_what_an_earlier_demo_left_is_accepted(tmp_path):
    for name in (
        "fit.json",
        "fit.json.starts.jsonl",
        "posterior.h5",
        "posterior.h5.snapshot",
        ".report.pdf.k2j3.tmp",
        "report.manifest.json",
        "summary.json",
    ):
        (tmp_path / name).write_text("")
    (tmp_path / "records").mkdir()
    check_demo_folder(tmp_path)
