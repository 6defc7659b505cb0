"""The stated limits of every size a user controls: one place for each (base layer).

A file larger than its limit, or a count or step beyond its bound, is refused with a message
that names the file, key or option and the limit, before any memory is allocated for it. The
README's "What valveid guarantees" section lists these values, and a test checks that the two
agree. Plain constants, so that building the command line imports nothing heavy.
"""

from __future__ import annotations

MiB = 1 << 20
GiB = 1 << 30

# --- input files (valveid.io.file_checks) --------------------------------------------------

#: A valve-train file, an identification config, a channel map or a record's sidecar (TOML).
MAX_TOML_BYTES = 1 * MiB
#: A cam lift table (CSV).
MAX_LIFT_TABLE_BYTES = 16 * MiB
#: A record (CSV or Parquet).
MAX_RECORD_BYTES = 512 * MiB
#: A fit result (``fit.json``).
MAX_FIT_BYTES = 64 * MiB
#: A posterior (``posterior.h5``, the MCMC checkpoint).
MAX_POSTERIOR_BYTES = 16 * GiB
#: A rig file (MDF4, TDMS).
MAX_RIG_FILE_BYTES = 64 * GiB
#: The deepest nesting of arrays and objects in a JSON input.
MAX_JSON_DEPTH = 64

# --- sizes inside inputs and options -------------------------------------------------------

#: The largest lift of a cam lift table, mm (an engine cam lifts far less).
MAX_CAM_LIFT_MM = 100.0
#: Lumped masses of a valve spring (``[spring] masses``).
MAX_SPRING_MASSES = 64
#: The finest cam-angle step of an output table (``--step-deg``) or a rig import's grid
#: (``grid_step_deg``), degrees.
MIN_STEP_DEG = 0.01
#: The highest camshaft speed of a record, a simulation, a sweep or a held-out speed, rev/min
#: (twice that engine speed; an engine's camshaft turns far slower).
MAX_CAM_RPM = 20_000.0
#: Camshaft speeds of one sweep (``--cam-rpm START:STOP:STEP``, ``--sweep``).
MAX_SWEEP_SPEEDS = 2000
#: Posterior draws re-simulated by ``predict``, ``report`` and ``export --predictive-draws``.
MAX_DRAWS = 100_000
#: Least-squares starts of one fit (``--starts``).
MAX_STARTS = 10_000
#: MCMC walkers of a chain (``--walkers``), and its ensembles (``--ensembles``).
MAX_WALKERS = 10_000
#: MCMC steps of a chain, all sessions together (``--max-steps``).
MAX_CHAIN_STEPS = 10_000_000
#: Local worker processes or jobs of a scale-out (``--workers``, ``--dask-workers``,
#: ``--chunks``).
MAX_WORKERS = 1024

#: The accepted range of each count a user sets (option or config key, by the settings name):
#: ``(lowest, highest)``, both included.
COUNTS: dict[str, tuple[int, int]] = {
    "starts": (1, MAX_STARTS),
    "walkers": (2, MAX_WALKERS),
    "ensembles": (2, MAX_WALKERS),  # R-hat compares independent ensembles
    "max_steps": (1, MAX_CHAIN_STEPS),
    "check_every": (1, MAX_CHAIN_STEPS),
    "draws": (1, MAX_DRAWS),
    "predictive_draws": (0, MAX_DRAWS),
    "workers": (1, MAX_WORKERS),
    "chunks": (1, MAX_WORKERS),
    "spring_masses": (1, MAX_SPRING_MASSES),
}

#: Every limit by the name the README gives it, for the test that compares the two.
ALL: dict[str, int | float] = {
    name: value for name, value in dict(globals()).items() if name.startswith(("MAX_", "MIN_"))
}
