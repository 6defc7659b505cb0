"""Identification subcommands of the command line: fit, sample, summary, predict, report,
demo, import and export (see :mod:`valveid.cli` for the conventions).

Heavy modules are imported inside the ``_run_`` functions so ``valveid --help`` stays fast.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from valveid import defaults
from valveid.cli_util import (
    ATOMIC,
    Command,
    StoreGiven,
    add_executor_options,
    add_number_option,
    add_output_option,
    add_seed_option,
    add_set_option,
    add_step_option,
    add_valvetrain_options,
    check_files,
    check_writable,
    counted,
    executor_from_args,
    executor_requested,
    format_table,
    given,
    load_valvetrain,
    one_of,
    parse_overrides,
    parse_speed_range,
    progress_enabled,
    write_csv,
    write_text,
)
from valveid.errors import ConfigError, ParameterError
from valveid.io.json_file import dumps


def _names(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ParameterError("--free expects comma-separated parameter names")
    return names


# --- fit -----------------------------------------------------------------------------------


def _add_fit_options(parser: argparse.ArgumentParser, *, groups: bool = False) -> None:
    """The options ``fit`` and ``fit-many`` (``groups``) share."""
    per = " per group" if groups else ""
    derived = " (each group's is derived from it and the group's name)" if groups else ""
    parser.add_argument(
        "--free",
        metavar="NAMES",
        help="comma-separated free parameters (default: [fit] free of --config, else "
        f"{','.join(defaults.FREE)})",
    )
    parser.add_argument(
        "--config",
        type=Path,
        metavar="FIT.toml",
        help="identification config: free parameters, priors, bounds, noise, nuisance terms, "
        "fixed values, fit and sampler settings (default: none)",
    )
    add_number_option(
        parser,
        "--starts",
        defaults.STARTS,
        f"least-squares starts{per}; [fit] starts of --config applies when not given",
        from_config=True,
        count="starts",
    )
    add_seed_option(
        parser,
        f"seed of the space-filling starts{derived}; [fit] seed of --config applies when not given",
        from_config=True,
    )
    parser.add_argument(
        "--nuisance",
        action="store_true",
        help="fit a sensor offset per channel and a cam-angle phase per record",
    )
    parser.add_argument(
        "--no-profile",
        action="store_true",
        help="skip the profile likelihoods (faster; default: computed unless [fit] profile = "
        "false)",
    )
    add_valvetrain_options(parser)
    add_set_option(parser)


def _add_fit(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "records",
        nargs="+",
        metavar="RECORD",
        help="record files (CSV or Parquet, docs/data-format.md)",
    )
    _add_fit_options(parser)
    add_output_option(
        parser,
        "FIT.json",
        "fit result",
        how=ATOMIC + "; finished starts are kept in FIT.json.starts.jsonl until then, "
        "so a rerun continues",
    )


def _run_fit(args: argparse.Namespace) -> int:
    from valveid import pipeline

    check_writable(args.output, "fit result")
    result = pipeline.fit(
        args.records,
        valvetrain=load_valvetrain(args),
        config=args.config,
        free=_names(args.free),
        nuisance=True if args.nuisance else None,
        fixed=parse_overrides(args.overrides),
        starts=given(args, "starts"),
        rng=given(args, "seed"),
        profile=False if args.no_profile else None,
        output=args.output,
        progress=progress_enabled(),
    )
    rows = [
        [
            n,
            f"{result.values[n]:.6g}",
            f"{result.stderr.get(n, float('nan')):.3g}",
            result.verdicts.get(n, ""),
        ]
        for n in result.names
    ]
    print(format_table(["parameter", "value", "stderr", "identifiability"], rows))
    print(
        f"{result.message}; chi-square {result.chi_square:.6g} for {result.ndata} points; "
        f"AIC {result.aic:.6g}; BIC {result.bic:.6g} -> {args.output}"
    )
    return 0 if result.success else 1


# --- fit-many ------------------------------------------------------------------------------


def _add_fit_many(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "folder", type=Path, metavar="FOLDER", help="folder of records (CSV or Parquet)"
    )
    parser.add_argument(
        "--group-by",
        default="subfolder",
        metavar="subfolder|metadata:KEY",
        help="one fit per subfolder or per value of a record metadata key",
    )
    _add_fit_options(parser, groups=True)
    add_executor_options(parser, without="one process per CPU")
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="DIR",
        help="folder (created if missing) for GROUP.json per group and fit_many.json, each "
        "written atomically",
    )


def _run_fit_many(args: argparse.Namespace) -> int:
    from valveid.scaleout import fit_many, group_records

    groups = group_records(args.folder, by=args.group_by)
    with executor_from_args(args) as executor:
        results = fit_many(
            groups,
            out_dir=args.output,
            valvetrain_file=args.valvetrain,
            cam_file=args.cam,
            free=_names(args.free),
            starts=given(args, "starts"),
            rng=given(args, "seed"),
            nuisance=True if args.nuisance else None,
            profile=False if args.no_profile else None,
            config_file=args.config,
            fixed=parse_overrides(args.overrides),
            executor=executor,
        )
    rows = [
        [
            r.name,
            str(len(r.records)),
            "error" if r.error else ("ok" if r.success else "not converged"),
            f"{r.chi_square:.6g}",
            r.error or r.message,
        ]
        for r in results
    ]
    print(format_table(["group", "records", "fit", "chi-square", "message"], rows))
    print(
        f"{sum(r.error is None for r in results)} of {len(results)} groups fitted -> {args.output}"
    )
    return 0 if all(r.error is None and r.success for r in results) else 1


# --- sample --------------------------------------------------------------------------------


def _add_sample(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("fit", type=Path, metavar="FIT.json", help="result of valveid fit")
    parser.add_argument(
        "--config",
        type=Path,
        metavar="FIT.toml",
        help="identification config whose [sample] section gives the settings not given "
        "here (default: none)",
    )
    chain = parser.add_argument_group(
        "chain",
        "Settings of a new chain; a resumed chain keeps its walkers, ensembles, moves and "
        "check interval. An option given here wins over [sample] of --config.",
    )
    add_number_option(
        chain,
        "--walkers",
        defaults.WALKERS,
        "walkers of each ensemble, even and at least twice the free parameters k (default: 2k + 2)",
        from_config=True,
        count="walkers",
    )
    add_number_option(
        chain,
        "--ensembles",
        defaults.ENSEMBLES,
        "independent ensembles, each started overdispersed from a least-squares end point; "
        "R-hat compares them",
        from_config=True,
        count="ensembles",
    )
    add_number_option(
        chain,
        "--max-steps",
        defaults.MAX_STEPS,
        "steps of the chain in all, resumed sessions included; it stops earlier once converged",
        from_config=True,
        count="max_steps",
    )
    add_number_option(
        chain,
        "--check-every",
        defaults.CHECK_EVERY,
        "steps between convergence checks and snapshots of the checkpoint",
        from_config=True,
        count="check_every",
    )
    chain.add_argument(
        "--moves",
        choices=defaults.MOVE_NAMES,
        type=one_of("moves", defaults.MOVE_NAMES),
        action=StoreGiven,
        default=defaults.MOVES,
        help="proposal moves: de (differential evolution with snooker updates) or stretch "
        "(emcee's own default)",
    )
    add_seed_option(chain, "seed of the chain", from_config=True)
    existing = parser.add_mutually_exclusive_group()
    existing.add_argument(
        "--resume",
        action="store_true",
        help="continue the chain in the output file from its last finished step",
    )
    existing.add_argument(
        "--overwrite", action="store_true", help="replace an existing chain in the output file"
    )
    add_output_option(
        parser,
        "POSTERIOR.h5",
        "MCMC checkpoint",
        how="written at every step and snapshotted at every check, so a killed run resumes; "
        "an existing chain is kept unless --resume or --overwrite",
    )


def _run_sample(args: argparse.Namespace) -> int:
    from valveid import pipeline

    check_files([(args.output, "posterior")])
    res = pipeline.sample(
        args.fit,
        args.output,
        config=args.config,
        walkers=given(args, "walkers"),
        ensembles=given(args, "ensembles"),
        max_steps=given(args, "max_steps"),
        check_every=given(args, "check_every"),
        moves=given(args, "moves"),
        rng=given(args, "seed"),
        resume=args.resume,
        overwrite=args.overwrite,
        progress=progress_enabled(),
    )
    print(
        f"{res.message}; {res.steps} steps, acceptance {np.mean(res.acceptance_fraction):.2f}, "
        f"{res.n_failures} failed solves of {res.n_evaluations} -> {args.output}"
    )
    return 0


# --- summary -------------------------------------------------------------------------------


def _add_summary(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "posterior", type=Path, metavar="POSTERIOR.h5", help="MCMC checkpoint of valveid sample"
    )
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _run_summary(args: argparse.Namespace) -> int:
    from valveid.identification.posterior import Posterior

    posterior = Posterior.load(args.posterior)
    summary = posterior.to_dict()
    assessment = posterior.fit_result().assessment if posterior.definition else {}
    if args.json:
        print(dumps({**summary, "assessment": assessment}, indent=2))
        return 0
    cols = (
        ("median", "median"),
        ("q05", "q05"),
        ("q95", "q95"),
        ("profile_q05", "profile 90 % from"),
        ("profile_q95", "to"),
        ("q025", "q025"),
        ("q975", "q975"),
        ("mcse_q05", "mcse q05"),
        ("ess_bulk", "ess bulk"),
        ("ess_tail", "ess tail"),
        ("rhat", "rhat"),
        ("tau", "tau"),
    )

    def cell(value: object) -> str:
        return "-" if value is None else f"{value:.5g}"

    rows = [
        [name, *(cell(p.get(key)) for key, _ in cols), p.get("bound") or ""]
        for name, p in summary["parameters"].items()
    ]
    print(format_table(["parameter", *(head for _, head in cols), "box limits"], rows))
    crit = summary["criteria"]
    print(
        f"converged: {summary.get('converged')} (R-hat < {crit['rhat_max']:g} across "
        f"{summary['ensembles']} ensembles, bulk and tail ESS >= {crit['ess_min']:g}, quantile "
        f"MCSE <= {crit['mcse_sd_max']:g} sd); {summary.get('steps')} steps, burn-in "
        f"{summary['burn_in']}, {summary['ensembles']} x {summary['walkers']} walkers, "
        f"acceptance {summary.get('acceptance', float('nan')):.2f}"
    )
    _print_assessment(assessment)
    return 0


def _difference(diff: float | None, se: float | None) -> str:
    """A held-out difference and its standard error, ``-`` where the table has none."""
    if diff is None or se is None or not (math.isfinite(diff) and math.isfinite(se)):
        return "-"
    return f"{diff:.1f} +- {se:.1f}"


def _print_assessment(assessment: dict) -> None:
    """The model comparison, the adequacy verdict and the held-out coverage, where assessed."""
    from valveid.identification.criteria import selection_frame

    table = assessment.get("model_selection")
    if table:
        frame = selection_frame(table)
        rows = [
            [
                r.candidate,
                f"{r.k}",
                f"{r.log_likelihood:.1f}",
                f"{r.bic:.1f}",
                f"{r.delta_bic:.1f}",
                f"{r.held_out_score:.4f}",
                _difference(r.held_out_diff, r.held_out_diff_se),
                f"{r.held_out_coverage:.1%}",
                "yes" if r.adequate else "no",
                "<-" if r.selected else "tied" if r.tied else "",
            ]
            for r in frame.itertuples()
        ]
        print(f"model selection ({table['rule']}):")
        print(
            format_table(
                [
                    "candidate",
                    "k",
                    "log L",
                    "BIC",
                    "dBIC",
                    "held-out score",
                    "behind selected",
                    "coverage",
                    "adequate",
                    "selected",
                ],
                rows,
            )
        )
        for step in table.get("cam_error_test") or []:
            print(
                f"cam-error score test: harmonic {step['harmonic']}: drop {step['drop']:.1f} "
                f"against {step['threshold']:.1f} ({step['amplitude_um']:.2f} um): "
                + ("proposed" if step["proposed"] else "not proposed")
            )
    if assessment.get("adequacy"):
        print(f"adequacy: {assessment['adequacy']['verdict']}")
    held = assessment.get("held_out_posterior")
    if held:
        names = ", ".join(str(r["record"]) for r in held["records"])
        print(
            f"held out {names}: {held['coverage']:.1%} inside the {held['level']:.0%} "
            "predictive band"
        )


# --- predict -------------------------------------------------------------------------------


def _add_predict(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "posterior", type=Path, metavar="POSTERIOR.h5", help="MCMC checkpoint of valveid sample"
    )
    what = parser.add_mutually_exclusive_group(required=True)
    one_of = "(one of the camshaft speed, the engine speed and a sweep is required)"
    what.add_argument(
        "--cam-rpm",
        type=float,
        metavar="SPEED",
        help=f"camshaft speed of the bands, rev/min {one_of}",
    )
    what.add_argument(
        "--engine-rpm",
        type=float,
        metavar="SPEED",
        help=f"engine speed of the bands, rev/min {one_of}",
    )
    what.add_argument(
        "--sweep",
        metavar="START:STOP:STEP",
        help=f"camshaft speeds of a posterior-predictive sweep, rev/min, STOP included {one_of}",
    )
    add_number_option(parser, "--draws", defaults.PREDICT_DRAWS, "posterior draws", count="draws")
    add_seed_option(parser, "seed of the draws")
    add_step_option(parser, "cam-angle step of the bands")
    parser.add_argument(
        "--chunks",
        type=counted("chunks"),
        metavar="N",
        help="with an executor: split the sweep's draws into this many jobs (default: one per "
        "worker)",
    )
    add_executor_options(parser, without="in this process")
    add_output_option(parser, "FILE.csv", "prediction table (bands, or one row per speed)")


def _run_predict(args: argparse.Namespace) -> int:
    from valveid.identification.posterior import Posterior
    from valveid.identification.predict import drivers, predict, predict_sweep, record_scatter
    from valveid.reporting.verdict import drivers_sentence
    from valveid.valvetrain import camshaft_rpm

    post = Posterior.load(args.posterior)
    check_files([(args.output, "prediction table")], post.input_files())
    problem = post.problem()
    draws = post.draws(min(args.draws, len(post.samples)), rng=args.seed)
    if args.sweep:
        speeds = parse_speed_range(args.sweep, flag="--sweep")
        if executor_requested(args):
            from valveid.scaleout import predict_sweep_many

            with executor_from_args(args) as executor:
                pred = predict_sweep_many(
                    [args.posterior],
                    speeds,
                    draws=args.draws,
                    rng=args.seed,
                    executor=executor,
                    chunks=args.chunks or max(1, executor.workers),
                )[0]
            table, no_follow = pred.table, pred.no_follow
        else:
            table, no_follow = predict_sweep(
                problem.valvetrain, post.names, draws, speeds, fixed=problem.fixed
            )
        write_csv(args.output, table, "prediction table")
        print(f"{no_follow.text()} -> {args.output}")
        found = drivers(no_follow.rank_correlations(post.names, draws), len(draws))
        if found:
            print(drivers_sentence(found, post.fit_result().verdicts))
        return 0
    speed = camshaft_rpm(args.cam_rpm, args.engine_rpm)
    pred = predict(
        problem.valvetrain,
        post.names,
        draws,
        speed,
        fixed=problem.fixed,
        noise=record_scatter(problem, draws, speed, rng=args.seed),
        step_deg=args.step_deg,
        rng=args.seed,
    )
    write_csv(args.output, pred.bands, "prediction table")
    derived = pred.derived_summary()
    rows = [[q, *(f"{derived.loc[q, c]:.5g}" for c in derived.columns)] for q in derived.index]
    print(format_table(["quantity", *derived.columns], rows))
    print(f"{len(draws) - pred.n_failed} draws at camshaft {speed:.0f} rev/min -> {args.output}")
    return 0


# --- report and demo -----------------------------------------------------------------------


def _add_report(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "posterior", type=Path, metavar="POSTERIOR.h5", help="MCMC checkpoint of valveid sample"
    )
    add_number_option(
        parser,
        "--draws",
        defaults.REPORT_DRAWS,
        "posterior draws re-simulated for the bands and derived quantities",
        count="draws",
    )
    add_seed_option(parser, "seed of the draws")
    margin = parser.add_mutually_exclusive_group()
    margin.add_argument(
        "--margin-cam-rpm",
        type=float,
        metavar="SPEED",
        help="camshaft speed that the no-follow margin is taken to, e.g. the rated speed, "
        "rev/min (default: the highest measured speed)",
    )
    margin.add_argument(
        "--margin-engine-rpm",
        type=float,
        metavar="SPEED",
        help="the same as an engine speed, rev/min, twice the camshaft speed (default: the "
        "highest measured speed)",
    )
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="DIR",
        help="folder (created if missing) for report.html, report.pdf and summary.json, written "
        "as one set under report.manifest.json",
    )


def _run_report(args: argparse.Namespace) -> int:
    from valveid import pipeline

    flag, given, reference = "--margin-cam-rpm", args.margin_cam_rpm, args.margin_cam_rpm
    if args.margin_engine_rpm is not None:
        flag, given = "--margin-engine-rpm", args.margin_engine_rpm
        reference = given / 2.0
    if given is not None and not (math.isfinite(given) and given > 0):
        raise ParameterError(f"{flag} {given:g}: expected a positive, finite speed in rev/min")
    paths = pipeline.report(
        args.posterior, args.output, draws=args.draws, rng=args.seed, reference_cam_rpm=reference
    )
    print(f"report -> {paths['html']} and {paths['pdf']}")
    return 0


def _add_identify(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "records",
        nargs="+",
        metavar="RECORD",
        help="record files (CSV or Parquet, docs/data-format.md) at one or more camshaft speeds",
    )
    parser.add_argument(
        "--config",
        type=Path,
        metavar="FIT.toml",
        help="identification config: [models] candidates, [known] measured inputs, [holdout], "
        "priors, bounds, noise, nuisance terms, sampler settings (default: none)",
    )
    parser.add_argument(
        "--holdout",
        type=float,
        action="append",
        metavar="SPEED",
        help="camshaft speed whose records are left out of the fit and predicted from the "
        "posterior; repeatable (default: [holdout] speeds of --config, else none)",
    )
    add_seed_option(parser, "seed of every random step")
    parser.add_argument("--quick", action="store_true", help="tiny budgets (a smoke test)")
    add_valvetrain_options(parser)
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="DIR",
        help="folder (created if missing) for fit.json, posterior.h5, summary.json and the "
        "report; its files are replaced",
    )


def _say(args: argparse.Namespace):
    """Progress lines on stderr, each after the minutes and seconds since the start."""
    import sys
    import time

    if args.quiet:
        return lambda text: None
    start = time.monotonic()

    def say(text: str) -> None:
        minutes, seconds = divmod(int(time.monotonic() - start), 60)
        print(f"[{minutes}:{seconds:02d}] {text}", file=sys.stderr)

    return say


def _run_identify(args: argparse.Namespace) -> int:
    from valveid.pipeline.identify import identify

    paths = identify(
        args.records,
        args.output,
        valvetrain=load_valvetrain(args),
        config=args.config,
        holdout_speeds=args.holdout,
        rng=int(args.seed),
        quick=args.quick,
        progress=progress_enabled(),
        say=_say(args),
    )
    print(f"identified -> {paths['fit']}, {paths['posterior']}; report {paths['html']}")
    return 0


def _add_demo(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=Path(defaults.DEMO_OUTPUT),
        metavar="DIR",
        help="folder (created if missing; in the current directory by default) for a copy of "
        "the records, fit.json, posterior.h5 and the report (default: %(default)s)",
    )
    parser.add_argument("--quick", action="store_true", help="tiny budgets (a smoke test)")


def _run_demo(args: argparse.Namespace) -> int:
    from valveid.pipeline import run_demo

    paths = run_demo(args.output, quick=args.quick, progress=progress_enabled(), say=_say(args))
    print(f"demo report -> {paths['html']} and {paths['pdf']}")
    return 0


# --- rig import and ArviZ export -----------------------------------------------------------


def _add_import(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "rig_file", type=Path, metavar="RIG_FILE", help="rig file: MDF4 (.mf4) or TDMS (.tdms)"
    )
    parser.add_argument(
        "--map",
        type=Path,
        required=True,
        metavar="MAP.toml",
        help="channel map (docs/rig-import.md)",
    )
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="DIR",
        help="folder (created if missing) for one record per speed step, each written atomically",
    )


def _run_import(args: argparse.Namespace) -> int:
    import logging

    from valveid.io.rig import analyse_rig_file, write_records

    rig_log, quiet = logging.getLogger("valveid.io.rig"), logging.NullHandler()
    rig_log.addHandler(quiet)  # the summary printed below holds every gap and warning
    rig_log.propagate = False
    try:
        result = analyse_rig_file(args.rig_file, args.map)
    finally:
        rig_log.removeHandler(quiet)
        rig_log.propagate = True
    args.output.mkdir(parents=True, exist_ok=True)
    paths = write_records(result, args.output)
    print(result.summary())
    print(f"{len(paths)} records -> {args.output}")
    return 0


def _add_export(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "source",
        type=Path,
        metavar="POSTERIOR.h5|FIT.json",
        help="a posterior (valveid sample) or a fit result (valveid fit)",
    )
    out = parser.add_argument_group(
        "outputs", "At least one; each written atomically, an existing file replaced."
    )
    out.add_argument(
        "--arviz",
        type=Path,
        metavar="OUT.nc",
        help="ArviZ netCDF file, posteriors only (default: not written)",
    )
    out.add_argument(
        "--json",
        type=Path,
        metavar="OUT.json",
        help="the summary (posterior) or the result (fit) as plain JSON (default: not written)",
    )
    out.add_argument(
        "--csv",
        type=Path,
        metavar="TABLE.csv",
        help="the parameter table as CSV (default: not written)",
    )
    add_number_option(
        parser,
        "--predictive-draws",
        defaults.PREDICTIVE_DRAWS,
        "posterior samples (the last steps of every walker) re-simulated for the ArviZ "
        "posterior-predictive group; 0: none",
        count="predictive_draws",
    )
    add_seed_option(parser, "seed of the predictive noise")


def _run_export(args: argparse.Namespace) -> int:
    if not (args.arviz or args.json or args.csv):
        raise ConfigError("give at least one of --arviz, --json, --csv")
    outputs = [(args.arviz, "ArviZ file"), (args.json, "JSON"), (args.csv, "parameter table")]
    if args.source.suffix.lower() == ".json":
        from valveid.identification.results import FitResult

        if args.arviz:
            raise ConfigError(
                f"{args.source}: --arviz needs a posterior (valveid sample), not a fit result"
            )
        fit = FitResult.from_json(args.source)
        check_files(outputs, [(args.source, "fit result"), *fit.input_files()])
        table, document = fit.to_pandas().reset_index(), fit.to_dict()
    else:
        from valveid import pipeline
        from valveid.identification.posterior import Posterior

        post = Posterior.load(args.source)
        check_files(outputs, post.input_files())
        if args.arviz:
            pipeline.export_arviz(
                post, args.arviz, predictive_draws=args.predictive_draws, rng=args.seed
            )
        table, document = post.summary().reset_index(), post.to_dict()
    if args.json:
        write_text(args.json, dumps(document, indent=2) + "\n", "JSON")
    if args.csv:
        write_csv(args.csv, table, "parameter table")
    print(f"exported {args.source}")
    return 0


IDENTIFY_COMMANDS: tuple[Command, ...] = (
    Command(
        "fit",
        "least-squares fit of records (multistart, identifiability)",
        _add_fit,
        _run_fit,
        "the finished starts are kept: run the same command again to continue",
    ),
    Command(
        "fit-many",
        "fit each group of records (engine, cylinder) in parallel, locally or on Dask",
        _add_fit_many,
        _run_fit_many,
    ),
    Command(
        "sample",
        "MCMC from a fit result, checkpointed and resumable",
        _add_sample,
        _run_sample,
        "the chain is kept up to its last finished step: `--resume` continues it",
    ),
    Command(
        "summary",
        "posterior quantiles, effective sample size and R-hat",
        _add_summary,
        _run_summary,
    ),
    Command(
        "predict", "posterior-predictive bands at a speed, or a sweep", _add_predict, _run_predict
    ),
    Command("report", "HTML and PDF identification report", _add_report, _run_report),
    Command(
        "identify",
        "records to a report: candidate models compared, the best sampled, held-out speeds",
        _add_identify,
        _run_identify,
    ),
    Command("demo", "valveid identify on the bundled synthetic rig dataset", _add_demo, _run_demo),
    Command(
        "import", "rig file (MDF4, TDMS) to records, one per speed step", _add_import, _run_import
    ),
    Command(
        "export",
        "posterior to ArviZ netCDF, JSON or CSV; fit result to JSON or CSV",
        _add_export,
        _run_export,
    ),
)
