"""Default settings of the library and the command line: one place for each.

The functions that use a setting take its default from here, the identification config file
(:mod:`valveid.identification.fit_file`) leaves out what it does not set, and ``valveid
--help`` shows these values (``%(default)s``). Plain constants, so that building the command
line does not import the solvers.
"""

from __future__ import annotations

#: Free parameters of a fit when neither the caller nor the config names them.
FREE = ("alpha", "beta", "c_cam", "c_tappet", "c_valve")
#: The same with the hydraulic lash adjuster (``[tappet] hla``), whose own physical parameters
#: replace the paper's blend coefficients.
FREE_HYDRAULIC = ("hla_air_fraction", "hla_clearance", "c_cam", "c_tappet", "c_valve")
#: Least-squares starts: the valve train's own values, then Latin-hypercube points.
STARTS = 8
#: Seed of a fit, a chain and the draws of a prediction when the user gives none on the command
#: line or in a config file (the library's algorithm functions take ``rng=None``: fresh entropy).
SEED = 0
#: Whether ``valveid fit`` and :func:`valveid.fit` compute profile likelihoods.
PROFILE = True

#: MCMC walkers of each ensemble of a new chain; ``None``: ``2 k + 2`` for ``k`` free
#: parameters (:func:`valveid.identification.mcmc.default_walkers`).
WALKERS: int | None = None
#: Independent MCMC ensembles of a new chain (R-hat compares them).
ENSEMBLES = 4
#: MCMC step limit of a chain (all sessions together); the chain stops earlier once converged.
MAX_STEPS = 20_000
#: Steps between two convergence checks (and snapshots of the checkpoint).
CHECK_EVERY = 50
#: Names of the MCMC proposal moves (:data:`valveid.identification.moves.MOVES`).
MOVE_NAMES = ("de", "stretch")
#: Proposal moves of a new chain.
MOVES = "de"

#: Posterior draws re-simulated by ``valveid predict`` and a posterior-predictive sweep (a 90 %
#: interval from 200 draws covers 0.90 +/- 0.02 of the predictive distribution).
PREDICT_DRAWS = 200
#: Folder that ``valveid demo`` writes into, relative to the current directory.
DEMO_OUTPUT = "valveid-demo"

#: Posterior draws re-simulated for the bands and derived quantities of a report.
REPORT_DRAWS = 200
#: Of those, the draws whose no-follow speed a report's sweep finds (each needs a bisection).
REPORT_SWEEP_DRAWS = 200
#: Posterior samples replicated for the posterior-predictive group of an ArviZ export.
PREDICTIVE_DRAWS = 400

#: Cam-angle step of simulated and predicted output tables, degrees.
OUTPUT_STEP_DEG = 0.5
#: Camshaft-speed resolution of a no-follow speed found by bisection, rev/min.
RESOLUTION_RPM = 10.0

#: ``valveid identify``: the candidate valve springs (lumped masses), the nuisance terms (one
#: rig: a phase and an offset per channel shared by the records), the selection rule and the
#: least-squares starts of each candidate.
IDENTIFY_SPRING_MASSES = (2, 4, 8)
IDENTIFY_NUISANCE = {"phase": True, "offset": True, "shared": True}
IDENTIFY_SELECT = "loso"
#: The likelihood's model discrepancy in ``valveid identify`` (``[models] discrepancy``):
#: ``"none"`` (white noise) or ``"gp"`` (a Matern-3/2 process per record and channel).
IDENTIFY_DISCREPANCY = "gp"
#: The cam-profile error terms ``valveid identify`` tries (``[models] cam_error``): ``"auto"``,
#: the harmonics a score test on the selected candidate's residuals proposes
#: (:mod:`valveid.identification.cam_error`), ``"none"``, or a tuple of harmonics.
IDENTIFY_CAM_ERROR = "auto"
IDENTIFY_STARTS = 2
