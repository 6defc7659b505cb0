"""Scale-out of fits and posterior-predictive sweeps over local processes or a Dask cluster.

Many independent jobs (one fit per engine or cylinder, one sweep per posterior, or chunks of
one sweep's draws) are run through a ``concurrent.futures``-style executor
(:func:`make_executor`): a local process pool by default, a local Dask cluster, or an existing
Dask scheduler. Jobs take only paths and plain values, so each worker builds its own valve
train and problem, and every job's seed is derived from the base seed and the job's *name*
(:func:`job_seed`), so results do not depend on the executor, the number of workers or the
order of the jobs. See ``docs/scale-out.md``.
"""

from __future__ import annotations

from valveid.scaleout.executor import EXECUTOR_KINDS, Executor, make_executor
from valveid.scaleout.grouping import group_records
from valveid.scaleout.jobs import (
    GroupFit,
    SweepPrediction,
    fit_many,
    job_seed,
    predict_sweep_many,
)

__all__ = [
    "EXECUTOR_KINDS",
    "Executor",
    "GroupFit",
    "SweepPrediction",
    "fit_many",
    "group_records",
    "job_seed",
    "make_executor",
    "predict_sweep_many",
]
