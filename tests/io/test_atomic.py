"""A signal that arrives while an atomic write creates its temporary file leaves no file behind.

The command line's SIGTERM lands wherever Python happens to be. The narrowest window is inside
:func:`tempfile.NamedTemporaryFile`: the file exists on disk, but its name has not yet reached
the writer that would delete it. The tests send the signal at exactly that point, by wrapping
the standard library's file creation so that it raises the signal right after the file exists.
"""

from __future__ import annotations

import signal
import tempfile
from pathlib import Path

import pytest

from valveid.errors import Terminated
from valveid.interrupts import handle_signals
from valveid.io.atomic import atomic_path, atomic_write_text


@pytest.fixture
def signal_at_creation(monkeypatch):
    """Deliver SIGTERM the moment a temporary file has been created, before it is returned."""
    create = tempfile._mkstemp_inner
    fired = []

    def create_then_signal(*args):
        made = create(*args)
        fired.append(made[1])
        signal.raise_signal(signal.SIGTERM)
        return made

    monkeypatch.setattr(tempfile, "_mkstemp_inner", create_then_signal)
    return fired


def _write_text(target: Path) -> None:
    atomic_write_text(target, "new\n")


def _write_path(target: Path) -> None:
    with atomic_path(target) as temp:
        temp.write_text("new\n")


@pytest.mark.parametrize("write", [_write_text, _write_path], ids=["atomic_write", "atomic_path"])
def test_a_signal_while_the_temporary_file_is_created_leaves_nothing_behind(
    write, signal_at_creation, tmp_path
):
    target = tmp_path / "out.json"
    target.write_text("old\n")
    with handle_signals(), pytest.raises(Terminated):
        write(target)
    assert len(signal_at_creation) == 1  # the signal did land after the file existed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]
    assert target.read_text() == "old\n"
