"""Everything an identification report shows, computed from a posterior file.

The report writers in :mod:`valveid.reporting` only render; this module does the work: it
rebuilds the problem from the fit stored with the chain, re-simulates posterior draws at every
measured speed (bands, derived quantities) and over a speed sweep (no-follow margin), and
collects provenance. Records are shown corrected by the posterior-median sensor offset and
phase, so that they sit on the valve train's own model.
"""

from __future__ import annotations

import hashlib
import os
import platform
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

import valveid
from valveid import defaults, seeding
from valveid.identification import checkpoint
from valveid.identification import diagnostics as diag
from valveid.identification.posterior import Posterior
from valveid.identification.predict import (
    NoFollow,
    Prediction,
    predict,
    predict_sweep,
    record_scatter,
)
from valveid.parameters import REGISTRY


@dataclass(frozen=True)
class RecordView:
    """One record as the report shows it."""

    label: str
    cam_rpm: float
    angle_deg: np.ndarray
    measured: dict[str, np.ndarray]
    residuals: dict[str, np.ndarray]
    bands: pd.DataFrame


@dataclass(frozen=True)
class ReportData:
    """Computed content of an identification report."""

    title: str
    fit: dict
    summary: dict
    names: list[str]
    samples: np.ndarray
    chain: np.ndarray
    burn_in: int
    records: list[RecordView]
    kinematics: pd.DataFrame
    predictions: dict[float, Prediction]
    sweep: pd.DataFrame
    no_follow: NoFollow
    parameter_table: pd.DataFrame
    diagnostics_table: pd.DataFrame
    provenance: dict = field(default_factory=dict)
    synthetic: bool = True


def _relative(path: str | Path, base: Path) -> str:
    """``path`` relative to ``base`` (the posterior's folder), for provenance that travels."""
    return os.path.relpath(Path(path).resolve(), base)


def _sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _prior_text(prior: dict | None, bounds) -> str:
    if not prior or prior.get("dist", "uniform") == "uniform":
        return f"uniform [{bounds[0]:.4g}, {bounds[1]:.4g}]"
    args = ", ".join(f"{k}={v:.4g}" for k, v in prior.items() if k != "dist")
    return f"{prior['dist']}({args}) in [{bounds[0]:.4g}, {bounds[1]:.4g}]"


def _nan(v: float | None) -> float:
    return np.nan if v is None else float(v)


def _parameter_table(fit: dict, summary: dict, problem_dict: dict) -> pd.DataFrame:
    rows = []
    verdicts = fit.get("identifiability", {})
    for name, post in summary["parameters"].items():
        ls = fit["parameters"].get(name, {})
        verdict = verdicts.get(name)
        if isinstance(verdict, dict):
            verdict = verdict.get("verdict")
        rows.append(
            {
                "parameter": name,
                "unit": REGISTRY[name].unit if name in REGISTRY else "nuisance",
                "least_squares": ls.get("value", np.nan),
                "stderr": ls.get("stderr", np.nan),
                "posterior_median": post["median"],
                "q05": post["q05"],
                "q95": post["q95"],
                "profile_q05": _nan(post.get("profile_q05")),
                "profile_q95": _nan(post.get("profile_q95")),
                "box_limits": post.get("bound") or "",
                "prior": _prior_text(
                    problem_dict.get("priors", {}).get(name), problem_dict["bounds"][name]
                ),
                "identifiability": verdict or "n/a",
                "ess_bulk": _nan(post.get("ess_bulk")),
                "rhat": _nan(post.get("rhat")),
            }
        )
    return pd.DataFrame(rows)


