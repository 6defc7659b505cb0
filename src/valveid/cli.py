"""The ``valveid`` command line.

Each subcommand is an ``_add_<name>(parser)`` that declares its options and a
``_run_<name>(args) -> int`` that does the work and prints the results; the pair is listed in
:data:`_COMMANDS`. To add a subcommand, write the pair (shared options and helpers are in
:mod:`valveid.cli_util`) and append a :class:`~valveid.cli_util.Command` to the table.
``run`` functions raise :class:`~valveid.errors.ValveidError` (or ``OSError`` for files) on
failure; :func:`main` prints one ``valveid: error: <message>`` line and returns 2.

Output goes to stdout; errors, log messages (``-v`` for more, ``-q`` for errors only) and
progress bars (``--no-progress`` for none) to stderr. Every option's help ends with its
default (:class:`~valveid.cli_util.HelpFormatter`). Speeds are always camshaft or engine
(crankshaft) speeds in rev/min; engine speed is twice camshaft speed.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from valveid import __version__, defaults
from valveid.cli_identify import IDENTIFY_COMMANDS
from valveid.cli_util import (
    ATOMIC,
    Command,
    HelpFormatter,
    add_common_options,
    add_number_option,
    add_output_option,
    add_set_option,
    add_solver_option,
    add_step_option,
    add_valvetrain_options,
    check_files,
    error_message,
    format_table,
    load_valvetrain,
    parse_channels,
    parse_overrides,
    parse_speed_range,
    seed_value,
    separations_text,
    session,
    sweep_progress,
    synthetic_record,
    write_csv,
    write_text,
    writing,
)
from valveid.errors import ParameterError, SolverError, Terminated, ValveidError
from valveid.interrupts import EXIT_STATUS, handle_signals
from valveid.io.atomic import discard_unfinished
from valveid.limits import MIN_STEP_DEG

DEFAULT_CHANNELS = "valve_lift_mm,tappet_disp_mm"

logger = logging.getLogger(__name__)


# --- params --------------------------------------------------------------------------------


def _add_params(parser: argparse.ArgumentParser) -> None:
    add_valvetrain_options(parser)
    parser.add_argument(
        "--json",
        action="store_true",
        help="print JSON (an object keyed by parameter name) instead of a table",
    )


def _run_params(args: argparse.Namespace) -> int:
    from valveid.parameters import REGISTRY

    values = load_valvetrain(args).parameters
    entries = {}
    for name, s in REGISTRY.items():
        fit_lower, fit_upper = s.fit_bounds
        entries[name] = {
            "unit": s.unit,
            "value": float(values[name]),
            "lower": s.lower,
            "upper": s.upper,
            "scale": s.scale,
            "fit_lower": fit_lower,
            "fit_upper": fit_upper,
            "source": s.source,
            "derived": s.derived,
            "description": s.description,
        }
    if args.json:
        print(json.dumps(entries, indent=2))
        return 0
    headers = ("name", "unit", "value", "bounds", "scale", "fit bounds", "derived from", "source")
    rows = [
        (
            name,
            e["unit"],
            f"{e['value']:.6g}",
            f"[{e['lower']:g}, {e['upper']:g}]",
            e["scale"],
            f"[{e['fit_lower']:g}, {e['fit_upper']:g}]",
            e["derived"] or "-",
            e["source"],
        )
        for name, e in entries.items()
    ]
    print(format_table(headers, rows))
    return 0


# --- init ----------------------------------------------------------------------------------


def _add_init(parser: argparse.ArgumentParser) -> None:
    add_output_option(
        parser,
        "FILE.toml",
        "valve-train file",
        how="written atomically; an existing file is kept unless --force",
    )
    parser.add_argument("--force", action="store_true", help="replace an existing file")


def _run_init(args: argparse.Namespace) -> int:
    import errno

    from valveid.config import template

    if args.output.exists() and not args.force:
        raise FileExistsError(
            errno.EEXIST, "already exists; pass --force to replace it", str(args.output)
        )
    check_files([(args.output, "valve-train file")])
    write_text(args.output, template(), "valve-train file")
    print(
        f"wrote the default valve-train file {args.output}; edit it and pass it as "
        f"--valvetrain {args.output}"
    )
    return 0


# --- kinematics ----------------------------------------------------------------------------


def _add_kinematics(parser: argparse.ArgumentParser) -> None:
    add_valvetrain_options(parser)
    add_step_option(parser, "cam-angle step; must divide 360")
    add_output_option(parser, "FILE.csv", "kinematics table (CSV)")


def _run_kinematics(args: argparse.Namespace) -> int:
    import numpy as np

    vt = load_valvetrain(args)
    check_files([(args.output, "kinematics CSV")], vt.input_files)
    kin = vt.kinematics(step_deg=args.step_deg)
    write_csv(args.output, kin, "kinematics CSV")
    angle = np.radians(kin["cam_angle_deg"].to_numpy())
    base = int(np.argmin(np.abs(np.angle(np.exp(1j * (angle - vt.cam.base_circle_middle_rad()))))))
    ratio, trans = kin["rocker_ratio"], kin["transmission_ratio"]
    peak = int(kin["kinematic_valve_lift_mm"].idxmax())
    print(
        f"rocker ratio {ratio.iloc[base]:.4f} on the base circle (min {ratio.min():.4f}, "
        f"max {ratio.max():.4f}); transmission ratio {trans.iloc[base]:.4f} (min "
        f"{trans.min():.4f}, max {trans.max():.4f}); peak valve lift "
        f"{kin['kinematic_valve_lift_mm'].iloc[peak]:.3f} mm at cam angle "
        f"{kin['cam_angle_deg'].iloc[peak]:.1f} deg; {len(kin)} rows -> {args.output}"
    )
    return 0


# --- simulate ------------------------------------------------------------------------------


def _add_speed_options(parser: argparse.ArgumentParser) -> None:
    speed = parser.add_mutually_exclusive_group(required=True)
    speed.add_argument(
        "--cam-rpm",
        type=float,
        metavar="SPEED",
        help="camshaft speed, rev/min (this or the engine speed is required)",
    )
    speed.add_argument(
        "--engine-rpm",
        type=float,
        metavar="SPEED",
        help="engine (crankshaft) speed, rev/min: twice the camshaft speed (this or the "
        "camshaft speed is required)",
    )


def _add_simulate(parser: argparse.ArgumentParser) -> None:
    _add_speed_options(parser)
    add_set_option(parser)
    add_valvetrain_options(parser)
    add_solver_option(parser)
    add_step_option(parser, f"output cam-angle step, in [{MIN_STEP_DEG:g}, 10]")
    add_output_option(parser, "FILE.csv", "per-angle simulation table (CSV)")
    parser.add_argument(
        "--events-json",
        type=Path,
        metavar="FILE.json",
        help=f"also write the events (separation, seating, bounce) as JSON, {ATOMIC} "
        "(default: not written)",
    )
    record = parser.add_argument_group("synthetic record")
    record.add_argument(
        "--record",
        type=Path,
        metavar="OUT.csv",
        help="also write a synthetic rig record (docs/data-format.md) of the "
        f"channels at the output angles, truth in its metadata, {ATOMIC} (default: not "
        "written)",
    )
    record.add_argument(
        "--noise-mm",
        type=float,
        metavar="MM",
        default=None,
        help="standard deviation of Gaussian noise added to the mm channels; needs --record "
        "(default: 0.0)",
    )
    record.add_argument(
        "--seed",
        type=seed_value,
        metavar="N",
        default=None,
        help=f"seed of numpy.random.default_rng for the noise; needs --record (default: "
        f"{defaults.SEED})",
    )
    record.add_argument(
        "--channels",
        metavar="NAMES",
        default=None,
        help="comma-separated record channels; valve_velocity_m_s is recorded without noise; "
        f"needs --record (default: {DEFAULT_CHANNELS})",
    )


def _record_options(args: argparse.Namespace) -> tuple[list[str], float, int] | None:
    """Checked ``--record`` options, or None without ``--record``."""
    if args.record is None:
        given = [
            o
            for o, v in (
                ("--noise-mm", args.noise_mm),
                ("--seed", args.seed),
                ("--channels", args.channels),
            )
            if v is not None
        ]
        if given:
            verb = "needs" if len(given) == 1 else "need"
            raise ParameterError(f"{' and '.join(given)} {verb} --record OUT.csv")
        return None
    channels = parse_channels(args.channels or DEFAULT_CHANNELS)
    noise = 0.0 if args.noise_mm is None else args.noise_mm
    seed = defaults.SEED if args.seed is None else args.seed
    return channels, noise, seed


def _run_simulate(args: argparse.Namespace) -> int:
    from valveid.dynamics.solvers.compiled import NOT_SETTLED
    from valveid.valvetrain import camshaft_rpm

    overrides = parse_overrides(args.overrides)
    speed = camshaft_rpm(args.cam_rpm, args.engine_rpm)
    record_opts = _record_options(args)
    vt = load_valvetrain(args)
    check_files(
        [
            (args.output, "simulation CSV"),
            (args.events_json, "events JSON"),
            (args.record, "record"),
        ],
        vt.input_files,
    )
    result = vt.simulate(speed, params=overrides, solver=args.solver, step_deg=args.step_deg)
    if not result.success and result.status != NOT_SETTLED:
        raise SolverError(
            f"simulation at camshaft {speed:g} rev/min failed: {result.message}",
            status=str(result.status),
        )
    if not result.success:
        logger.warning("%s; the last revolution is reported", result.message)
    if record_opts is not None:  # built (and validated) before anything is written
        from valveid.io.records import write_record

        channels, noise, seed = record_opts
        record = synthetic_record(
            result,
            channels,
            noise_mm=noise,
            rng=seed,
            extra_metadata={"valvetrain": vt.config.source, "cam": vt.cam.name},
        )
    if record_opts is not None:  # first: write_record refuses an unknown suffix
        with writing(args.record, "record"):
            write_record(args.record, record)
    write_csv(args.output, result.frame, "simulation CSV")
    if args.events_json:
        events = {
            "cam_rpm": result.cam_rpm,
            "engine_rpm": 2.0 * result.cam_rpm,
            "solver": result.solver,
            "success": result.success,
            "message": result.message,
            "jump": bool(result.events.jump),
            "jump_intervals": [vars(i) for i in result.events.jump],
            "bounce_count": result.events.bounce_count,
            **result.events.to_dict(),
        }
        write_text(args.events_json, json.dumps(events, indent=2) + "\n", "events JSON")
    e = result.events
    seating = "none" if e.seating_velocity_m_s is None else f"{e.seating_velocity_m_s:.4f} m/s"
    print(
        f"camshaft {speed:g} rev/min (engine {2 * speed:g} rev/min), {result.solver} solver: "
        f"peak valve lift {result.frame['valve_lift_mm'].max():.3f} mm, seating velocity "
        f"{seating}, {e.bounce_count} bounce(s), jump {'yes' if e.jump else 'no'}, "
        f"separations: {separations_text(result)}; {len(result.frame)} rows -> {args.output}"
    )
    return 0


# --- sweep ---------------------------------------------------------------------------------


def _add_sweep(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--cam-rpm",
        required=True,
        metavar="START:STOP:STEP",
        help="camshaft speeds, rev/min, STOP included (at most 2000 speeds)",
    )
    add_set_option(parser)
    add_valvetrain_options(parser)
    add_solver_option(parser)
    add_number_option(
        parser,
        "--resolution-rpm",
        defaults.RESOLUTION_RPM,
        "camshaft-speed resolution of the no-follow speed, rev/min",
        metavar="SPEED",
        type=float,
    )
    add_output_option(parser, "FILE.csv", "per-speed sweep table (CSV)")


def _run_sweep(args: argparse.Namespace) -> int:
    speeds = parse_speed_range(args.cam_rpm)
    if not args.resolution_rpm > 0.0:
        raise ParameterError(
            f"--resolution-rpm must be a positive camshaft speed, got {args.resolution_rpm:g}"
        )
    overrides = parse_overrides(args.overrides)
    vt = load_valvetrain(args)
    check_files([(args.output, "sweep CSV")], vt.input_files)
    bar, update = sweep_progress(speeds.size)
    with bar:
        result = vt.sweep(
            speeds,
            params=overrides,
            solver=args.solver,
            resolution_rpm=args.resolution_rpm,
            progress=update,
        )
    write_csv(args.output, result.table, "sweep CSV")
    table = result.table
    failed = int((~table["success"].astype(bool)).sum())
    where = f"between camshaft {speeds[0]:g} and {speeds[-1]:g} rev/min"
    jump, follow = result.no_follow_cam_rpm, result.last_follow_cam_rpm
    if jump is None:
        found = f"no jump (no-follow) found {where}"
    elif follow is None:
        found = (
            f"the follower already jumps at camshaft {jump:g} rev/min (engine "
            f"{2 * jump:g} rev/min), the lowest speed: no-follow speed at or below it"
        )
    else:
        found = (
            f"no-follow (jump) speed: camshaft {jump:g} rev/min (engine {2 * jump:g} "
            f"rev/min), last following camshaft {follow:g} rev/min"
        )
    note = f", {failed} failed solve(s)" if failed else ""
    print(f"{found}; {len(table)} speeds simulated{note} -> {args.output}")
    return 0


# --- the command table and main ------------------------------------------------------------

_COMMANDS: tuple[Command, ...] = (
    Command(
        "params",
        "list the model parameters: unit, value, bounds, scale, source",
        _add_params,
        _run_params,
    ),
    Command("init", "write a commented default valve-train file", _add_init, _run_init),
    Command(
        "kinematics",
        "tabulate the kinematics over one camshaft revolution",
        _add_kinematics,
        _run_kinematics,
    ),
    Command(
        "simulate",
        "simulate one settled revolution at a camshaft or engine speed",
        _add_simulate,
        _run_simulate,
    ),
    Command(
        "sweep", "sweep camshaft speeds and find the no-follow (jump) speed", _add_sweep, _run_sweep
    ),
    *IDENTIFY_COMMANDS,
)


def build_parser(commands: Sequence[Command] = _COMMANDS) -> argparse.ArgumentParser:
    """The ``valveid`` parser with one subparser per command."""
    parser = argparse.ArgumentParser(
        prog="valveid",
        description="Identify parameters of a finger-follower cam-valve train with a hydraulic "
        "lash adjuster from rig records.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"valveid {__version__}")
    sub = parser.add_subparsers(
        dest="command_name", metavar="COMMAND", required=True, help="`valveid COMMAND --help`"
    )
    for command in commands:
        p = sub.add_parser(
            command.name,
            help=command.help,
            description=command.help,
            formatter_class=HelpFormatter,
        )
        command.add_arguments(p)
        add_common_options(p)
        p.set_defaults(run=command.run, on_interrupt=command.on_interrupt)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status.

    0 success; 1 a fit or chain that finished without converging; 2 a usage or input error
    (one ``valveid: error:`` line); 130 Ctrl-C, 143 SIGTERM, 129 SIGHUP (one ``valveid:
    interrupted`` line saying how to continue; :mod:`valveid.interrupts`).

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.
    """
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse printed the usage error, --help or --version
        return exc.code if isinstance(exc.code, int) else int(exc.code is not None) * 2
    try:
        with handle_signals(), session(args):
            return args.run(args)
    except (ValveidError, OSError) as exc:
        print(f"valveid: error: {error_message(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        signum = exc.signal_number if isinstance(exc, Terminated) else signal.SIGINT
        name = signal.Signals(signum).name
        hint = f"; {args.on_interrupt}" if args.on_interrupt else ""
        print(f"valveid: interrupted ({name}){hint}", file=sys.stderr)
        return EXIT_STATUS.get(signum, 128 + signum)
    finally:
        discard_unfinished()
