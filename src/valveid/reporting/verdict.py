"""The verdict the report opens with: what was identified and how well, whether the model fits
the records, how it predicts records it was not fitted to, and the no-follow margin.

It renders computed report data (:class:`~valveid.identification.report_data.ReportData`) as
findings of one line each, with a status that the page marks:

* identified parameters: "good" when every physical parameter is identifiable;
* sampling: "good" when the chain converged;
* model adequacy, per record and channel: "good" when every channel is adequate; "not
  assessed" when the identification gives no diagnostics;
* model choice: "good" when no candidate that the selection rule cannot tell from the selected
  one moves an identified parameter's estimate by
  :data:`~valveid.identification.report_data.MODEL_CHOICE_SD` posterior sd or more; "not
  assessed" when the fit compares no candidates;
* held-out records: "good" when the coverage of every held-out record is within 10 points
  below the band's level or above it; "not assessed" when no record was held out;
* no-follow speed: "good" when the 5 % quantile of the margin to the stated speed is positive;
  the line names the parameters its spread follows over the draws, and says where the records
  hardly constrain them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import pandas as pd

from valveid.identification.diagnostics import ESS_MIN, RHAT_MAX
from valveid.identification.identifiability import WEAK
from valveid.identification.report_data import NoFollowMargin, ReportData
from valveid.reporting.document import Finding, Table, Verdict
from valveid.reporting.tables import grouped


def _join(names: list[str]) -> str:
    return ", ".join(names)


def _identified(table: pd.DataFrame) -> Finding:
    verdicts = table.set_index("parameter")["identifiability"]
    physical = table.loc[~table["nuisance"], "parameter"].tolist()
    if (verdicts == "n/a").all():
        return Finding(
            "Identified parameters",
            f"{_join(physical)}; identifiability was not assessed (no Fisher information or "
            "profiles in the fit).",
            "not assessed",
        )
    parts = []
    good = [n for n in verdicts.index if verdicts[n] == "identifiable"]
    if good:
        parts.append(f"identified: {_join(good)}")
    for what in WEAK:
        names = [n for n in verdicts.index if verdicts[n] == what]
        if names:
            parts.append(f"{what}: {_join(names)}")
    weak_physical = [n for n in physical if verdicts[n] in WEAK]
    text = "; ".join(parts) + "."
    if weak_physical:
        text += (
            " The records hardly constrain the weak ones: their intervals show the prior box "
            "more than the data."
        )
    return Finding("Identified parameters", text, "warning" if weak_physical else "good")


def _sampling(data: ReportData) -> Finding:
    mcmc = data.provenance["mcmc"]
    table = data.diagnostics_table.set_index("parameter")
    ess = table[["ess_bulk", "ess_tail"]].min(axis=1)
    head = (
        f"{'converged' if mcmc['converged'] else 'NOT converged'} after {mcmc['steps']} steps of "
        f"{mcmc['ensembles']} ensembles of {mcmc['walkers']} walkers"
    )
    if mcmc["converged"]:
        text = (
            f"{head} (R-hat at most {table['rhat'].max():.4g}, bulk and tail effective sample "
            f"size at least {ess.min():.0f})."
        )
        return Finding("Sampling", text, "good")
    rhat = table["rhat"].dropna()
    worst_rhat = (
        f"R-hat up to {rhat.max():.4g} ({rhat.idxmax()}; the stopping rule asks below {RHAT_MAX:g})"
        if len(rhat)
        else "no R-hat yet (too few kept steps)"
    )
    ess = ess.dropna()
    worst_ess = (
        f"effective sample size down to {ess.min():.0f} ({ess.idxmin()}; it asks {ESS_MIN:g})"
        if len(ess)
        else "no effective sample size yet"
    )
    text = (
        f"{head}: {worst_rhat}, {worst_ess}. Sample longer: valveid sample --resume with a "
        "larger --max-steps."
    )
    return Finding("Sampling", text, "warning")


def _not_assessed(label: str, why: str) -> Finding:
    return Finding(label, f"not assessed: {why}.", "not assessed")


def _adequacy(data: ReportData) -> Finding:
    if data.adequacy is None:
        return _not_assessed(
            "Model adequacy",
            "the identification gives no adequacy diagnostics (residuals against an "
            "independent noise estimate); the residuals are shown per record below",
        )
    bad = [a for a in data.adequacy if not a.adequate]
    if not bad:
        return Finding(
            "Model adequacy",
            f"the model fits all {len(data.adequacy)} record channels within their noise.",
            "good",
        )
    misfits = "; ".join(
        f"{a.record} ({a.cam_rpm:.0f} camshaft rpm) {a.channel}"
        + (f": {a.misfit}" if a.misfit else "")
        for a in bad
    )
    return Finding(
        "Model adequacy",
        f"misfit in {len(bad)} of {len(data.adequacy)} record channels: {misfits}.",
        "warning",
    )


def _held_out(data: ReportData) -> Finding:
    if data.held_out is None:
        return _not_assessed(
            "Held-out records",
            "every record was used in the fit, none was held out to test the predictions",
        )
    parts = [
        f"{h.record} ({h.cam_rpm:.0f} camshaft rpm{', ' + h.channel if h.channel else ''}): "
        f"{100 * h.coverage:.0f} % of points inside the {100 * h.level:.0f} % band"
        for h in data.held_out
    ]
    low = any(h.coverage < h.level - 0.10 for h in data.held_out)
    return Finding("Held-out records", "; ".join(parts) + ".", "warning" if low else "good")


_RULES = {"loso": "the best leave-one-speed-out score", "bic": "the lowest BIC"}


def _model_choice(data: ReportData) -> Finding:
    choice = data.model_choice
    if choice is None:
        return _not_assessed(
            "Model choice",
            "the fit compares no candidate models, or does not say which the rule could not "
            "tell apart (valveid identify compares them)",
        )
    head = (
        f"{choice.selected} selected from {choice.candidates} candidates "
        f"({_RULES.get(choice.rule, choice.rule)})."
    )
    if not choice.tied:
        return Finding("Model choice", f"{head} The rule tells every other one from it.", "good")
    parts = []
    for t in choice.tied:
        how = (
            f"{t.held_out_diff:.1f} ± {t.held_out_diff_se:.1f} behind in held-out log density"
            if t.held_out_diff is not None and t.held_out_diff_se is not None
            else f"BIC {t.delta_bic:+.1f}"
        )
        shifts = ", ".join(f"{n} {v:+.1f} sd" for n, v in t.shift_sd.items())
        parts.append(f"{t.candidate} ({how})" + (f": {shifts}" if shifts else ""))
    text = (
        f"{head} The records cannot tell it from {'; '.join(parts)} (least-squares estimates "
        "against the selected model's, in posterior sd)."
    )
    if choice.matters:
        text += " The intervals are the selected model's and leave this spread out."
    return Finding("Model choice", text, "warning" if choice.matters else "good")


def no_follow_text(nf: NoFollowMargin) -> str:
    """The no-follow speed, its interval and its margin to the stated speed, in one sentence
    or two; also the draws, the bisection's resolution and the draws outside the sweep."""
    ref = nf.reference_cam_rpm
    first, top = nf.sweep_cam_rpm
    where = f"{ref:.0f} camshaft rpm ({nf.reference})"
    if nf.median is None:
        side = f"above {top:.0f}" if nf.median_above_sweep else f"below {first:.0f}"
        return (
            f"{side} camshaft rpm for most draws: {nf.n_above_sweep} of {nf.n_draws} draws "
            f"follow the cam over the whole sweep, {nf.n_at_lowest_speed} jump already at its "
            f"lowest speed ({first:.0f} rpm); margin to {where} "
            + (f"more than {top - ref:+.0f} rpm." if nf.median_above_sweep else "negative.")
        )
    margin, m05, m95 = nf.margin
    lo = f"{nf.q05:.0f}" if nf.q05 is not None else f"below {first:.0f}"
    hi = f"{nf.q95:.0f}" if nf.q95 is not None else f"above {top:.0f}"
    m_lo = f"{m05:+.0f}" if m05 is not None else f"less than {first - ref:+.0f}"
    m_hi = f"{m95:+.0f}" if m95 is not None else f"more than {top - ref:+.0f}"
    text = (
        f"{nf.median:.0f} camshaft rpm ({2 * round(nf.median)} engine rpm), 90 % interval "
        f"{lo} to {hi} rpm; margin to {where}: {margin:+.0f} rpm ({100 * margin / ref:+.0f} %), "
        f"90 % interval {m_lo} to {m_hi} rpm. From {nf.n_draws} posterior draws, each bisected "
        f"to {nf.resolution_rpm:.0f} rpm (included in the interval)"
    )
    notes = []
    if nf.n_above_sweep:
        notes.append(
            f"{nf.n_above_sweep} of {nf.n_draws} draws follow the cam up to the top of the "
            f"sweep ({top:.0f} rpm)"
        )
    if nf.n_at_lowest_speed:
        notes.append(f"{nf.n_at_lowest_speed} jump already at its lowest speed ({first:.0f} rpm)")
    if notes:
        text += f"; {' and '.join(notes)}, counted as censored"
    return text + "."


