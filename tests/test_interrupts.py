"""The command line's signal handling (:mod:`valveid.interrupts`) as the pool workers use it."""

from __future__ import annotations

import signal
import threading

import pytest

from valveid.errors import Terminated
from valveid.interrupts import absorbed, deferred, handle_signals


def _worker_job() -> None:
    """A job as ``scaleout.executor`` runs one in a worker thread: inside ``handle_signals``."""
    with handle_signals():
        pass


def test_a_job_in_another_thread_leaves_the_main_threads_pending_signal_alone():
    """A SIGTERM noted inside the main thread's deferred block is raised when the block ends,
    also when a job in a worker thread has finished meanwhile."""
    with handle_signals():
        with pytest.raises(Terminated):
            with deferred():
                signal.raise_signal(signal.SIGTERM)
                job = threading.Thread(target=_worker_job)
                job.start()
                job.join()


def test_terminated_travels_between_processes_by_its_signal():
    """A pool worker's job stopped by SIGTERM returns Terminated to the parent through pickle;
    rebuilt from its message (the default) it raised inside the pool, which then counted
    itself broken."""
    import pickle

    back = pickle.loads(pickle.dumps(Terminated(signal.SIGTERM)))
    assert type(back) is Terminated and back.signal_number == signal.SIGTERM
    assert str(back) == str(Terminated(signal.SIGTERM))


@pytest.mark.parametrize("block", [handle_signals, absorbed], ids=["handle_signals", "absorbed"])
def test_a_handler_set_outside_python_is_left_alone(monkeypatch, block):
    """``signal.getsignal`` gives None for a handler that C code installed: neither block
    replaces it (handle_signals did, then failed to put None back when the block ended), and
    the other signals are handled and restored as usual."""
    real = signal.getsignal
    monkeypatch.setattr(signal, "getsignal", lambda s: None if s == signal.SIGHUP else real(s))
    before = {s: real(s) for s in (signal.SIGHUP, signal.SIGTERM)}
    with block():
        seen = {s: real(s) for s in before}
    assert seen[signal.SIGHUP] is before[signal.SIGHUP]
    assert seen[signal.SIGTERM] is not before[signal.SIGTERM]
    assert {s: real(s) for s in before} == before
