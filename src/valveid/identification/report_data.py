"""Everything an identification report shows, computed from a posterior file.

The report writers in :mod:`valveid.reporting` only render; this module does the work: it
rebuilds the problem from the fit stored with the chain, re-simulates posterior draws at every
measured speed (bands, derived quantities) and over a speed sweep (no-follow margin), and
collects provenance. Records are shown corrected by the posterior-median sensor offset and
phase, so that they sit on the valve train's own model.

The report opens with a verdict: the identified parameters with their intervals and
identifiability (:attr:`ReportData.parameter_table`), the model's adequacy
(:attr:`ReportData.adequacy`), the coverage of held-out records (:attr:`ReportData.held_out`)
and the no-follow speed with its margin to a stated speed (:class:`NoFollowMargin`). The fields that
the identification does not compute yet are optional: ``None`` means "not assessed", and the
report says so.
"""

from __future__ import annotations

import hashlib
import os
import platform
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import valveid
from valveid import defaults, seeding
from valveid.errors import ParameterError
from valveid.identification import checkpoint
from valveid.identification import diagnostics as diag
from valveid.identification.criteria import selection_frame
from valveid.identification.identifiability import WEAK
from valveid.identification.posterior import Posterior
from valveid.identification.predict import (
    NoFollow,
    Prediction,
    drivers,
    posterior_sigmas,
    predict,
    predict_sweep,
    record_scatter,
)
from valveid.io.file_checks import display_name
from valveid.limits import COUNTS
from valveid.parameters import CAM_ERROR_NAMES, REGISTRY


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
class NoFollowMargin:
    """The no-follow (jump) camshaft speed over the posterior draws of the report's sweep, and
    its margin to a stated speed.

    Each draw's speed is a bisection bracket censored by the sweep
    (:class:`~valveid.identification.predict.NoFollow`): a draw that follows over the whole
    sweep is above it, one that jumps at its first speed below it; no draw is moved to a sweep
    end. The median is the middle of its bracket; the 90 % interval runs from the lower end of
    the 5 % quantile's bracket to the upper end of the 95 % one, and an end outside the sweep
    is None (censored), never a number.

    Attributes
    ----------
    speeds : NoFollow
        Each draw's bracket.
    reference_cam_rpm : float
        The stated camshaft speed that the margin is taken to.
    reference : str
        What that speed is, e.g. "the highest measured speed".
    rank_correlation : dict of str to float
        Per physical parameter, the Spearman rank correlation of its draws with the draws'
        no-follow speeds (:meth:`NoFollow.rank_correlations
        <valveid.identification.predict.NoFollow.rank_correlations>`): what the interval's
        spread follows.
    """

    speeds: NoFollow
    reference_cam_rpm: float
    reference: str
    rank_correlation: dict[str, float] = field(default_factory=dict)

    method = (
        "median: the middle of its bisection bracket; 90 % interval: from the lower end of the "
        "5 % quantile's bracket to the upper end of the 95 % one, draws outside the sweep "
        "counted as censored"
    )

    @property
    def _summary(self) -> dict:
        return self.speeds.summary(0.9)

    @property
    def draws(self) -> np.ndarray:
        """Each draw's speed, rev/min: the middle of its bracket, ``+inf`` above the sweep,
        ``-inf`` below it."""
        return self.speeds.speed

    @property
    def sweep_cam_rpm(self) -> tuple[float, float]:
        """Lowest and highest camshaft speed of the sweep."""
        return self.speeds.sweep_cam_rpm

    @property
    def resolution_rpm(self) -> float:
        """The bisection's resolution (included in the interval)."""
        return self.speeds.resolution_rpm

    @property
    def n_draws(self) -> int:
        """Draws in the sweep."""
        return int(self.speeds.lower.size)

    @property
    def n_above_sweep(self) -> int:
        """Draws that follow the cam up to the highest sweep speed."""
        return self.speeds.above

    @property
    def n_at_lowest_speed(self) -> int:
        """Draws that jump already at the lowest sweep speed."""
        return self.speeds.below

    @property
    def median(self) -> float | None:
        """Median no-follow speed; None where it lies outside the sweep."""
        return self._summary["median"]

    @property
    def q05(self) -> float | None:
        """Lower end of the 90 % interval; None where it lies below the sweep."""
        return self._summary["lower"]

    @property
    def q95(self) -> float | None:
        """Upper end of the 90 % interval; None where it lies above the sweep."""
        return self._summary["upper"]

    @property
    def median_above_sweep(self) -> bool:
        """Whether more than half of the draws follow over the whole sweep."""
        return self.median is None and bool(np.isinf(self.speeds.quantile(0.5)[1]))

    @property
    def margin(self) -> tuple[float | None, float | None, float | None]:
        """Median and 90 % interval of the no-follow speed minus the reference speed, rev/min;
        None for an end outside the sweep."""
        ref = self.reference_cam_rpm
        return tuple(None if v is None else v - ref for v in (self.median, self.q05, self.q95))

    def to_dict(self) -> dict:
        """The summary as ``summary.json`` holds it."""
        margin = self.margin
        return {
            **self._summary,
            "q05": self.q05,
            "q95": self.q95,
            "method": self.method,
            "above_sweep": self.n_above_sweep,
            "below_sweep": self.n_at_lowest_speed,
            "reference_cam_rpm": self.reference_cam_rpm,
            "reference": self.reference,
            "margin_rpm": dict(zip(("median", "q05", "q95"), margin, strict=True)),
            "rank_correlation": dict(self.rank_correlation),
        }

    def drivers(self) -> list[tuple[str, float]]:
        """What the interval's spread follows (:func:`~valveid.identification.predict.drivers`
        of :attr:`rank_correlation` over the report's draws), the strongest first."""
        return drivers(self.rank_correlation, self.n_draws)


