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


def test_the_numbers_check_allows_rounding_only_where_the_cpu_rounds():
    """``docs/model_numbers.py --check``: a solver-agreement block may differ in its last digits
    (fast-math rounds by the CPU), within its tolerance; any other block, or other text, or a
    number far off, is out of date and named."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "model_numbers", ROOT / "docs" / "model_numbers.py"
    )
    numbers = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(numbers)
    row = "| 4000 | 0.0259 | 0.0331 | 0.091% (tappet) | 0.0000 | 17 | 0.0016 |"
    moved = "| 4000 | 0.0264 | 0.0338 | 0.090% (tappet) | 0.0001 | 17 | 0.0015 |"
    assert numbers.same_block("agreement", row, moved)
    assert not numbers.same_block("agreement", row, row.replace("0.0259", "0.0400"))
    assert not numbers.same_block("agreement", row, row.replace("(tappet)", "(cam)"))
    assert not numbers.same_block("ratios", row, moved)  # not a block the CPU rounds
    doc = "".join(
        f"<!-- numbers:{name} -->\n{row}\n<!-- /numbers:{name} -->\n" for name in numbers.BLOCKS
    )
    changed = doc.replace(
        f"<!-- numbers:ratios -->\n{row}", f"<!-- numbers:ratios -->\n{moved}"
    ).replace(f"<!-- numbers:agreement -->\n{row}", f"<!-- numbers:agreement -->\n{moved}")
    assert numbers.stale_blocks(doc, changed) == ["ratios"]
