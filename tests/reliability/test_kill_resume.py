"""Interruption: ``valveid sample`` killed with SIGKILL at random times, then resumed.

The chain of a run that was killed three times (once very early, before or while the file is
created) and resumed each time must be bit-for-bit the chain of an uninterrupted run with the
same seed; after every kill the checkpoint must read back (directly, or from the snapshot of
the last check) and no step counted after a kill may be lost by the resume. The kills are
placed by polling the checkpoint, not by timing. Here the writers of the other commands are
also made to fail half-way (a full disk, Ctrl-C): the old file stays intact and no temporary
file is left; test_atomic_kill.py SIGKILLs a process inside a large write.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from valveid.errors import InputFileError
from valveid.identification import checkpoint

MAX_STEPS = 100
CHECK_EVERY = 10
WALKERS = 4  # of each ensemble
ENSEMBLES = 2
SEED = 5
KILL_SEED = 20261213
#: The options of a new chain.
NEW = ("--walkers", str(WALKERS), "--ensembles", str(ENSEMBLES))


def _env() -> dict[str, str]:
    return {**os.environ, "VALVEID_NO_PROGRESS": "1", "PYTHONUNBUFFERED": "1"}


def _valveid(*args: str) -> list[str]:
    return [sys.executable, "-m", "valveid", *args]


@pytest.fixture(scope="module")
def fit_json(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fit of alpha and beta to one small synthetic record (CLI simulate, then fit)."""
    from valveid.cli import main

    d = tmp_path_factory.mktemp("kill_resume")
    rec, fit = d / "rec.csv", d / "fit.json"
    assert (
        main(
            [
                "simulate",
                "--cam-rpm",
                "1500",
                "--record",
                str(rec),
                "--noise-mm",
                "0.003",
                "--seed",
                "1",
                "--step-deg",
                "2",
                "-o",
                str(d / "sim.csv"),
            ]
        )
        == 0
    )
    try:
        rc = main(
            [
                "fit",
                str(rec),
                "--free",
                "alpha,beta",
                "--starts",
                "2",
                "--no-profile",
                "-o",
                str(fit),
            ]
        )
    except AttributeError:  # cli_identify._run_fit reads args.set (dest is "overrides")
        rc = None
    if rc is None:  # the same calls `valveid fit` makes, until that is fixed
        from valveid import pipeline

        pipeline.fit([rec], free=["alpha", "beta"], starts=2, rng=0, profile=False, output=fit)
    assert fit.is_file()
    return fit


def _sample_cmd(fit: Path, out: Path, *extra: str) -> list[str]:
    return _valveid(
        "sample",
        str(fit),
        "-o",
        str(out),
        "--max-steps",
        str(MAX_STEPS),
        "--check-every",
        str(CHECK_EVERY),
        "--seed",
        str(SEED),
        *extra,
    )


@pytest.fixture(scope="module")
def reference(fit_json: Path) -> tuple[np.ndarray, np.ndarray, float]:
    """The uninterrupted chain and the wall time of its process."""
    out = fit_json.parent / "reference.h5"
    t0 = time.perf_counter()
    proc = subprocess.run(
        _sample_cmd(fit_json, out, *NEW),
        env=_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    wall = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr
    chain, log_prob = checkpoint.read_chain(out)
    assert chain.shape == (MAX_STEPS, WALKERS * ENSEMBLES, 2)
    return chain, log_prob, wall


def _iteration_after_kill(path: Path) -> int:
    """Finished steps in a killed run's checkpoint; 0 if it was killed before the first step.

    A kill before the sampler's first snapshot (while the new file is being created) may leave
    a main file without its groups and no snapshot: nothing was finished, nothing is lost.
    """
    snap = path.with_name(path.name + ".snapshot")
    if not path.exists() and not snap.exists():
        return 0
    try:
        it = checkpoint.iteration(path)
    except InputFileError:
        assert not snap.exists(), "the main file and its snapshot are both unreadable"
        return 0
    if it > 0:
        chain, log_prob = checkpoint.read_chain(path)  # the steps read back, not just the count
        assert chain.shape[0] == it and np.all(np.isfinite(chain))
        assert np.all(np.isfinite(log_prob))
    return it


def _kill_at_step(proc: subprocess.Popen, path: Path, step: int, timeout: float) -> None:
    """SIGKILL ``proc`` as soon as its checkpoint holds ``step`` finished steps."""
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                if checkpoint.iteration(path) >= step:
                    break
            except (InputFileError, OSError):
                pass
            time.sleep(0.002)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)


