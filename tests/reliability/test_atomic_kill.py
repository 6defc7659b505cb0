"""Atomic writes under SIGKILL: a process killed inside a large write leaves the old file or
the whole new one, never a mix.

Nothing is patched. A child process overwrites a file with tens of megabytes through a
valveid writer; the parent watches the directory and sends SIGKILL the moment the write shows
(a temporary file appears, or the target itself changes), then compares the target byte for
byte with the old contents and with the complete new contents. Each case is repeated, and at
least one kill must have landed inside the write (its temporary file left behind, the rename
not yet done), so the test cannot pass by killing too early or too late.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ATTEMPTS = 3
DEADLINE_S = 120.0

CHILD = {
    "bytes": """
        import sys
        from valveid.io.atomic import atomic_write_bytes
        data = b"".join(b"%09d\\n" % i for i in range(3_000_000))  # 30 MB, every line unique
        print("ready", flush=True)
        sys.stdin.readline()
        atomic_write_bytes(sys.argv[1], data)
    """,
    "record": """
        import sys
        import numpy as np
        from valveid.io.records import make_record, write_record
        n = 400_000
        angle = np.linspace(-180.0, 179.9, n)
        rec = make_record(angle, 1500.0, {"valve_lift_mm": np.sin(np.radians(angle)) + 1.0})
        print("ready", flush=True)
        sys.stdin.readline()
        write_record(sys.argv[1], rec)
    """,
}


def _start(kind: str, target: Path) -> subprocess.Popen:
    """The child, ready to write once told (its data built, its imports done)."""
    proc = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(CHILD[kind]), str(target)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "ready"
    return proc


def _temporaries(target: Path) -> list[Path]:
    return [p for p in target.parent.iterdir() if p.name != target.name]


def _kill_inside_the_write(proc: subprocess.Popen, target: Path) -> None:
    """Tell the child to write, then SIGKILL it as soon as the write shows on disk."""
    before = target.stat()
    proc.stdin.write("go\n")
    proc.stdin.flush()
    deadline = time.monotonic() + DEADLINE_S
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            now = target.stat()
            if _temporaries(target) or (now.st_mtime_ns, now.st_size) != (
                before.st_mtime_ns,
                before.st_size,
            ):
                break
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)


@pytest.mark.parametrize("kind", sorted(CHILD))
def test_sigkill_inside_a_large_write_leaves_old_or_whole_new(kind, tmp_path):
    complete = tmp_path / "complete" / "out.csv"
    complete.parent.mkdir()
    done = _start(kind, complete)
    done.stdin.write("go\n")
    done.stdin.close()
    assert done.wait(timeout=DEADLINE_S) == 0
    new = complete.read_bytes()
    assert len(new) > 10_000_000

    inside = 0
    for attempt in range(ATTEMPTS):
        folder = tmp_path / f"kill{attempt}"
        folder.mkdir()
        target = folder / "out.csv"
        old = f"# the previous file, attempt {attempt}\n".encode() * 1000
        target.write_bytes(old)
        proc = _start(kind, target)
        _kill_inside_the_write(proc, target)
        assert proc.returncode == -signal.SIGKILL, "the write finished before the kill"
        after = target.read_bytes()
        assert after == old or after == new, (
            f"attempt {attempt}: {len(after)} bytes, neither the old file ({len(old)}) "
            f"nor the new one ({len(new)})"
        )
        left = _temporaries(target)
        assert all(p.name.startswith(".out.csv.") and p.suffix == ".tmp" for p in left)
        inside += after == old and bool(left)
    assert inside >= 1, "no kill landed inside the write"
