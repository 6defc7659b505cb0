"""Helpers of the command line (:mod:`valveid.cli`): shared options, parsing, output files.

Everything here is quiet (no printing): it declares the options shared by several commands
(with their help, metavar and shown default), parses option values into checked Python
values, sets up logging and progress bars for one command (:func:`session`), loads the valve
train the options name, writes output files atomically, and builds the synthetic records of
``valveid simulate --record``. Errors are :class:`~valveid.errors.ValveidError`
(bad values, bad input files) or :class:`OSError` naming the output file; :func:`valveid.cli.main`
turns either into one ``valveid: error: ...`` line and exit status 2.

The heavy modules (numba, the solvers) are imported inside the functions that need them, so
``valveid --help`` and ``valveid init`` start quickly.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import logging
import math
import os
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from valveid import defaults
from valveid.errors import ParameterError
from valveid.io.atomic import atomic_write_text
from valveid.limits import COUNTS, MAX_CAM_RPM, MAX_SWEEP_SPEEDS
from valveid.parameters import check_values

if TYPE_CHECKING:
    import pandas as pd

    from valveid.dynamics.simulate import SimulationResult
    from valveid.io.records import Record
    from valveid.valvetrain import Valvetrain

SOLVER_NAMES = ("compiled", "reference", "python")
"""Same as :data:`valveid.dynamics.simulate.SOLVERS` (a test checks), kept here so that building
the parser does not import numba."""
MM_CHANNEL_SUFFIX = "_mm"
NO_PROGRESS_ENV = "VALVEID_NO_PROGRESS"
#: What ``-o`` promises for a file written in one go.
ATOMIC = "written atomically: complete or not at all; an existing file is replaced"


@dataclass(frozen=True)
class Command:
    """One subcommand: its name, one-line help, how to add its options and how to run it.

    ``run`` takes the parsed arguments and returns the exit status; it prints the command's
    results on stdout and raises ``ValveidError`` or ``OSError`` on failure. ``on_interrupt``
    says how to continue after Ctrl-C or SIGTERM (``""``: nothing was kept, run it again).
    """

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    on_interrupt: str = ""


class HelpFormatter(argparse.HelpFormatter):
    """argparse's formatter with every option's default at the end of its help.

    An option with a default shows ``(default: %(default)s)``, a flag ``(default: off)``, a
    required option ``(required)``; an option whose default is ``None`` says what happens
    without it in its own help (``default: ...``), which a test checks for every command.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if not action.option_strings or "default:" in text or "%(default)" in text:
            return text
        if action.required:
            return f"{text} (required)"
        if action.nargs == 0 and action.default is False:
            return f"{text} (default: off)"
        if action.default is not None and action.default is not argparse.SUPPRESS:
            return f"{text} (default: %(default)s)"
        return text


class StoreGiven(argparse.Action):
    """``store`` that remembers the option was given, for :func:`given`.

    For options whose value may also come from a config file or a stored chain: their
    ``default`` (from :mod:`valveid.defaults`) is shown in ``--help``, and the library gets
    ``None`` unless the user typed the option, so that the config or the chain decides.
    """

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        setattr(namespace, self.dest, values)
        namespace.given = {*getattr(namespace, "given", ()), self.dest}


def one_of(what: str, names: Sequence[str]) -> Callable[[str], str]:
    """An argparse ``type`` for an option with ``choices``: the usage error names the option's
    value the way the library does (``unknown moves 'walk'; valid: de, stretch``)."""

    def check(text: str) -> str:
        if text not in names:
            raise argparse.ArgumentTypeError(f"unknown {what} {text!r}; valid: {', '.join(names)}")
        return text

    return check


