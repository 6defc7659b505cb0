"""The report as a verdict and an ordered list of sections, rendered alike to HTML and to PDF.

:func:`valveid.reporting.report.render_document` builds it from computed report data; the
HTML writer (:mod:`~valveid.reporting.html`) renders it for a screen or for print, and the PDF
(:mod:`~valveid.reporting.pdf`) is the print rendering typeset by WeasyPrint. Figures and
tables are numbered in the order they appear, the same in both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import pandas as pd
from matplotlib.figure import Figure as MplFigure

Status = Literal["good", "warning", "not assessed"]


@dataclass
class Table:
    """A table of the report.

    Attributes
    ----------
    id : str
        Anchor in the HTML, unique in the document.
    caption : str
    frame : pandas.DataFrame
        The cells. Columns are flat, or a two-level :class:`pandas.MultiIndex` of (group,
        column) whose groups head the columns they span. Floats are shown with 4 significant
        digits, NaN and None as a dash; strings as they are (escaped).
    key_columns : int
        Leading columns that name a row; a table too wide for the page is split into parts,
        each repeating them.
    """

    id: str
    caption: str
    frame: pd.DataFrame
    key_columns: int = 1


@dataclass
class Figure:
    """A figure of the report: a matplotlib figure and its caption."""

    id: str
    caption: str
    figure: MplFigure


@dataclass
class Section:
    """One report section: an id, a heading, paragraphs, tables and figures, in that order."""

    id: str
    title: str
    paragraphs: list[str] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)


@dataclass
class Finding:
    """One line of the verdict: what was assessed, what came out, and how it reads."""

    label: str
    text: str
    status: Status


@dataclass
class Verdict:
    """The block the report opens with: the findings, then the identified parameters."""

    findings: list[Finding]
    parameters: Table


@dataclass
class Document:
    """A whole report."""

    title: str
    subtitle: str
    verdict: Verdict
    sections: list[Section]
    synthetic: bool = False

    @property
    def figures(self) -> list[Figure]:
        """Every figure, in order."""
        return [f for s in self.sections for f in s.figures]

    @property
    def figure_ids(self) -> list[str]:
        """Ids of every figure, in order."""
        return [f.id for f in self.figures]

    @property
    def numbers(self) -> dict[str, int]:
        """The number of each figure and table by id (figures and tables counted apart; the
        verdict's table is table 1)."""
        tables = [self.verdict.parameters, *(t for s in self.sections for t in s.tables)]
        out = {t.id: i + 1 for i, t in enumerate(tables)}
        out.update({f.id: i + 1 for i, f in enumerate(self.figures)})
        return out
