"""The README's "What valveid guarantees" section says what the code does.

Its table of limits must list every constant of :mod:`valveid.limits` with the value the code
uses, and nothing else; its exit statuses must be those of :func:`valveid.cli.main`; the files
it names (lock, snapshot, manifest, start journal) must be the ones the code writes.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from valveid import limits
from valveid.interrupts import EXIT_STATUS
from valveid.io.file_lock import lock_path
from valveid.reporting.report import MANIFEST

README = Path(__file__).resolve().parents[1] / "README.md"
_UNITS = {"MiB": 1 << 20, "GiB": 1 << 30}


@pytest.fixture(scope="module")
def section() -> str:
    text = README.read_text(encoding="utf-8")
    start = text.index("## What valveid guarantees")
    end = text.index("\n## ", start + 1)
    return text[start:end]


def _value(cell: str) -> float:
    number, _, unit = cell.strip().partition(" ")
    value = float(number.replace(",", ""))
    return value * _UNITS[unit] if unit else value


def test_the_limits_table_is_the_code(section):
    rows = re.findall(r"^\| `(\w+)` \| [^|]+ \| ([^|]+) \|$", section, flags=re.MULTILINE)
    table = {name: _value(cell) for name, cell in rows}
    assert table == pytest.approx(limits.ALL)
    assert set(table) == set(limits.ALL)


def test_the_exit_statuses_are_the_code(section):
    status = re.search(r"\*\*Exit status\.\*\*(.*?)\n- \*\*", section, flags=re.DOTALL).group(1)
    stated = {int(n) for n in re.findall(r"\b(\d{1,3})\b(?: \(|:)", status)}
    assert stated == {0, 1, 2, *EXIT_STATUS.values()}
    for signum in EXIT_STATUS:
        assert f"{EXIT_STATUS[signum]} ({'Ctrl-C' if signum == 2 else signum.name})" in status


def test_the_files_named_are_the_ones_written(section):
    from valveid.identification.checkpoint import snapshot_path

    assert f"`{lock_path('POSTERIOR.h5')}`" in section
    assert f"`{snapshot_path('POSTERIOR.h5')}`" in section
    assert f"`{MANIFEST}`" in section
    assert "`FIT.json.starts.jsonl`" in section
