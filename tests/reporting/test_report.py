"""End to end on the bundled dataset (tiny budgets): fit, sample, report; then check the report.

The HTML is parsed and every section and figure must be there with an embedded image; every PDF
page is rendered to pixels and must have content.
"""

from __future__ import annotations

import json
from html.parser import HTMLParser

import numpy as np
import pandas as pd
import pytest

from valveid.cli import main
from valveid.pipeline import run_demo
from valveid.reporting.report import SECTION_IDS


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    return run_demo(out, quick=True)


class _Collect(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.sections: list[str] = []
        self.figures: list[str] = []
        self.images: list[str] = []
        self.headings = 0
        self._in_h2 = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section":
            self.sections.append(a.get("id"))
        elif tag == "figure":
            self.figures.append(a.get("id"))
        elif tag == "img":
            self.images.append(a.get("src", ""))
        elif tag == "h2":
            self.headings += 1


def test_html_has_every_section_and_figure(demo):
    parser = _Collect()
    parser.feed(demo["html"].read_text(encoding="utf-8"))
    assert parser.sections == list(SECTION_IDS)
    assert parser.headings == len(SECTION_IDS)
    expected = {
        "fig-correlation",
        "fig-corner",
        "fig-traces",
        "fig-kinematics",
        "fig-forces",
        "fig-derived",
        "fig-sweep",
        "fig-record-0",
        "fig-record-1",
        "fig-residual-0",
        "fig-residual-1",
    }
    assert expected <= set(parser.figures)
    assert len(parser.images) == len(parser.figures)
    assert all(
        src.startswith("data:image/png;base64,") and len(src) > 2000 for src in parser.images
    ), "figures must be embedded, not linked"
    text = demo["html"].read_text(encoding="utf-8")
    assert "SYNTHETIC" in text
    assert "http://" not in text and "https://" not in text


def test_every_pdf_page_has_content(demo):
    pdfium = pytest.importorskip("pypdfium2")
    pdf = pdfium.PdfDocument(str(demo["pdf"]))
    parser = _Collect()
    parser.feed(demo["html"].read_text(encoding="utf-8"))
    assert len(pdf) >= len(parser.figures) + 1
    for i in range(len(pdf)):
        pixels = np.asarray(pdf[i].render(scale=0.5).to_pil().convert("L"), dtype=float)
        ink = np.mean(pixels < 200)
        text = pdf[i].get_textpage().get_text_range().strip()
        assert ink > 0.0005, f"page {i + 1} looks blank ({ink:.4f} of pixels inked)"
        assert len(text) >= 20 or ink > 0.01, f"page {i + 1} has neither text nor a figure"


def test_summary_and_fit_outputs(demo):
    fit = json.loads(demo["fit"].read_text())
    assert set(fit["parameters"]) >= {"alpha", "beta", "c_cam", "c_tappet", "c_valve"}
    for entry in fit["parameters"].values():
        assert {"value", "stderr", "bounds"} <= set(entry)
    summary = json.loads(demo["summary"].read_text())
    for p in summary["posterior"]["parameters"].values():
        assert p["q05"] <= p["median"] <= p["q95"]
    assert summary["provenance"]["inputs_sha256"]


def test_cli_summary_and_predict(demo, tmp_path, capsys):
    assert main(["summary", str(demo["posterior"]), "--json"]) == 0
    parsed = json.loads(capsys.readouterr().out)
    assert {"median", "q025", "q05", "q95", "q975", "ess_bulk", "ess_tail", "rhat"} <= set(
        parsed["parameters"]["alpha"]
    )
    assert {"profile_q05", "profile_q95", "bound", "mcse_q05"} <= set(parsed["parameters"]["alpha"])
    bands = tmp_path / "bands.csv"
    assert (
        main(
            [
                "predict",
                str(demo["posterior"]),
                "--engine-rpm",
                "5000",
                "--draws",
                "8",
                "-o",
                str(bands),
            ]
        )
        == 0
    )
    frame = pd.read_csv(bands)
    for q in (
        "valve_lift_mm",
        "valve_velocity_m_s",
        "valve_accel_m_s2",
        "tappet_disp_mm",
        "force_cam_N",
    ):
        assert (frame[f"{q}_q05"] <= frame[f"{q}_median"] + 1e-12).all()
        assert (frame[f"{q}_median"] <= frame[f"{q}_q95"] + 1e-12).all()
    noisy = (frame["valve_lift_mm_noisy_q95"] - frame["valve_lift_mm_noisy_q05"]).mean()
    clean = (frame["valve_lift_mm_q95"] - frame["valve_lift_mm_q05"]).mean()
    record = (frame["valve_lift_mm_record_q95"] - frame["valve_lift_mm_record_q05"]).mean()
    assert noisy > clean, "measurement noise must widen the predictive band"
    assert record > noisy, "a new mounting's offset and phase widen it further"


def test_cli_export_arviz_with_posterior_predictive(demo, tmp_path):
    az = pytest.importorskip("arviz")
    out = tmp_path / "posterior.nc"
    table = tmp_path / "summary.csv"
    assert (
        main(
            [
                "export",
                str(demo["posterior"]),
                "--arviz",
                str(out),
                "--csv",
                str(table),
                "--predictive-draws",
                "30",
            ]
        )
        == 0
    )
    data = az.from_netcdf(out)
    assert {"posterior", "posterior_predictive", "observed_data"} <= set(data.groups())
    assert "alpha" in data.posterior and "valve_lift_mm_r0" in data.posterior_predictive
    observed = data.observed_data["valve_lift_mm_r0"].values
    replicated = data.posterior_predictive["valve_lift_mm_r0"].values
    assert replicated.shape[-1] == observed.size
    assert np.abs(np.median(replicated, axis=(0, 1)) - observed).max() < 0.05  # mm
    assert "median" in pd.read_csv(table).columns


def test_replicated_records_are_the_per_draw_solves_batched(demo):
    """The ArviZ export's posterior predictive (one batched solve per speed for all draws) is,
    value for value, what one solve per record and draw gives with the noise drawn in the same
    order (the sigmas given each draw's residuals, then record, step, walker, channel)."""
    from valveid.identification.posterior import Posterior
    from valveid.identification.predict import replicate_walkers

    post = Posterior.load(demo["posterior"])
    problem = post.problem()
    predictive, observed = replicate_walkers(post, 2 * post.chains, rng=5)
    chain = post.samples.reshape(-1, post.chains, len(post.names))[-2:]
    rows = chain.reshape(-1, len(post.names))
    rng = np.random.default_rng(5)
    raw = np.vstack([problem.raw_residuals_batch(theta[None, :]) for theta in rows])
    ss = np.add.reduceat(raw * raw, [g.start for g in problem.noise_groups], axis=1)
    n = np.array([g.n for g in problem.noise_groups])
    sigma = np.sqrt(ss / rng.chisquare(n, size=ss.shape))  # sigma^2 | theta ~ SS / chi2_n
    group = {(g.record, g.channel): j for j, g in enumerate(problem.noise_groups)}
    for i, rec in enumerate(problem.records):
        expected = {c: np.empty((2, post.chains, v.size)) for c, v in rec.channels.items()}
        for s in range(2):
            for w in range(post.chains):
                model = problem.predict(chain[s, w], i)
                for c in rec.channels:
                    scale = sigma[s * post.chains + w, group[(i, c)]]
                    expected[c][s, w] = model[c] + scale * rng.standard_normal(model[c].size)
        for c, values in expected.items():
            assert np.array_equal(predictive[f"{c}_r{i}"], values), (i, c)
            assert np.array_equal(observed[f"{c}_r{i}"], rec.channels[c])
    assert replicate_walkers(post, 0) == (None, None)


def test_posterior_refers_to_its_records_relative_to_itself(demo):
    """A posterior keeps working when the folder tree moves (a fresh clone elsewhere)."""
    import os

    from valveid.identification.posterior import Posterior

    definition = json.loads(Posterior.load(demo["posterior"]).definition)
    paths = [r["path"] for r in definition["problem"]["records"]]
    assert paths and not any(os.path.isabs(p) for p in paths)
    summary = json.loads(demo["summary"].read_text())
    assert not any(os.path.isabs(p) for p in summary["provenance"]["inputs_sha256"])
