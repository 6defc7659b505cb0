"""Mutation check: do the tests catch a wrong line?

Each mutation below is one meaningful change to one line of the source (a factor lost, a
sign, an axis off by a grid step, a guard switched off). For each, the script copies ``src/``,
``tests/`` and ``pyproject.toml`` to a temporary directory, applies the mutation there (the
line must occur exactly once, else the mutation is reported ``stale``), and runs the tests
chosen to catch it with that copy first on ``PYTHONPATH`` and an empty ``NUMBA_CACHE_DIR``, so
no compiled code of the unmutated source is reused. A mutation is *killed* when a test fails,
*survived* when they all pass, and *error* when pytest could not run them (collection error,
timeout). First the chosen tests run once on an unmutated copy (the baseline): a failing
baseline makes every verdict meaningless, and the script stops.

Usage (from the repository root; see tests/README.md)::

    python tools/mutations.py [--only ID ...] [--list] [--no-baseline] [--out build/mutations.json]

It prints a table and writes the verdicts as JSON. The exit status is 0 when every mutation
was killed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 900


@dataclass(frozen=True)
class Mutation:
    """One line of ``path`` (under ``src/valveid``) changed from ``old`` to ``new``."""

    id: str
    stage: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]
    what: str


MUTATIONS = [
    Mutation(
        "spring-chain-damping",
        "dynamics",
        "dynamics/spring.py",
        "c = 2.0 * zeta / omega0 * k",
        "c = zeta / omega0 * k",
        ("tests/dynamics/test_spring.py",),
        "n-mass spring damping 2 zeta / omega -> zeta / omega (SpringChain.uniform)",
    ),
    Mutation(
        "seat-pulls",
        "dynamics",
        "dynamics/model.py",
        "fs = _compression_force(on_s, el_s, d_s)",
        "fs = el_s + d_s",
        ("tests/dynamics/test_contact_law.py",),
        "the valve seat pulls the valve when it lifts off (no compression-only law)",
    ),
    Mutation(
        "cam-damper-halved",
        "dynamics",
        "dynamics/model.py",
        "d_c = p[CC] * rate_c",
        "d_c = 0.5 * p[CC] * rate_c",
        (
            "tests/dynamics/test_contact_law.py::"
            "test_dampers_act_with_their_coefficient_on_the_geometric_compression_rate",
        ),
        "the cam contact's damper acts with half its coefficient in the equations of motion",
    ),
    Mutation(
        "critical-damping-halved",
        "dynamics",
        "dynamics/derive.py",
        "return 2.0 * np.sqrt(stiffness * reduced)",
        "return np.sqrt(stiffness * reduced)",
        ("tests/dynamics/test_hertz.py",),
        "every contact's critical damping halved",
    ),
    Mutation(
        "anderson-difference",
        "dynamics",
        "dynamics/solvers/compiled.py",
        "d2 = r - (ends[1, i] - starts[1, i]) * w[i] if m == 2 else 0.0",
        "d2 = r - (ends[0, i] - starts[0, i]) * w[i] if m == 2 else 0.0",
        ("tests/dynamics/test_settling.py",),
        "the settling extrapolation's second residual difference taken from the wrong pair",
    ),
    Mutation(
        "cache-guard-off",
        "dynamics",
        "dynamics/solvers/compiled.py",
        "drop_stale_cache(globals())",
        "pass",
        ("tests/dynamics/test_compiled_rhs.py::test_an_edit_to_the_model_renews_a_warm_cache",),
        "the numba cache guard switched off (an edit to model.py meets a stale cache)",
    ),
    Mutation(
        "valve-arm-offset",
        "kinematics",
        "kinematics/table.py",
        "valve_arm = ex - px",
        "valve_arm = ex",
        ("tests/kinematics",),
        "the rocker's valve arm measured from the origin instead of the pivot",
    ),
    Mutation(
        "record-angle-late",
        "io",
        "io/rig/importer.py",
        "record = make_record(result.grid_deg, step.cam_rpm, means, meta)",
        "record = make_record(result.grid_deg + result.channel_map.grid_step_deg, step.cam_rpm, "
        "means, meta)",
        ("tests/io/rig/test_import.py",),
        "imported record angles one grid step late",
    ),
    Mutation(
        "record-csv-rounded",
        "io",
        "io/records.py",
        'lines.extend(",".join(map(repr, row)) for row in rows)',
        'lines.extend(",".join(f"{v:.6g}" for v in row) for row in rows)',
        ("tests/io/test_records.py",),
        "records written to CSV with 6 significant digits instead of exactly",
    ),
    Mutation(
        "write-not-atomic",
        "io",
        "io/atomic.py",
        "fd, temp = _temporary(target)\n            handle = _open(",
        "fd, temp = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666), target\n"
        "            handle = _open(",
        ("tests/reliability/test_atomic_kill.py",),
        "atomic_write writes straight into the target",
    ),
    Mutation(
        "dense-output-columns",
        "dynamics",
        "dynamics/solvers/compiled.py",
        "out[c] = y[i] + acc",
        "out[c] = y[c] + acc",
        (
            "tests/dynamics/test_batch_and_errors.py::test_chosen_columns_are_the_full_solves_columns",
        ),
        "a chosen output column takes the step's value of the column at its own position",
    ),
    Mutation(
        "hermite-slope-node",
        "identification",
        "identification/dense_grid.py",
        "d1 = states[r, i1, dcol] * slope",
        "d1 = states[r, i0, dcol] * slope",
        (
            "tests/identification/test_dense_grid.py::"
            "test_interpolation_is_fourth_order_for_displacements_and_velocities",
        ),
        "the Hermite interpolation takes both slopes at the left grid node",
    ),
    Mutation(
        "adapt-not-replayed-on-resume",
        "identification",
        "identification/mcmc.py",
        "_adapt(chain, (it // check_every) * check_every)",
        "pass",
        (
            "tests/identification/test_mcmc.py::"
            "test_a_target_that_adapts_sees_the_walkers_of_every_check_and_resumes_exactly",
        ),
        "a resumed chain does not show an adapting target the walkers of its last check",
    ),
    Mutation(
        "refit-start-from-current-model",
        "identification",
        "identification/problem.py",
        "self._starts = self._node_starts.refit(u, solve)",
        "self._starts = self._starts.refit(u, solve)",
        (
            "tests/identification/test_problem.py::"
            "test_start_states_refitted_to_the_walkers_settle_sooner_and_depend_on_them_alone",
        ),
        "the refit starts from the last refit instead of the node model (history-dependent)",
    ),
    Mutation(
        "start-covariance-in-units",
        "identification",
        "identification/target.py",
        "np.linalg.cholesky(cov / np.outer(sd, sd))",
        "np.linalg.cholesky(cov if np.min(np.linalg.eigvalsh(cov)) > 0 else -cov)",
        (
            "tests/identification/test_mcmc.py::"
            "test_a_covariance_is_judged_positive_definite_whatever_the_parameters_units",
        ),
        "the start covariance judged on its eigenvalues in the parameters' units (rounding)",
    ),
    Mutation(
        "log-posterior-no-prior",
        "identification",
        "identification/problem.py",
        "lp[good] = lp[good] + self.log_likelihood(theta[good])",
        "lp[good] = self.log_likelihood(theta[good])",
        (
            "tests/identification/test_problem.py::"
            "test_log_posterior_is_log_likelihood_plus_the_stated_prior",
            "tests/identification/test_mcmc.py::test_flat_likelihood_gives_back_the_prior",
        ),
        "log_posterior ignores the prior",
    ),
    Mutation(
        "gaussian-normalisation",
        "identification",
        "identification/likelihood.py",
        "fixed = -0.5 * n * np.log(2 * math.pi * self.sigma**2) - 0.5 * ss / self.sigma**2",
        "fixed = -0.5 * n * np.log(2 * math.pi * self.sigma) - 0.5 * ss / self.sigma**2",
        (
            "tests/identification/test_problem.py::"
            "test_log_likelihood_peaks_at_the_truth_and_batches",
        ),
        "the Gaussian log-likelihood of a given sigma normalised by sigma, not sigma^2",
    ),
    Mutation(
        "discrepancy-covariance",
        "identification",
        "identification/discrepancy.py",
        "i11 = lam * (a10 * a10 + k * k * a11 * a11)",
        "i11 = lam * (a10 * a10 + a11 * a11)",
        ("tests/identification/test_discrepancy.py::test_filter_is_the_dense_gaussian_likelihood",),
        "the Matern-3/2 filter's process noise loses the slope variance's k^2",
    ),
    Mutation(
        "least-squares-without-priors",
        "identification",
        "identification/least_squares.py",
        "return np.concatenate([problem.residuals(x), problem.prior_residuals(x)[0]])",
        "return np.concatenate([problem.residuals(x), 0.0 * problem.prior_residuals(x)[0]])",
        (
            "tests/identification/test_least_squares.py::"
            "test_a_gaussian_prior_counts_as_a_measurement_of_its_parameter",
        ),
        "least squares drops a measured input's prior (the chain alone holds it)",
    ),
    Mutation(
        "criteria-count-found-discrepancies",
        "identification",
        "identification/criteria.py",
        "hyper += 2 if d is not None else 0",
        "hyper += 2 if d is not None and d.lam > 0.0 else 0",
        (
            "tests/identification/test_discrepancy.py::"
            "test_the_criteria_count_every_group_s_hyperparameters_whatever_their_estimate",
        ),
        "the criteria count a discrepancy's hyperparameters only where lam came out above 0",
    ),
    Mutation(
        "held-out-undetermined-fixed",
        "identification",
        "identification/holdout.py",
        "cov[j, j] = problem.priors[names[j]].variance()",
        "cov[j, j] = 0.0",
        (
            "tests/identification/test_holdout.py::"
            "test_an_undetermined_parameter_keeps_its_prior_s_variance_and_a_bound_one_none",
        ),
        "a held-out band treats a parameter the training records do not determine as known",
    ),
    Mutation(
        "sweep-jump-only",
        "dynamics",
        "dynamics/sweep.py",
        "return bool(result.success) and reseats and not e.jump",
        "return not e.jump",
        (
            "tests/dynamics/test_hla_valvetrain.py::test_the_sweep_stops_following_before_the_pump_up",
        ),
        "the sweep's no-follow test looks at the jump alone (a pumped-up valve follows)",
    ),
    Mutation(
        "report-wrong-quantile",
        "reporting",
        "identification/report_data.py",
        '"q05": post["q05"],',
        '"q05": post["q025"],',
        (
            "tests/reporting/test_report.py::"
            "test_pdf_parameter_table_holds_the_posterior_and_fit_numbers",
        ),
        "the report's parameter table shows the 2.5 % quantile as the 5 % one",
    ),
]


def _copy_tree(dest: Path) -> None:
    """``src/``, ``tests/`` and ``pyproject.toml`` of the repository, without caches."""
    skip = shutil.ignore_patterns("__pycache__", "*.egg-info", ".pytest_cache")
    shutil.copytree(ROOT / "src", dest / "src", ignore=skip)
    shutil.copytree(ROOT / "tests", dest / "tests", ignore=skip)
    shutil.copy2(ROOT / "pyproject.toml", dest / "pyproject.toml")


def _apply(mutation: Mutation, tree: Path) -> bool:
    """Apply ``mutation`` in ``tree``; False if its line does not occur exactly once."""
    path = tree / "src" / "valveid" / mutation.path
    text = path.read_text()
    if text.count(mutation.old) != 1:
        return False
    path.write_text(text.replace(mutation.old, mutation.new))
    return True


def _pytest(tree: Path, tests: list[str]) -> tuple[int, list[str], float]:
    """Run ``tests`` on the copy ``tree`` with an empty numba cache: exit status, the
    failing tests, wall time."""
    env = {
        **os.environ,
        "PYTHONPATH": str(tree / "src"),
        "NUMBA_CACHE_DIR": str(tree / "numba-cache"),
        "VALVEID_NO_PROGRESS": "1",
    }
    env.pop("NUMBA_DISABLE_JIT", None)
    where = subprocess.run(
        [sys.executable, "-c", "import valveid; print(valveid.__file__)"],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    if not Path(where.stdout.strip()).is_relative_to(tree):
        raise RuntimeError(f"the copy is not the valveid imported: {where.stdout.strip()}")
    # -n0: in one process, so that -x stops at the first failure with exit status 1 (under
    # pytest-xdist a stop by -x is an interrupted session, status 2)
    command = [sys.executable, "-m", "pytest", "-q", "-x", "-n0", "-p", "no:cacheprovider", *tests]
    start = time.perf_counter()
    try:
        done = subprocess.run(
            command, cwd=tree, env=env, capture_output=True, text=True, timeout=TIMEOUT_S
        )
    except subprocess.TimeoutExpired:
        return -1, [], time.perf_counter() - start
    failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", done.stdout, flags=re.MULTILINE)
    return done.returncode, failed, time.perf_counter() - start


def _verdict(rc: int) -> str:
    return {0: "survived", 1: "killed"}.get(rc, "error")


def run(mutations: list[Mutation], baseline: bool) -> dict:
    """Baseline, then every mutation on its own fresh copy; the verdicts as a dict."""
    results = []
    base = None
    if baseline:
        tests = sorted({t for m in mutations for t in m.tests})
        with tempfile.TemporaryDirectory(prefix="valveid-mutation-") as tmp:
            _copy_tree(Path(tmp))
            rc, failed, wall = _pytest(Path(tmp), tests)
        base = {"tests": tests, "returncode": rc, "failed": failed, "wall_s": round(wall, 1)}
        print(f"baseline: exit {rc} in {wall:.0f} s", flush=True)
        if rc != 0:
            return {"baseline": base, "mutations": []}
    for m in mutations:
        with tempfile.TemporaryDirectory(prefix="valveid-mutation-") as tmp:
            tree = Path(tmp)
            _copy_tree(tree)
            if not _apply(m, tree):
                row = {**asdict(m), "verdict": "stale", "failed": [], "wall_s": 0.0}
            else:
                rc, failed, wall = _pytest(tree, list(m.tests))
                row = {
                    **asdict(m),
                    "verdict": _verdict(rc),
                    "returncode": rc,
                    "failed": failed,
                    "wall_s": round(wall, 1),
                }
        results.append(row)
        print(f"{m.id}: {row['verdict']} ({row['wall_s']:.0f} s)", flush=True)
    return {"baseline": base, "mutations": results}


def table(report: dict) -> str:
    """The verdicts as a markdown table."""
    lines = [
        "| mutation | stage | file | tests run | verdict | first failing test |",
        "|---|---|---|---|---|---|",
    ]
    for r in report["mutations"]:
        first = r["failed"][0].split("::")[-1] if r["failed"] else ""
        tests = ", ".join(t.removeprefix("tests/") for t in r["tests"])
        lines.append(
            f"| {r['what']} | {r['stage']} | {r['path']} | {tests} | {r['verdict']} | {first} |"
        )
    killed = sum(r["verdict"] == "killed" for r in report["mutations"])
    lines.append("")
    lines.append(f"{killed} of {len(report['mutations'])} mutations killed")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", nargs="+", metavar="ID", help="run only these mutations")
    parser.add_argument("--list", action="store_true", help="list the mutations and exit")
    parser.add_argument("--no-baseline", action="store_true", help="skip the unmutated run")
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "mutations.json")
    args = parser.parse_args(argv)
    known = {m.id: m for m in MUTATIONS}
    if args.list:
        for m in MUTATIONS:
            print(f"{m.id:26s} {m.stage:15s} {m.path}: {m.what}")
        return 0
    unknown = sorted(set(args.only or ()) - set(known))
    if unknown:
        parser.error(f"unknown mutation(s) {', '.join(unknown)}; valid: {', '.join(known)}")
    chosen = [known[i] for i in args.only] if args.only else MUTATIONS
    report = run(chosen, baseline=not args.no_baseline)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print()
    print(table(report))
    print(f"\nJSON: {args.out}")
    verdicts = [r["verdict"] for r in report["mutations"]]
    return 0 if verdicts and all(v == "killed" for v in verdicts) else 1


if __name__ == "__main__":
    sys.exit(main())
