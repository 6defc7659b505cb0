"""The workflow layer: an identification from records to a report, each step from files.

:func:`fit` (records -> least-squares result), :func:`sample` (fit result -> MCMC checkpoint),
:func:`report` (posterior -> HTML and PDF report), :func:`export_arviz` (posterior -> ArviZ
netCDF with its posterior predictive), :func:`identify` (records -> candidate models compared,
the best sampled and reported) and :func:`run_demo` (identify on the bundled dataset) string
the stages together; ``valveid fit``, ``sample``, ``report``, ``export``, ``identify`` and
``demo`` call them. Each step writes its result to a file (atomically) so that the next step, or a
rerun after an interruption, starts from it, and each merges the identification config file
with explicit options in one place (:func:`valveid.identification.fit_file.resolve`).

This layer sits above :mod:`valveid.identification` and :mod:`valveid.reporting`; no stage
imports it.
"""

from __future__ import annotations

from valveid.pipeline.demo import run_demo
from valveid.pipeline.identify import identify
from valveid.pipeline.steps import build_problem, export_arviz, fit, report, sample

__all__ = ["build_problem", "export_arviz", "fit", "identify", "report", "run_demo", "sample"]
