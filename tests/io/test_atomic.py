"""A signal at any point of an atomic write leaves the old file or the whole new one, and no
temporary file.

The command line's SIGTERM lands wherever Python happens to be. The tests deliver a real
SIGTERM, through the command line's handler, at each line that an atomic write executes in
turn, in :mod:`valveid.io.atomic` and in the standard library's :mod:`tempfile` (where the
file exists on disk before its name is returned to the writer that would delete it), one run
per line. After each run, and :func:`~valveid.io.atomic.discard_unfinished` (which the
command line calls as it exits), the folder must hold the destination alone, with its old or
its new contents, and the signal must have been raised, not lost. The same holds for a write
inside a job as a pool worker runs it, where the terminal's Ctrl-C arrives as SIGINT.
"""

from __future__ import annotations

import gc
import signal
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import pytest

import valveid.io.atomic as atomic
import valveid.io.file_lock as file_lock
from valveid.interrupts import handle_signals
from valveid.io.atomic import atomic_path, atomic_write, atomic_write_text, discard_unfinished
from valveid.io.file_lock import exclusive, lock_path
from valveid.scaleout.executor import _run_limited

TRACED = (atomic.__file__, tempfile.__file__)


def _write_text(target: Path) -> None:
    atomic_write_text(target, "new\n")


def _write_path(target: Path) -> None:
    with atomic_path(target) as temp:
        temp.write_text("new\n")


def _write_failing(target: Path) -> None:
    """A writer that fails with an ordinary error half-way: the signal may land in the
    cleanup of that error."""
    with atomic_write(target) as handle:
        handle.write("ne")
        raise ValueError("the writer failed")


def _run(
    write: Callable[[Path], None],
    target: Path,
    at: int | None,
    traced: tuple[str, ...] = TRACED,
    *,
    worker: bool = False,
) -> tuple[int, str]:
    """Run ``write`` with a signal raised before the ``at``-th traced line (None: count them).

    As the command line does (SIGTERM, its handler installed, :func:`discard_unfinished` as it
    exits), or with ``worker`` as a pool worker runs a job (SIGINT, the terminal's Ctrl-C,
    through ``scaleout.executor._run_limited`` alone).

    Returns the number of traced lines and the outcome: ``"done"``, the exception's name, or
    ``"not reached"`` when the write ended before line ``at``.
    """
    seen = 0
    fired = False
    signum = signal.SIGINT if worker else signal.SIGTERM

    def local(frame, event, arg):
        nonlocal seen, fired
        if event == "line":
            seen += 1
            if seen - 1 == at:
                fired = True
                signal.raise_signal(signum)
        return local

    def calls(frame, event, arg):
        return local if frame.f_code.co_filename in traced else None

    def traced_write(target: Path) -> None:
        sys.settrace(calls)
        try:
            write(target)
        finally:
            sys.settrace(None)

    outcome = "done"
    try:
        if worker:
            _run_limited(1, traced_write, target)
        else:
            with handle_signals():
                traced_write(target)
    except (KeyboardInterrupt, ValueError) as exc:
        outcome = type(exc).__name__
    finally:
        if not worker:
            discard_unfinished()
    gc.collect()  # a generator left suspended by the exception is finished here
    if at is not None and not fired:
        outcome = "not reached"
    return seen, outcome


@pytest.mark.parametrize(
    ("write", "exists", "worker"),
    [
        (_write_text, True, False),
        (_write_text, False, False),
        (_write_path, True, False),
        (_write_path, False, False),
        (_write_failing, True, False),
        (_write_text, True, True),
        (_write_failing, True, True),
    ],
    ids=[
        "write-over",
        "write-new",
        "path-over",
        "path-new",
        "failing-writer",
        "worker-write-over",
        "worker-failing-writer",
    ],
)
def test_a_signal_at_any_line_of_an_atomic_write_leaves_old_or_new_and_no_temporary_file(
    write, exists, worker, tmp_path
):
    target = tmp_path / "out.json"
    old = "old\n" if exists else None
    if exists:
        target.write_text(old)
    _run(write, target, None, worker=worker)  # tempfile's first call sets up its name sequence
    target.unlink()
    if exists:
        target.write_text(old)
    lines, outcome = _run(write, target, None, worker=worker)
    assert outcome == ("ValueError" if write is _write_failing else "done")
    assert lines > 20  # the write was traced, tempfile's creation included
    for at in range(lines):
        if exists:
            target.write_text(old)
        else:
            target.unlink(missing_ok=True)
        _, outcome = _run(write, target, at, worker=worker)
        signalled = "KeyboardInterrupt" if worker else "Terminated"
        assert outcome in (signalled, "ValueError"), f"signal at line {at}: {outcome}"
        left = sorted(p.name for p in tmp_path.iterdir())
        assert left in (["out.json"], [] if old is None else ["out.json"]), f"line {at}: {left}"
        contents = target.read_text() if target.exists() else None
        assert contents in (old, "new\n"), f"signal at line {at}: {contents!r}"
        if write is _write_failing:
            assert contents == old


def test_a_signal_while_the_write_lock_is_taken_leaves_no_lock_file(tmp_path):
    """SIGTERM at each line that :func:`~valveid.io.file_lock.exclusive` executes before its
    block starts (the lock file is created, locked, checked): the lock file is removed. A lock
    file left by a signal in the release is harmless (the kernel drops the lock with the
    process) and is not probed."""
    target = tmp_path / "chain.h5"
    started = []

    def lock(target: Path) -> None:
        with exclusive(target, "chain"):
            started.append(True)
            target.write_text("new\n")

    lines, outcome = _run(lock, target, None, (file_lock.__file__,))
    assert outcome == "done" and lines > 10
    for at in range(lines):
        started.clear()
        _, outcome = _run(lock, target, at, (file_lock.__file__,))
        if started:  # the signal landed after the block had started: the release
            break
        assert outcome == "Terminated", f"signal at line {at}: {outcome}"
        assert not lock_path(target).exists(), f"signal at line {at}: the lock file is left"
