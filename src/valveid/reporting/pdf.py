"""The same report as a PDF: text and tables as pages of their own, then each figure."""

from __future__ import annotations

import io
import textwrap

import matplotlib.pyplot as plt
from matplotlib.backends.backend_pdf import PdfPages

from valveid.reporting.document import Document, Section

_PAGE = (8.27, 11.69)  # A4 portrait, inches
_LINES_PER_PAGE = 70


def _text_lines(section: Section) -> list[str]:
    lines = [section.title.upper(), ""]
    for p in section.paragraphs:
        lines += textwrap.wrap(p, 95) + [""]
    for caption, table in section.tables:
        lines += [
            caption,
            *table.to_string(index=False, float_format=lambda v: f"{v:.4g}").splitlines(),
            "",
        ]
    return lines


def _text_pages(pdf: PdfPages, lines: list[str]) -> None:
    for start in range(0, len(lines), _LINES_PER_PAGE):
        page = lines[start : start + _LINES_PER_PAGE]
        widest = max((len(line) for line in page), default=1)
        # monospace glyphs are about 0.6 em wide; fit the widest line into 88 % of the page
        size = min(7.0, 0.88 * _PAGE[0] * 72 / (0.6 * widest))
        fig = plt.figure(figsize=_PAGE)
        fig.text(0.06, 0.96, "\n".join(page), va="top", family="monospace", fontsize=size)
        pdf.savefig(fig)
        plt.close(fig)


def render_pdf(doc: Document) -> bytes:
    """The report as PDF bytes (the caller writes them atomically)."""
    buf = io.BytesIO()
    with PdfPages(buf) as pdf:
        _text_pages(
            pdf,
            [
                doc.title,
                doc.subtitle,
                "",
                *[f"{i + 1}. {s.title}" for i, s in enumerate(doc.sections)],
            ],
        )
        for section in doc.sections:
            if section.paragraphs or section.tables:
                _text_pages(pdf, _text_lines(section))
            for _, caption, fig in section.figures:
                fig.text(0.01, 0.005, caption, fontsize=7, va="bottom")
                pdf.savefig(fig)
        info = pdf.infodict()
        info["Title"] = doc.title
    return buf.getvalue()