def counted(name: str) -> Callable[[str], int]:
    """An argparse ``type``: an integer within ``valveid.limits.COUNTS[name]``."""
    low, high = COUNTS[name]

    def check(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{value} is outside [{low}, {high}] (valveid.limits)")
        return value

    return check


def seed_value(text: str) -> int:
    """An argparse ``type``: a seed of :func:`numpy.random.default_rng`, an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer seed, got {text!r}")
    return value


def given(args: argparse.Namespace, dest: str) -> Any:
    """The value of a :class:`StoreGiven` option if the user typed it, else ``None``."""
    return getattr(args, dest) if dest in getattr(args, "given", ()) else None


def add_number_option(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    flag: str,
    default: float,
    help: str,
    *,
    metavar: str = "N",
    type: Callable[[str], Any] = int,
    from_config: bool = False,
    count: str | None = None,
) -> None:
    """A numeric option with its default (from :mod:`valveid.defaults`) shown in ``--help``;
    ``from_config``: a :class:`StoreGiven` option, passed on only when typed (:func:`given`);
    ``count``: an integer within its range in :data:`valveid.limits.COUNTS` (usage error
    otherwise)."""
    parser.add_argument(
        flag,
        type=type if count is None else counted(count),
        default=default,
        metavar=metavar,
        help=help,
        action=StoreGiven if from_config else "store",
    )


def add_seed_option(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    help: str,
    *,
    from_config: bool = False,
) -> None:
    """``--seed N``, a non-negative integer (:func:`seed_value`), default
    :data:`valveid.defaults.SEED`."""
    add_number_option(
        parser, "--seed", defaults.SEED, help, type=seed_value, from_config=from_config
    )


def add_step_option(parser: argparse.ArgumentParser, help: str) -> None:
    """``--step-deg DEG``, the cam-angle step of an output table."""
    add_number_option(
        parser, "--step-deg", defaults.OUTPUT_STEP_DEG, help, metavar="DEG", type=float
    )


def add_common_options(parser: argparse.ArgumentParser) -> None:
    """``-v/--verbose``, ``-q/--quiet`` and ``--no-progress``, shared by every command."""
    group = parser.add_argument_group("messages")
    group.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="more messages on stderr: -v what each step does, -vv debugging detail "
        "(default: warnings and errors only)",
    )
    group.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="errors only, and no progress bars",
    )
    group.add_argument(
        "--no-progress",
        action="store_true",
        help=f"no progress bars (they are shown only on a terminal, and never when "
        f"{NO_PROGRESS_ENV} is set)",
    )


class _LogFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"valveid: {record.levelname.lower()}: {record.getMessage()}"


_progress_off = False


@contextlib.contextmanager
def session(args: argparse.Namespace) -> Iterator[None]:
    """Logging and progress bars for one command, as ``-v``, ``-q`` and ``--no-progress`` say.

    valveid's log messages go to stderr as ``valveid: <level>: <message>``, from level
    WARNING (``-v``: INFO, ``-vv``: DEBUG, ``-q``: ERROR). Everything is restored afterwards,
    so :func:`valveid.cli.main` can be called repeatedly in one process.
    """
    global _progress_off
    verbose, quiet = getattr(args, "verbose", 0), getattr(args, "quiet", False)
    level = (
        logging.ERROR
        if quiet
        else {0: logging.WARNING, 1: logging.INFO}.get(verbose, logging.DEBUG)
    )
    logger = logging.getLogger("valveid")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_LogFormatter())
    old_level, old_off = logger.level, _progress_off
    logger.addHandler(handler)
    logger.setLevel(level)
    _progress_off = quiet or getattr(args, "no_progress", False)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(old_level)
        _progress_off = old_off


# --- shared options -----------------------------------------------------------------------


def add_valvetrain_options(parser: argparse.ArgumentParser, *, cam: bool = True) -> None:
    """``--valvetrain FILE.toml`` and, where the cam matters, ``--cam LIFT.csv``."""
    parser.add_argument(
        "--valvetrain",
        metavar="FILE.toml",
        type=Path,
        help="valve-train file (see `valveid init`) (default: the built-in valve train of the "
        "paper)",
    )
    if cam:
        parser.add_argument(
            "--cam",
            metavar="LIFT.csv",
            type=Path,
            help="cam lift table (cam_angle_deg, cam_lift_mm) replacing the valve-train "
            "file's cam (default: the valve-train file's cam)",
        )


def add_set_option(parser: argparse.ArgumentParser) -> None:
    """Repeatable ``--set NAME=VALUE`` parameter overrides."""
    parser.add_argument(
        "--set",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        dest="overrides",
        help="override a model parameter, value in SI units (`valveid params` "
        "lists names, units and bounds); repeatable (default: none)",
    )


def add_solver_option(parser: argparse.ArgumentParser) -> None:
    """``--solver`` with the solver names."""
    parser.add_argument(
        "--solver",
        choices=SOLVER_NAMES,
        default="compiled",
        help="compiled Dormand-Prince, scipy Radau reference, or "
        "scipy LSODA on the pure-Python right-hand side",
    )


def add_output_option(
    parser: argparse.ArgumentParser, metavar: str, what: str, *, how: str = ATOMIC
) -> None:
    """Required ``-o/--output``; ``how`` says how the file is written (default :data:`ATOMIC`)."""
    parser.add_argument(
        "-o",
        "--output",
        metavar=metavar,
        type=Path,
        required=True,
        help=f"{what}, {how}",
    )


def load_valvetrain(args: argparse.Namespace) -> Valvetrain:
    """The valve train named by ``--valvetrain`` (default built-in), on ``--cam`` if given."""
    from valveid.valvetrain import Valvetrain

    path = getattr(args, "valvetrain", None)
    vt = Valvetrain.default() if path is None else Valvetrain.from_toml(path)
    cam = getattr(args, "cam", None)
    return vt if cam is None else vt.with_cam(cam)


# --- option values -------------------------------------------------------------------------


def parse_overrides(items: Sequence[str]) -> dict[str, float]:
    """``--set NAME=VALUE`` items as checked registry values (names and bounds).

    Raises
    ------
    ParameterError
        Malformed item, repeated name, unknown name (the valid ones are listed) or a value
        outside the registry bounds.
    """
    raw: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name or not value.strip():
            raise ParameterError(f"--set expects NAME=VALUE (SI units), got '{item}'")
        if name in raw:
            raise ParameterError(f"--set {name} is given twice; give each parameter once")
        raw[name] = value.strip()
    return check_values(raw, context="--set")


def parse_speed_range(
    text: str, *, max_speeds: int = MAX_SWEEP_SPEEDS, flag: str = "--cam-rpm"
) -> np.ndarray:
    """Camshaft speeds from ``START:STOP:STEP`` (rev/min), STOP included when on the grid;
    messages name the option ``flag``.

    Raises
    ------
    ParameterError
        Not three numbers, non-positive start or step, stop below start, a speed above
        :data:`~valveid.limits.MAX_CAM_RPM`, too many speeds, or a step too small to tell the
        speeds apart.
    """
    usage = f"{flag} '{text}': expected START:STOP:STEP in camshaft rev/min, e.g. 500:3500:100"
    parts = text.split(":")
    try:
        start, stop, step = (float(p) for p in parts)
    except ValueError:
        raise ParameterError(usage) from None
    if not all(math.isfinite(v) for v in (start, stop, step)):
        raise ParameterError(f"{usage}; got a non-finite number")
    if step <= 0.0:
        raise ParameterError(f"{usage}; STEP must be positive, got {step:g}")
    if start <= 0.0:
        raise ParameterError(f"{usage}; START must be a positive camshaft speed, got {start:g}")
    if stop < start:
        raise ParameterError(f"{usage}; STOP {stop:g} is below START {start:g}")
    count = math.floor((stop - start) / step + 0.5) + 1
    if count > max_speeds:
        raise ParameterError(
            f"{usage}; that is {count} speeds, more than {max_speeds}: use a larger STEP"
        )
    if stop > MAX_CAM_RPM:
        raise ParameterError(
            f"{usage}; STOP {stop:g} is above the highest camshaft speed {MAX_CAM_RPM:g} "
            "(valveid.limits)"
        )
    speeds = np.arange(start, stop + step / 2.0, step)
    if speeds.size == 0 or np.any(np.diff(speeds) <= 0.0):  # STEP below the speeds' precision
        raise ParameterError(f"{usage}; STEP {step:g} is too small for speeds near {stop:g}")
    if speeds[-1] > MAX_CAM_RPM:  # STOP rounded up to the grid
        raise ParameterError(
            f"{usage}; its last speed {speeds[-1]:g} is above the highest camshaft speed "
            f"{MAX_CAM_RPM:g} (valveid.limits)"
        )
    return speeds


def parse_channels(text: str) -> list[str]:
    """Comma-separated record channel names, checked against the record format."""
    from valveid.io.records import CHANNELS

    names = [c.strip() for c in text.split(",")]
    for name in names:
        if name not in CHANNELS:
            raise ParameterError(
                f"--channels: unknown channel '{name}'; valid: {', '.join(CHANNELS)}"
            )
    if len(set(names)) != len(names):
        raise ParameterError(f"--channels '{text}' names a channel twice")
    return names


# --- output files --------------------------------------------------------------------------


def check_writable(path: Path, what: str) -> None:
    """Fail early (before long work) if ``path`` cannot be an output file.

    Raises
    ------
    OSError
        The directory is missing, or ``path`` is a directory or another non-regular file (a
        FIFO, a device); the error names ``path``.
    """
    directory = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OSError(errno.EISDIR, f"cannot write the {what}: it is a directory", str(path))
    if path.exists() and not path.is_file():  # a FIFO or a device (/dev/null) is not replaced
        raise OSError(errno.EINVAL, f"cannot write the {what}: it is not a regular file", str(path))
    if not directory.is_dir():
        raise OSError(
            errno.ENOENT,
            f"cannot write the {what}: directory {directory} does not exist",
            str(path),
        )


def check_files(
    outputs: Sequence[tuple[Path | None, str]],
    inputs: Sequence[tuple[str | os.PathLike[str] | None, str]] = (),
) -> None:
    """Before any work: every output can be written (:func:`check_writable`) and is neither an
    input nor another output (:func:`valveid.io.file_checks.check_outputs`).

    ``None`` entries (an output or input not given) are skipped.

    Raises
    ------
    OSError
        An output's directory is missing, or the output is a directory.
    OutputFileError
        An output would overwrite an input or another output.
    """
    from valveid.io.file_checks import check_outputs

    for path, what in outputs:
        if path is not None:
            check_writable(path, what)
    check_outputs(outputs, inputs)


def valvetrain_inputs(args: argparse.Namespace) -> list[tuple[Path | None, str]]:
    """The input files the valve-train options name (before the valve train is read)."""
    return [
        (getattr(args, "valvetrain", None), "valve-train file"),
        (getattr(args, "cam", None), "cam lift table"),
    ]


@contextlib.contextmanager
def writing(path: Path, what: str) -> Iterator[None]:
    """Re-raise an OSError while writing ``path`` as one that names it (not a temporary file)."""
    try:
        yield
    except OSError as exc:
        raise OSError(
            exc.errno, f"cannot write the {what}: {exc.strerror or exc}", str(path)
        ) from exc


def write_text(path: Path, text: str, what: str) -> None:
    """Write an output file atomically (see :func:`writing` for errors)."""
    with writing(path, what):
        atomic_write_text(path, text)


def write_csv(path: Path, frame: pd.DataFrame, what: str) -> None:
    """A table as CSV (full-precision floats, no index), atomically."""
    write_text(path, frame.to_csv(index=False), what)


def error_message(exc: BaseException) -> str:
    """One line for ``valveid: error:``: the file and reason of an OSError, else the text."""
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())


# --- results and records -------------------------------------------------------------------


def separations_text(result: SimulationResult) -> str:
    """``cam 2.1 deg, valve 0.4 deg`` (total separated angle per contact) or ``none``."""
    spans = {
        name: sum(i.span_deg for i in found)
        for name, found in result.events.separation.items()
        if found
    }
    return ", ".join(f"{name} {span:.1f} deg" for name, span in spans.items()) or "none"


def synthetic_record(
    result: SimulationResult,
    channels: Sequence[str],
    *,
    noise_mm: float,
    rng: int,
    extra_metadata: Mapping[str, Any] | None = None,
) -> Record:
    """A record of simulated channels at the result's angles, with Gaussian noise on mm channels.

    Noise of standard deviation ``noise_mm`` is drawn from ``numpy.random.default_rng(rng)``
    channel by channel in the order given; channels not in mm (``valve_velocity_m_s``) are
    exact. The metadata carry the speed, noise, seed, solver, valveid version and every
    parameter value as ``param_<name>`` (repr floats), so the truth is recoverable.
    """
    from valveid import __version__
    from valveid.io.records import make_record

    if not math.isfinite(noise_mm) or noise_mm < 0.0:
        raise ParameterError(f"--noise-mm must be a non-negative number of mm, got {noise_mm}")
    if rng < 0:
        raise ParameterError(f"--seed must be a non-negative integer, got {rng}")
    seed, rng = int(rng), np.random.default_rng(rng)
    data = {}
    for name in channels:
        values = result.frame[name].to_numpy(dtype=float)
        if name.endswith(MM_CHANNEL_SUFFIX) and noise_mm > 0.0:
            values = values + rng.normal(0.0, noise_mm, size=values.size)
        data[name] = values
    meta: dict[str, Any] = {
        "cam_rpm": repr(float(result.cam_rpm)),
        "synthetic": True,
        "noise_mm": repr(float(noise_mm)),
        "seed": int(seed),
        "solver": result.solver,
        "valveid_version": __version__,
    }
    meta.update(extra_metadata or {})
    meta.update({f"param_{name}": repr(float(v)) for name, v in result.params.items()})
    return make_record(result.frame["cam_angle_deg"].to_numpy(), result.cam_rpm, data, meta)


# --- presentation --------------------------------------------------------------------------


def format_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A left-aligned text table with a rule under the header (the last column unpadded)."""
    widths = [max(len(h), *(len(r[j]) for r in rows)) for j, h in enumerate(headers)]

    def line(cells: Sequence[str]) -> str:
        padded = [c.ljust(w) for c, w in zip(cells[:-1], widths[:-1], strict=True)]
        return "  ".join([*padded, cells[-1]]).rstrip()

    rule = ["-" * w for w in widths]
    return "\n".join([line(headers), line(rule), *(line(r) for r in rows)])


def progress_enabled(stream: TextIO | None = None) -> bool:
    """Progress bars only on a terminal, not with ``--no-progress`` or ``-q``
    (:func:`session`), and not when ``VALVEID_NO_PROGRESS`` is set."""
    stream = sys.stderr if stream is None else stream
    if _progress_off or NO_PROGRESS_ENV in os.environ:
        return False
    return bool(getattr(stream, "isatty", lambda: False)())


def sweep_progress(total: int):
    """A tqdm bar on stderr and the per-row callback for :func:`valveid.dynamics.sweep.sweep`.

    The bar grows by one for each bisection speed beyond the grid.
    """
    from tqdm import tqdm

    bar = tqdm(
        total=total,
        file=sys.stderr,
        unit="speed",
        desc="sweep",
        disable=not progress_enabled(),
        leave=False,
    )

    def update(row: Mapping[str, Any]) -> None:
        if bar.total is not None and bar.n >= bar.total:
            bar.total += 1
        bar.set_postfix_str(f"camshaft {row['cam_rpm']:.0f} rev/min", refresh=False)
        bar.update(1)

    return bar, update


# --- executors (scale-out) -----------------------------------------------------------------


def add_executor_options(parser: argparse.ArgumentParser, *, without: str) -> None:
    """``--workers N`` | ``--dask-workers N`` | ``--scheduler ADDRESS``; ``without`` says where
    the jobs run when none is given."""
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=counted("workers"),
        metavar="N",
        help=f"local worker processes (default: {without})",
    )
    where.add_argument(
        "--dask-workers",
        type=counted("workers"),
        metavar="N",
        help="local Dask cluster of N single-threaded worker processes (needs valveid[dask]) "
        "(default: none)",
    )
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="Dask scheduler, e.g. tcp://host:8786; its workers must see the "
        "files under the same paths (default: none)",
    )


def executor_from_args(args: argparse.Namespace):
    """The executor the options name (a local process pool by default)."""
    from valveid.scaleout import make_executor

    if args.scheduler:
        return make_executor(scheduler=args.scheduler)
    if args.dask_workers is not None:
        return make_executor("dask", workers=args.dask_workers)
    return make_executor("process", workers=args.workers)


def executor_requested(args: argparse.Namespace) -> bool:
    """Whether any executor option was given."""
    return bool(args.scheduler) or args.dask_workers is not None or args.workers is not None
