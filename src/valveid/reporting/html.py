"""Self-contained HTML: figures embedded as base64 PNG, no network needed to view it."""

from __future__ import annotations

import base64
import html
import io

from valveid.reporting.document import Document

_STYLE = """
body { font-family: sans-serif; max-width: 60em; margin: 2em auto; color: #222; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f3f3f3; } td:first-child, th:first-child { text-align: left; }
figure { margin: 1em 0; } figure img { max-width: 100%; }
figcaption { font-size: 0.9em; color: #555; }
.synthetic { background: #fff3cd; padding: 0.5em; border: 1px solid #e0c36c; }
"""


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def render_html(doc: Document) -> str:
    """The report as one HTML string."""
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(doc.title)}</title><style>{_STYLE}</style></head><body>",
        f"<h1>{html.escape(doc.title)}</h1><p>{html.escape(doc.subtitle)}</p>",
        "<nav><ol>",
        *[f'<li><a href="#{s.id}">{html.escape(s.title)}</a></li>' for s in doc.sections],
        "</ol></nav>",
    ]
    for s in doc.sections:
        out.append(f'<section id="{s.id}"><h2>{html.escape(s.title)}</h2>')
        out += [f"<p>{html.escape(p)}</p>" for p in s.paragraphs]
        for caption, table in s.tables:
            out.append(f"<h3>{html.escape(caption)}</h3>")
            out.append(table.to_html(index=False, float_format=lambda v: f"{v:.4g}", border=0))
        for fid, caption, fig in s.figures:
            out.append(
                f'<figure id="{fid}"><img alt="{html.escape(caption)}" '
                f'src="data:image/png;base64,{_png(fig)}">'
                f"<figcaption>{html.escape(caption)}</figcaption></figure>"
            )
        out.append("</section>")
    out.append("</body></html>")
    return "\n".join(out)