@dataclass(frozen=True)
class ChannelAdequacy:
    """Whether the model fits one channel of one record: residuals against the noise.

    Attributes
    ----------
    record : str
        The record's label (its file name).
    cam_rpm : float
        Its camshaft speed, rev/min.
    channel : str
        The channel, e.g. ``"tappet_disp_mm"``.
    residual_rms : float
        RMS of the residuals, in the channel's unit.
    noise : float or None
        An independent estimate of the channel's noise in the same unit (None: none).
    noise_source : str
        Where that estimate comes from, e.g. "base circle" or "cycle-to-cycle spread".
    adequate : bool
        The diagnostics' verdict.
    misfit : str
        Where the model misfits (cam-angle range, what the residuals show); empty when adequate.
    """

    record: str
    cam_rpm: float
    channel: str
    residual_rms: float
    noise: float | None
    noise_source: str
    adequate: bool
    misfit: str = ""


@dataclass(frozen=True)
class HeldOutCoverage:
    """How well a record left out of the fit falls inside the predictive band.

    Attributes
    ----------
    record : str
        The held-out record's label (its file name).
    cam_rpm : float
        Its camshaft speed, rev/min.
    level : float
        Nominal level of the band, e.g. 0.9.
    coverage : float
        Fraction of the record's points inside the band.
    channel : str or None
        The channel; None: all channels together.
    """

    record: str
    cam_rpm: float
    level: float
    coverage: float
    channel: str | None = None


#: A candidate that the selection rule cannot tell from the selected one, whose least-squares
#: estimate of an identified parameter lies this many posterior standard deviations or more from
#: the selected model's, makes the model choice a warning: the intervals leave that spread out.
MODEL_CHOICE_SD = 1.0


