# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # valveid tutorial: from a lift table and rig records to an identification report
#
# This notebook walks through a valve-train engineer's day with valveid: the cam and the
# rocker kinematics, the dynamics at a few speeds, least squares and MCMC on rig records, a
# report, and finally importing a raw MDF4 rig file. All records used here are **synthetic**
# (bundled with the package in `valveid.datasets`, made by `datasets/make_datasets.py` with
# known truth). It is kept as a jupytext-paired
# script: edit this `.py` file; `jupytext --sync notebooks/tutorial.py` refreshes the notebook.
# The test suite runs it with small budgets (`VALVEID_TUTORIAL_QUICK=1`).

# %%
import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import valveid
from valveid import datasets
from valveid.identification.least_squares import minimize
from valveid.identification.problem import Problem

QUICK = os.environ.get("VALVEID_TUTORIAL_QUICK") == "1"
WORK = Path(tempfile.mkdtemp(prefix="valveid-tutorial-"))

# %% [markdown]
# ## 1. Cam and kinematics
# A lift table is a CSV of `cam_angle_deg` and flat-follower lift `cam_lift_mm`. The bundled
# `datasets.default_cam_table()` is the built-in cam; a valve train of your own is one TOML file
# (`valveid init -o my_train.toml`).

# %%
vt = valveid.Valvetrain.default().with_cam(datasets.default_cam_table())
kin = vt.kinematics()
ratio = kin["rocker_ratio"]
print(f"rocker ratio: {ratio.iloc[0]:.3f} on the base circle, {ratio.min():.3f}-{ratio.max():.3f}")
fig, ax = plt.subplots(2, 1, sharex=True)
ax[0].plot(kin["cam_angle_deg"], ratio)
ax[0].set_ylabel("rocker ratio [-]")
ax[1].plot(kin["cam_angle_deg"], kin["kinematic_valve_lift_mm"])
ax[1].set_ylabel("valve lift [mm]")
ax[1].set_xlabel("cam angle [deg]")

# %% [markdown]
# ## 2. Dynamics and the no-follow speed
# One settled revolution per speed; contacts carry compression only.

# %%
for speed in (1000.0, 3000.0):
    res = vt.simulate(cam_rpm=speed)
    print(
        f"{speed:.0f} camshaft rpm: seating velocity {res.events.seating_velocity_m_s:.3f} m/s,"
        f" bounces {res.events.bounce_count}, jump {bool(res.events.jump)}"
    )
sweep = vt.sweep(np.arange(3000.0, 4001.0, 500.0), resolution_rpm=50.0 if QUICK else 10.0)
print(f"no-follow speed: {sweep.no_follow_cam_rpm:.0f} camshaft rpm")

# %% [markdown]
# ## 3. Identification from records
# Records of valve lift and tappet displacement at several camshaft speeds are fitted jointly:
# multistart least squares first, then MCMC started at the optimum.

# %%
records = [valveid.read_record(p) for p in datasets.records("model_synthetic_B")]
if QUICK:
    records = records[1:3]
problem = Problem(records, vt, free=["alpha", "beta", "c_cam"])
result = minimize(problem, starts=2 if QUICK else 6, rng=1, profile=not QUICK)
print(result.to_pandas())
fit_path = WORK / "fit.json"
result.to_json(fit_path)

# %%
from valveid.identification.posterior import Posterior  # noqa: E402

post_path = WORK / "posterior.h5"
sampled = valveid.sample(
    fit_path,
    post_path,
    walkers=8 if QUICK else None,  # of each of 4 ensembles; default 2k + 2
    max_steps=60 if QUICK else 3000,
    check_every=30 if QUICK else 200,
    rng=1,
)
print(sampled.message)
posterior = Posterior.load(post_path)
print(
    posterior.summary()[["median", "q05", "q95", "profile_q05", "profile_q95", "ess_bulk", "rhat"]]
)

# %% [markdown]
# ## 4. Predictions at an unmeasured speed, and the report

# %%
from valveid.identification.predict import predict, record_scatter  # noqa: E402

draws = posterior.draws(min(8 if QUICK else 64, len(posterior.samples)), rng=2)
scatter = record_scatter(posterior.problem(), draws, 3200.0, rng=2)  # noise, new mounting
pred = predict(vt, posterior.names, draws, 3200.0, noise=scatter)
print(pred.derived_summary())
paths = valveid.report(
    post_path,
    WORK / "report",
    draws=6 if QUICK else 48,
    sweep_draws=3 if QUICK else 16,
    sweep_speeds_cam_rpm=np.array([3000.0, 3600.0]) if QUICK else None,
)
print("report:", paths["html"])

# %% [markdown]
# ## 5. Starting from a raw MDF4 rig file
# Rigs record time-sampled channels with an encoder or a once-per-revolution trigger. Here a
# small synthetic MDF4 file is written with asammdf (valve lift in micrometres and a trigger
# at the cam angle -180 deg), then `valveid.io.rig.import_rig_file` turns it into one record
# per speed step, resampled onto a uniform cam-angle grid, with the cycle-to-cycle spread as
# the noise estimate.

# %%
from asammdf import MDF, Signal  # noqa: E402

from valveid.io.rig import import_rig_file  # noqa: E402

speed, cycles, fs = 2000.0, 12, 50_000.0
t = np.arange(0.0, cycles * 60.0 / speed, 1.0 / fs)
angle = -180.0 + 6.0 * speed * t
truth = vt.simulate(cam_rpm=speed, step_deg=0.25).frame
lift_um = 1e3 * np.interp(
    np.mod(angle + 180.0, 360.0) - 180.0,
    truth["cam_angle_deg"],
    truth["valve_lift_mm"],
    period=360.0,
)
rng = np.random.default_rng(3)
trigger = (np.mod(angle + 180.0, 360.0) < 1.0).astype(np.uint8)
mdf = MDF(version="4.10")
mdf.append(
    [
        Signal(lift_um + rng.normal(0, 3.0, t.size), t, name="LVDT_valve", unit="um"),
        Signal(trigger, t, name="TDC_trigger", unit=""),
    ]
)
rig_file = WORK / "run.mf4"
mdf.save(str(rig_file), overwrite=True)
(WORK / "map.toml").write_text(
    'min_cycles = 5\n[channels.valve_lift_mm]\nname = "LVDT_valve"\nunit = "um"\n'
    '[angle]\nkind = "trigger"\nchannel = "TDC_trigger"\nencoder_on = "camshaft"\n'
    "angle_at_index_deg = -180.0\n"
)
written = import_rig_file(rig_file, WORK / "map.toml", WORK / "imported")
rec = valveid.read_record(written[0])
print(
    f"{written[0].name}: {rec.cam_rpm:.1f} camshaft rpm, {rec.cam_angle_deg.size} angles; "
    f"noise estimate {rec.metadata.get('noise_valve_lift_mm')} mm"
)
