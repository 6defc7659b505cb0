"""Identification report: the verdict, then the sections, as HTML and as a typeset PDF.

:func:`render_document` turns computed :class:`~valveid.identification.report_data.ReportData`
into the verdict (:mod:`~valveid.reporting.verdict`) and the sections
(:mod:`~valveid.reporting.sections`) of text, tables and figures;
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

from valveid.identification.report_data import ReportData
from valveid.io.atomic import atomic_write_bytes, atomic_write_text
from valveid.io.json_file import dumps
from valveid.reporting import figures, sections
from valveid.reporting.document import Document
from valveid.reporting.html import render_figures, render_html
from valveid.reporting.pdf import render_pdf
from valveid.reporting.sections import SECTION_IDS
from valveid.reporting.verdict import build_verdict

__all__ = [
    "MANIFEST",
    "REPORT_FILES",
    "SECTION_IDS",
    "render_document",
    "report_is_complete",
    "write_report",
]

#: The manifest of a report folder (see the module docstring).
MANIFEST = "report.manifest.json"
#: The files of a report, in the order they are written.
REPORT_FILES = ("report.html", "report.pdf", "summary.json")


def render_document(data: ReportData) -> Document:
    """The verdict, sections, tables and figures of the report (figures drawn in
    :data:`~valveid.reporting.figures.REPORT_STYLE`)."""
    with matplotlib.rc_context(figures.REPORT_STYLE):
        records, residuals = sections.records_and_residuals(data)
        parts = [
            sections.summary(data),
            records,
            residuals,
            sections.adequacy(data),
            sections.parameters(data),
            sections.correlation(data),
            sections.convergence(data),
            sections.kinematics(data),
            sections.derived(data),
            sections.sweep(data),
            sections.provenance(data),
        ]
    subtitle = "SYNTHETIC DATA — " if data.synthetic else ""
    return Document(
        data.title,
        subtitle + f"valveid {data.provenance['valveid_version']}, "
        f"{data.provenance['created_utc']}",
        build_verdict(data),
        parts,
        synthetic=data.synthetic,
    )


def _summary_json(data: ReportData) -> str:
    nf = data.no_follow
    summary = {  # valveid summary --json's layout, and what the report derives
        **data.summary,
        "no_follow_cam_rpm": [
            {"from": None if np.isinf(lo) else float(lo), "to": None if np.isinf(hi) else float(hi)}
            for lo, hi in zip(nf.speeds.lower, nf.speeds.upper, strict=True)
        ],
        "no_follow": nf.to_dict(),
        "provenance": data.provenance,
    }
    return dumps(summary, indent=2) + "\n"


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
        images = render_figures(doc)
        contents = {
            "report.html": render_html(doc, images=images).encode("utf-8"),
            "report.pdf": render_pdf(doc, images),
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
