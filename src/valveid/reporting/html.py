"""The report as one self-contained HTML page, for a screen or for print.

Figures are embedded as PNG (no network needed to view the page). Both media show the verdict
first, then the sections in order, with numbered figures and tables.

* ``screen``: fits a laptop's window; a wide table scrolls sideways inside its own box, a
  figure shrinks with the window.
* ``print``: the page that :mod:`~valveid.reporting.pdf` typesets. A title page with the
  verdict and the contents (with page numbers), then the sections; A4, page numbers in the
  footer, tables at 8.5 pt split into parts that fit the page, every figure at its own size
  (never wider than the text, never taller than a page).
"""

from __future__ import annotations

import base64
import html
import io
from typing import Literal

from valveid.reporting.document import Document, Figure, Verdict
from valveid.reporting.tables import render_table

Medium = Literal["screen", "print"]

#: Resolution of the embedded figures, dots per inch: print quality, and sharp on a
#: high-density screen. Both media embed the same image, drawn once (:func:`render_figures`).
DPI = 200
#: Screen pixels per inch of figure (a figure shows a little above its print size).
SCREEN_PX_PER_IN = 118
#: Largest size of a printed figure, inches: the text area of an A4 page with the report's
#: margins, less room for the caption.
PRINT_MAX_IN = (7.0, 9.0)

_COMMON = """
.synthetic { background: #fff3cd; padding: 0.4em 0.6em; border: 1px solid #e0c36c; }
table { border-collapse: collapse; margin: 0 0 0.8em; }
.table-caption { font-weight: bold; margin: 0.6em 0 0.2em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.45em; vertical-align: top; }
th { background: #f3f3f3; text-align: center; font-weight: 600; }
td { text-align: left; overflow-wrap: anywhere; }
td.num { text-align: right; white-space: nowrap; font-variant-numeric: tabular-nums; }
figure { margin: 1em 0; }
figure img { display: block; max-width: 100%; height: auto; }
figcaption { color: #444; margin-top: 0.3em; }
.verdict { border: 2px solid #456; padding: 0.2em 0.9em 0.5em; margin: 1em 0; }
.verdict h2 { margin-top: 0.4em; border: none; }
.verdict dl { display: grid; grid-template-columns: max-content 1fr; gap: 0.35em 1em; }
.verdict dt { font-weight: bold; }
.verdict dd { margin: 0; }
.status-good::before { content: "\\2714\\00a0"; color: #2a7a2a; }
.status-warning::before { content: "\\26a0\\00a0"; color: #b36b00; }
.status-not-assessed::before { content: "\\2013\\00a0"; color: #777; }
.status-not-assessed { color: #555; }
h2 { border-bottom: 1px solid #ccc; }
p, dd, li { overflow-wrap: break-word; }
"""

_SCREEN = """
body { font-family: sans-serif; max-width: 62em; margin: 1.5em auto; padding: 0 1em;
       color: #222; line-height: 1.4; }
h1 { margin-bottom: 0.2em; } h2 { margin-top: 1.8em; }
.table-box { max-width: 100%; overflow-x: auto; }
table { font-size: 0.9em; }
figcaption { font-size: 0.9em; }
"""

_PRINT = """
@page {
  size: A4; margin: 16mm 16mm 18mm 16mm;
  @bottom-center { content: "page " counter(page) " of " counter(pages);
                   font-size: 8pt; color: #555; }
  @top-right { content: string(doctitle); font-size: 8pt; color: #777; }
}
@page :first { @top-right { content: none; } }
html { font-family: "DejaVu Sans", "Liberation Sans", sans-serif; font-size: 9.5pt;
       color: #222; line-height: 1.35; }
body { margin: 0; }
h1 { font-size: 18pt; margin: 0 0 0.2em; string-set: doctitle content(); }
h2 { font-size: 13pt; margin: 1.2em 0 0.4em; break-after: avoid; }
.title-page { break-after: page; }
.title-page .subtitle { color: #444; }
.contents ol { padding-left: 0; list-style-position: inside; columns: 2; column-gap: 3em;
               margin: 0; }
.contents h2 { margin-top: 0.8em; }
.contents a { color: inherit; text-decoration: none; }
.contents a::after { content: leader(".") target-counter(attr(href), page); }
table { font-size: 8.5pt; }
thead { display: table-header-group; }
tr, figure { break-inside: avoid; }
.table-caption { break-after: avoid; }
figcaption { font-size: 8.5pt; }
a { color: inherit; }
"""


