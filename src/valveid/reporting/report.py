"""Identification report: the verdict, then the sections, as HTML and as a typeset PDF.

:func:`render_document` turns computed :class:`~valveid.identification.report_data.ReportData`
into the verdict (:mod:`~valveid.reporting.verdict`) and sections of text, tables and figures;
:func:`write_report` writes ``report.html`` (figures embedded), ``report.pdf`` and
``summary.json`` into a folder as one set.

The set is written under a manifest, ``report.manifest.json``: first marked incomplete, then
each file (to a temporary name, renamed), then the manifest again, complete, with each file's
SHA-256. A run killed half-way leaves a manifest that says so, never a mixed set that looks
whole; :func:`report_is_complete` checks a folder.
"""

from __future__ import annotations

import hashlib
import json
from datetime import UTC, datetime
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from valveid.identification.report_data import ReportData
from valveid.io.atomic import atomic_write_bytes, atomic_write_text
from valveid.reporting import figures
from valveid.reporting.document import Document, Figure, Section, Table
from valveid.reporting.html import render_html
from valveid.reporting.pdf import render_pdf
from valveid.reporting.tables import grouped
from valveid.reporting.verdict import build_verdict, no_follow_text, parameter_frame

SECTION_IDS = (
    "summary",
    "records",
    "residuals",
    "adequacy",
    "parameters",
    "correlation",
    "convergence",
    "kinematics",
    "derived",
    "sweep",
    "provenance",
)
#: The manifest of a report folder (see the module docstring).
MANIFEST = "report.manifest.json"
#: The files of a report, in the order they are written.
REPORT_FILES = ("report.html", "report.pdf", "summary.json")


def _label(name: str, unit: str) -> str:
    return name if unit in ("1", "") else f"{name} [{unit}]"


def _summary(data: ReportData) -> Section:
    fit, post, draws = data.fit, data.summary, data.provenance["draws"]
    paras = [
        f"{len(data.records)} records at camshaft speeds "
        f"{', '.join(f'{r.cam_rpm:.0f}' for r in data.records)} rpm were fitted jointly; free "
        f"parameters: {', '.join(data.names)}.",
        f"Least squares: {fit.get('message', '')} (success: {fit.get('success')}); "
        f"chi-square {fit.get('chi_square', float('nan')):.4g} for {fit.get('ndata')} points, "
        f"AIC {fit.get('aic', float('nan')):.4g}, BIC {fit.get('bic', float('nan')):.4g}.",
        f"MCMC: {post.get('steps')} steps, converged: {post.get('converged')} "
        f"({data.provenance['mcmc']['message']}); mean acceptance "
        f"{post.get('acceptance', float('nan')):.2f}.",
        f"Predictions: {draws['bands']} posterior draws re-simulated at each measured speed "
        f"(bands and derived quantities), {draws['sweep']} of them over the speed sweep.",
    ]
    if data.synthetic:
        paras.insert(0, "SYNTHETIC DATA: every record in this report is synthetic, not measured.")
    return Section("summary", "Summary", paras)


def _records_and_residuals(data: ReportData) -> tuple[Section, Section]:
    rec = Section(
        "records",
        "Records and fitted model",
        [
            "Records (corrected by the posterior-median probe offset and phase) with the "
            f"posterior-predictive model: median, 50 % and 90 % bands from "
            f"{data.provenance['draws']['bands']} draws."
        ],
    )
    res = Section(
        "residuals",
        "Residuals over cam angle",
        ["Record minus the model at the posterior median (offsets and phase included)."],
    )
    for i, view in enumerate(data.records):
        title = f"{view.label}: {view.cam_rpm:.0f} camshaft rpm ({2 * view.cam_rpm:.0f} engine rpm)"
        fit_fig = figures.record_fit(view.angle_deg, view.measured, view.bands, title)
        rec.figures.append(Figure(f"fig-record-{i}", f"record and model, {title}", fit_fig))
        res.figures.append(
            Figure(
                f"fig-residual-{i}",
                f"residuals, {title}",
                figures.residuals(view.angle_deg, view.residuals, title),
            )
        )
    rms = pd.DataFrame(data.fit.get("record_rms", []))
    if not rms.empty:
        channels = [c for c in rms.columns if c not in ("record", "path", "cam_rpm")]
        frame = pd.DataFrame(
            {
                "record": rms["path"],
                "camshaft rpm": rms["cam_rpm"],
                **{f"{c} RMS [µm]": 1e3 * rms[c] for c in channels if c.endswith("_mm")},
            }
        )
        res.tables.append(Table("table-rms", "residual RMS per record (least squares)", frame))
    return rec, res