def drivers_sentence(found: Sequence[tuple[str, float]], verdicts: Mapping[str, str]) -> str:
    """What the no-follow interval's spread follows (``found``: the parameters and their rank
    correlations, :func:`valveid.identification.predict.drivers`), and which of them the
    records hardly constrain (their identifiability ``verdicts``); empty when ``found`` is.

    Examples
    --------
    >>> drivers_sentence([("alpha", 0.41), ("c_cam", -0.35)], {"alpha": "identifiable"})
    'It follows alpha (rank correlation +0.41), c_cam (-0.35).'
    """
    if not found:
        return ""
    named = ", ".join(
        f"{n} ({'rank correlation ' if i == 0 else ''}{r:+.2f})" for i, (n, r) in enumerate(found)
    )
    weak = [n for n, _ in found if verdicts.get(n) in WEAK]
    if not weak:
        return f"It follows {named}."
    return (
        f"It follows {named}; the records hardly constrain {_join(weak)}: the interval leans "
        f"on {'its' if len(weak) == 1 else 'their'} prior box."
    )


def _drivers_text(nf: NoFollowMargin, table: pd.DataFrame) -> str:
    """:func:`drivers_sentence` of the report's draws, after a space; empty when no parameter's
    rank correlation reaches the threshold."""
    verdicts = table.set_index("parameter")["identifiability"].to_dict()
    sentence = drivers_sentence(nf.drivers(), verdicts)
    return f" {sentence}" if sentence else ""


