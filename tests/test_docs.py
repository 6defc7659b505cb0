"""The API reference (``docs/api``, sphinx autodoc + numpydoc) builds without a warning."""

from __future__ import annotations

from pathlib import Path

from sphinx.cmd import build

ROOT = Path(__file__).resolve().parents[1]


def test_api_reference_builds_without_warnings(tmp_path):
    out = tmp_path / "html"
    argv = ["-W", "--keep-going", "-q", "-E", "-b", "html", str(ROOT / "docs" / "api"), str(out)]
    assert build.build_main([*argv, "-d", str(tmp_path / "doctrees")]) == 0
    page = (out / "identification.html").read_text(encoding="utf-8")
    for name in (
        "run_until_converged",
        "replicate_records",
        "Posterior.summary",
        "Scales",
        "NoiseModel.log_likelihood",
        "WithinEnsembles",
        "NoFollow",
    ):
        assert name in page, name
    assert "coverage_band" in (out / "pipeline.html").read_text(encoding="utf-8")
    assert "valveid.fit" in (out / "index.html").read_text(encoding="utf-8")
