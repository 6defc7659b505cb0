"""Identification: the problem definition, least squares, identifiability, MCMC, predictions.

``Problem`` (:mod:`.problem`) is the objective shared by least squares (:func:`minimize`,
:mod:`.least_squares`) and MCMC (:func:`run_mcmc`, :mod:`.mcmc`, storing its chain through
:mod:`.checkpoint`); :class:`FitResult` (:mod:`.results`) is the typed, JSON-serialisable
outcome of a fit and :class:`Posterior` (:mod:`.posterior`) the chain read back;
:mod:`.predict` re-simulates posterior draws; :class:`NoiseModel` (:mod:`.likelihood`) is the
noise of every record and channel. Names are imported on first use so that
``import valveid.identification`` stays cheap. The workflow from record files to a report is
:mod:`valveid.pipeline`.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_LAZY = {
    "Problem": "valveid.identification.problem",
    "minimize": "valveid.identification.least_squares",
    "NoiseModel": "valveid.identification.likelihood",
    "FitResult": "valveid.identification.results",
    "run_mcmc": "valveid.identification.mcmc",
    "Posterior": "valveid.identification.posterior",
    "Scales": "valveid.identification.scales",
    "fisher_summary": "valveid.identification.identifiability",
    "verdicts": "valveid.identification.identifiability",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    """Import public names on first use."""
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'valveid.identification' has no attribute '{name}'")
