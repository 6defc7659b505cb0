"""``valveid identify``: from rig records to an identification a colleague can trust.

1. **Candidate models.** Every combination of the valve-train settings listed in the
   identification config's ``[models]`` (by default the valve spring as 2, 4 and 8 lumped
   masses, :data:`valveid.defaults.IDENTIFY_SPRING_MASSES`; ``lash_adjuster = ["paper",
   "hydraulic"]`` adds the hydraulic lash adjuster, whose chamber parameters replace alpha and
   beta) is fitted by least squares, with the measured inputs of ``[known]`` freed under
   normal priors of their stated uncertainty. Then the cam-profile error terms (``[models]
   cam_error``): by default a score test on the residuals of the candidate the rule selects
   proposes harmonics (:mod:`valveid.identification.cam_error`), and that candidate with
   their amplitudes free is one more candidate; so is every other candidate the rule cannot
   tell from it (:func:`indistinguishable`), since the cam's error does not depend on the spring
   model and the terms can reorder candidates the records barely separate.
2. **Comparison.** For each candidate: comparable criteria (log likelihood of the records,
   AIC, AICc, BIC; :mod:`valveid.identification.criteria`), the leave-one-speed-out predictive
   score and coverage (:mod:`valveid.identification.holdout`), and the residual diagnostics
   (:mod:`valveid.identification.adequacy`). One rule selects (``[models] select``: the best
   held-out score by default, or the lowest BIC); the table goes into ``fit.json``.
3. **Posterior.** MCMC of the selected candidate to convergence (``posterior.h5``), with the
   records of any ``--holdout`` speed left out and then predicted from the posterior.
4. **Report.** Predictions, the no-follow sweep and the report (``report.html``, ``.pdf``),
   with the posterior's summary in ``summary.json`` (``valveid summary --json``'s layout).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from valveid import defaults
from valveid.errors import ConfigError
from valveid.identification import adequacy, cam_error, criteria, holdout
from valveid.identification.discrepancy import (
    Discrepancy,
    discrepancy_definition,
    fit_discrepancies,
    variance_by_channel,
)
from valveid.identification.fit_config import NuisanceSettings
from valveid.identification.fit_file import FitConfig, read_fit_config, resolve
from valveid.identification.least_squares import minimize
from valveid.identification.likelihood import NoiseModel
from valveid.identification.posterior import Posterior
from valveid.identification.predict import replicate_records
from valveid.identification.problem import Problem
from valveid.identification.results import FitResult
from valveid.io.records import Record, read_record
from valveid.parameters import (
    CAM_ERROR_NAMES,
    HLA_PARAMETERS,
    REGISTRY,
    cam_error_names,
    unused_parameters,
)
from valveid.pipeline.steps import build_problem, check_solved, report, sample
from valveid.valvetrain import Valvetrain

__all__ = [
    "Candidate",
    "choose_model",
    "identify",
    "fit_candidates",
    "indistinguishable",
    "select",
    "selection_table",
]

logger = logging.getLogger(__name__)

#: The spread of a known input's box around its nominal value, in its standard deviations.
KNOWN_BOX_SDS = 5.0
HELD_OUT_DRAWS = 200
#: Two candidates whose summed held-out log predictive densities differ by less than this
#: predict alike (Sivula, Magnusson and Vehtari 2020, for ``elpd_diff``) ...
TIE_SCORE = 4.0
#: ... or by less than this many standard errors of the paired difference.
TIE_SE = 2.0
#: Under the BIC rule: a BIC within this of the best's ("not worth more than a bare mention",
#: Kass and Raftery 1995).
TIE_BIC = 2.0


@dataclass
class Candidate:
    """One candidate model, fitted and assessed.

    Attributes
    ----------
    name : str
        What distinguishes it (``"spring.masses=8"``).
    changes : dict
        The valve-train file keys it sets.
    fit : FitResult
    criteria : valveid.identification.criteria.Criteria
    held_out : list of valveid.identification.holdout.HeldOut
    adequacy : valveid.identification.adequacy.Adequacy
    discrepancies : dict
        ``(record index, channel) -> Discrepancy`` at the fit's optimum; empty without one.
    free : list of str
        Its free registry parameters (the measured inputs and cam-error amplitudes included).
    cam_error : tuple of int
        The harmonics of its cam-profile error terms (empty: none).
    """

    name: str
    changes: dict[str, Any]
    fit: FitResult
    criteria: criteria.Criteria
    held_out: list[holdout.HeldOut] = field(default_factory=list)
    adequacy: adequacy.Adequacy | None = None
    discrepancies: dict[tuple[int, str], Discrepancy] = field(default_factory=dict)
    free: list[str] = field(default_factory=list)
    cam_error: tuple[int, ...] = ()

    def discrepancy_variance(self) -> dict[str, float]:
        """Per channel, the discrepancy's mean variance relative to the noise (empty: none)."""
        return variance_by_channel(self.discrepancies)

    @property
    def held_out_score(self) -> float:
        """Mean log predictive density per held-out sample over the held-out speeds."""
        if not self.held_out:
            return float("nan")
        return float(np.mean([h.log_score for h in self.held_out]))

    def row(self) -> dict[str, Any]:
        """The candidate's line of the comparison table."""
        return {
            "candidate": self.name,
            "changes": dict(self.changes),
            "cam_error_harmonics": list(self.cam_error),
            **self.criteria.to_dict(),
            "held_out_score": self.held_out_score,
            "held_out_coverage": [h.coverage for h in self.held_out],
            "adequate": None if self.adequacy is None else self.adequacy.adequate,
            "adequacy": None if self.adequacy is None else self.adequacy.verdict,
            "discrepancy_variance": self.discrepancy_variance(),
            "discrepancy_groups": sum(d.lam > 0.0 for d in self.discrepancies.values()),
            "estimates": {n: self.fit.values[n] for n in self.free if n in self.fit.values},
        }