def build_report_data(
    posterior_path: str | Path,
    *,
    n_draws: int = defaults.REPORT_DRAWS,
    sweep_speeds_cam_rpm: np.ndarray | None = None,
    sweep_draws: int = defaults.REPORT_SWEEP_DRAWS,
    rng: int | np.random.Generator | None = defaults.SEED,
    progress: Callable[[str], None] | None = None,
) -> ReportData:
    """Compute the content of the report for a posterior file.

    Parameters
    ----------
    posterior_path : path
        HDF5 file written by ``valveid sample``.
    n_draws : int
        Posterior draws re-simulated for the bands and derived quantities.
    sweep_speeds_cam_rpm : numpy.ndarray, optional
        Speed grid of the no-follow sweep; default from half the lowest measured speed to 1.4
        times the highest, in 250 rpm steps.
    sweep_draws : int
        Draws used for the sweep and the no-follow speed (each needs a bisection).
    rng : int, numpy.random.Generator or None
        Seed of the draw selection and of the with-noise bands (an int is recorded in the
        provenance).
    progress : callable, optional
        ``progress(text)`` after each long step.
    """
    path = Path(posterior_path)
    post = Posterior.load(path)
    fit = post.fit_result().to_dict()
    problem = post.problem()
    names = list(post.names)
    rng, seed = seeding.generator(rng)
    draws = post.draws(min(n_draws, len(post.samples)), rng=rng)
    median = np.median(post.samples, axis=0)
    vt = problem.valvetrain
    fixed = dict(problem.fixed)
    speeds = sorted({float(r.cam_rpm) for r in problem.records})
    predictions = {}
    for speed in speeds:
        scatter = record_scatter(problem, draws, speed, rng=rng)
        predictions[speed] = predict(vt, names, draws, speed, fixed=fixed, noise=scatter, rng=rng)
        if progress:
            progress(f"bands at {speed:.0f} camshaft rpm")
    resid = problem.raw_residuals(median)
    views = []
    for i, rec in enumerate(problem.records):
        cols = problem.nuisance_columns(i)
        phase = median[cols["phase"]] if "phase" in cols else 0.0
        measured = {
            ch: values - (median[cols[ch]] if ch in cols else 0.0)
            for ch, values in rec.channels.items()
        }
        label = Path(rec.path).name if rec.path else f"record {i}"
        views.append(
            RecordView(
                label,
                float(rec.cam_rpm),
                rec.cam_angle_deg + phase,
                measured,
                {ch: -r for ch, r in resid[i].items()},
                predictions[float(rec.cam_rpm)].bands,
            )
        )
    if sweep_speeds_cam_rpm is None:
        sweep_speeds_cam_rpm = np.arange(
            250.0 * np.floor(speeds[0] / 500.0), 1.4 * speeds[-1] + 1.0, 250.0
        )[1:]
    sweep, no_follow = predict_sweep(
        vt, names, draws[:sweep_draws], sweep_speeds_cam_rpm, fixed=fixed
    )
    if progress:
        progress("speed sweep")
    summary = post.to_dict()
    d = post.diagnostics
    diagnostics = pd.DataFrame(
        {
            "parameter": names,
            "rhat": d.rhat,
            "ess_bulk": d.ess_bulk,
            "ess_tail": d.ess_tail,
            "mcse_q05": d.mcse["q05"],
            "tau": d.tau,
        }
    )
    here = path.resolve().parent
    files = [r.path for r in problem.records if r.path]
    if vt.config.source != "default":
        files.append(vt.config.source)
    inputs = {_relative(f, here): _sha256(f) for f in [*files, path]}
    import numba
    import scipy

    provenance = {
        "valveid_version": valveid.__version__,
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "platform": platform.platform(),
        "inputs_sha256": inputs,
        "seeds": {"fit": fit.get("seed"), "mcmc": post.seed, "report": seed},
        "solver_settings": fit["problem"].get("settings"),
        "mcmc": {
            "walkers": post.walkers,
            "ensembles": post.ensembles,
            "steps": post.steps,
            "burn_in": post.burn_in,
            "thin": post.thin,
            "converged": post.converged,
            "message": post.message,
            "stopping_rule": {
                "rhat_max": diag.RHAT_MAX,
                "ess_bulk_and_tail_min": diag.ESS_MIN,
                "quantile_mcse_max_sd": diag.MCSE_SD,
                "burn_in_fraction": diag.BURN_FRACTION,
            },
        },
        "draws": {"bands": int(len(draws)), "sweep": int(min(sweep_draws, len(draws)))},
    }
    synthetic = all(
        str(r.metadata.get("synthetic", "false")).lower() == "true" for r in problem.records
    )
    return ReportData(
        title="valveid identification report",
        fit=fit,
        summary=summary,
        names=names,
        samples=post.samples,
        chain=checkpoint.read_chain(path)[0],
        burn_in=post.burn_in,
        records=views,
        kinematics=vt.kinematics(),
        predictions=predictions,
        sweep=sweep,
        no_follow=no_follow,
        parameter_table=_parameter_table(fit, summary, fit["problem"]),
        diagnostics_table=diagnostics,
        provenance=provenance,
        synthetic=synthetic,
    )
