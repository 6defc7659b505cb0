"""The sections of an identification report, each built from computed report data.

One function per section, in the order the report shows them (:data:`SECTION_IDS`); each
returns a :class:`~valveid.reporting.document.Section` of paragraphs, tables and figures and
computes nothing new: every number comes from
:class:`~valveid.identification.report_data.ReportData`.
"""

from __future__ import annotations

import json

import pandas as pd

from valveid.identification.report_data import ReportData
from valveid.parameters import CAM_ERROR_NAMES
from valveid.reporting import figures
from valveid.reporting.document import Figure, Section, Table
from valveid.reporting.tables import grouped
from valveid.reporting.verdict import no_follow_text, parameter_frame

#: Samples drawn in a corner plot at most: every k-th of the chain's kept samples, which are
#: correlated over tens of steps, so the thinned set shows the same posterior.
CORNER_SAMPLES = 10_000

SECTION_IDS = (
    "summary",
    "records",
    "residuals",
    "adequacy",
    "parameters",
    "correlation",
    "convergence",
    "kinematics",
    "derived",
    "sweep",
    "provenance",
)


def _label(name: str, unit: str) -> str:
    return name if unit in ("1", "") else f"{name} [{unit}]"


def summary(data: ReportData) -> Section:
    fit, post, draws = data.fit, data.summary, data.provenance["draws"]
    paras = [
        f"{len(data.records)} records at camshaft speeds "
        f"{', '.join(f'{r.cam_rpm:.0f}' for r in data.records)} rpm were fitted jointly; free "
        f"parameters: {', '.join(data.names)}.",
        f"Least squares: {fit.get('message', '')} (success: {fit.get('success')}); "
        f"chi-square {fit.get('chi_square', float('nan')):.4g} for {fit.get('ndata')} points, "
        f"AIC {fit.get('aic', float('nan')):.4g}, BIC {fit.get('bic', float('nan')):.4g}.",
        f"MCMC: {post.get('steps')} steps, converged: {post.get('converged')} "
        f"({data.provenance['mcmc']['message']}); mean acceptance "
        f"{post.get('acceptance', float('nan')):.2f}.",
        f"Predictions: {draws['bands']} posterior draws re-simulated at each measured speed "
        f"(bands and derived quantities), {draws['sweep']} of them over the speed sweep.",
    ]
    if data.synthetic:
        paras.insert(0, "SYNTHETIC DATA: every record in this report is synthetic, not measured.")
    return Section("summary", "Summary", paras)


def records_and_residuals(data: ReportData) -> tuple[Section, Section]:
    rec = Section(
        "records",
        "Records and fitted model",
        [
            "Records (corrected by the posterior-median probe offset and phase) with the "
            f"posterior-predictive model: median, 50 % and 90 % bands from "
            f"{data.provenance['draws']['bands']} draws."
        ],
    )
    res = Section(
        "residuals",
        "Residuals over cam angle",
        ["Record minus the model at the posterior median (offsets and phase included)."],
    )
    for i, view in enumerate(data.records):
        title = f"{view.label}: {view.cam_rpm:.0f} camshaft rpm ({2 * view.cam_rpm:.0f} engine rpm)"
        fit_fig = figures.record_fit(view.angle_deg, view.measured, view.bands, title)
        rec.figures.append(Figure(f"fig-record-{i}", f"record and model, {title}", fit_fig))
        res.figures.append(
            Figure(
                f"fig-residual-{i}",
                f"residuals, {title}",
                figures.residuals(view.angle_deg, view.residuals, title),
            )
        )
    rms = pd.DataFrame(data.fit.get("record_rms", []))
    if not rms.empty:
        channels = [c for c in rms.columns if c not in ("record", "path", "cam_rpm")]
        frame = pd.DataFrame(
            {
                "record": rms["path"],
                "camshaft rpm": rms["cam_rpm"],
                **{f"{c} RMS [µm]": 1e3 * rms[c] for c in channels if c.endswith("_mm")},
            }
        )
        res.tables.append(Table("table-rms", "residual RMS per record (least squares)", frame))
    return rec, res


def adequacy(data: ReportData) -> Section:
    sec = Section("adequacy", "Model adequacy and held-out records")
    if data.adequacy is None:
        sec.paragraphs.append(
            "Adequacy not assessed: the identification gives no diagnostics of the residuals "
            "against an independent noise estimate."
        )
    else:
        frame = pd.DataFrame(
            {
                "record": [a.record for a in data.adequacy],
                "camshaft rpm": [a.cam_rpm for a in data.adequacy],
                "channel": [a.channel for a in data.adequacy],
                "residual RMS": [a.residual_rms for a in data.adequacy],
                "noise": [a.noise for a in data.adequacy],
                "noise from": [a.noise_source for a in data.adequacy],
                "adequate": [a.adequate for a in data.adequacy],
                "misfit": [a.misfit for a in data.adequacy],
            }
        )
        sec.tables.append(Table("table-adequacy", "adequacy per record and channel", frame, 3))
    if data.held_out is None:
        sec.paragraphs.append("Held-out records: not assessed (every record was fitted).")
    else:
        frame = pd.DataFrame(
            {
                "record": [h.record for h in data.held_out],
                "camshaft rpm": [h.cam_rpm for h in data.held_out],
                "channel": [h.channel or "all" for h in data.held_out],
                "band level": [h.level for h in data.held_out],
                "coverage": [h.coverage for h in data.held_out],
            }
        )
        sec.tables.append(Table("table-held-out", "held-out records: band coverage", frame, 3))
    return sec