def candidate_changes(config: FitConfig, base: Valvetrain) -> list[dict[str, Any]]:
    """The valve-train settings of every candidate: each spring model, with each lash-adjuster
    variant where ``[models] lash_adjuster`` lists them."""
    masses = resolve(None, config.models.spring_masses, defaults.IDENTIFY_SPRING_MASSES)
    variants = config.models.lash_adjuster
    if variants is None:
        return [{"spring.masses": int(m)} for m in masses]
    return [{"spring.masses": int(m), "tappet.hla": v} for v in variants for m in masses]


def candidate_free(free: Sequence[str], valvetrain: Valvetrain) -> list[str]:
    """The free names for a candidate: those of the other lash-adjuster variant (the paper's
    alpha and beta, or the hydraulic chamber's parameters) replaced by the default free
    parameters of this one (:data:`valveid.defaults.FREE_HYDRAULIC`, :data:`~valveid.defaults.
    FREE`)."""
    unused = set(unused_parameters(valvetrain.hla))
    if not unused & set(free):
        return list(free)
    own = defaults.FREE if valvetrain.hla == "paper" else defaults.FREE_HYDRAULIC
    kept = [n for n in free if n not in unused]
    return list(dict.fromkeys([*[n for n in own if n in HLA_PARAMETERS[valvetrain.hla]], *kept]))


def known_inputs(
    config: FitConfig, valvetrain: Valvetrain
) -> tuple[list[str], dict[str, dict], dict[str, tuple[float, float]]]:
    """Free names, normal priors and boxes of the measured inputs of ``[known]``.

    Raises
    ------
    ConfigError
        An unknown parameter name.
    """
    values = valvetrain.parameters
    priors, boxes = {}, {}
    for name, rel in config.known.items():
        if name not in REGISTRY:
            raise ConfigError(f"[known] {name}: not a registry parameter (`valveid params`)")
        nominal = values[name]
        sd = abs(nominal) * rel
        reg = REGISTRY[name]
        lo = max(reg.lower, nominal - KNOWN_BOX_SDS * sd)
        hi = min(reg.upper, nominal + KNOWN_BOX_SDS * sd)
        priors[name] = {"dist": "normal", "mu": nominal, "sigma": sd}
        boxes[name] = (lo, hi)
    return list(config.known), priors, boxes


