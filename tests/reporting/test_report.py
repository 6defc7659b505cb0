"""End to end on the bundled dataset (tiny budgets, the ``demo`` fixture of conftest.py): fit,
sample, report; then check the report as a reader gets it.

The HTML is parsed: the verdict comes first, then every section and figure with an embedded,
uncropped image. The PDF is read as a reader's tools read it: its text (the parameter table's
numbers against the posterior and fit files, the font size of every character), and every page
rendered to pixels (nothing outside the text area).
"""

from __future__ import annotations

import base64
import ctypes
import io
import json
import re
from dataclasses import replace
from html.parser import HTMLParser

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from valveid.cli import main
from valveid.identification.report_data import (
    ChannelAdequacy,
    HeldOutCoverage,
    build_report_data,
)
from valveid.parameters import CAM_ERROR_NAMES
from valveid.reporting import report as report_module
from valveid.reporting.html import render_html
from valveid.reporting.report import (
    MANIFEST,
    SECTION_IDS,
    render_document,
    report_is_complete,
    write_report,
)

MM = 72 / 25.4  # PDF points per millimetre


@pytest.fixture(scope="module")
def data(demo):
    """Report data of the demo's posterior, on small budgets (as the demo's own report)."""
    return build_report_data(
        demo["posterior"],
        n_draws=12,
        sweep_draws=4,
        sweep_speeds_cam_rpm=np.array([2500.0, 3500.0]),
    )


@pytest.fixture(scope="module")
def document(data):
    doc = render_document(data)
    yield doc
    for f in doc.figures:
        plt.close(f.figure)


@pytest.fixture(scope="module")
def pdf(demo):
    """The demo's PDF, opened with pypdfium2 (the tests that read it skip without it)."""
    pdfium = pytest.importorskip("pypdfium2")
    document = pdfium.PdfDocument(str(demo["pdf"]))
    yield document
    document.close()


def _page_text(page) -> str:
    return page.get_textpage().get_text_range()


