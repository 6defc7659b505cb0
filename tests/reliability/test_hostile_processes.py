"""Hostile situations that need real processes: FIFOs, endless devices, signals, two writers.

Each test runs ``python -m valveid`` in a subprocess the way a user meets the situation: a
named pipe (``mkfifo``) or ``/dev/zero`` given as an input (which used to hang or read until
memory ran out: every call here has a timeout), Ctrl-C (a real SIGINT) and SIGTERM in the
middle of ``fit``, ``sample`` and ``report``, two ``valveid sample`` runs on one posterior, and
a sampler killed with SIGKILL whose chain is then resumed by another process.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from valveid.identification import checkpoint
from valveid.io.file_lock import lock_path
from valveid.reporting.report import MANIFEST, report_is_complete

TIMEOUT_S = 120
REC = "records/rec_1600.csv"


def _env() -> dict[str, str]:
    return {**os.environ, "VALVEID_NO_PROGRESS": "1", "PYTHONUNBUFFERED": "1"}


_STARTED: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_process_left():
    """Kill what a test started and left running (a failed assertion midway)."""
    yield
    while _STARTED:
        proc = _STARTED.pop()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def _start(cwd: Path, *args: str) -> subprocess.Popen:
    """``valveid ARGS`` in ``cwd`` with Ctrl-C delivered as in a terminal (not ignored)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "valveid", *args],
        cwd=cwd,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    _STARTED.append(proc)
    return proc


def _valveid(cwd: Path, *args: str, preexec_fn=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "valveid", *args],
        cwd=cwd,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        preexec_fn=preexec_fn,
    )


def _one_error_line(result: subprocess.CompletedProcess | tuple, *needles: str) -> str:
    rc, err = (result.returncode, result.stderr) if hasattr(result, "stderr") else result
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("valveid: error:"), (rc, err)
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def fifo_ws(workspace: Path, tmp_path: Path) -> Path:
    """The workspace's files, a FIFO ``pipe`` and a valve-train file whose cam is the FIFO."""
    import shutil

    ws = tmp_path / "ws"
    shutil.copytree(workspace, ws)
    os.mkfifo(ws / "pipe")
    for name in ("pipe.csv", "pipe.json", "pipe.h5", "pipe.toml", "pipe.mf4"):
        (ws / name).symlink_to(ws / "pipe")
    text = (ws / "vt.toml").read_text().replace('lift_table = "lift.csv"', 'lift_table = "pipe"')
    (ws / "vt_pipe.toml").write_text(text)
    return ws


FIFO_CASES = [
    ("record", ["fit", "pipe.csv", "-o", "f.json"]),
    ("cam", ["kinematics", "--cam", "pipe.csv", "-o", "k.csv"]),
    ("valve-train file", ["kinematics", "--valvetrain", "pipe.toml", "-o", "k.csv"]),
    ("valve train's lift table", ["kinematics", "--valvetrain", "vt_pipe.toml", "-o", "k.csv"]),
    ("identification config", ["fit", REC, "--config", "pipe.toml", "-o", "f.json"]),
    ("fit result", ["sample", "pipe.json", "-o", "p.h5"]),
    ("posterior", ["summary", "pipe.h5"]),
    ("rig file", ["import", "pipe.mf4", "--map", "map.toml", "-o", "out"]),
    ("channel map", ["import", REC, "--map", "pipe.toml", "-o", "out"]),
]


@pytest.mark.parametrize("argv", [c[1] for c in FIFO_CASES], ids=[c[0] for c in FIFO_CASES])
def test_a_fifo_as_input_is_refused_without_hanging(fifo_ws, argv):
    _one_error_line(_valveid(fifo_ws, *argv), "FIFO")


def test_a_fifo_as_record_sidecar_is_refused(fifo_ws):
    os.mkfifo(fifo_ws / "records" / "rec_1600.csv.meta.toml")
    _one_error_line(_valveid(fifo_ws, "fit", REC, "-o", "f.json"), "meta.toml", "FIFO")