def _problem_builder(
    valvetrain: Valvetrain, config: FitConfig, free: Sequence[str], nuisance: Any
) -> tuple[list[str], Callable[..., Problem]]:
    """The free names with the measured inputs of ``[known]``, and ``build(records,
    noise=None)``: the candidate's problem for some of the records."""
    extra, priors, boxes = known_inputs(config, valvetrain)
    cfg = replace(
        config,
        priors={**config.priors, **priors},
        bounds={**config.bounds, **{n: list(b) for n, b in boxes.items()}},
    )
    names = list(dict.fromkeys([*free, *extra]))

    def build(records: Sequence[Record], noise: Mapping[str, float] | None = None) -> Problem:
        problem = build_problem(list(records), valvetrain, cfg, free=names, nuisance=nuisance)
        return problem if noise is None else problem.with_noise(noise)

    return names, build


def _assess(
    records: Sequence[Record],
    vt: Valvetrain,
    config: FitConfig,
    changes: dict[str, Any],
    free: Sequence[str],
    *,
    nuisance: Any,
    starts: int,
    rng: int,
    cam_error: tuple[int, ...] = (),
    start: FitResult | None = None,
) -> Candidate:
    """Fit one candidate and compute its criteria, discrepancies, adequacy and held-out score;
    a related fit ``start`` gives the first start (its values by name, 0 for the others) and
    the noise's first guess."""
    names, build = _problem_builder(vt, config, [*free, *cam_error_names(cam_error)], nuisance)
    problem = build(records)
    x0 = None
    if start is not None:
        x0 = [start.values.get(n, 0.0) for n in problem.names]
        problem = problem.with_noise(problem.noise.with_guess(start.channel_sigma()))
    fit = minimize(problem, starts=starts, rng=rng, start=x0)
    check_solved(fit, problem, None)
    final = build(records, fit.channel_sigma())
    theta = [fit.values[n] for n in final.names]
    gp = resolve(None, config.models.discrepancy, defaults.IDENTIFY_DISCREPANCY) == "gp"
    table = {k: h.discrepancy for k, h in fit_discrepancies(final, theta).items()} if gp else {}
    crit = criteria.criteria(final, theta, table)
    name = ", ".join(
        [f"{k}={v}" for k, v in changes.items()]
        + ([f"cam_error={'+'.join(map(str, cam_error))}"] if cam_error else [])
    )
    cand = Candidate(
        name, changes, fit, crit, [], adequacy.assess(final, theta), table, names, cam_error
    )
    if len(holdout.speed_groups(records)) > 1:
        cand.held_out = holdout.leave_one_speed_out(build, records, fit, rng=rng)
    return cand


def _say_candidate(cand: Candidate, say: Callable[[str], None]) -> None:
    crit = cand.criteria
    say(
        f"candidate {cand.name}: log likelihood {crit.log_likelihood:.1f}, BIC {crit.bic:.1f}, "
        f"held-out score {cand.held_out_score:.4f}; {cand.adequacy.verdict}"
    )


def cam_error_harmonics(
    records: Sequence[Record],
    base: Valvetrain,
    config: FitConfig,
    cand: Candidate,
    nuisance: Any,
) -> tuple[tuple[int, ...], list[cam_error.HarmonicStep]]:
    """The cam-error harmonics to try on ``cand``: those of ``[models] cam_error``, or with
    ``"auto"`` the ones :func:`valveid.identification.cam_error.propose_harmonics` proposes at
    its estimate (with its steps)."""
    setting = resolve(None, config.models.cam_error, defaults.IDENTIFY_CAM_ERROR)
    if setting == "none":
        return (), []
    if setting != "auto":
        return tuple(setting), []
    _, build = _problem_builder(
        base.variant(cand.changes), config, [*cand.free, *CAM_ERROR_NAMES], nuisance
    )
    problem = build(records)
    problem = problem.with_noise(NoiseModel.from_dict(problem.noise_groups, cand.fit.noise))
    theta = [cand.fit.values.get(n, 0.0) for n in problem.names]
    steps = cam_error.propose_harmonics(problem, theta)
    return tuple(sorted(s.harmonic for s in steps if s.proposed)), steps


