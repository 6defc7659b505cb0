"""Shared fixtures: the default valve train is built once per test session.

The suite runs on one pytest-xdist worker per CPU, a test file at a time on one worker
(``--dist loadfile``, pyproject.toml). A session fixture is built once per worker that uses it,
so the folders whose files share an expensive one (:data:`ONE_WORKER`) go to one worker whole.

The tests of Ctrl-C and SIGTERM deliver real signals, to the test process and to the command
lines it starts, so the suite runs as from a terminal: :func:`pytest_configure` gives back the
default disposition of a SIGINT or SIGTERM that the process inherited as ignored (what a shell
without job control does to a background job's SIGINT, and ``valveid`` keeps on purpose).
"""

from __future__ import annotations

import signal

import pytest

from valveid.valvetrain import Valvetrain

#: Test folders run on one worker whole: ``tests/reporting`` shares the quick demo
#: (``tests/reporting/conftest.py``) between its files.
ONE_WORKER = ("tests/reporting/",)


def pytest_configure(config):
    """Signals inherited as ignored get their defaults back (the module docstring says why)."""
    defaults = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}
    for signum, handler in defaults.items():
        if signal.getsignal(signum) is signal.SIG_IGN:
            signal.signal(signum, handler)


@pytest.hookimpl(optionalhook=True, tryfirst=True)
def pytest_xdist_make_scheduler(config, log):
    """``--dist loadfile`` with the folders of :data:`ONE_WORKER` each one unit of work."""
    if config.getvalue("dist") != "loadfile":
        return None
    from xdist.scheduler import LoadFileScheduling

    class Scheduling(LoadFileScheduling):
        def _split_scope(self, nodeid: str) -> str:
            folder = next((f for f in ONE_WORKER if nodeid.startswith(f)), None)
            return folder or super()._split_scope(nodeid)

    return Scheduling(config, log)


@pytest.fixture(scope="session")
def default_vt() -> Valvetrain:
    """``Valvetrain.default()`` with its forward model (kinematics on the dynamics grid) built."""
    vt = Valvetrain.default()
    vt.forward_model  # noqa: B018  (build the cached kinematics and parameters once)
    return vt


@pytest.fixture(scope="session")
def hydraulic_vt() -> Valvetrain:
    """The default valve train with the hydraulic lash adjuster (``hla = "hydraulic"``)."""
    vt = Valvetrain.default().with_hla("hydraulic")
    vt.forward_model  # noqa: B018
    return vt