def _adequacy(data: ReportData) -> Section:
    sec = Section("adequacy", "Model adequacy and held-out records")
    if data.adequacy is None:
        sec.paragraphs.append(
            "Adequacy not assessed: the identification gives no diagnostics of the residuals "
            "against an independent noise estimate."
        )
    else:
        frame = pd.DataFrame(
            {
                "record": [a.record for a in data.adequacy],
                "camshaft rpm": [a.cam_rpm for a in data.adequacy],
                "channel": [a.channel for a in data.adequacy],
                "residual RMS": [a.residual_rms for a in data.adequacy],
                "noise": [a.noise for a in data.adequacy],
                "noise from": [a.noise_source for a in data.adequacy],
                "adequate": [a.adequate for a in data.adequacy],
                "misfit": [a.misfit for a in data.adequacy],
            }
        )
        sec.tables.append(Table("table-adequacy", "adequacy per record and channel", frame, 3))
    if data.held_out is None:
        sec.paragraphs.append("Held-out records: not assessed (every record was fitted).")
    else:
        frame = pd.DataFrame(
            {
                "record": [h.record for h in data.held_out],
                "camshaft rpm": [h.cam_rpm for h in data.held_out],
                "channel": [h.channel or "all" for h in data.held_out],
                "band level": [h.level for h in data.held_out],
                "coverage": [h.coverage for h in data.held_out],
            }
        )
        sec.tables.append(Table("table-held-out", "held-out records: band coverage", frame, 3))
    return sec


def _parameters(data: ReportData) -> Section:
    fit = data.fit
    frame = parameter_frame(data.parameter_table, full=True)
    noise = pd.DataFrame(
        {
            "channel": list(fit.get("noise_sigma", {})),
            "sigma [µm]": [1e3 * v for v in fit.get("noise_sigma", {}).values()],
        }
    )
    eig = fit.get("fisher_eigenvalues", [])
    sec = Section(
        "parameters",
        "Parameters",
        [
            "Least-squares value and standard error, posterior median and 90 % credible "
            "interval, prior, and the identifiability verdict (Fisher information and "
            "profile likelihood).",
            f"Fisher information eigenvalues: {', '.join(f'{e:.3g}' for e in eig)};"
            f" condition number {fit.get('condition_number', float('nan')):.3g}.",
        ],
        tables=[
            Table("table-parameters", "parameter table", frame),
            Table("table-noise", "noise sigma per channel (least squares)", noise),
        ],
    )
    if data.model_selection is not None:
        sec.tables.append(
            Table("table-model-selection", "model selection: candidates", data.model_selection)
        )
    return sec


def _short_label(name: str, unit: str, nuisance: bool) -> str:
    """An axis label: the name and unit; a nuisance term's name shortened
    (``offset_valve_lift_mm_shared`` -> ``valve lift offset``, ``phase_r1`` -> ``phase r1``)."""
    if nuisance:
        kind, _, rest = name.partition("_")
        channel, _, tag = rest.rpartition("_")
        for suffix in ("_mm", "_m_s"):
            channel = channel.removesuffix(suffix)
        where = "" if tag == "shared" else f" {tag}"
        name = f"{channel.replace('_', ' ')} {kind}{where}".strip()
    return _label(name, unit)


def _correlation(data: ReportData) -> Section:
    fit, p = data.fit, data.parameter_table.set_index("parameter")
    sec = Section(
        "correlation",
        "Correlation and posterior",
        [
            "The corner plots show the posterior samples pairwise: the physical parameters, "
            "and the nuisance terms (probe offsets, encoder phase) apart; the correlation "
            "matrix has all of them."
        ],
        figures=[
            Figure(
                "fig-correlation",
                "correlation matrix of the least-squares estimate",
                figures.correlation(list(fit["parameters"]), fit["correlation"]),
            )
        ],
    )
    groups = (
        ("fig-corner", "physical parameters", [n for n in data.names if not p.loc[n, "nuisance"]]),
        ("fig-corner-nuisance", "nuisance terms", [n for n in data.names if p.loc[n, "nuisance"]]),
    )
    for fid, what, names in groups:
        if not names:
            continue
        cols = [data.names.index(n) for n in names]
        labels = [_short_label(n, p.loc[n, "unit"], p.loc[n, "nuisance"]) for n in names]
        sec.figures.append(
            Figure(
                fid,
                f"posterior corner plot of the {what} ({len(data.samples)} samples): pairwise "
                "marginals, the 5, 50 and 95 % quantiles dashed",
                figures.corner_plot(data.samples[:, cols], names, labels=labels),
            )
        )
    return sec