def parameters(data: ReportData) -> Section:
    fit = data.fit
    frame = parameter_frame(data.parameter_table, full=True)
    noise_model = fit.get("noise", {})
    noise = pd.DataFrame(noise_model.get("groups", []))
    eig = fit.get("fisher_eigenvalues", [])
    sec = Section(
        "parameters",
        "Parameters",
        [
            "Least-squares value and standard error, posterior median and 90 % credible "
            "interval beside the 90 % profile-likelihood interval, where the box limits the "
            "posterior, prior, and the identifiability verdict (Fisher information and "
            "profile likelihood). Noise: one sigma per record and channel "
            f"({noise_model.get('kind', 'white')} noise; least-squares estimates; MCMC "
            "integrates each estimated sigma out).",
            f"Fisher information eigenvalues: {', '.join(f'{e:.3g}' for e in eig)};"
            f" condition number {fit.get('condition_number', float('nan')):.3g}.",
        ],
        tables=[
            Table("table-parameters", "parameter table", frame),
            Table("table-noise", "noise sigma per record and channel (least squares)", noise),
        ],
    )
    if data.model_selection is not None:
        sec.tables.append(
            Table("table-model-selection", "model selection: candidates", data.model_selection)
        )
    return sec


def _short_label(name: str, unit: str, nuisance: bool) -> str:
    """An axis label: the name and unit; a nuisance term's name shortened
    (``offset_valve_lift_mm_shared`` -> ``valve lift offset``, ``phase_r1`` -> ``phase r1``,
    ``cam_error_sin_7`` -> ``cam error sin 7``)."""
    if name in CAM_ERROR_NAMES:
        name = name.replace("_", " ")
    elif nuisance:
        kind, _, rest = name.partition("_")
        channel, _, tag = rest.rpartition("_")
        for suffix in ("_mm", "_m_s"):
            channel = channel.removesuffix(suffix)
        where = "" if tag == "shared" else f" {tag}"
        name = f"{channel.replace('_', ' ')} {kind}{where}".strip()
    return _label(name, unit)


