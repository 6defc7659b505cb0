"""Report tables as HTML: cells formatted once, wide tables split into parts for print.

A screen shows a wide table whole, in a box that scrolls sideways; a printed page cannot
scroll, so :func:`column_parts` splits the columns into parts that fit the page's width, each
part repeating the key columns that name a row. Column widths are estimated in characters:
a header wraps at its spaces, so its longest word counts, and a cell does not wrap.
"""

from __future__ import annotations

import html
import math
import numbers

import numpy as np
import pandas as pd

from valveid.reporting.document import Table

#: Characters of table text that fit the width of a printed page (A4 portrait, 8.5 pt).
PRINT_WIDTH_CHARS = 100
#: Characters of padding and border that each column adds.
COLUMN_PADDING_CHARS = 2


def grouped(columns: dict[tuple[str, str], object]) -> pd.DataFrame:
    """A frame with a two-level header, from ``{(group, column): values}`` (an empty group:
    a column of its own)."""
    frame = pd.DataFrame(columns)
    frame.columns = pd.MultiIndex.from_tuples(list(columns))
    return frame


def cell_text(value: object) -> tuple[str, bool]:
    """A cell's text, and whether it is a number (numbers align right).

    Floats get 4 significant digits; NaN and None a dash.

    Examples
    --------
    >>> cell_text(3.14159), cell_text(float("nan")), cell_text(12), cell_text("α")
    (('3.142', True), ('–', False), ('12', True), ('α', False))
    """
    if isinstance(value, bool | np.bool_):
        return ("yes" if value else "no"), False
    if value is None or (isinstance(value, numbers.Real) and math.isnan(float(value))):
        return "–", False
    if isinstance(value, numbers.Integral):
        return str(int(value)), True
    if isinstance(value, numbers.Real):
        return f"{float(value):.4g}", True
    return str(value), False


def _headers(frame: pd.DataFrame) -> list[tuple[str, str]]:
    """(group, name) of each column; the group is empty for a flat header."""
    if isinstance(frame.columns, pd.MultiIndex):
        return [(str(g), str(n)) for g, n in frame.columns]
    return [("", str(c)) for c in frame.columns]


def column_widths(frame: pd.DataFrame) -> list[int]:
    """Estimated width of each column in characters (see the module docstring)."""
    widths = []
    for j, (_, name) in enumerate(_headers(frame)):
        words = max((len(w) for w in name.split()), default=0)
        cells = max((len(cell_text(v)[0]) for v in frame.iloc[:, j]), default=0)
        widths.append(max(words, cells) + COLUMN_PADDING_CHARS)
    return widths


def column_parts(table: Table, width_chars: int = PRINT_WIDTH_CHARS) -> list[list[int]]:
    """Column indices of each part of a table split to fit ``width_chars``.

    Each part starts with the key columns; the others are packed in order, and columns of
    one group stay together where the group fits in a part. A table that fits is one part.

    Examples
    --------
    >>> frame = pd.DataFrame({"name": ["a"], "x" * 40: [1.0], "y" * 40: [2.0]})
    >>> column_parts(Table("t", "", frame), width_chars=80)
    [[0, 1], [0, 2]]
    """
    frame = table.frame
    widths = column_widths(frame)
    keys = list(range(min(table.key_columns, frame.shape[1])))
    budget = width_chars - sum(widths[j] for j in keys)
    groups: list[list[int]] = []
    for j, (group, _) in enumerate(_headers(frame)):
        if j in keys:
            continue
        previous = _headers(frame)[groups[-1][-1]][0] if groups else None
        if groups and group and group == previous:
            groups[-1].append(j)
        else:
            groups.append([j])
    parts: list[list[int]] = [[]]
    used = 0
    for group in groups:
        cols = [[j] for j in group] if sum(widths[j] for j in group) > budget else [group]
        for chunk in cols:
            need = sum(widths[j] for j in chunk)
            if parts[-1] and used + need > budget:
                parts.append([])
                used = 0
            parts[-1].extend(chunk)
            used += need
    return [keys + part for part in parts]


def _header_rows(headers: list[tuple[str, str]]) -> str:
    if not any(group for group, _ in headers):
        return "<tr>" + "".join(f"<th>{html.escape(n)}</th>" for _, n in headers) + "</tr>"
    top, bottom, j = [], [], 0
    while j < len(headers):
        group = headers[j][0]
        span = 1
        while j + span < len(headers) and group and headers[j + span][0] == group:
            span += 1
        if group:
            top.append(f'<th colspan="{span}" class="group">{html.escape(group)}</th>')
            bottom += [f"<th>{html.escape(n)}</th>" for _, n in headers[j : j + span]]
        else:
            top.append(f'<th rowspan="2">{html.escape(headers[j][1])}</th>')
        j += span
    return "<tr>" + "".join(top) + "</tr><tr>" + "".join(bottom) + "</tr>"


def table_html(table: Table, number: int, columns: list[int] | None = None, part: str = "") -> str:
    """One ``<table>`` after its numbered caption; ``columns`` picks a part's columns."""
    frame = table.frame if columns is None else table.frame.iloc[:, columns]
    caption = f"Table {number}. {table.caption}{part}"
    rows = []
    for values in frame.itertuples(index=False):
        cells = []
        for value in values:
            text, numeric = cell_text(value)
            cls = ' class="num"' if numeric else ""
            cells.append(f"<td{cls}>{html.escape(text)}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return (
        f'<p class="table-caption">{html.escape(caption)}</p>'
        f"<table><thead>{_header_rows(_headers(frame))}</thead><tbody>{''.join(rows)}</tbody>"
        "</table>"
    )


def render_table(table: Table, number: int, *, medium: str) -> str:
    """The table for a screen (whole, in a box that scrolls sideways) or for print (split into
    parts that fit the page, :func:`column_parts`)."""
    if medium == "screen":
        body = table_html(table, number)
        return f'<div class="table-box" id="{table.id}">{body}</div>'
    parts = column_parts(table)
    out = []
    for i, cols in enumerate(parts):
        part = f" (part {i + 1} of {len(parts)})" if len(parts) > 1 else ""
        out.append(table_html(table, number, cols, part))
    return f'<div class="table-box" id="{table.id}">{"".join(out)}</div>'
