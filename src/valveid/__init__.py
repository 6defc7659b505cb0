"""valveid: identify the parameters of a finger-follower cam-valve train from rig records.

The forward model follows Kim, Jeon and Park (KSME Journal 4(1), 1990): cam lift table ->
cam shape (Eq. 7) -> kinematic contact search -> 6-DOF lumped dynamics. See the README and
docs/model.md.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_LAZY = {
    "Valvetrain": "valveid.valvetrain",
    "camshaft_rpm": "valveid.valvetrain",
    "TwoMassSpring": "valveid.dynamics.spring",
    "SimulationResult": "valveid.dynamics.simulate",
    "SolverSettings": "valveid.dynamics.simulate",
    "REGISTRY": "valveid.parameters",
    "ValveidError": "valveid.errors",
    "read_lift_table": "valveid.io.lift_table",
    "fit": "valveid.pipeline",
    "sample": "valveid.pipeline",
    "report": "valveid.pipeline",
    "FitResult": "valveid.identification.results",
    "Posterior": "valveid.identification.posterior",
    "Problem": "valveid.identification.problem",
    "read_record": "valveid.io.records",
    "write_record": "valveid.io.records",
}

__all__ = sorted([*_LAZY, "__version__"])


def __getattr__(name: str) -> Any:
    """Import public names on first use, so ``import valveid`` stays fast (no numba at import).

    ``__version__`` is the installed distribution's version (its metadata, written from
    ``pyproject.toml``: the one place the version is set).
    """
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("valveid")
        except PackageNotFoundError:  # a source tree on sys.path, never installed
            return "0+unknown"
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'valveid' has no attribute '{name}'")