@pytest.mark.parametrize(
    "argv",
    [
        ["fit", "/dev/zero", "-o", "f.json"],
        ["kinematics", "--cam", "/dev/zero", "-o", "k.csv"],
        ["export", "/dev/zero", "--json", "o.json"],
        ["summary", "/dev/zero"],
        ["fit", REC, "--config", "/dev/zero", "-o", "f.json"],
    ],
    ids=["record", "cam", "fit result", "posterior", "config"],
)
def test_an_endless_device_as_input_is_refused_unread(fifo_ws, argv):
    _one_error_line(_valveid(fifo_ws, *argv), "/dev/zero", "character device")


# --------------------------------------------------------------------------------------------
# signals
# --------------------------------------------------------------------------------------------


#: The quick fit's record: a name matplotlib would read as mathtext, which used to break
#: ``report`` (every signal test below carries it through fit, sample and report).
MATHTEXT_RECORD = r"$\frac{$.csv"


@pytest.fixture(scope="module")
def quick_fit(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fit of alpha and beta to one small synthetic record (named :data:`MATHTEXT_RECORD`):
    a chain whose steps are quick."""
    d = tmp_path_factory.mktemp("signals")
    sim = _valveid(
        d,
        "simulate",
        "--cam-rpm",
        "1500",
        "--record",
        MATHTEXT_RECORD,
        "--noise-mm",
        "0.003",
        "--seed",
        "1",
        "--step-deg",
        "2",
        "-o",
        "sim.csv",
    )
    assert sim.returncode == 0, sim.stderr
    fit = _valveid(
        d,
        "fit",
        MATHTEXT_RECORD,
        "--free",
        "alpha,beta",
        "--starts",
        "2",
        "--no-profile",
        "-o",
        "fit.json",
    )
    assert fit.returncode == 0, fit.stderr
    return d / "fit.json"


def _sample_args(fit: Path, out: Path, *extra: str) -> list[str]:
    return [
        "sample",
        str(fit),
        "-o",
        str(out),
        "--walkers",
        "4",
        "--max-steps",
        "100000",
        "--check-every",
        "10",
        "--seed",
        "3",
        *extra,
    ]


def _wait_for_steps(proc: subprocess.Popen, path: Path, steps: int) -> int:
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        try:
            now = checkpoint.iteration(path)
        except Exception:  # noqa: BLE001  (not written yet, or mid-step)
            now = 0
        if now >= steps:
            return now
        time.sleep(0.05)
    raise AssertionError(f"{path} did not reach {steps} steps")


@pytest.mark.parametrize(
    ("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["ctrl-c", "sigterm"]
)
def test_a_signal_during_sample_gives_one_line_and_the_chain_resumes(
    quick_fit, tmp_path, signum, status
):
    out = tmp_path / "post.h5"
    proc = _start(tmp_path, *_sample_args(quick_fit, out))
    _wait_for_steps(proc, out, 15)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=TIMEOUT_S)
    lines = err.strip().splitlines()
    assert proc.returncode == status, err
    assert len(lines) == 1 and lines[0].startswith("valveid: interrupted"), err
    assert "--resume" in lines[0]
    stopped = checkpoint.iteration(out)
    assert stopped >= 15
    resumed = _valveid(
        tmp_path, *_sample_args(quick_fit, out, "--resume", "--max-steps", str(stopped + 10))
    )
    assert resumed.returncode == 0, resumed.stderr
    assert checkpoint.iteration(out) == stopped + 10
    assert not lock_path(out).exists()  # released, and its file removed


def test_ctrl_c_during_fit_gives_one_line_and_keeps_the_finished_starts(quick_fit, tmp_path):
    rec = quick_fit.parent / MATHTEXT_RECORD
    proc = _start(
        tmp_path,
        "fit",
        str(rec),
        "--free",
        "alpha,beta,c_cam",
        "--starts",
        "40",
        "--no-profile",
        "-o",
        "fit.json",
    )
    journal = tmp_path / "fit.json.starts.jsonl"
    deadline = time.monotonic() + TIMEOUT_S
    while not (journal.exists() and len(journal.read_text().splitlines()) >= 2):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=TIMEOUT_S)
    lines = err.strip().splitlines()
    assert proc.returncode == 130 and len(lines) == 1, err
    assert lines[0].startswith("valveid: interrupted") and "again" in lines[0]
    assert journal.exists() and not (tmp_path / "fit.json").exists()


@pytest.fixture(scope="module")
def quick_posterior(quick_fit: Path) -> Path:
    out = quick_fit.parent / "post.h5"
    done = _valveid(quick_fit.parent, *_sample_args(quick_fit, out, "--max-steps", "40"))
    assert done.returncode == 0, done.stderr
    return out


def _first_change(folder: Path, proc: subprocess.Popen) -> None:
    """Return as soon as an entry of ``folder`` appears, goes or changes (the first write)."""

    def listing() -> dict[str, tuple[int, int]]:
        out = {}
        for p in folder.iterdir():
            try:
                st = p.stat()
            except FileNotFoundError:  # renamed away while listed: a change
                return {}
            out[p.name] = (st.st_mtime_ns, st.st_size)
        return out

    before = listing()
    deadline = time.monotonic() + TIMEOUT_S
    while listing() == before:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.002)


def test_sigterm_at_the_reports_first_write_keeps_the_old_set_whole(quick_posterior, tmp_path):
    """SIGTERM the moment ``report`` starts writing into a folder holding a complete report:
    one line, exit 130 or 143, no temporary file, and the folder is either the old set or
    marked incomplete, never a new page beside an old PDF passed off as a set. The first,
    complete report is of a record named :data:`MATHTEXT_RECORD` (matplotlib used to fail on it
    as mathtext): its page shows the name as it is."""
    folder = tmp_path / "rep"
    first = _valveid(tmp_path, "report", str(quick_posterior), "--draws", "2", "-o", str(folder))
    assert first.returncode == 0, first.stderr
    assert MATHTEXT_RECORD in (folder / "report.html").read_text()
    old = {p.name: p.read_bytes() for p in folder.iterdir()}
    proc = _start(
        tmp_path, "report", str(quick_posterior), "--draws", "2", "--seed", "9", "-o", str(folder)
    )
    _first_change(folder, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=TIMEOUT_S)
    assert proc.returncode in (130, 143), err
    assert len(err.strip().splitlines()) == 1 and "interrupted" in err
    assert not [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]
    manifest = json.loads((folder / MANIFEST).read_text())
    now = {p.name: p.read_bytes() for p in folder.iterdir()}
    if manifest["complete"]:
        assert report_is_complete(folder) and now == old
    else:
        assert not report_is_complete(folder)


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (a pool's workers and resource tracker)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and _stat(int(entry.name))[1] == pid:
            out.append(int(entry.name))
    return out


def _stat(pid: int) -> tuple[str, int]:
    """State letter and parent of ``pid`` (``("", 0)`` if it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return "", 0
    return fields[0], int(fields[1])


@pytest.fixture(scope="module")
def two_groups(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of two groups (subfolders), each one small synthetic record."""
    d = tmp_path_factory.mktemp("fit_many_signals")
    sim = _valveid(
        d, "simulate", "--cam-rpm", "1500", "--step-deg", "2", "--record", "rec.csv", "-o", "s.csv"
    )
    assert sim.returncode == 0, sim.stderr
    for group in ("a", "b"):
        (d / "recs" / group).mkdir(parents=True)
        (d / "recs" / group / "rec.csv").write_bytes((d / "rec.csv").read_bytes())
    return d / "recs"


@pytest.mark.parametrize(
    ("signum", "status"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)], ids=["sigterm", "ctrl-c"]
)
def test_two_signals_to_the_group_stop_fit_many_and_its_workers(
    two_groups, tmp_path, signum, status
):
    """``timeout`` and supervisors signal the process, then its group: two signals 10 ms
    apart to every process of ``fit-many --workers 2`` while both workers fit. It used to
    print its line and hang for ever (the second signal broke the pool's shutdown, a worker
    took the pool's SIGTERM for a job's and stayed). Now: one line, 130 or 143 within
    seconds, no worker left, no temporary file."""
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "valveid", "fit-many", str(two_groups), "--workers", "2"]
        + ["--starts", "40", "--no-profile", "-o", str(out)],
        cwd=tmp_path,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as under `timeout`
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    _STARTED.append(proc)
    try:
        journals = [out / "a.json.starts.jsonl", out / "b.json.starts.jsonl"]
        deadline = time.monotonic() + TIMEOUT_S
        while not all(j.exists() for j in journals):  # both workers are in a job
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.05)
        children = _children(proc.pid)
        assert len(children) >= 2, children
        os.killpg(proc.pid, signum)
        time.sleep(0.01)
        os.killpg(proc.pid, signum)
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=30)
        assert time.monotonic() - t0 < 30
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # whatever is left of a failed run
    lines = err.strip().splitlines()
    assert proc.returncode == status, err
    assert len(lines) == 1 and lines[0].startswith("valveid: interrupted"), err
    deadline = time.monotonic() + 10  # the resource tracker ends once its parent has
    while [c for c in children if _stat(c)[0] not in ("", "Z")] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [c for c in children if _stat(c)[0] not in ("", "Z")], children
    assert not [p.name for p in out.iterdir() if p.name.endswith(".tmp")]


# --------------------------------------------------------------------------------------------
# two writers
# --------------------------------------------------------------------------------------------


def test_a_second_sampler_on_one_posterior_is_refused(quick_fit, tmp_path):
    out = tmp_path / "post.h5"
    first = _start(tmp_path, *_sample_args(quick_fit, out))
    _wait_for_steps(first, out, 5)
    second = _valveid(tmp_path, *_sample_args(quick_fit, out, "--resume"))
    line = _one_error_line(second, "post.h5")
    assert "another valveid process" in line and str(first.pid) in line
    first.send_signal(signal.SIGINT)
    first.communicate(timeout=TIMEOUT_S)
    assert first.returncode == 130


SLOW_SAMPLER = """
import sys, time
import numpy as np
from valveid.identification.mcmc import run_mcmc

class Slow:
    names = ["x", "y"]
    bounds = np.array([[-10.0, 10.0], [-10.0, 10.0]])
    def log_posterior(self, theta):
        time.sleep(0.01)
        return -0.5 * np.sum(theta**2, axis=1)

run_mcmc(Slow(), np.zeros(2), np.ones(2), path=sys.argv[1], walkers=4, max_steps=100000, rng=1)
"""


def test_run_mcmc_from_python_takes_the_same_lock(tmp_path):
    """The lock is the sampler's own, not the command line's: a second ``run_mcmc`` on a
    chain another process is writing is refused, by name, with that process's id."""
    import numpy as np

    from valveid.errors import InputFileError
    from valveid.identification.mcmc import run_mcmc

    path = tmp_path / "chain.h5"
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_SAMPLER, str(path)], env=_env(), stderr=subprocess.PIPE
    )
    _STARTED.append(proc)
    deadline = time.monotonic() + TIMEOUT_S
    while not (lock_path(path).exists() and path.exists()) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)

    class Normal:
        names = ["x", "y"]
        bounds = np.array([[-10.0, 10.0], [-10.0, 10.0]])

        def log_posterior(self, theta):
            return -0.5 * np.sum(theta**2, axis=1)

    with pytest.raises(InputFileError, match="another valveid process") as err:
        run_mcmc(Normal(), path=path, max_steps=10, resume=True)
    assert str(proc.pid) in str(err.value) and "chain.h5" in str(err.value)