def fit_candidates(
    records: Sequence[Record],
    base: Valvetrain,
    config: FitConfig,
    *,
    free: Sequence[str],
    nuisance: Any,
    starts: int,
    rng: int,
    rule: str = defaults.IDENTIFY_SELECT,
    say: Callable[[str], None] = logger.info,
) -> tuple[list[Candidate], list[cam_error.HarmonicStep]]:
    """Fit and assess every candidate of the config on the records; then the cam-error terms
    (``[models] cam_error``) on the one ``rule`` selects, as one more candidate.

    Returns
    -------
    candidates : list of Candidate
    steps : list of valveid.identification.cam_error.HarmonicStep
        The score test's steps (empty unless ``cam_error = "auto"``).
    """
    out = []
    for changes in candidate_changes(config, base):
        vt = base.variant(changes)
        cand = _assess(
            records,
            vt,
            config,
            changes,
            candidate_free(free, vt),
            nuisance=nuisance,
            starts=starts,
            rng=rng,
        )
        _say_candidate(cand, say)
        out.append(cand)
    best = select(out, rule)
    harmonics, steps = cam_error_harmonics(records, base, config, best, nuisance)
    if steps:
        say(
            "cam-error score test on "
            + best.name
            + ": "
            + "; ".join(
                f"harmonic {s.harmonic}: drop {s.drop:.1f} against {s.threshold:.1f} "
                f"({s.amplitude_um:.2f} um)"
                for s in steps
            )
        )
    if harmonics:
        alike = indistinguishable(out, best, rule)
        if alike:
            say(
                f"cam-error terms also on {', '.join(c.name for c in alike)}: "
                f"the {rule} rule cannot tell {'it' if len(alike) == 1 else 'them'} "
                f"from {best.name}"
            )
        for spring in [best, *alike]:
            # from the candidate's own optimum, where the score test linearised: one start
            vt = base.variant(spring.changes)
            cand = _assess(
                records,
                vt,
                config,
                dict(spring.changes),
                candidate_free(free, vt),
                nuisance=nuisance,
                starts=1,
                rng=rng,
                cam_error=harmonics,
                start=spring.fit,
            )
            _say_candidate(cand, say)
            out.append(cand)
    return out, steps


def _by_held_out(candidates: Sequence[Candidate], rule: str) -> bool:
    return rule == "loso" and all(c.held_out for c in candidates)


def indistinguishable(
    candidates: Sequence[Candidate], best: Candidate, rule: str
) -> list[Candidate]:
    """The candidates other than ``best`` that ``rule`` cannot tell from it: under ``"loso"``
    a summed held-out log predictive density short of the best's by less than
    :data:`TIE_SCORE` or than :data:`TIE_SE` standard errors of the paired difference
    (:func:`valveid.identification.holdout.score_difference`); else a BIC within
    :data:`TIE_BIC` of the best's."""
    out = []
    for c in candidates:
        if c is best:
            continue
        if _by_held_out([best, c], rule):
            diff, se = holdout.score_difference(best.held_out, c.held_out)
            if diff < max(TIE_SCORE, TIE_SE * se):
                out.append(c)
        elif c.criteria.bic - best.criteria.bic < TIE_BIC:
            out.append(c)
    return out


def select(candidates: Sequence[Candidate], rule: str) -> Candidate:
    """The candidate ``rule`` (``"loso"``: best held-out score; ``"bic"``: lowest BIC) picks;
    without held-out speeds, the lowest BIC."""
    if _by_held_out(candidates, rule):
        return max(candidates, key=lambda c: c.held_out_score)
    return min(candidates, key=lambda c: c.criteria.bic)


def selection_table(candidates: Sequence[Candidate], chosen: Candidate, rule: str) -> dict:
    """``fit.json``'s ``assessment.model_selection`` (without the score test's steps): the rule,
    the selected candidate's name and one row per candidate (:meth:`Candidate.row`, with its
    BIC's difference to the lowest, its held-out difference to the selected one, whether the
    rule can tell it from the selected one (``tied``: :func:`indistinguishable`) and whether it
    was selected)."""
    best_bic = min(c.criteria.bic for c in candidates)
    ties = indistinguishable(candidates, chosen, rule)
    rows = []
    for c in candidates:
        row = c.row()
        row["delta_bic"] = c.criteria.bic - best_bic
        diff, se = (
            holdout.score_difference(chosen.held_out, c.held_out)
            if chosen.held_out and c.held_out
            else (None, None)
        )
        row["held_out_diff"], row["held_out_diff_se"] = diff, se
        row["tied"] = any(c is t for t in ties)
        row["selected"] = c is chosen
        rows.append(row)
    return {"rule": rule, "selected": chosen.name, "candidates": rows}