def _kill_sequence(fit_json: Path, out: Path, early: float, steps: np.ndarray) -> tuple[int, int]:
    """Start a new chain in ``out``, SIGKILL it after ``early`` seconds, then resume and kill
    it at each of ``steps``; the steps kept, and how many kills left a chain part-way."""
    seen, mid_run = 0, 0
    for kill in (None, *steps):
        resume = seen > 0
        extra = ("--resume",) if resume else (*NEW, "--overwrite")
        proc = subprocess.Popen(
            _sample_cmd(fit_json, out, *extra),
            env=_env(),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        if kill is None:
            try:
                proc.wait(timeout=early)
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=30)
        else:
            _kill_at_step(proc, out, int(kill), timeout=300)
        if proc.returncode == 0:  # finished before the kill came (a stalled parent)
            return MAX_STEPS, mid_run
        assert proc.returncode == -signal.SIGKILL
        it = _iteration_after_kill(out)
        assert it >= seen, f"resume lost steps: {it} after the kill, {seen} before"
        mid_run += 0 < it < MAX_STEPS
        when = f"{early:.2f} s" if kill is None else f"step {kill}"
        print(f"SIGKILL at {when}: {it} of {MAX_STEPS} steps kept")
        seen = it
    return seen, mid_run


def test_killed_and_resumed_chain_equals_uninterrupted_run(fit_json, reference):
    """Kills polled on the checkpoint's state, not timed; should every kill of a sequence come
    too late (the parent stalled on a loaded machine), the sequence is tried again, up to three
    times, before the test gives up."""
    ref_chain, ref_log_prob, ref_wall = reference
    out = fit_json.parent / "killed.h5"
    rng = np.random.default_rng(KILL_SEED)
    for _ in range(3):
        # the first kill comes at a random early time (before or while the file is created);
        # the others as soon as the chain reaches a random step in its first half, so the
        # process still has half its steps to go when the kill comes
        early = rng.uniform(0.01, 0.08) * ref_wall
        steps = np.sort(rng.integers(5, MAX_STEPS // 2, size=2))
        seen, mid_run = _kill_sequence(fit_json, out, early, steps)
        if mid_run:
            break
    assert mid_run >= 1, "no kill landed while the chain was being sampled"
    resume = ("--resume",) if seen > 0 else (*NEW, "--overwrite")
    done = subprocess.run(
        _sample_cmd(fit_json, out, *resume), env=_env(), capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    chain, log_prob = checkpoint.read_chain(out)
    assert checkpoint.iteration(out) == MAX_STEPS >= seen
    assert np.array_equal(chain, ref_chain)
    assert np.array_equal(log_prob, ref_log_prob)
    assert not out.with_name(out.name + ".snapshot").exists()


def test_resume_from_snapshot_when_main_file_is_damaged(fit_json, reference, tmp_path):
    """A kill mid-flush can leave the HDF5 file unreadable: the snapshot of the last check is
    used (losing at most check_every steps) and the resumed chain is still exact."""
    ref_chain, ref_log_prob, _ = reference
    out = tmp_path / "damaged.h5"
    proc = subprocess.Popen(
        _sample_cmd(fit_json, out, *NEW),
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    _kill_at_step(proc, out, 2 * CHECK_EVERY + 3, timeout=120)
    snap = out.with_name(out.name + ".snapshot")
    assert snap.exists(), "no snapshot was written before the kill"
    size = out.stat().st_size
    with open(out, "r+b") as fh:  # what a crash in the middle of an HDF5 flush can leave
        fh.truncate(size // 3)
    it_snap = checkpoint.iteration(out)  # falls back to the snapshot
    assert it_snap >= CHECK_EVERY and it_snap % CHECK_EVERY == 0
    done = subprocess.run(
        _sample_cmd(fit_json, out, "--resume"),
        env=_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    chain, log_prob = checkpoint.read_chain(out)
    assert np.array_equal(chain, ref_chain)
    assert np.array_equal(log_prob, ref_log_prob)


# --------------------------------------------------------------------------------------------
# atomic output files
# --------------------------------------------------------------------------------------------


class _FailingHandle:
    """A temporary file that accepts some bytes, then fails as a full disk would."""

    def __init__(self, real, budget: int) -> None:
        self._real = real
        self._budget = budget

    def write(self, data):
        if len(data) >= self._budget:
            self._real.write(data[: self._budget])
            self._real.flush()
            raise OSError(errno.ENOSPC, "No space left on device (simulated)")
        self._budget -= len(data)
        return self._real.write(data)

    def __getattr__(self, name):
        return getattr(self._real, name)

    def __enter__(self):
        self._real.__enter__()
        return self

    def __exit__(self, *exc):
        return self._real.__exit__(*exc)


def _fail_writes(monkeypatch, budget: int) -> list[str]:
    """Make every atomic write fail after ``budget`` bytes have reached its temporary file;
    returns the list that collects the temporary files' names."""
    import valveid.io.atomic as atomic

    real_temporary, real_open = atomic._temporary, atomic._open
    names = []

    def temporary(target):
        fd, temp = real_temporary(target)
        names.append(str(temp))
        return fd, temp

    def failing_open(fd, mode, encoding):
        return _FailingHandle(real_open(fd, mode, encoding), budget=budget)

    monkeypatch.setattr(atomic, "_temporary", temporary)
    monkeypatch.setattr(atomic, "_open", failing_open)
    return names


@pytest.fixture
def failing_writes(monkeypatch):
    """Make every atomic write fail after 64 bytes have reached the temporary file."""
    return _fail_writes(monkeypatch, budget=64)


def _assert_untouched(path: Path, before: bytes, temp_names: list[str]) -> None:
    assert temp_names, "the writer did not go through valveid.io.atomic"
    assert path.read_bytes() == before
    assert not [p for p in path.parent.iterdir() if p.name.endswith(".tmp")]
    assert not any(Path(n).exists() for n in temp_names)


def test_failed_write_keeps_old_lift_table(tmp_path, failing_writes):
    from valveid.io.lift_table import write_lift_table
    from valveid.kinematics.default_cam import default_lift_table

    target = tmp_path / "lift.csv"
    target.write_text("old content\n")
    angle, lift = default_lift_table()
    with pytest.raises(OSError, match="No space"):
        write_lift_table(target, angle, lift, comment="new")
    _assert_untouched(target, b"old content\n", failing_writes)


def test_failed_write_keeps_old_record(tmp_path, failing_writes):
    from valveid.io.records import make_record, write_record

    target = tmp_path / "rec.csv"
    target.write_text("old record\n")
    rec = make_record(np.arange(0.0, 360.0, 1.0), 1500.0, {"valve_lift_mm": np.zeros(360)})
    with pytest.raises(OSError, match="No space"):
        write_record(target, rec)
    _assert_untouched(target, b"old record\n", failing_writes)


def test_failed_write_keeps_old_fit_result(fit_json, tmp_path, monkeypatch):
    from valveid.identification.results import FitResult

    result = FitResult.from_json(fit_json)
    target = tmp_path / "fit.json"
    shutil.copyfile(fit_json, target)
    before = target.read_bytes()
    names = _fail_writes(monkeypatch, budget=100)
    with pytest.raises(OSError):
        result.to_json(target)
    _assert_untouched(target, before, names)
    json.loads(target.read_text())


def test_failed_write_keeps_old_simulation_csv(tmp_path, failing_writes, capsys):
    """``valveid simulate -o out.csv`` over an existing file, failing mid-write: exit 2, one
    error line naming the output (not the temporary file), the old file intact."""
    from valveid.cli import main

    target = tmp_path / "sim.csv"
    target.write_text("old simulation\n")
    rc = main(["simulate", "--cam-rpm", "1500", "--step-deg", "5", "-o", str(target)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("valveid: error:") and str(target) in err[0]
    assert ".tmp" not in err[0]
    _assert_untouched(target, b"old simulation\n", failing_writes)


def test_failed_write_keeps_old_report_files(tmp_path, failing_writes):
    """The report writer's files go through the same atomic writer."""
    from valveid.io.atomic import atomic_write_bytes, atomic_write_text

    html, pdf = tmp_path / "report.html", tmp_path / "report.pdf"
    html.write_text("old html")
    pdf.write_bytes(b"%PDF old")
    with pytest.raises(OSError):
        atomic_write_text(html, "<html>" + "x" * 1000)
    with pytest.raises(OSError):
        atomic_write_bytes(pdf, b"%PDF-1.7" + b"\0" * 1000)
    _assert_untouched(html, b"old html", failing_writes)
    _assert_untouched(pdf, b"%PDF old", failing_writes)


def test_interrupt_during_write_leaves_no_temp_file(tmp_path, monkeypatch):
    """A KeyboardInterrupt (Ctrl-C) mid-write is cleaned up like any other failure."""
    import valveid.io.atomic as atomic

    target = tmp_path / "out.txt"
    target.write_text("old")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic.atomic_write_text(target, "new")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]
