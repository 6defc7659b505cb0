"""The command line's signal handling (:mod:`valveid.interrupts`) as the pool workers use it."""

from __future__ import annotations

import signal
import threading

import pytest

from valveid.errors import Terminated
from valveid.interrupts import deferred, handle_signals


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