def _nuisance(config: FitConfig) -> Any:
    """The nuisance settings of ``valveid identify``: the config's, else
    :data:`valveid.defaults.IDENTIFY_NUISANCE`."""
    return resolve(None, config.nuisance or None, dict(defaults.IDENTIFY_NUISANCE))


def choose_model(
    records: Sequence[Record],
    base: Valvetrain,
    config: FitConfig,
    *,
    rng: int,
    quick: bool = False,
    say: Callable[[str], None] = logger.info,
) -> tuple[list[Candidate], Candidate, dict]:
    """Steps 1 and 2 of ``valveid identify`` on ``records``: every candidate of the config fitted
    and assessed with its settings or the defaults (:func:`fit_candidates`), and the one its
    rule selects.

    Returns
    -------
    candidates : list of Candidate
    chosen : Candidate
    table : dict
        ``fit.json``'s ``assessment.model_selection``: :func:`selection_table` and the
        cam-error score test's steps (``cam_error_test``).
    """
    rule = resolve(None, config.models.select, defaults.IDENTIFY_SELECT)
    cands, steps = fit_candidates(
        records,
        base,
        config,
        free=resolve(None, config.free, defaults.FREE),
        nuisance=_nuisance(config),
        starts=resolve(None, config.starts, 1 if quick else defaults.IDENTIFY_STARTS),
        rng=rng,
        rule=rule,
        say=say,
    )
    chosen = select(cands, rule)
    say(f"selected {chosen.name} ({rule})")
    table = {
        **selection_table(cands, chosen, rule),
        "cam_error_test": [s.to_dict() for s in steps],
    }
    return cands, chosen, table


def held_out_from_posterior(
    posterior: Posterior,
    problem: Problem,
    *,
    draws: int = HELD_OUT_DRAWS,
    level: float = holdout.LEVEL,
    rng: int = 0,
) -> dict[str, Any]:
    """Coverage of held-out records by the posterior's predictive band at ``level``.

    ``problem`` holds the held-out records with the fitted problem's settings; its parameters
    are taken from posterior draws by name (the shared nuisance terms with them), and the
    replicated records carry the fit's noise.
    """
    sample_theta = posterior.draws(min(draws, len(posterior.samples)), rng=rng)
    idx = [posterior.names.index(n) for n in problem.names]
    # the scatter the fit's residuals had (noise and any misfit) is what a new record shows
    fitted = posterior.fit_result().channel_sigma()
    sigma = np.array([[fitted[g.channel] for g in problem.noise_groups]])
    reps = replicate_records(
        problem, sample_theta[:, idx], sigma=sigma.repeat(len(sample_theta), axis=0), rng=rng
    )
    lo_q, hi_q = 0.5 - 0.5 * level, 0.5 + 0.5 * level
    out: dict[str, Any] = {"level": level, "draws": int(sample_theta.shape[0]), "records": []}
    flags = []
    for rec, rep in zip(problem.records, reps, strict=True):
        row = {"record": Path(rec.path).name if rec.path else None, "cam_rpm": rec.cam_rpm}
        for c, values in rep.items():
            lo, hi = np.quantile(values, [lo_q, hi_q], axis=0)
            inside = (rec.channels[c] >= lo) & (rec.channels[c] <= hi)
            row[c] = float(inside.mean())
            flags.append(inside)
        out["records"].append(row)
    out["coverage"] = float(np.concatenate(flags).mean())
    return out