def _convergence(data: ReportData) -> Section:
    mcmc = data.provenance["mcmc"]
    table = data.diagnostics_table.rename(
        columns={"tau": "autocorrelation time τ", "ess": "ESS", "rhat": "R-hat"}
    )
    return Section(
        "convergence",
        "Convergence diagnostics",
        [
            f"Chain: {mcmc['walkers']} walkers, {mcmc['steps']} steps, burn-in {data.burn_in}, "
            f"thinning {mcmc['thin']}."
        ],
        tables=[Table("table-diagnostics", "autocorrelation time, ESS and R-hat", table)],
        figures=[
            Figure(
                "fig-traces",
                "walker traces, one panel per parameter",
                figures.traces(data.chain, data.names, data.burn_in),
            )
        ],
    )


def _kinematics(data: ReportData) -> Section:
    top = max(data.predictions)
    return Section(
        "kinematics",
        "Kinematics and contact forces",
        figures=[
            Figure(
                "fig-kinematics",
                "rocker ratio, lift and contact point",
                figures.kinematics(data.kinematics),
            ),
            Figure(
                "fig-forces",
                f"contact forces at {top:.0f} camshaft rpm, posterior bands",
                figures.forces(data.predictions[top].bands, top),
            ),
        ],
    )


def _derived(data: ReportData) -> Section:
    derived = {s: p.derived for s, p in data.predictions.items()}
    rows = []
    for speed, pred in data.predictions.items():
        summary = pred.derived_summary()
        for quantity, row in summary.iterrows():
            rows.append(
                {
                    "camshaft rpm": speed,
                    "quantity": figures.DERIVED_LABELS.get(quantity, quantity),
                    "median": row["median"],
                    "5 %": row["q05"],
                    "95 %": row["q95"],
                }
            )
    n = data.provenance["draws"]["bands"]
    sec = Section(
        "derived",
        "Derived quantities with uncertainty",
        [
            f"Posterior-predictive distributions from {n} draws at each measured speed: one "
            "figure per quantity, one panel per speed on its own scale (median solid, 5 % and "
            "95 % dotted)."
        ],
        tables=[
            Table(
                "table-derived",
                "derived quantities: median and 90 % interval per camshaft speed",
                pd.DataFrame(rows),
                key_columns=2,
            )
        ],
    )
    for quantity in figures.DERIVED_SHOWN:
        label = figures.DERIVED_LABELS[quantity]
        sec.figures.append(
            Figure(
                f"fig-derived-{quantity}",
                f"{label}: posterior-predictive distribution at each camshaft speed ({n} draws)",
                figures.derived(derived, quantity),
            )
        )
    return sec


def _sweep(data: ReportData) -> Section:
    t, nf = data.sweep, data.no_follow
    columns: dict[tuple[str, str], object] = {
        ("", "camshaft rpm"): t["cam_rpm"],
        ("", "engine rpm"): t["engine_rpm"],
        ("", "P(jump)"): t["jump_probability"],
        ("", "mean bounces"): t["bounce_count_mean"],
    }
    for quantity, label in (
        ("min_force_cam_lift_N", "min cam force during lift [N]"),
        ("seating_velocity_m_s", "seating velocity [m/s]"),
        ("peak_valve_lift_mm", "peak valve lift [mm]"),
    ):
        for tag, name in (("median", "median"), ("q05", "5 %"), ("q95", "95 %")):
            columns[(label, name)] = t[f"{quantity}_{tag}"]
    return Section(
        "sweep",
        "Speed sweep: no-follow margin",
        [
            "Minimum cam contact force during the lift event (the margin against jump) over "
            "camshaft speed, and the distribution of the no-follow speed over posterior draws.",
            "No-follow speed: " + no_follow_text(nf),
        ],
        tables=[Table("table-sweep", "posterior-predictive speed sweep", grouped(columns))],
        figures=[
            Figure(
                "fig-sweep",
                f"no-follow margin over camshaft speed, and the no-follow speed of "
                f"{nf.n_draws} draws (dashed: {nf.reference_cam_rpm:.0f} camshaft rpm, "
                f"{nf.reference})",
                figures.sweep_margin(
                    t,
                    nf.draws,
                    resolution_rpm=nf.resolution_rpm,
                    reference_cam_rpm=nf.reference_cam_rpm,
                    reference_label=nf.reference,
                ),
            )
        ],
    )