@dataclass(frozen=True)
class TiedCandidate:
    """A candidate model that the selection rule could not tell from the selected one.

    Attributes
    ----------
    candidate : str
        Its name (``"spring.masses=4, cam_error=7"``).
    held_out_diff, held_out_diff_se : float or None
        How far its summed held-out log predictive density lies behind the selected one's,
        and the standard error of that difference; None without held-out speeds.
    delta_bic : float
        Its BIC minus the selected one's.
    shift_sd : dict of str to float
        Per identified physical parameter: its least-squares estimate minus the selected
        model's, in posterior standard deviations of the selected model.
    """

    candidate: str
    held_out_diff: float | None
    held_out_diff_se: float | None
    delta_bic: float
    shift_sd: dict[str, float]


@dataclass(frozen=True)
class ModelChoice:
    """Which candidate model was selected, by what rule, and the candidates the rule could not
    tell from it (:class:`TiedCandidate`)."""

    selected: str
    rule: str
    candidates: int
    tied: tuple[TiedCandidate, ...]

    @property
    def matters(self) -> bool:
        """Whether a tied candidate moves an identified parameter by :data:`MODEL_CHOICE_SD`
        posterior sd or more."""
        return any(abs(v) >= MODEL_CHOICE_SD for t in self.tied for v in t.shift_sd.values())


def model_choice(
    selection: Mapping[str, Any], parameter_table: pd.DataFrame, summary: Mapping[str, Any]
) -> ModelChoice | None:
    """The model choice of ``fit.json``'s ``assessment.model_selection``, each tied candidate's
    estimates compared with the selected one's on the physical parameters the fit identifies
    (or all of them where it did not assess identifiability), in posterior standard
    deviations. None where no candidate was selected, or the table does not say which are
    tied (a fit of an earlier version)."""
    rows = selection.get("candidates") or []
    chosen = next((r for r in rows if r.get("selected")), None)
    if chosen is None or not all("tied" in r for r in rows):
        return None
    table = parameter_table.set_index("parameter")
    names = [
        n
        for n in table.index
        if not table.at[n, "nuisance"] and table.at[n, "identifiability"] not in WEAK
    ]
    mine = chosen.get("estimates") or {}
    tied = []
    for row in rows:
        if not row.get("tied"):
            continue
        theirs = row.get("estimates") or {}
        shift = {}
        for n in names:
            sd = summary["parameters"][n]["std"]
            if n in theirs and n in mine and sd and sd > 0.0:
                shift[n] = (float(theirs[n]) - float(mine[n])) / float(sd)
        diff, se = row.get("held_out_diff"), row.get("held_out_diff_se")
        tied.append(
            TiedCandidate(
                row["candidate"],
                None if diff is None else float(diff),
                None if se is None else float(se),
                float(row["bic"]) - float(chosen["bic"]),
                shift,
            )
        )
    return ModelChoice(chosen["candidate"], str(selection.get("rule", "")), len(rows), tuple(tied))


@dataclass(frozen=True)
class ReportData:
    """Computed content of an identification report.

    ``adequacy``, ``held_out`` and ``model_selection`` are optional: ``None`` means the
    identification did not assess them, and the report says "not assessed".

    Attributes
    ----------
    parameter_table : pandas.DataFrame
        Per free parameter: least-squares value and standard error, posterior median and 90 %
        interval (``q05``, ``q95``), prior, identifiability verdict, ESS and R-hat.
    no_follow : NoFollowMargin
        The no-follow speed over the sweep's draws, with its margin to a stated speed.
    adequacy : tuple of ChannelAdequacy, optional
        Per record and channel; None: not assessed.
    held_out : tuple of HeldOutCoverage, optional
        Per held-out record (and channel); None: no record was held out.
    model_selection : pandas.DataFrame, optional
        One row per candidate model (name, criteria, whether chosen); None: one model fitted.
    model_choice : ModelChoice, optional
        The selected candidate and those the rule could not tell from it; None: one model
        fitted.
    """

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
    no_follow: NoFollowMargin
    parameter_table: pd.DataFrame
    diagnostics_table: pd.DataFrame
    provenance: dict = field(default_factory=dict)
    synthetic: bool = True
    adequacy: tuple[ChannelAdequacy, ...] | None = None
    held_out: tuple[HeldOutCoverage, ...] | None = None
    model_selection: pd.DataFrame | None = None
    model_choice: ModelChoice | None = None