def identify(
    records: Sequence[str | os.PathLike[str] | Record],
    out_dir: str | os.PathLike[str],
    *,
    valvetrain: Valvetrain | None = None,
    config: FitConfig | str | os.PathLike[str] | None = None,
    holdout_speeds: Sequence[float] | None = None,
    rng: int = defaults.SEED,
    quick: bool = False,
    progress: bool = False,
    say: Callable[[str], None] = logger.info,
) -> dict[str, Path]:
    """Identify a valve train from records, with model selection, into ``out_dir``.

    Parameters
    ----------
    records : sequence of paths or Record
    out_dir : path
        Gets ``fit.json``, ``posterior.h5``, ``summary.json``, ``report.html`` and
        ``report.pdf``; created if missing.
    valvetrain : Valvetrain, optional
        Default :meth:`Valvetrain.default`; the candidates vary its settings.
    config : FitConfig or path, optional
        The identification config (:mod:`valveid.identification.fit_file`).
    holdout_speeds : sequence of float, optional
        Camshaft speeds whose records are left out of the fit and predicted from the
        posterior; default the config's ``[holdout] speeds``.
    rng : int
        Seed of every random step.
    quick : bool
        Shrink every budget (a smoke test of the whole chain).
    progress : bool
        Progress bars on stderr.
    say : callable
        Gets a line of text after each step.

    Returns
    -------
    dict of str to pathlib.Path
        ``fit``, ``posterior``, ``summary``, ``html``, ``pdf``.

    Raises
    ------
    ConfigError
        No record, a held-out speed without records, or nothing left to fit on.
    """
    config = read_fit_config(config)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    recs = [r if isinstance(r, Record) else read_record(r) for r in records]
    if not recs:
        raise ConfigError("give at least one record file")
    base = valvetrain if valvetrain is not None else Valvetrain.default()
    held_speeds = [float(s) for s in resolve(holdout_speeds, config.holdout.speeds or None, ())]
    groups = holdout.speed_groups(recs)
    for s in held_speeds:
        if s not in groups:
            raise ConfigError(
                f"--holdout {s:g}: no record at that camshaft speed; the records are at "
                f"{', '.join(f'{g:g}' for g in sorted(groups))}"
            )
    held = [r for r in recs if float(r.cam_rpm) in held_speeds]
    train = [r for r in recs if float(r.cam_rpm) not in held_speeds]
    if not train:
        raise ConfigError("every record is held out: nothing left to fit on")
    if held:
        holdout.check_nuisance(NuisanceSettings.from_arg(_nuisance(config)))
    say(
        f"identifying from {len(train)} records at "
        f"{', '.join(f'{s:g}' for s in sorted({r.cam_rpm for r in train}))} camshaft rpm"
        + (f", holding out {', '.join(f'{s:g}' for s in held_speeds)}" if held else "")
    )
    _, chosen, table = choose_model(train, base, config, rng=rng, quick=quick, say=say)
    assessment = {
        **chosen.fit.assessment,
        "model_selection": table,
        "adequacy": chosen.adequacy.to_dict(),
        "held_out": [h.to_dict() for h in chosen.held_out],
    }
    fit_path = out / "fit.json"
    definition = chosen.fit.problem_definition
    if chosen.discrepancies:  # the chain samples the likelihood with the discrepancy
        definition = {**definition, "discrepancy": discrepancy_definition(chosen.discrepancies)}
    fit = replace(chosen.fit, assessment=assessment, problem_definition=definition)
    fit.to_json(fit_path)
    post_path = out / "posterior.h5"
    settings = config.sample
    result = sample(
        fit_path,
        post_path,
        walkers=settings.walkers,
        ensembles=resolve(None, settings.ensembles, 2 if quick else defaults.ENSEMBLES),
        max_steps=resolve(None, settings.max_steps, 100 if quick else defaults.MAX_STEPS),
        check_every=settings.check_every,
        moves=settings.moves,
        rng=resolve(None, settings.seed, rng),
        overwrite=True,
        progress=progress,
    )
    say(f"MCMC: {result.message}")
    posterior = Posterior.load(post_path)
    if held:
        _, build = _problem_builder(
            base.variant(chosen.changes), config, chosen.free, _nuisance(config)
        )
        held_problem = build(held, fit.channel_sigma())
        coverage = held_out_from_posterior(posterior, held_problem, rng=rng)
        say(
            f"held-out {', '.join(f'{s:g}' for s in held_speeds)} camshaft rpm: "
            f"{coverage['coverage']:.1%} of the samples inside the "
            f"{coverage['level']:.0%} predictive band"
        )
        fit = replace(fit, assessment={**fit.assessment, "held_out_posterior": coverage})
        fit.to_json(fit_path)
    paths = report(
        post_path,
        out,
        draws=12 if quick else defaults.REPORT_DRAWS,
        sweep_draws=4 if quick else defaults.REPORT_SWEEP_DRAWS,
        sweep_speeds_cam_rpm=np.array([2500.0, 3500.0]) if quick else None,
        rng=rng,
        assessment=fit.assessment,
    )
    say(f"report written to {paths['html']} and {paths['pdf']}")
    return {"fit": fit_path, "posterior": post_path, **paths}
