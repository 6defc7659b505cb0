"""Identification report: HTML and PDF with the same sections, written atomically.

:func:`render_document` turns computed :class:`~valveid.identification.report_data.ReportData`
into sections of text, tables and figures; :func:`write_report` writes ``report.html`` (figures
embedded) and ``report.pdf`` into a folder, each to a temporary name first and renamed.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from valveid.identification.report_data import ReportData
from valveid.io.atomic import atomic_write_bytes, atomic_write_text
from valveid.reporting import figures
from valveid.reporting.document import Document, Section
from valveid.reporting.html import render_html
from valveid.reporting.pdf import render_pdf

SECTION_IDS = (
    "summary",
    "records",
    "residuals",
    "parameters",
    "correlation",
    "convergence",
    "kinematics",
    "derived",
    "sweep",
    "provenance",
)


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _summary(data: ReportData) -> Section:
    fit, post = data.fit, data.summary
    verdict = data.parameter_table["identifiability"]
    weak = data.parameter_table.loc[
        verdict.isin(["not identifiable", "poorly identified"]), "parameter"
    ].tolist()
    nf = data.no_follow.text()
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
        nf + ".",
        ("Parameters the data do not pin down: " + ", ".join(weak) + ".")
        if weak
        else (
            "No free parameter was flagged as poorly identified."
            if (verdict != "n/a").any()
            else "Identifiability was not assessed."
        ),
    ]
    if data.synthetic:
        paras.insert(0, "SYNTHETIC DATA: every record in this report is synthetic, not measured.")
    return Section("summary", "Summary", paras)


def render_document(data: ReportData) -> Document:
    """Sections, tables and figures of the report."""
    fit = data.fit
    sections = [_summary(data)]
    rec = Section(
        "records",
        "Records and fitted model",
        [
            "Records (corrected by the posterior-median probe offset and phase) with the "
            "posterior-predictive model: median, 50 % and 90 % bands."
        ],
    )
    res = Section(
        "residuals",
        "Residuals over cam angle",
        ["Record minus the model at the posterior median (offsets and phase included)."],
    )
    for i, view in enumerate(data.records):
        title = f"{view.label}: {view.cam_rpm:.0f} camshaft rpm ({2 * view.cam_rpm:.0f} engine rpm)"
        rec.figures.append(
            (
                f"fig-record-{i}",
                title,
                figures.record_fit(view.angle_deg, view.measured, view.bands, title),
            )
        )
        res.figures.append(
            (f"fig-residual-{i}", title, figures.residuals(view.angle_deg, view.residuals, title))
        )
    rms = pd.DataFrame(fit.get("record_rms", []))
    if not rms.empty:
        res.tables.append(("residual RMS per record (least squares)", rms))
    sections += [rec, res]
    noise = pd.DataFrame(fit.get("noise", {}).get("groups", []))
    par = Section(
        "parameters",
        "Parameters",
        [
            "Least-squares value and standard error, posterior median and 90 % credible "
            "interval beside the 90 % profile-likelihood interval, where the box limits the "
            "posterior, prior, and the identifiability verdict (Fisher information and "
            "profile likelihood). Noise: one sigma per record and channel "
            f"({fit.get('noise', {}).get('kind', 'white')} noise; least-squares estimates; "
            "MCMC integrates each estimated sigma out)."
        ],
        tables=[("parameter table", data.parameter_table), ("noise sigma", noise)],
    )
    eig = fit.get("fisher_eigenvalues", [])
    par.paragraphs.append(
        f"Fisher information eigenvalues: {', '.join(f'{e:.3g}' for e in eig)};"
        f" condition number {fit.get('condition_number', float('nan')):.3g}."
    )
    sections.append(par)
    ls_names = list(fit["parameters"])
    cor = Section(
        "correlation",
        "Correlation and posterior",
        figures=[
            (
                "fig-correlation",
                "correlation matrix (least squares)",
                figures.correlation(ls_names, fit["correlation"]),
            ),
            ("fig-corner", "posterior corner plot", figures.corner_plot(data.samples, data.names)),
        ],
    )
    sections.append(cor)
    sections.append(
        Section(
            "convergence",
            "Convergence diagnostics",
            [
                f"Chain: {data.provenance['mcmc']['ensembles']} independent ensembles of "
                f"{data.provenance['mcmc']['walkers']} walkers, "
                f"{data.provenance['mcmc']['steps']} steps, burn-in {data.burn_in} (the first "
                "half). Stopping rule: rank-normalised split R-hat across the ensembles "
                f"< {data.summary['criteria']['rhat_max']:g}, bulk and tail effective sample "
                f"sizes >= {data.summary['criteria']['ess_min']:g}, Monte Carlo standard error "
                f"of every reported quantile <= {data.summary['criteria']['mcse_sd_max']:g} "
                "posterior sd (docs/statistics.md)."
            ],
            tables=[
                (
                    "R-hat, bulk and tail effective sample size, Monte Carlo standard error of "
                    "the 5 % quantile, emcee's autocorrelation time",
                    data.diagnostics_table,
                )
            ],
            figures=[
                (
                    "fig-traces",
                    "walker traces",
                    figures.traces(data.chain, data.names, data.burn_in),
                )
            ],
        )
    )
    top = max(data.predictions)
    sections.append(
        Section(
            "kinematics",
            "Kinematics and contact forces",
            figures=[
                (
                    "fig-kinematics",
                    "rocker ratio, lift and contact point",
                    figures.kinematics(data.kinematics),
                ),
                (
                    "fig-forces",
                    f"contact forces at {top:.0f} camshaft rpm",
                    figures.forces(data.predictions[top].bands, top),
                ),
            ],
        )
    )
    derived = {s: p.derived for s, p in data.predictions.items()}
    table = pd.concat({f"{s:.0f} rpm": p.derived_summary() for s, p in data.predictions.items()})
    sections.append(
        Section(
            "derived",
            "Derived quantities with uncertainty",
            tables=[
                (
                    "median and 90 % interval per camshaft speed",
                    table.reset_index(names=["speed", "quantity"]),
                )
            ],
            figures=[
                ("fig-derived", "posterior-predictive distributions", figures.derived(derived))
            ],
        )
    )
    sections.append(
        Section(
            "sweep",
            "Speed sweep: no-follow margin",
            [
                "Minimum cam contact force during the lift event (the margin against jump) over "
                "camshaft speed, and the distribution of the no-follow speed over posterior draws."
            ],
            tables=[("sweep", data.sweep)],
            figures=[
                (
                    "fig-sweep",
                    "no-follow margin",
                    figures.sweep_margin(data.sweep, data.no_follow.speed),
                )
            ],
        )
    )
    rows = []  # one row per entry of a nested table, so that no line is a page wide
    for k, v in data.provenance.items():
        items = v.items() if isinstance(v, dict) and k != "inputs_sha256" else [(None, v)]
        for sub, value in items:
            text = json.dumps(value) if isinstance(value, (dict, list)) else str(value)
            rows.append({"item": k if sub is None else f"{k}.{sub}", "value": text})
    prov = pd.DataFrame(rows)
    sections.append(Section("provenance", "Provenance", tables=[("provenance", prov)]))
    subtitle = "SYNTHETIC DATA — " if data.synthetic else ""
    return Document(
        data.title,
        subtitle + f"valveid {data.provenance['valveid_version']}, "
        f"{data.provenance['created_utc']}",
        sections,
    )


def write_report(data: ReportData, out_dir: str | Path) -> dict[str, Path]:
    """Write ``report.html``, ``report.pdf`` and ``summary.json`` into ``out_dir``.

    Each file is written to a temporary name in ``out_dir`` and renamed, so an interrupted run
    never leaves a half-written report.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = render_document(data)
    try:
        paths = {
            "html": out / "report.html",
            "pdf": out / "report.pdf",
            "summary": out / "summary.json",
        }
        atomic_write_text(paths["html"], render_html(doc))
        atomic_write_bytes(paths["pdf"], render_pdf(doc))
        summary = {
            "posterior": data.summary,
            "no_follow": data.no_follow.summary(),
            "no_follow_cam_rpm": [
                {"from": _finite(lo), "to": _finite(hi)}
                for lo, hi in zip(data.no_follow.lower, data.no_follow.upper, strict=True)
            ],
            "provenance": data.provenance,
        }
        atomic_write_text(paths["summary"], json.dumps(summary, indent=2, default=float) + "\n")
    finally:
        for _, _, fig in (f for s in doc.sections for f in s.figures):
            plt.close(fig)
    return paths