def test_a_killed_sampler_leaves_no_lock_behind(quick_fit, tmp_path):
    out = tmp_path / "post.h5"
    first = _start(tmp_path, *_sample_args(quick_fit, out))
    _wait_for_steps(first, out, 12)
    first.kill()  # SIGKILL: no handler, no cleanup
    first.communicate(timeout=TIMEOUT_S)
    stopped = checkpoint.iteration(out)
    resumed = _valveid(
        tmp_path, *_sample_args(quick_fit, out, "--resume", "--max-steps", str(stopped + 5))
    )
    assert resumed.returncode == 0, resumed.stderr
    assert checkpoint.iteration(out) == stopped + 5


# --------------------------------------------------------------------------------------------
# a full disk
# --------------------------------------------------------------------------------------------

FULL_DISK_KB = 1024
LEFT_FREE_KB = 96


@pytest.fixture(scope="module")
def full_disk(tmp_path_factory: pytest.TempPathFactory):
    """A folder on a file system with little room left: a small tmpfs, filled, where the tests
    run as root and may mount one; else None (the tests then limit the file size instead)."""
    folder = tmp_path_factory.mktemp("full_disk")
    mounted = (
        os.geteuid() == 0
        and subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={FULL_DISK_KB}k", "tmpfs", str(folder)],
            capture_output=True,
        ).returncode
        == 0
    )
    if mounted:
        with open(folder / "filler", "wb") as f:
            f.write(b"\0" * ((FULL_DISK_KB - LEFT_FREE_KB) * 1024))
    try:
        yield folder if mounted else None
    finally:
        if mounted:
            subprocess.run(["umount", str(folder)], check=False)