def _relative(path: str | Path, base: Path) -> str:
    """``path`` relative to ``base`` (the posterior's folder), for provenance that travels, as
    text that can be shown (:func:`~valveid.io.file_checks.display_name`)."""
    return display_name(os.path.relpath(Path(path).resolve(), base))


def _shown(value: Any) -> Any:
    """A fit document (or part of it) with every string made displayable: file names in it
    that were not UTF-8 (:func:`~valveid.io.file_checks.display_name`) would stop the figures,
    the HTML and the PDF."""
    if isinstance(value, str):
        return display_name(value)
    if isinstance(value, Mapping):
        return {_shown(k): _shown(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_shown(v) for v in value)
    return value


def _sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _prior_text(prior: dict | None, bounds) -> str:
    if not prior or prior.get("dist", "uniform") == "uniform":
        return f"uniform [{bounds[0]:.4g}, {bounds[1]:.4g}]"
    args = ", ".join(f"{k}={v:.4g}" for k, v in prior.items() if k != "dist")
    return f"{prior['dist']}({args}) in [{bounds[0]:.4g}, {bounds[1]:.4g}]"


def _nuisance_unit(name: str) -> str:
    """Unit of a nuisance term: phases in cam degrees, offsets in their channel's unit."""
    if name.startswith("phase"):
        return "deg"
    for suffix, unit in (("_mm", "mm"), ("_m_s", "m/s")):
        if suffix + "_" in name or name.endswith(suffix):
            return unit
    return "1"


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
                "unit": REGISTRY[name].unit if name in REGISTRY else _nuisance_unit(name),
                "nuisance": name not in REGISTRY or name in CAM_ERROR_NAMES,
                "least_squares": ls.get("value", np.nan),
                "stderr": ls.get("stderr", np.nan),
                "posterior_median": post["median"],
                "q05": post["q05"],
                "q95": post["q95"],
                "prior": _prior_text(
                    problem_dict.get("priors", {}).get(name), problem_dict["bounds"][name]
                ),
                "identifiability": verdict or "n/a",
                "profile_q05": _nan(post.get("profile_q05")),
                "profile_q95": _nan(post.get("profile_q95")),
                "box_limits": post.get("bound") or "",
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
    reference_cam_rpm: float | None = None,
    rng: int | np.random.Generator | None = defaults.SEED,
    progress: Callable[[str], None] | None = None,
    assessment: Mapping[str, Any] | None = None,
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
    reference_cam_rpm : float, optional
        The camshaft speed the no-follow margin is taken to (e.g. the rated speed); default the
        highest measured speed.
    rng : int, numpy.random.Generator or None
        Seed of the draw selection and of the with-noise bands (an int is recorded in the
        provenance).
    progress : callable, optional
        ``progress(text)`` after each long step.
    assessment : mapping, optional
        The fit's assessment (:func:`assessed`) when it holds more than the one stored with
        the chain: ``valveid identify`` adds the held-out records' coverage by the posterior
        after sampling.
    """
    low, high = COUNTS["draws"]
    for key, value in (("n_draws", n_draws), ("sweep_draws", sweep_draws)):
        if not low <= value <= high:
            raise ParameterError(f"{key} = {value}: expected {low} to {high} posterior draws")
    path = Path(posterior_path)
    post = Posterior.load(path)
    fit = _shown(post.fit_result().to_dict())
    problem = post.problem()
    names = list(post.names)
    rng, seed = seeding.generator(rng)
    draws = post.draws(min(n_draws, len(post.samples)), rng=rng)
    median = np.median(post.samples, axis=0)
    vt = problem.valvetrain
    fixed = dict(problem.fixed)
    speeds = sorted({float(r.cam_rpm) for r in problem.records})
    predictions = {}
    sigmas = posterior_sigmas(problem, draws, rng)
    for speed in speeds:
        scatter = record_scatter(problem, draws, speed, rng=rng, sigmas=sigmas)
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
        label = display_name(Path(rec.path).name) if rec.path else f"record {i}"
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
    resolution = defaults.RESOLUTION_RPM
    sweep, speeds_no_follow = predict_sweep(
        vt, names, draws[:sweep_draws], sweep_speeds_cam_rpm, fixed=fixed, resolution_rpm=resolution
    )
    if progress:
        progress("speed sweep")
    no_follow = NoFollowMargin(
        speeds_no_follow,
        speeds[-1] if reference_cam_rpm is None else reference_cam_rpm,
        "the highest measured speed" if reference_cam_rpm is None else "the stated speed",
        speeds_no_follow.rank_correlations(names, draws[:sweep_draws]),
    )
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
                "burn_in_fraction": post.burn_fraction,
            },
        },
        "draws": {"bands": int(len(draws)), "sweep": int(min(sweep_draws, len(draws)))},
    }
    synthetic = all(
        str(r.metadata.get("synthetic", "false")).lower() == "true" for r in problem.records
    )
    assessment = (fit.get("assessment") or {}) if assessment is None else _shown(assessment)
    table = _parameter_table(fit, summary, fit["problem"])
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
        parameter_table=table,
        diagnostics_table=diagnostics,
        provenance=provenance,
        synthetic=synthetic,
        model_choice=model_choice(assessment.get("model_selection") or {}, table, summary),
        **assessed(assessment),
    )


def _misfit_text(channel: Mapping[str, Any]) -> str:
    reasons = "; ".join(channel.get("reasons") or [])
    ranges = ", ".join(f"{a:.0f} to {b:.0f} deg" for a, b in channel.get("misfit_ranges_deg") or [])
    return "; ".join(t for t in (reasons, f"at {ranges}" if ranges else "") if t)


def assessed(assessment: Mapping[str, Any]) -> dict[str, Any]:
    """The report's ``adequacy``, ``held_out`` and ``model_selection`` from a fit's assessment
    (``fit.json``'s ``assessment``, as ``valveid identify`` writes it); those it lacks are left
    out (the report then says "not assessed").

    The held-out records are those of ``--holdout`` predicted from the posterior, else the
    leave-one-speed-out refits of the selected candidate (per speed and channel).
    """
    out: dict[str, Any] = {}
    if assessment.get("adequacy"):
        out["adequacy"] = tuple(
            ChannelAdequacy(
                record=c["record"],
                cam_rpm=float(c["cam_rpm"]),
                channel=c["channel"],
                residual_rms=float(c["residual_rms"]),
                noise=None if c.get("noise_estimate") is None else float(c["noise_estimate"]),
                noise_source=c.get("noise_source") or "",
                adequate=c.get("verdict") == "adequate",
                misfit=_misfit_text(c),
            )
            for c in assessment["adequacy"]["channels"]
        )
    posterior_held = assessment.get("held_out_posterior")
    if posterior_held:
        level = float(posterior_held["level"])
        out["held_out"] = tuple(
            HeldOutCoverage(r["record"], float(r["cam_rpm"]), level, float(v), channel)
            for r in posterior_held["records"]
            for channel, v in r.items()
            if channel not in ("record", "cam_rpm")
        )
    elif assessment.get("held_out"):
        out["held_out"] = tuple(
            HeldOutCoverage(
                ", ".join(h["records"]) + " (left out in turn)",
                float(h["cam_rpm"]),
                float(h["level"]),
                float(v),
                channel,
            )
            for h in assessment["held_out"]
            for channel, v in h["coverage_by_channel"].items()
        )
    if assessment.get("model_selection"):
        out["model_selection"] = selection_frame(assessment["model_selection"])
    return out
