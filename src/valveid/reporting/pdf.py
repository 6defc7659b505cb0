"""The report as a typeset PDF: the print rendering of the HTML, laid out by WeasyPrint.

WeasyPrint is a layout engine for HTML and CSS paged media: the PDF has the same sections as
the HTML page, real tables (split to fit, header rows repeated across pages), searchable text,
numbered pages and bookmarks from the headings, from one source of layout. It needs Pango, a
system library (Debian: ``libpango-1.0-0``, ``libpangoft2-1.0-0``).
"""

from __future__ import annotations

from valveid.errors import ConfigError
from valveid.reporting.document import Document
from valveid.reporting.html import Images, render_html

PANGO_HINT = (
    "the PDF report needs WeasyPrint and the Pango library: pip install weasyprint, and on "
    "Debian or Ubuntu apt-get install libpango-1.0-0 libpangoft2-1.0-0"
)


def render_pdf(doc: Document, images: Images | None = None) -> bytes:
    """The report as PDF bytes (the caller writes them atomically); ``images`` as for
    :func:`~valveid.reporting.html.render_html`.

    Raises
    ------
    ConfigError
        If WeasyPrint or the Pango library it needs is missing (with the install hint).
    """
    try:
        import weasyprint
    except (ImportError, OSError) as exc:
        raise ConfigError(f"{PANGO_HINT} ({exc})") from exc
    return weasyprint.HTML(string=render_html(doc, medium="print", images=images)).write_pdf()