def _run_limited(cwd: Path, limit_bytes: int, *args: str) -> subprocess.CompletedProcess:
    """``valveid ARGS`` whose files may not grow beyond ``limit_bytes`` (RLIMIT_FSIZE; the
    write then fails with EFBIG, as on a full disk)."""
    import resource

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return _valveid(cwd, *args, preexec_fn=limit)


FULL_DISK_CASES = [
    ("export --arviz", ["export", "posterior.h5", "--predictive-draws", "0", "--arviz"], "a.nc"),
    (
        "predict",
        [
            "predict",
            "posterior.h5",
            "--cam-rpm",
            "2000",
            "--draws",
            "2",
            "--step-deg",
            "0.05",
            "-o",
        ],
        "p.csv",
    ),
    ("kinematics", ["kinematics", "--step-deg", "0.05", "-o"], "k.csv"),
    ("simulate", ["simulate", "--cam-rpm", "1000", "--step-deg", "0.05", "-o"], "s.csv"),
]


@pytest.mark.parametrize(
    ("argv", "name"), [c[1:] for c in FULL_DISK_CASES], ids=[c[0] for c in FULL_DISK_CASES]
)
def test_a_full_disk_gives_one_line_and_leaves_no_temporary(workspace, full_disk, argv, name):
    if full_disk is not None:
        folder = full_disk
        out = folder / name
        out.write_bytes(b"old")  # an earlier output: kept as it was
        result = _valveid(workspace, *argv, str(out))
    else:
        folder = workspace.parent / "limited"
        folder.mkdir(exist_ok=True)
        out = folder / name
        out.write_bytes(b"old")
        if name.endswith(".nc"):
            pytest.skip("HDF5 under RLIMIT_FSIZE: needs a real full disk (a tmpfs, as root)")
        result = _run_limited(workspace, 64 * 1024, *argv, str(out))
    line = _one_error_line(result, str(out))
    assert "No space" in line or "too large" in line or "needs about" in line, line
    assert out.read_bytes() == b"old"
    assert not [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]