def _png(fig, dpi: int) -> tuple[str, float, float]:
    """The figure as base64 PNG (the tight box around its ink) and its size in inches."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight", pad_inches=0.06)
    png = buf.getvalue()
    width, height = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
    return base64.b64encode(png).decode("ascii"), width / dpi, height / dpi


# A drawn figure: base64 PNG and its width and height in inches, by figure id.
Images = dict[str, tuple[str, float, float]]


def render_figures(doc: Document) -> Images:
    """Every figure of ``doc`` drawn once, at :data:`DPI`, for :func:`render_html`."""
    return {f.id: _png(f.figure, DPI) for f in doc.figures}


def _figure(figure: Figure, number: int, medium: Medium, image: tuple[str, float, float]) -> str:
    data, w, h = image
    if medium == "screen":
        size = f"width:{w * SCREEN_PX_PER_IN:.0f}px"
    else:
        scale = min(1.0, PRINT_MAX_IN[0] / w, PRINT_MAX_IN[1] / h)
        size = f"width:{w * scale:.3f}in;height:{h * scale:.3f}in"
    caption = f"Figure {number}. {figure.caption}"
    return (
        f'<figure id="{figure.id}"><img alt="{html.escape(figure.caption)}" style="{size}" '
        f'src="data:image/png;base64,{data}"><figcaption>{html.escape(caption)}</figcaption>'
        "</figure>"
    )


def _verdict(verdict: Verdict, numbers: dict[str, int], medium: Medium) -> str:
    items = "".join(
        f"<dt>{html.escape(f.label)}</dt>"
        f'<dd class="status-{f.status.replace(" ", "-")}">{html.escape(f.text)}</dd>'
        for f in verdict.findings
    )
    table = render_table(verdict.parameters, numbers[verdict.parameters.id], medium=medium)
    return (
        f'<section id="verdict" class="verdict"><h2>Verdict</h2><dl>{items}</dl>{table}</section>'
    )


def render_html(doc: Document, *, medium: Medium = "screen", images: Images | None = None) -> str:
    """The report as one HTML string, for ``"screen"`` or for ``"print"`` (the PDF's source);
    ``images`` from :func:`render_figures` (drawn here when not given)."""
    images = render_figures(doc) if images is None else images
    css = _COMMON + (_SCREEN if medium == "screen" else _PRINT)
    numbers = doc.numbers
    contents = "".join(
        f'<li><a href="#{s.id}">{html.escape(s.title)}</a></li>' for s in doc.sections
    )
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{html.escape(doc.title)}</title><style>{css}</style></head><body>",
        '<header class="title-page">',
        f'<h1>{html.escape(doc.title)}</h1><p class="subtitle">{html.escape(doc.subtitle)}</p>',
    ]
    if doc.synthetic:
        out.append(
            '<p class="synthetic"><strong>SYNTHETIC DATA</strong>: every record in this report '
            "is synthetic, not measured.</p>"
        )
    out += [
        _verdict(doc.verdict, numbers, medium),
        f'<nav class="contents"><h2>Contents</h2><ol>{contents}</ol></nav>',
        "</header>",
    ]
    for s in doc.sections:
        out.append(f'<section id="{s.id}"><h2>{html.escape(s.title)}</h2>')
        out += [f"<p>{html.escape(p)}</p>" for p in s.paragraphs]
        out += [render_table(t, numbers[t.id], medium=medium) for t in s.tables]
        out += [_figure(f, numbers[f.id], medium, images[f.id]) for f in s.figures]
        out.append("</section>")
    out.append("</body></html>")
    return "\n".join(out)
