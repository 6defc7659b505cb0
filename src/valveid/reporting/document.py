"""The report as an ordered list of sections, rendered the same way to HTML and to PDF."""

from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd
from matplotlib.figure import Figure


@dataclass
class Section:
    """One report section: an id, a heading, paragraphs, tables and figures, in that order."""

    id: str
    title: str
    paragraphs: list[str] = field(default_factory=list)
    tables: list[tuple[str, pd.DataFrame]] = field(default_factory=list)
    figures: list[tuple[str, str, Figure]] = field(default_factory=list)  # (id, caption, fig)


@dataclass
class Document:
    """A whole report."""

    title: str
    subtitle: str
    sections: list[Section]

    @property
    def figure_ids(self) -> list[str]:
        """Ids of every figure, in order."""
        return [fid for s in self.sections for fid, _, _ in s.figures]