@pytest.fixture
def filling_disk(tmp_path: Path):
    """A 3 MiB tmpfs with 1.2 MiB left: a chain starts on it and fills it within steps (root
    only; skipped elsewhere)."""
    folder = tmp_path / "filling"
    folder.mkdir()
    if (
        os.geteuid() != 0
        or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=3072k", "tmpfs", str(folder)], capture_output=True
        ).returncode
    ):
        pytest.skip("needs root to mount a small tmpfs")
    with open(folder / "filler", "wb") as f:
        f.write(b"\0" * (1800 * 1024))
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=False)


def test_a_disk_that_fills_while_sampling_stops_the_chain_whole(quick_fit, full_disk, filling_disk):
    """``sample`` on a full disk is refused before it writes anything; on a disk that fills
    while it samples it stops before the HDF5 write that would fail (which used to end in a
    traceback and a segmentation fault): one line naming the chain, exit 2, no temporary file,
    the chain readable up to its last step; with room again, ``--resume`` continues it."""
    if full_disk is not None:
        out = full_disk / "post.h5"
        line = _one_error_line(_valveid(quick_fit.parent, *_sample_args(quick_fit, out)), "post.h5")
        assert "needs about" in line and not out.exists()
    out = filling_disk / "post.h5"
    result = _valveid(quick_fit.parent, *_sample_args(quick_fit, out))
    line = _one_error_line(result, "post.h5")
    assert "needs about" in line and "free" in line
    assert not [p.name for p in filling_disk.iterdir() if p.name.endswith(".tmp")]
    stopped = checkpoint.iteration(out)
    assert stopped > 0 and not lock_path(out).exists()
    (filling_disk / "filler").unlink()
    resumed = _valveid(
        quick_fit.parent,
        *_sample_args(quick_fit, out, "--resume", "--max-steps", str(stopped + 5)),
    )
    assert resumed.returncode == 0, resumed.stderr
    assert checkpoint.iteration(out) == stopped + 5