def _provenance(data: ReportData) -> Section:
    rows = []
    for key, value in data.provenance.items():
        if key == "inputs_sha256":
            rows += [{"item": f"SHA-256 of {name}", "value": h} for name, h in value.items()]
        elif isinstance(value, dict):
            rows += [
                {"item": f"{key}: {k}", "value": json.dumps(v) if isinstance(v, dict) else v}
                for k, v in value.items()
            ]
        else:
            rows.append({"item": key, "value": value})
    frame = pd.DataFrame(rows).astype({"value": str})
    return Section(
        "provenance", "Provenance", tables=[Table("table-provenance", "provenance", frame)]
    )


def render_document(data: ReportData) -> Document:
    """The verdict, sections, tables and figures of the report (figures drawn in
    :data:`~valveid.reporting.figures.REPORT_STYLE`)."""
    with matplotlib.rc_context(figures.REPORT_STYLE):
        records, residuals = _records_and_residuals(data)
        sections = [
            _summary(data),
            records,
            residuals,
            _adequacy(data),
            _parameters(data),
            _correlation(data),
            _convergence(data),
            _kinematics(data),
            _derived(data),
            _sweep(data),
            _provenance(data),
        ]
    subtitle = "SYNTHETIC DATA — " if data.synthetic else ""
    return Document(
        data.title,
        subtitle + f"valveid {data.provenance['valveid_version']}, "
        f"{data.provenance['created_utc']}",
        build_verdict(data),
        sections,
        synthetic=data.synthetic,
    )


def _summary_json(data: ReportData) -> str:
    nf = data.no_follow
    summary = {
        "posterior": data.summary,
        "no_follow_cam_rpm": [None if not np.isfinite(v) else float(v) for v in nf.draws],
        "no_follow": {
            "median": nf.median,
            "q05": nf.q05,
            "q95": nf.q95,
            "method": nf.method,
            "resolution_rpm": nf.resolution_rpm,
            "draws": nf.n_draws,
            "above_sweep": nf.n_above_sweep,
            "sweep_cam_rpm": list(nf.sweep_cam_rpm),
            "reference_cam_rpm": nf.reference_cam_rpm,
            "reference": nf.reference,
            "margin_rpm": None
            if nf.margin is None
            else dict(zip(("median", "q05", "q95"), nf.margin, strict=True)),
        },
        "provenance": data.provenance,
    }
    return json.dumps(summary, indent=2, default=float) + "\n"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def write_report(data: ReportData, out_dir: str | Path) -> dict[str, Path]:
    """Write ``report.html``, ``report.pdf`` and ``summary.json`` into ``out_dir`` as one set.

    Everything is rendered first; then the manifest is marked incomplete, each file is written
    atomically, and the manifest is completed with the files' SHA-256 (see the module
    docstring).

    Returns
    -------
    dict of str to pathlib.Path
        ``html``, ``pdf``, ``summary`` and ``manifest``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = render_document(data)
    try:
        contents = {
            "report.html": render_html(doc).encode("utf-8"),
            "report.pdf": render_pdf(doc),
            "summary.json": _summary_json(data).encode("utf-8"),
        }
    finally:
        for f in doc.figures:
            plt.close(f.figure)
    manifest = out / MANIFEST
    started = datetime.now(UTC).isoformat(timespec="seconds")
    atomic_write_text(
        manifest, json.dumps({"complete": False, "started_utc": started, "files": {}}) + "\n"
    )
    for name in REPORT_FILES:
        atomic_write_bytes(out / name, contents[name])
    done = {
        "complete": True,
        "started_utc": started,
        "files": {name: _sha256(contents[name]) for name in REPORT_FILES},
    }
    atomic_write_text(manifest, json.dumps(done, indent=2) + "\n")
    return {
        "html": out / "report.html",
        "pdf": out / "report.pdf",
        "summary": out / "summary.json",
        "manifest": manifest,
    }


def report_is_complete(out_dir: str | Path) -> bool:
    """Whether ``out_dir`` holds a complete report: its manifest says so, and every file it
    lists is there with the SHA-256 it lists."""
    manifest = Path(out_dir) / MANIFEST
    try:
        entry = json.loads(manifest.read_text(encoding="utf-8"))
        files = entry["files"] if entry.get("complete") is True else None
    except (OSError, ValueError, KeyError):
        return False
    if not files:
        return False
    for name, digest in files.items():
        try:
            if _sha256((Path(out_dir) / name).read_bytes()) != digest:
                return False
        except OSError:
            return False
    return True