class _Collect(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.sections: list[str] = []
        self.figures: list[str] = []
        self.images: list[str] = []
        self.headings = 0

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


def _parsed(path) -> _Collect:
    parser = _Collect()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser


def test_html_has_the_verdict_then_every_section_and_figure(demo):
    parser = _parsed(demo["html"])
    assert parser.sections == ["verdict", *SECTION_IDS]
    assert parser.headings == len(SECTION_IDS) + 2  # the verdict and the contents
    expected = {
        "fig-correlation",
        "fig-corner",
        "fig-corner-nuisance",
        "fig-traces",
        "fig-kinematics",
        "fig-forces",
        "fig-derived-peak_valve_lift_mm",
        "fig-derived-seating_velocity_m_s",
        "fig-derived-min_force_cam_lift_N",
        "fig-derived-max_tappet_disp_mm",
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


def test_every_figure_is_whole_with_a_white_margin(demo):
    """bbox_inches="tight" keeps every label: no ink on the image's outer pixels (the corner
    plot used to be cut at the right)."""
    from PIL import Image

    for src in _parsed(demo["html"]).images:
        png = base64.b64decode(src.split(",", 1)[1])
        pixels = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
        frame = np.concatenate([pixels[:2].ravel(), pixels[-2:].ravel()])
        frame = np.concatenate([frame, pixels[:, :2].ravel(), pixels[:, -2:].ravel()])
        assert frame.min() > 240, "a figure's ink reaches the edge of its image (cropped)"


def test_verdict_first_in_both_with_the_identifications_assessment(demo, pdf):
    """The verdict opens the page and the PDF; the demo is ``valveid identify``, whose
    adequacy and held-out (leave-one-speed-out) assessment the verdict reports, never "not
    assessed", and whose quick chain the verdict calls unconverged."""
    summary = json.loads(demo["summary"].read_text())
    brackets = summary["no_follow_cam_rpm"]  # each draw's (follows, jumps] speeds
    lower = np.array([-np.inf if b["from"] is None else b["from"] for b in brackets])
    upper = np.array([np.inf if b["to"] is None else b["to"] for b in brackets])
    inside = np.isfinite(upper) & np.isfinite(lower)  # the others are censored by the sweep
    assert inside.any() and np.all(upper[inside] - lower[inside] <= 10.0)  # bisected
    # the median's bracket: from the middle draw's lower end to its upper end
    ends = [np.quantile(e, 0.5, method="inverted_cdf") for e in (lower, upper)]
    top = summary["no_follow"]["sweep_cam_rpm"][1]
    censored = not np.all(np.isfinite(ends))  # most draws follow over the whole sweep
    median = f"above {top:.0f} camshaft rpm" if censored else f"{np.mean(ends):.0f} camshaft rpm"
    html = demo["html"].read_text(encoding="utf-8")
    verdict = html[html.index('id="verdict"') : html.index('id="summary"')]
    first = _page_text(pdf[0])
    for text in (verdict, first):
        assert "Verdict" in text
        assert median in text
        assert "margin to 2400 camshaft rpm (the highest measured speed)" in " ".join(text.split())
        assert censored or "bisected to 10 rpm" in text
        for label in ("Model adequacy", "Held-out records"):
            after = text[text.index(label) :]
            assert "not assessed" not in after[:200], label
        # the quick chain stops short of the rule: said once, with what to do
        flat = " ".join(text.split())
        assert "NOT converged after 100 steps of 2 ensembles" in flat
        assert "Sample longer: valveid sample --resume" in flat and "not converged" not in flat
    assert html.index('id="verdict"') < html.index('id="summary"')


def test_pdf_parameter_table_holds_the_posterior_and_fit_numbers(demo, pdf):
    """The numbers read off the PDF's text are the posterior file's quantiles and the fit
    file's values, each formatted to 4 significant digits."""
    from valveid.identification.posterior import Posterior

    post = Posterior.load(demo["posterior"])
    fit = json.loads(demo["fit"].read_text())
    pages = [_page_text(pdf[i]) for i in range(len(pdf))]
    table = " ".join(p for p in pages if "parameter table" in p)
    assert table, "no page carries the parameter table"
    tokens = set(table.split())
    quantiles = np.quantile(post.samples, [0.05, 0.5, 0.95], axis=0)
    for j, name in enumerate(post.names):
        assert name in tokens
        expected = [f"{q:.4g}" for q in quantiles[:, j]]
        ls = fit["parameters"][name]  # no standard error at a bound of the box
        expected += [f"{ls[k]:.4g}" for k in ("value", "stderr") if ls[k] is not None]
        missing = [e for e in expected if e not in tokens]
        assert not missing, f"{name}: {missing} not in the PDF's parameter table"


def test_pdf_text_is_at_least_8_pt(pdf):
    """Every character of the PDF (tables, captions, page numbers) is set at 8 pt or more at
    print size: the font size times the scale of its text matrix."""
    import pypdfium2.raw as raw

    smallest = np.inf
    for i in range(len(pdf)):
        page = pdf[i].get_textpage()
        for k in range(page.count_chars()):
            if chr(raw.FPDFText_GetUnicode(page.raw, k)).isspace():
                continue
            m = raw.FS_MATRIX()
            assert raw.FPDFText_GetMatrix(page.raw, k, ctypes.byref(m))
            size = raw.FPDFText_GetFontSize(page.raw, k) * np.sqrt(abs(m.a * m.d - m.b * m.c))
            smallest = min(smallest, size)
    assert 8.0 - 1e-3 <= smallest < 20.0  # font sizes are stored as 32-bit floats


def test_no_ink_outside_the_text_area_of_any_page(pdf):
    """Figures and tables stay inside the text column: nothing in the 16 mm side margins or
    near the top and bottom edges (page numbers sit 5 mm or more inside)."""
    assert len(pdf) >= 8
    for i in range(len(pdf)):
        pixels = np.asarray(pdf[i].render(scale=1).to_pil().convert("L"), dtype=float)
        ink = pixels < 200
        side = int(14 * MM)
        edge = int(5 * MM)
        assert not ink[:, :side].any() and not ink[:, -side:].any(), f"page {i + 1}: side margin"
        assert not ink[:edge].any() and not ink[-edge:].any(), f"page {i + 1}: top or bottom"
        assert ink.mean() > 0.0005, f"page {i + 1} looks blank"


def test_pdf_is_typeset_text_with_page_numbers_and_captions(pdf):
    pages = [_page_text(pdf[i]) for i in range(len(pdf))]
    for i, text in enumerate(pages):
        assert f"page {i + 1} of {len(pdf)}" in text
    every = "\n".join(pages)
    assert re.search(r"Figure 1\. record and model", every)
    assert "Table 1. identified parameters" in every
    # the title pages (verdict, then contents) come before the first section's figure
    contents = next(i for i, text in enumerate(pages) if "Contents" in text)
    first_figure = next(i for i, text in enumerate(pages) if "Figure 1." in text)
    assert contents <= 1 and contents < first_figure


def test_every_figure_prints_at_its_own_size_with_8_pt_text(document):
    """No figure is wider than the printed text (so the PDF does not shrink it) and none of its
    text is smaller than 8 pt."""
    from valveid.reporting.figures import WIDTH_IN

    for f in document.figures:
        assert f.figure.get_size_inches()[0] <= WIDTH_IN + 1e-9, f.id
        sizes = [
            t.get_fontsize()
            for t in f.figure.findobj(plt.Text)
            if t.get_visible() and t.get_text().strip()
        ]
        assert sizes and min(sizes) >= 8.0, f.id


def _boxes(fig, texts):
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    return [t.get_window_extent(renderer) for t in texts]


def test_corner_and_trace_labels_do_not_overlap(document, data):
    figs = {f.id: f.figure for f in document.figures}
    corner = figs["fig-corner"]
    labels = [a.xaxis.label for a in corner.axes if a.xaxis.label.get_text()]
    labels += [a.yaxis.label for a in corner.axes if a.yaxis.label.get_text()]
    physical = len([n for n in data.fit["problem"]["free"] if n not in CAM_ERROR_NAMES])
    assert len(labels) == 2 * physical - 1  # the bottom row and the left column
    assert all(t.get_fontsize() >= 9 for t in labels)
    traces = figs["fig-traces"]
    names = [t for a in traces.axes for t in a.texts]
    assert len(names) == len(data.names)  # every parameter, nuisance terms included
    for fig, texts in ((corner, labels), (traces, names)):
        boxes = _boxes(fig, texts)
        for i, a in enumerate(boxes):
            for b in boxes[i + 1 :]:
                assert not a.overlaps(b), "two labels overlap"


def test_derived_quantities_are_small_multiples_on_their_own_scales(document, data):
    """One figure per quantity, one panel per speed; in each panel the distribution spans a
    good part of the axis instead of being one spike on an axis shared by every speed."""
    figs = {f.id: f.figure for f in document.figures}
    for quantity in ("seating_velocity_m_s", "min_force_cam_lift_N"):
        fig = figs[f"fig-derived-{quantity}"]
        assert len(fig.axes) == len(data.predictions)
        for a, (speed, pred) in zip(fig.axes, data.predictions.items(), strict=True):
            assert f"{speed:.0f} camshaft rpm" == a.get_title()
            values = pred.derived[quantity].astype(float)
            lo, hi = a.get_xlim()
            assert (values.max() - values.min()) > 0.4 * (hi - lo), (quantity, speed)


def test_optional_verdict_fields_render_when_present(data):
    adequacy = (
        ChannelAdequacy(
            "rec_1600.csv", 1600.0, "valve_lift_mm", 0.0031, 0.0030, "base circle", True
        ),
        ChannelAdequacy(
            "rec_2400.csv",
            2400.0,
            "tappet_disp_mm",
            0.0014,
            0.0010,
            "base circle",
            False,
            "-40 to 10 deg: residuals follow the spring surge",
        ),
    )
    held = (HeldOutCoverage("rec_3000.csv", 3000.0, 0.9, 0.87),)
    doc = render_document(replace(data, adequacy=adequacy, held_out=held))
    try:
        findings = {f.label: f for f in doc.verdict.findings}
        assert findings["Model adequacy"].status == "warning"
        assert "rec_2400.csv (2400 camshaft rpm) tappet_disp_mm" in findings["Model adequacy"].text
        assert "spring surge" in findings["Model adequacy"].text
        assert findings["Held-out records"].status == "good"
        assert "87 % of points inside the 90 % band" in findings["Held-out records"].text
        html = render_html(doc)
        assert "not assessed" not in html[: html.index('id="summary"')]
        assert {"table-adequacy", "table-held-out"} <= set(re.findall(r'id="(table-[^"]+)"', html))
    finally:
        for f in doc.figures:
            plt.close(f.figure)


def test_names_from_the_inputs_are_escaped_in_figures_and_html(data):
    """A record named like mathtext or markup is shown as it is, in figures and in the page."""
    name = r"$\frac{$<b>.csv"
    records = [replace(r, label=name) for r in data.records]
    doc = render_document(replace(data, records=records))
    try:
        html = render_html(doc)  # draws every figure: bad mathtext would raise here
    finally:
        for f in doc.figures:
            plt.close(f.figure)
    assert r"$\frac{$&lt;b&gt;.csv" in html
    assert "<b>.csv" not in html


def test_an_interrupted_write_leaves_the_report_marked_incomplete(data, tmp_path, monkeypatch):
    # the rendering is tested above; here only the order of the writes matters
    monkeypatch.setattr(report_module, "render_figures", lambda doc: {})
    monkeypatch.setattr(report_module, "render_html", lambda doc, images: "<html></html>")
    monkeypatch.setattr(report_module, "render_pdf", lambda doc, images: b"%PDF-1.7")
    original = report_module.atomic_write_bytes
    written = []

    def stop_after_the_first(path, blob):
        if written:
            raise KeyboardInterrupt
        written.append(path)
        original(path, blob)

    monkeypatch.setattr(report_module, "atomic_write_bytes", stop_after_the_first)
    with pytest.raises(KeyboardInterrupt):
        write_report(data, tmp_path)
    assert written and written[0].exists()
    assert json.loads((tmp_path / MANIFEST).read_text())["complete"] is False
    assert not report_is_complete(tmp_path)
    monkeypatch.setattr(report_module, "atomic_write_bytes", original)
    paths = write_report(data, tmp_path)
    assert report_is_complete(tmp_path)
    paths["summary"].write_text("{}")
    assert not report_is_complete(tmp_path), "a file changed after the manifest must show"


def test_demo_folder_is_complete_and_self_contained(demo):
    out = demo["html"].parent
    assert report_is_complete(out)
    assert sorted(p.name for p in (out / "records").iterdir()) == ["rec_1600.csv", "rec_2400.csv"]


def test_summary_and_fit_outputs(demo):
    fit = json.loads(demo["fit"].read_text())
    assert set(fit["parameters"]) >= {"alpha", "beta", "c_cam", "c_tappet", "c_valve"}
    for entry in fit["parameters"].values():
        assert {"value", "stderr", "bounds"} <= set(entry)
    summary = json.loads(demo["summary"].read_text())
    # the summary's quantiles are the posterior file's samples', its point estimates the fit's
    from valveid.identification.posterior import Posterior

    post = Posterior.load(demo["posterior"])
    assert set(summary["parameters"]) == set(post.names)
    for j, name in enumerate(post.names):
        p = summary["parameters"][name]
        for key, level in (("q05", 0.05), ("median", 0.5), ("q95", 0.95)):
            expected = np.quantile(post.samples[:, j], level)
            assert p[key] == pytest.approx(expected, rel=1e-9, abs=1e-12), (name, key)
    assert summary["provenance"]["inputs_sha256"]
    nf = summary["no_follow"]
    assert nf["resolution_rpm"] == 10.0 and nf["draws"] == len(summary["no_follow_cam_rpm"])
    assert nf["margin_rpm"]["median"] == pytest.approx(nf["median"] - nf["reference_cam_rpm"])


def test_cli_report_takes_the_margin_to_a_stated_speed(demo, tmp_path):
    out = tmp_path / "report"
    argv = ["report", str(demo["posterior"]), "--draws", "4", "--margin-engine-rpm", "5000"]
    assert main([*argv, "-o", str(out)]) == 0
    nf = json.loads((out / "summary.json").read_text())["no_follow"]
    assert nf["reference_cam_rpm"] == 2500.0 and nf["reference"] == "the stated speed"
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "margin to 2500 camshaft rpm (the stated speed)" in html
    assert report_is_complete(out)
    assert main([*argv, "--margin-cam-rpm", "2500", "-o", str(out)]) == 2  # one or the other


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
    # the bands are the quantiles over the 8 draws (the default seed's), each simulated here
    # on its own at camshaft 2500 rev/min
    from valveid import defaults
    from valveid.identification.posterior import Posterior

    post = Posterior.load(demo["posterior"])
    problem = post.problem()
    draws = post.draws(8, rng=defaults.SEED)
    from valveid.parameters import REGISTRY

    runs = [
        problem.valvetrain.simulate(
            2500.0,
            params={
                **problem.fixed,
                **{n: float(v) for n, v in zip(post.names, d, strict=True) if n in REGISTRY},
            },
            step_deg=0.5,
        ).frame
        for d in draws
    ]
    for q in ("valve_lift_mm", "valve_velocity_m_s", "tappet_disp_mm", "force_cam_N"):
        values = np.stack([r[q].to_numpy() for r in runs])
        scale = np.max(np.abs(values))
        for tag, level in (("q05", 0.05), ("median", 0.5), ("q95", 0.95)):
            np.testing.assert_allclose(
                frame[f"{q}_{tag}"], np.quantile(values, level, axis=0), atol=1e-6 * scale
            )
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
