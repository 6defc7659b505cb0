"""Identification: the problem definition, least squares, identifiability, results.

``Problem`` (:mod:`.problem`) is the objective shared by least squares (:func:`fit`,
:mod:`.least_squares`) and MCMC (:mod:`.mcmc`); :class:`FitResult` (:mod:`.results`) is the
typed, JSON-serialisable outcome of a fit. Names are imported on first use so that
``import valveid.identification`` stays cheap.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_LAZY = {
    "Problem": "valveid.identification.problem",
    "DEFAULT_FREE": "valveid.identification.problem",
    "DEFAULT_FREE_HYDRAULIC": "valveid.identification.problem",
    "fit": "valveid.identification.least_squares",
    "estimate_noise": "valveid.identification.least_squares",
    "FitResult": "valveid.identification.results",
    "fisher_summary": "valveid.identification.identifiability",
    "verdicts": "valveid.identification.identifiability",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    """Import public names on first use."""
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'valveid.identification' has no attribute '{name}'")