def correlation(data: ReportData) -> Section:
    fit, p = data.fit, data.parameter_table.set_index("parameter")
    sec = Section(
        "correlation",
        "Correlation and posterior",
        [
            "The corner plots show the posterior samples pairwise: the physical parameters, "
            "and the nuisance terms (probe offsets, encoder phase) apart; the correlation "
            "matrix has all of them."
        ],
        figures=[
            Figure(
                "fig-correlation",
                "correlation matrix of the least-squares estimate",
                figures.correlation(list(fit["parameters"]), fit["correlation"]),
            )
        ],
    )
    groups = (
        ("fig-corner", "physical parameters", [n for n in data.names if not p.loc[n, "nuisance"]]),
        ("fig-corner-nuisance", "nuisance terms", [n for n in data.names if p.loc[n, "nuisance"]]),
    )
    every = -(-len(data.samples) // CORNER_SAMPLES)
    shown = data.samples[::every]
    drawn = f"{len(data.samples)} samples" + (f", one in {every} drawn" if every > 1 else "")
    for fid, what, names in groups:
        if not names:
            continue
        cols = [data.names.index(n) for n in names]
        labels = [_short_label(n, p.loc[n, "unit"], p.loc[n, "nuisance"]) for n in names]
        sec.figures.append(
            Figure(
                fid,
                f"posterior corner plot of the {what} ({drawn}): pairwise "
                "marginals, the 5, 50 and 95 % quantiles dashed",
                figures.corner_plot(shown[:, cols], names, labels=labels),
            )
        )
    return sec


def convergence(data: ReportData) -> Section:
    mcmc = data.provenance["mcmc"]
    table = data.diagnostics_table.rename(
        columns={
            "rhat": "R-hat",
            "ess_bulk": "bulk ESS",
            "ess_tail": "tail ESS",
            "mcse_q05": "MCSE of the 5 % quantile",
            "tau": "autocorrelation time τ",
        }
    )
    rule = data.summary["criteria"]
    return Section(
        "convergence",
        "Convergence diagnostics",
        [
            f"Chain: {mcmc['ensembles']} independent ensembles of {mcmc['walkers']} walkers, "
            f"{mcmc['steps']} steps, burn-in {data.burn_in} (the first "
            f"{100 * mcmc['stopping_rule']['burn_in_fraction']:g} %), thinning "
            f"{mcmc['thin']}. Stopping rule: rank-normalised split R-hat across the ensembles "
            f"< {rule['rhat_max']:g}, bulk and tail effective sample sizes >= "
            f"{rule['ess_min']:g}, Monte Carlo standard error of every reported quantile <= "
            f"{rule['mcse_sd_max']:g} posterior sd (docs/statistics.md)."
        ],
        tables=[
            Table(
                "table-diagnostics",
                "R-hat, bulk and tail effective sample size, Monte Carlo standard error of the "
                "5 % quantile, emcee's autocorrelation time",
                table,
            )
        ],
        figures=[
            Figure(
                "fig-traces",
                "walker traces, one panel per parameter",
                figures.traces(data.chain, data.names, data.burn_in),
            )
        ],
    )


def kinematics(data: ReportData) -> Section:
    top = max(data.predictions)
    return Section(
        "kinematics",
        "Kinematics and contact forces",
        figures=[
            Figure(
                "fig-kinematics",
                "rocker ratio, lift and contact point",
                figures.kinematics(data.kinematics),
            ),
            Figure(
                "fig-forces",
                f"contact forces at {top:.0f} camshaft rpm, posterior bands",
                figures.forces(data.predictions[top].bands, top),
            ),
        ],
    )


def derived(data: ReportData) -> Section:
    derived = {s: p.derived for s, p in data.predictions.items()}
    rows = []
    for speed, pred in data.predictions.items():
        summary = pred.derived_summary()
        for quantity, row in summary.iterrows():
            rows.append(
                {
                    "camshaft rpm": speed,
                    "quantity": figures.DERIVED_LABELS.get(quantity, quantity),
                    "median": row["median"],
                    "5 %": row["q05"],
                    "95 %": row["q95"],
                }
            )
    n = data.provenance["draws"]["bands"]
    sec = Section(
        "derived",
        "Derived quantities with uncertainty",
        [
            f"Posterior-predictive distributions from {n} draws at each measured speed: one "
            "figure per quantity, one panel per speed on its own scale (median solid, 5 % and "
            "95 % dotted)."
        ],
        tables=[
            Table(
                "table-derived",
                "derived quantities: median and 90 % interval per camshaft speed",
                pd.DataFrame(rows),
                key_columns=2,
            )
        ],
    )
    for quantity in figures.DERIVED_SHOWN:
        label = figures.DERIVED_LABELS[quantity]
        sec.figures.append(
            Figure(
                f"fig-derived-{quantity}",
                f"{label}: posterior-predictive distribution at each camshaft speed ({n} draws)",
                figures.derived(derived, quantity),
            )
        )
    return sec


def sweep(data: ReportData) -> Section:
    t, nf = data.sweep, data.no_follow
    columns: dict[tuple[str, str], object] = {
        ("", "camshaft rpm"): t["cam_rpm"],
        ("", "engine rpm"): t["engine_rpm"],
        ("", "P(jump)"): t["jump_probability"],
        ("", "mean bounces"): t["bounce_count_mean"],
    }
    for quantity, label in (
        ("min_force_cam_lift_N", "min cam force during lift [N]"),
        ("seating_velocity_m_s", "seating velocity [m/s]"),
        ("peak_valve_lift_mm", "peak valve lift [mm]"),
    ):
        for tag, name in (("median", "median"), ("q05", "5 %"), ("q95", "95 %")):
            columns[(label, name)] = t[f"{quantity}_{tag}"]
    return Section(
        "sweep",
        "Speed sweep: no-follow margin",
        [
            "Minimum cam contact force during the lift event (the margin against jump) over "
            "camshaft speed, and the distribution of the no-follow speed over posterior draws.",
            "No-follow speed: " + no_follow_text(nf),
        ],
        tables=[Table("table-sweep", "posterior-predictive speed sweep", grouped(columns))],
        figures=[
            Figure(
                "fig-sweep",
                f"no-follow margin over camshaft speed, and the no-follow speed of "
                f"{nf.n_draws} draws (dashed: {nf.reference_cam_rpm:.0f} camshaft rpm, "
                f"{nf.reference})",
                figures.sweep_margin(
                    t,
                    nf.draws,
                    resolution_rpm=nf.resolution_rpm,
                    reference_cam_rpm=nf.reference_cam_rpm,
                    reference_label=nf.reference,
                ),
            )
        ],
    )


def provenance(data: ReportData) -> Section:
    rows = []
    for key, value in data.provenance.items():
        if key == "inputs_sha256":
            rows += [{"item": f"SHA-256 of {name}", "value": h} for name, h in value.items()]
        elif isinstance(value, dict):
            rows += [
                {"item": f"{key}: {k}", "value": json.dumps(v) if isinstance(v, dict) else v}
                for k, v in value.items()
            ]
        else:
            rows.append({"item": key, "value": value})
    frame = pd.DataFrame(rows).astype({"value": str})
    return Section(
        "provenance", "Provenance", tables=[Table("table-provenance", "provenance", frame)]
    )