def _no_follow(data: ReportData) -> Finding:
    nf = data.no_follow
    lowest = nf.speeds.quantile(0.05)[0]  # the 90 % interval's lower end; -inf below the sweep
    return Finding(
        "No-follow (jump) speed",
        no_follow_text(nf) + _drivers_text(nf, data.parameter_table),
        "good" if lowest > nf.reference_cam_rpm else "warning",
    )


def parameter_frame(table: pd.DataFrame, *, full: bool = False) -> pd.DataFrame:
    """The parameter table as shown: name, unit, posterior median and 90 % interval,
    identifiability; ``full`` adds the least-squares value and standard error, where the box
    limits the posterior, bulk ESS, R-hat, the 90 % profile-likelihood interval and the prior."""
    shown = {("", "parameter"): "parameter", ("", "unit"): "unit"}
    if full:
        shown[("least squares", "value")] = "least_squares"
        shown[("least squares", "std. error")] = "stderr"
    shown[("posterior", "median")] = "posterior_median"
    shown[("posterior", "5 %")] = "q05"
    shown[("posterior", "95 %")] = "q95"
    if full:
        shown[("posterior", "box limits")] = "box_limits"
        shown.update({("posterior", "bulk ESS"): "ess_bulk", ("posterior", "R-hat"): "rhat"})
        shown[("profile likelihood", "5 %")] = "profile_q05"
        shown[("profile likelihood", "95 %")] = "profile_q95"
        shown[("", "prior")] = "prior"
    shown[("", "identifiability")] = "identifiability"
    return grouped({key: table[column] for key, column in shown.items()})


def build_verdict(data: ReportData) -> Verdict:
    """The verdict of a report."""
    findings = [
        _identified(data.parameter_table),
        _sampling(data),
        _adequacy(data),
        _model_choice(data),
        _held_out(data),
        _no_follow(data),
    ]
    caption = "identified parameters: posterior median and 90 % interval"
    return Verdict(findings, Table("table-verdict", caption, parameter_frame(data.parameter_table)))
