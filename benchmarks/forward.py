"""Forward-model benchmark: ms per simulated revolution of the valve-train solvers.

Run from the repository root::

    python benchmarks/forward.py [--quick] [--out benchmarks/results/forward.json]

Everything is measured in one run on one machine, at 3000 camshaft rev/min with
``Valvetrain.default()``:

1. the reference solver (scipy Radau, compiled right-hand side, tight tolerances);
2. scipy ``solve_ivp(method="LSODA")`` on the pure-Python right-hand side at rtol 1e-6
   (``solver="python"``), the path a user would write by hand;
3. the compiled Dormand-Prince solver (default settings), median of many repeats;
4. a batch of 32 parameter sets through ``Valvetrain.simulate_batch`` (numba ``prange``);
5. speed-up ratios from the numbers above;
6. accuracy of the compiled and LSODA paths against the reference (valve lift);
7. revolutions needed to settle at several speeds;
8. start-up: ``import valveid``, first result with a warm numba cache, first result with an
   empty numba cache (the first compile), each in a fresh subprocess;
9. the hydraulic lash adjuster (``hla = "hydraulic"``) against the paper's at the bundled
   speeds: settled solves of the two alternated, the ratio of their ms per revolution paired
   solve by solve (issue 15's target: at most 2).

A "settled solve" integrates revolution after revolution from the static equilibrium until the
state is periodic; ms per revolution is its wall time divided by the revolutions it integrated.
Two wall times are kept for every solve: ``call`` is the whole ``Valvetrain.simulate`` call
(parameter checks, the solve, the result table and events: what a user waits for) and
``integrate`` is the integration alone (``SimulationResult.wall_s``). Targets are judged on
``call``; ``integrate`` shows how much of it is fixed per-call overhead.

The machine's speed drifts (its CPUs are shared), so blocks of compiled solves are run just
before and after every slow measurement: each speed-up is the median of (slow measurement) /
(the compiled blocks around it), and the compiled headline is the median of every compiled
solve of the run. The spread of the block medians is reported as the run's drift.

The printed table has a pass/fail column; nothing is asserted. Results go to a JSON file,
written atomically.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CAM_RPM = 3000.0
SETTLE_SPEEDS = (500.0, 1000.0, 2000.0, 3000.0, 4000.0)
BATCH_SIZE = 32
BATCH_SPREAD = 0.30
BATCH_PARAMS = ("alpha", "beta", "c_cam", "c_valve", "c_tappet")
PYTHON_CAP_S = 120.0
LONG_SETTLE_REVS = 64
DRIFT_WARN = 0.2
HLA_SPEEDS = (800.0, 1600.0, 2400.0, 3000.0)
TARGETS = {
    "compiled_ms_per_rev": 2.0,
    "speedup_python_over_compiled": 150.0,
    "batch_ms_per_set_rev": 1.0,
    "import_s": 1.0,
    "hydraulic_over_paper_per_rev": 2.0,
}
REPEATS = {
    # (full, quick)
    "compiled": (200, 20),
    "batch": (30, 3),
    "reference": (3, 1),
    "python": (3, 1),
    "import": (5, 2),
    "first_result_warm": (3, 1),
    "first_result_cold": (1, 1),
    "settle": (20, 3),
    "clock_block": (20, 5),
    "hydraulic": (40, 4),
}


def repeats(kind: str, quick: bool) -> int:
    """Number of repeats of one measurement."""
    full, short = REPEATS[kind]
    return short if quick else full


def summary(values: list[float]) -> dict[str, float | int]:
    """Median, min, max, 10th and 90th percentiles of a list of timings."""
    a = np.asarray(values, dtype=float)
    return {
        "n": int(a.size),
        "median": float(np.median(a)),
        "min": float(a.min()),
        "max": float(a.max()),
        "p10": float(np.percentile(a, 10)),
        "p90": float(np.percentile(a, 90)),
    }


def timed_solves(vt, n: int, **kwargs) -> tuple[list, list[float]]:
    """``n`` calls of ``vt.simulate(CAM_RPM, **kwargs)``: results and whole-call wall times."""
    results, walls = [], []
    for _ in range(n):
        start = time.perf_counter()
        r = vt.simulate(CAM_RPM, **kwargs)
        walls.append(time.perf_counter() - start)
        results.append(r)
    return results, walls


def solve_record(results: list, walls: list[float]) -> dict:
    """Per-solve and per-revolution numbers for repeated settled solves."""
    r = results[-1]
    revs = r.revolutions
    call = summary(walls)
    integ = summary([x.wall_s for x in results])
    return {
        "revolutions": int(revs),
        "success": bool(r.success),
        "status": int(r.status),
        "message": r.message,
        "nfev": int(r.nfev),
        "nfev_per_rev": r.nfev / revs,
        "nsteps": int(r.nsteps),
        "call_ms_per_solve": {k: (v * 1e3 if k != "n" else v) for k, v in call.items()},
        "integrate_ms_per_solve": {k: (v * 1e3 if k != "n" else v) for k, v in integ.items()},
        "ms_per_rev": call["median"] * 1e3 / revs,
        "integrate_ms_per_rev": integ["median"] * 1e3 / revs,
    }


class CompiledClock:
    """Blocks of compiled solves run between the other measurements.

    This machine's speed drifts (shared virtual CPUs), so every ratio is formed from a slow
    measurement and the compiled blocks run just before and just after it; the blocks' spread
    over the run also shows how much the machine drifted.
    """

    def __init__(self, vt, block: int) -> None:
        self.vt = vt
        self.block = block
        self.blocks: list[dict] = []
        self.samples: list[tuple[float, float, int]] = []  # (call s, integrate s, revolutions)

    def add(self, results: list, walls: list[float]) -> None:
        """Keep individual compiled solves for the whole-run median."""
        self.samples += [(w, r.wall_s, r.revolutions) for r, w in zip(results, walls, strict=True)]

    def measure(self) -> dict:
        """One block: median whole-call and integration ms per solve and per revolution."""
        results, walls = timed_solves(self.vt, self.block)
        self.add(results, walls)
        revs = results[-1].revolutions
        call = statistics.median(walls) * 1e3
        integ = statistics.median(r.wall_s for r in results) * 1e3
        row = {
            "t_s": time.perf_counter(),
            "revolutions": revs,
            "call_ms_per_solve": call,
            "integrate_ms_per_solve": integ,
            "ms_per_rev": call / revs,
            "integrate_ms_per_rev": integ / revs,
        }
        self.blocks.append(row)
        return row

    def bracketed(self, fn, n: int) -> list[tuple]:
        """``n`` calls of ``fn()``, each between two compiled blocks.

        Returns ``(fn's value, compiled numbers averaged over the two blocks)`` per call.
        """
        out = []
        for _ in range(n):
            before = self.measure()
            value = fn()
            after = self.measure()
            keys = (
                "call_ms_per_solve",
                "integrate_ms_per_solve",
                "ms_per_rev",
                "integrate_ms_per_rev",
            )
            out.append((value, {k: 0.5 * (before[k] + after[k]) for k in keys}))
        return out

    def record(self, t0: float) -> dict:
        """Every block's median, and their spread over the run."""
        per_rev = [b["ms_per_rev"] for b in self.blocks]
        return {
            "block_size": self.block,
            "n_blocks": len(self.blocks),
            "ms_per_rev_block_medians": summary(per_rev),
            "max_over_min": max(per_rev) / min(per_rev),
            "blocks": [{**b, "t_s": b["t_s"] - t0} for b in self.blocks],
        }


def one_solve(vt, **kwargs):
    """A ``fn`` for :meth:`CompiledClock.bracketed`: one timed ``simulate`` call."""

    def fn():
        start = time.perf_counter()
        r = vt.simulate(CAM_RPM, **kwargs)
        return r, time.perf_counter() - start

    return fn


def paired_ratios(pairs: list[tuple], revs: int) -> dict:
    """Slow solver over the compiled blocks around it, per revolution, median over pairs."""
    call = [w * 1e3 / revs / c["ms_per_rev"] for (r, w), c in pairs]
    integ = [r.wall_s * 1e3 / revs / c["integrate_ms_per_rev"] for (r, w), c in pairs]
    per_solve = [w * 1e3 / c["call_ms_per_solve"] for (r, w), c in pairs]
    return {"call": summary(call), "integrate": summary(integ), "per_solve": summary(per_solve)}


def bench_compiled(vt, quick: bool, clock: CompiledClock) -> tuple[dict, object]:
    """The compiled solver at default settings: one long block (first call timed separately)."""
    start = time.perf_counter()
    vt.simulate(CAM_RPM)
    first_s = time.perf_counter() - start
    results, walls = timed_solves(vt, repeats("compiled", quick))
    clock.add(results, walls)
    rec = solve_record(results, walls)
    rec["first_call_in_process_s"] = first_s
    return rec, results[-1]


def whole_run_compiled(main_block: dict, clock: CompiledClock, t0: float) -> dict:
    """Headline compiled numbers: the median of every compiled solve of the run."""
    revs = main_block["revolutions"]
    call = summary([c for c, _, _ in clock.samples])
    integ = summary([i for _, i, _ in clock.samples])
    return {
        "revolutions": revs,
        "success": main_block["success"],
        "status": main_block["status"],
        "message": main_block["message"],
        "nfev": main_block["nfev"],
        "nfev_per_rev": main_block["nfev_per_rev"],
        "nsteps": main_block["nsteps"],
        "all_same_revolutions": all(r == revs for _, _, r in clock.samples),
        "call_ms_per_solve": {k: (v * 1e3 if k != "n" else v) for k, v in call.items()},
        "integrate_ms_per_solve": {k: (v * 1e3 if k != "n" else v) for k, v in integ.items()},
        "ms_per_rev": call["median"] * 1e3 / revs,
        "integrate_ms_per_rev": integ["median"] * 1e3 / revs,
        "ms_per_rev_p10_p90": [call["p10"] * 1e3 / revs, call["p90"] * 1e3 / revs],
        "main_block": main_block,
        "drift": clock.record(t0),
        "note": "median over every compiled solve of the run: one consecutive block "
        "(main_block) and the blocks run around each other measurement (drift.blocks)",
    }


def bench_reference(vt, quick: bool, clock: CompiledClock) -> tuple[dict, object]:
    """scipy Radau on the compiled right-hand side, ``SolverSettings.reference()``."""
    pairs = clock.bracketed(one_solve(vt, solver="reference"), repeats("reference", quick))
    results, walls = [r for (r, _), _ in pairs], [w for (_, w), _ in pairs]
    rec = solve_record(results, walls)
    rec["over_adjacent_compiled"] = paired_ratios(pairs, rec["revolutions"])
    return rec, results[-1]


def bench_python(vt, quick: bool, clock: CompiledClock) -> tuple[dict, object]:
    """scipy LSODA on the pure-Python right-hand side at rtol 1e-6, capped at PYTHON_CAP_S.

    One revolution is timed first; a settled solve runs only if ``max_revs`` such revolutions
    fit in the cap, otherwise the one-revolution numbers are reported (``capped``).
    """
    from valveid import SolverSettings
    from valveid.dynamics import model

    settings = SolverSettings(rtol=1e-6, atol_m=1e-9)
    probe_settings = SolverSettings(rtol=1e-6, atol_m=1e-9, max_revs=1)
    start = time.perf_counter()
    probe = vt.simulate(CAM_RPM, solver="python", settings=probe_settings)
    probe_s = time.perf_counter() - start
    predicted = probe_s * settings.max_revs
    info = {
        "settings": {
            "rtol": settings.rtol,
            "atol_m": settings.atol_m,
            "max_step_deg": settings.max_step_deg,
            "max_revs": settings.max_revs,
            "settle_tol_m": settings.settle_tol_m,
        },
        "rhs": f"{model.rhs.__module__}.{model.rhs.__qualname__} ({type(model.rhs).__name__}, "
        "runs as Python)",
        "one_rev_probe_s": probe_s,
        "one_rev_probe_nfev": int(probe.nfev),
        "predicted_worst_case_s": predicted,
        "cap_s": PYTHON_CAP_S,
    }
    if predicted > PYTHON_CAP_S:
        rec = solve_record([probe], [probe_s])
        rec.update(
            info,
            capped=True,
            note=f"settled solve could take up to {predicted:.0f} s (> {PYTHON_CAP_S:.0f} s "
            "cap): one revolution only, not a settled solve",
        )
        return rec, probe
    fn = one_solve(vt, solver="python", settings=settings)
    pairs = clock.bracketed(fn, 1)
    # Repeat only when a settled solve is cheap, so the ratios rest on more than one sample.
    n_more = repeats("python", quick) - 1
    if n_more > 0 and pairs[0][0][1] * n_more < 10.0:
        pairs += clock.bracketed(fn, n_more)
    results, walls = [r for (r, _), _ in pairs], [w for (_, w), _ in pairs]
    rec = solve_record(results, walls)
    rec.update(info, capped=False)
    rec["over_adjacent_compiled"] = paired_ratios(pairs, rec["revolutions"])
    return rec, results[-1]


def batch_sets(vt) -> tuple[list[dict[str, float]], dict]:
    """32 parameter sets, uniform within +-30 % of the defaults, clipped to registry bounds."""
    from valveid import REGISTRY

    rng = np.random.default_rng(0)
    base = vt.parameters
    draws, boxes = {}, {}
    for name in BATCH_PARAMS:
        lo, hi = base[name] * (1 - BATCH_SPREAD), base[name] * (1 + BATCH_SPREAD)
        spec = REGISTRY[name]
        box = (max(lo, spec.lower), min(hi, spec.upper))
        boxes[name] = {
            "default": float(base[name]),
            "low": float(box[0]),
            "high": float(box[1]),
            "clipped_to_bounds": bool(box != (lo, hi)),
        }
        draws[name] = rng.uniform(box[0], box[1], size=BATCH_SIZE)
    sets = [{k: float(draws[k][i]) for k in BATCH_PARAMS} for i in range(BATCH_SIZE)]
    return sets, boxes


def bench_batch(vt, quick: bool, clock: CompiledClock) -> dict:
    """``Valvetrain.simulate_batch`` on 32 sets (numba prange over both cores)."""
    import numba

    from valveid import SolverSettings

    sets, boxes = batch_sets(vt)
    start = time.perf_counter()
    _, status, revs = vt.simulate_batch(CAM_RPM, sets)
    first_s = time.perf_counter() - start
    # The kernel alone, on ready solver vectors (the estimator's path), is timed too.
    fm = vt.forward_model
    angles = vt.output_angles_rad(None, 0.5)
    pvecs = np.array([fm.vector(fm.resolve(s), CAM_RPM) for s in sets])

    def fn():
        start, start_cpu = time.perf_counter(), time.process_time()
        _, status, revs = vt.simulate_batch(CAM_RPM, sets)
        wall, cpu = time.perf_counter() - start, time.process_time() - start_cpu
        start = time.perf_counter()
        fm.solve_vectors(CAM_RPM, pvecs, angle_rad=angles, settings=SolverSettings())
        return status, revs, wall, cpu, time.perf_counter() - start

    pairs = clock.bracketed(fn, repeats("batch", quick))
    status, revs = pairs[-1][0][0], pairs[-1][0][1]
    walls = [v[2] for v, _ in pairs]
    cpu = [v[3] for v, _ in pairs]
    kernel = [v[4] for v, _ in pairs]
    total_revs = int(np.sum(revs))
    med = statistics.median(walls)
    kmed = statistics.median(kernel)
    over = [c["call_ms_per_solve"] / (v[2] * 1e3 / BATCH_SIZE) for v, c in pairs]
    over_kernel = [c["integrate_ms_per_solve"] / (v[4] * 1e3 / BATCH_SIZE) for v, c in pairs]
    return {
        "n_sets": BATCH_SIZE,
        "draw": {
            "rng": "numpy.random.default_rng(0)",
            "spread": BATCH_SPREAD,
            "order": list(BATCH_PARAMS),
            "boxes": boxes,
        },
        "numba_threads": int(numba.get_num_threads()),
        "numba_threading_layer": numba.threading_layer(),
        "cpu_over_wall": summary([c / w for c, w in zip(cpu, walls, strict=True)]),
        "cpu_over_wall_note": "process CPU time / wall time per simulate_batch call: about the "
        "number of cores kept busy",
        "first_call_in_process_s": first_s,
        "status_counts": {
            str(int(k)): int(v) for k, v in zip(*np.unique(status, return_counts=True), strict=True)
        },
        "revolutions_per_set": [int(x) for x in revs],
        "total_set_revolutions": total_revs,
        "call_ms_per_batch": {k: (v * 1e3 if k != "n" else v) for k, v in summary(walls).items()},
        "kernel_ms_per_batch": {
            k: (v * 1e3 if k != "n" else v) for k, v in summary(kernel).items()
        },
        "ms_per_set": med * 1e3 / BATCH_SIZE,
        "ms_per_set_rev": med * 1e3 / total_revs,
        "kernel_ms_per_set": kmed * 1e3 / BATCH_SIZE,
        "kernel_ms_per_set_rev": kmed * 1e3 / total_revs,
        "adjacent_compiled_over_batch_per_set": {
            "call": summary(over),
            "kernel_vs_integrate": summary(over_kernel),
        },
    }


def bench_settling(vt, quick: bool) -> list[dict]:
    """Revolutions to the periodic state (compiled) at several camshaft speeds."""
    from valveid import SolverSettings

    rows = []
    for rpm in SETTLE_SPEEDS:
        vt.simulate(rpm)
        walls, r = [], None
        for _ in range(repeats("settle", quick)):
            start = time.perf_counter()
            r = vt.simulate(rpm)
            walls.append(time.perf_counter() - start)
        med = statistics.median(walls)
        row = {
            "cam_rpm": rpm,
            "revolutions": int(r.revolutions),
            "success": bool(r.success),
            "status": int(r.status),
            "message": r.message,
            "ms_per_solve": med * 1e3,
            "ms_per_rev": med * 1e3 / r.revolutions,
        }
        if not r.success:
            # Does it settle at all, given more revolutions?
            long = vt.simulate(rpm, settings=SolverSettings(max_revs=LONG_SETTLE_REVS))
            row[f"revolutions_with_max_revs_{LONG_SETTLE_REVS}"] = int(long.revolutions)
            row[f"settled_with_max_revs_{LONG_SETTLE_REVS}"] = bool(long.success)
        rows.append(row)
    return rows


def bench_hydraulic(vt, quick: bool) -> list[dict]:
    """The hydraulic lash adjuster against the paper's: settled solves alternated at each
    speed, ms per revolution of each and their ratio paired solve by solve."""
    hydraulic = vt.with_hla("hydraulic")
    rows = []
    for rpm in HLA_SPEEDS:
        vt.simulate(rpm)
        hydraulic.simulate(rpm)
        samples: dict[str, list[tuple[float, float, int, int]]] = {"paper": [], "hydraulic": []}
        for _ in range(repeats("hydraulic", quick)):
            for name, train in (("paper", vt), ("hydraulic", hydraulic)):
                start = time.perf_counter()
                r = train.simulate(rpm)
                wall = time.perf_counter() - start
                samples[name].append(
                    (wall / r.revolutions, r.wall_s / r.revolutions, r.revolutions, r.nsteps)
                )
        pairs = list(zip(samples["paper"], samples["hydraulic"], strict=True))
        row = {"cam_rpm": rpm}
        for name, rec in samples.items():
            a = np.asarray(rec, dtype=float)
            row[name] = {
                "ms_per_rev": float(np.median(a[:, 0]) * 1e3),
                "integrate_ms_per_rev": float(np.median(a[:, 1]) * 1e3),
                "revolutions": int(rec[-1][2]),
                "steps_per_rev": rec[-1][3] / rec[-1][2],
            }
        row["ratio_per_rev"] = summary([h[0] / p[0] for p, h in pairs])
        # the least-disturbed solves of each (the minima): robust to other work on the machine
        row["ratio_per_rev_of_minima"] = min(h[0] for _, h in pairs) / min(p[0] for p, _ in pairs)
        row["ratio_per_rev_integrate"] = summary([h[1] / p[1] for p, h in pairs])
        row["ratio_per_solve"] = summary([h[0] * h[2] / (p[0] * p[2]) for p, h in pairs])
        rows.append(row)
    return rows


def lift_error_um(a, b) -> float:
    """Largest valve-lift difference of two results on the same angles, micrometres."""
    return float(
        np.max(np.abs(a.frame["valve_lift_mm"].to_numpy() - b.frame["valve_lift_mm"].to_numpy()))
        * 1e3
    )


def run_fresh(code: str, env: dict[str, str] | None = None) -> dict:
    """Run ``python -c code`` in a fresh interpreter; the code prints seconds on its last line."""
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        check=False,
    )
    process_s = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"subprocess failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return {"inner_s": float(proc.stdout.strip().splitlines()[-1]), "process_s": process_s}


def bench_startup(quick: bool) -> dict:
    """Import time, first result with a warm numba cache, first result compiling from scratch."""
    import_code = "import time; t=time.perf_counter(); import valveid; print(time.perf_counter()-t)"
    first_code = (
        "import time; t=time.perf_counter(); import valveid; "
        "valveid.Valvetrain.default().simulate(3000); print(time.perf_counter()-t)"
    )
    imports = [run_fresh(import_code) for _ in range(repeats("import", quick))]
    warm = [run_fresh(first_code) for _ in range(repeats("first_result_warm", quick))]
    cold = []
    for _ in range(repeats("first_result_cold", quick)):
        with tempfile.TemporaryDirectory(prefix="valveid-numba-") as cache:
            cold.append(run_fresh(first_code, env={"NUMBA_CACHE_DIR": cache}))

    def pack(rows: list[dict]) -> dict:
        return {
            "inner_s": summary([r["inner_s"] for r in rows]),
            "process_s": summary([r["process_s"] for r in rows]),
        }

    return {
        "import_valveid": pack(imports),
        "first_result_warm_cache": pack(warm),
        "first_result_empty_cache": pack(cold),
        "note": "inner_s is timed inside the subprocess from before `import valveid`; "
        "process_s adds interpreter start-up and exit",
    }


def machine_info() -> dict:
    """Platform and library versions."""
    import numba
    import scipy

    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "cpu_affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "scipy": scipy.__version__,
    }


def cpu_pressure() -> str | None:
    """Linux PSI line for CPU (``some avg10=...``): time tasks waited for a CPU, if available."""
    try:
        return Path("/proc/pressure/cpu").read_text().splitlines()[0]
    except (OSError, IndexError):
        return None


def git_info() -> dict:
    """Commit of the checkout measured, and whether its tracked files differ from it."""
    root = Path(__file__).resolve().parent.parent

    def git(*cmd: str) -> str | None:
        try:
            proc = subprocess.run(
                ["git", *cmd], cwd=root, capture_output=True, text=True, check=True
            )
        except (OSError, subprocess.CalledProcessError):
            return None
        return proc.stdout.strip()

    status = git("status", "--porcelain", "--untracked-files=no")
    return {
        "commit": git("rev-parse", "HEAD"),
        "tracked_files_modified": None if status is None else bool(status),
    }


def write_json(path: Path, data: dict) -> None:
    """Write JSON atomically: a temporary file in the same folder, then ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh, indent=2)
            fh.write("\n")
        os.chmod(tmp, 0o644)  # mkstemp makes it private; a results file is for everyone
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def verdict(value: float, target: float, *, at_least: bool = False) -> str:
    """``PASS``/``FAIL`` and the margin."""
    ok = value >= target if at_least else value <= target
    return "PASS" if ok else f"FAIL ({value / target:.2f}x target)"


def print_table(res: dict) -> None:
    """The human-readable summary."""
    c, ref, py, b = res["compiled"], res["reference"], res["python_lsoda"], res["batch"]
    s, st = res["speedups"], res["startup"]
    t = TARGETS
    v_compiled = verdict(c["ms_per_rev"], t["compiled_ms_per_rev"])
    v_speedup = verdict(s["python_over_compiled"], t["speedup_python_over_compiled"], at_least=True)
    v_import = verdict(st["import_valveid"]["inner_s"]["median"], t["import_s"])
    rows = [
        (
            "reference (Radau, compiled RHS)",
            f"{ref['ms_per_rev']:.1f} ms/rev",
            f"{ref['call_ms_per_solve']['median']:.0f} ms/solve, {ref['revolutions']} revs",
            "",
        ),
        (
            "LSODA + pure-Python RHS, rtol 1e-6",
            f"{py['ms_per_rev']:.1f} ms/rev",
            f"{py['call_ms_per_solve']['median']:.0f} ms/solve, {py['revolutions']} revs"
            + (" (CAPPED: 1 rev)" if py["capped"] else "")
            + ("" if py["capped"] or py["success"] else ", NOT settled"),
            "",
        ),
        (
            "compiled (default settings)",
            f"{c['ms_per_rev']:.3f} ms/rev",
            f"{c['call_ms_per_solve']['median']:.2f} ms/solve, {c['revolutions']} revs, "
            f"n={c['call_ms_per_solve']['n']}, p10-p90 {c['ms_per_rev_p10_p90'][0]:.2f}-"
            f"{c['ms_per_rev_p10_p90'][1]:.2f} ms/rev",
            f"<= {t['compiled_ms_per_rev']:g}: {v_compiled}",
        ),
        (
            "  integration only",
            f"{c['integrate_ms_per_rev']:.3f} ms/rev",
            f"{c['integrate_ms_per_solve']['median']:.2f} ms/solve",
            "",
        ),
        (
            f"batch x{b['n_sets']} (simulate_batch)",
            f"{b['ms_per_set']:.3f} ms/set",
            f"{b['call_ms_per_batch']['median']:.1f} ms/batch, {b['numba_threads']} numba threads, "
            f"CPU/wall {b['cpu_over_wall']['median']:.2f}",
            f"<= {t['batch_ms_per_set_rev']:g} per set: "
            f"{verdict(b['ms_per_set'], t['batch_ms_per_set_rev'])}",
        ),
        (
            "  per set-revolution",
            f"{b['ms_per_set_rev']:.3f} ms/set-rev",
            f"{b['total_set_revolutions']} set-revs",
            f"<= {t['batch_ms_per_set_rev']:g} per set-rev: "
            f"{verdict(b['ms_per_set_rev'], t['batch_ms_per_set_rev'])}",
        ),
        (
            "speed-up LSODA-python / compiled",
            f"{s['python_over_compiled']:.0f}x",
            (
                "per settled solve n/a (capped); "
                if py["capped"]
                else f"per settled solve {s['python_over_compiled_per_solve']:.0f}x; "
                if py["success"]
                else f"per solve {s['python_over_compiled_per_solve']:.0f}x (LSODA not settled); "
            )
            + f"integration only {s['python_over_compiled_integrate']:.0f}x",
            f">= {t['speedup_python_over_compiled']:g}x: {v_speedup}",
        ),
        (
            "speed-up reference / compiled",
            f"{s['reference_over_compiled']:.0f}x",
            f"integration only: {s['reference_over_compiled_integrate']:.0f}x",
            "",
        ),
        (
            "speed-up compiled / batch per set",
            f"{s['compiled_over_batch_per_set']:.2f}x",
            f"kernel only: {s['compiled_over_batch_kernel_per_set']:.2f}x",
            "",
        ),
        (
            "valve lift |compiled - reference|",
            f"{res['accuracy']['compiled_vs_reference_um']:.3f} um",
            "max over 720 angles",
            "",
        ),
        (
            "valve lift |LSODA-python - reference|",
            f"{res['accuracy']['python_vs_reference_um']:.3f} um",
            "max over 720 angles",
            "",
        ),
        (
            "import valveid (fresh process)",
            f"{st['import_valveid']['inner_s']['median']:.3f} s",
            f"process {st['import_valveid']['process_s']['median']:.2f} s",
            f"< {t['import_s']:g} s: {v_import}",
        ),
        (
            "first result, warm numba cache",
            f"{st['first_result_warm_cache']['inner_s']['median']:.2f} s",
            f"process {st['first_result_warm_cache']['process_s']['median']:.2f} s",
            "",
        ),
        (
            "first result, empty numba cache",
            f"{st['first_result_empty_cache']['inner_s']['median']:.1f} s",
            f"process {st['first_result_empty_cache']['process_s']['median']:.1f} s",
            "",
        ),
    ]
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    print(
        f"\nvalveid forward model at {CAM_RPM:g} cam rpm, Valvetrain.default(); "
        f"{res['machine']['cpu_count']} CPUs, {res['machine']['platform']}"
    )
    head = ("measurement", "result", "detail", "target")
    print("  ".join(h.ljust(w[i]) for i, h in enumerate(head)))
    print("  ".join("-" * x for x in w))
    for r in rows:
        print("  ".join(r[i].ljust(w[i]) for i in range(4)).rstrip())

    def settle_text(row: dict) -> str:
        text = f"{row['cam_rpm']:g} rpm: {row['revolutions']} revs, {row['ms_per_solve']:.2f} ms"
        if not row["success"]:
            n = LONG_SETTLE_REVS
            text += f" (NOT settled; with max_revs={n}: " + (
                f"settles in {row[f'revolutions_with_max_revs_{n}']})"
                if row[f"settled_with_max_revs_{n}"]
                else "still not settled)"
            )
        return text

    print("\nhydraulic lash adjuster / paper's (compiled, settled solves alternated):")
    for row in res["hydraulic_lash_adjuster"]:
        r = row["ratio_per_rev"]["median"]
        print(
            f"  {row['cam_rpm']:g} rpm: {row['hydraulic']['ms_per_rev']:.3f} / "
            f"{row['paper']['ms_per_rev']:.3f} ms/rev = {r:.2f}x per revolution "
            f"(of the fastest solves {row['ratio_per_rev_of_minima']:.2f}x, integration "
            f"{row['ratio_per_rev_integrate']['median']:.2f}x, per solve "
            f"{row['ratio_per_solve']['median']:.2f}x; {row['hydraulic']['revolutions']} vs "
            f"{row['paper']['revolutions']} revs)  <= {t['hydraulic_over_paper_per_rev']:g}: "
            f"{verdict(r, t['hydraulic_over_paper_per_rev'])}"
        )
    print("\nsettling (compiled, default max_revs=8):")
    for row in res["settling"]:
        print("  " + settle_text(row))
    d = c["drift"]
    m = d["ms_per_rev_block_medians"]
    print(
        f"compiled blocks over the run ({d['n_blocks']} x {d['block_size']} solves): "
        f"{m['min']:.3f} to {m['max']:.3f} ms/rev (max/min {d['max_over_min']:.2f})"
        + (
            "  WARNING: machine speed drifted; ratios are paired with adjacent blocks"
            if d["max_over_min"] > 1 + DRIFT_WARN
            else ""
        )
    )
    if py["capped"]:
        print("\nNOTE: " + py["note"])
    clipped = [k for k, v in res["batch"]["draw"]["boxes"].items() if v["clipped_to_bounds"]]
    if clipped:
        print(
            "note: batch draw box clipped to registry bounds for "
            + ", ".join(
                f"{k} [{res['batch']['draw']['boxes'][k]['low']:.3g}, "
                f"{res['batch']['draw']['boxes'][k]['high']:.3g}]"
                for k in clipped
            )
        )
    print(
        "targets judged on whole simulate() calls (median); 'integration only' excludes the "
        "per-call result table and event search;\nspeed-ups are medians of ratios to the "
        "compiled blocks run just before and after each slow measurement"
    )


def main(argv: list[str] | None = None) -> int:
    """Run every measurement, print the table, write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (smoke test)")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("benchmarks/results/forward.json"),
        help="JSON output path (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    t_start = time.perf_counter()
    load_start, pressure_start = os.getloadavg(), cpu_pressure()

    import valveid

    vt = valveid.Valvetrain.default()
    _ = vt.forward_model
    clock = CompiledClock(vt, block=repeats("clock_block", args.quick))
    main_block, r_comp = bench_compiled(vt, args.quick, clock)
    reference, r_ref = bench_reference(vt, args.quick, clock)
    python, r_py = bench_python(vt, args.quick, clock)
    batch = bench_batch(vt, args.quick, clock)
    settling = bench_settling(vt, args.quick)
    hydraulic = bench_hydraulic(vt, args.quick)
    clock.measure()
    compiled = whole_run_compiled(main_block, clock, t_start)
    startup = bench_startup(args.quick)

    def med(rec: dict, key: str) -> float:
        return rec[key]["median"]

    def paired(rec: dict, key: str) -> float | None:
        return (
            rec["over_adjacent_compiled"][key]["median"]
            if "over_adjacent_compiled" in rec
            else None
        )

    unpaired = {
        "python_over_compiled": python["ms_per_rev"] / compiled["ms_per_rev"],
        "python_over_compiled_integrate": python["integrate_ms_per_rev"]
        / compiled["integrate_ms_per_rev"],
        "python_over_compiled_per_solve": med(python, "call_ms_per_solve")
        / med(compiled, "call_ms_per_solve"),
        "reference_over_compiled": reference["ms_per_rev"] / compiled["ms_per_rev"],
        "reference_over_compiled_integrate": reference["integrate_ms_per_rev"]
        / compiled["integrate_ms_per_rev"],
        "compiled_over_batch_per_set": med(compiled, "call_ms_per_solve") / batch["ms_per_set"],
        "compiled_over_batch_kernel_per_set": med(compiled, "integrate_ms_per_solve")
        / batch["kernel_ms_per_set"],
    }
    pairs = {
        "python_over_compiled": paired(python, "call"),
        "python_over_compiled_integrate": paired(python, "integrate"),
        "python_over_compiled_per_solve": paired(python, "per_solve"),
        "reference_over_compiled": paired(reference, "call"),
        "reference_over_compiled_integrate": paired(reference, "integrate"),
        "compiled_over_batch_per_set": batch["adjacent_compiled_over_batch_per_set"]["call"][
            "median"
        ],
        "compiled_over_batch_kernel_per_set": batch["adjacent_compiled_over_batch_per_set"][
            "kernel_vs_integrate"
        ]["median"],
    }
    speedups = {k: (pairs[k] if pairs[k] is not None else unpaired[k]) for k in pairs}
    speedups["paired"] = {k: v is not None for k, v in pairs.items()}
    speedups["unpaired"] = unpaired
    speedups["note"] = (
        "each ratio is the median over repeats of (slow measurement) / (the compiled blocks "
        "run just before and after it), per revolution unless named per_solve; 'unpaired' "
        "divides whole-run medians instead. The python ratio uses its one-revolution probe "
        "if capped."
    )
    accuracy = {
        "compiled_vs_reference_um": lift_error_um(r_comp, r_ref),
        "python_vs_reference_um": lift_error_um(r_py, r_ref),
        "python_result_is_settled": not python["capped"],
        "angles": "720 cam angles, every 0.5 deg",
    }
    targets = {
        "compiled_ms_per_rev": {
            "target": f"<= {TARGETS['compiled_ms_per_rev']}",
            "value": compiled["ms_per_rev"],
            "pass": compiled["ms_per_rev"] <= TARGETS["compiled_ms_per_rev"],
        },
        "speedup_python_over_compiled": {
            "target": f">= {TARGETS['speedup_python_over_compiled']}",
            "value": speedups["python_over_compiled"],
            "pass": speedups["python_over_compiled"] >= TARGETS["speedup_python_over_compiled"],
        },
        "batch_ms_per_set": {
            "target": f"<= {TARGETS['batch_ms_per_set_rev']}",
            "value": batch["ms_per_set"],
            "pass": batch["ms_per_set"] <= TARGETS["batch_ms_per_set_rev"],
        },
        "batch_ms_per_set_rev": {
            "target": f"<= {TARGETS['batch_ms_per_set_rev']}",
            "value": batch["ms_per_set_rev"],
            "pass": batch["ms_per_set_rev"] <= TARGETS["batch_ms_per_set_rev"],
        },
        "import_s": {
            "target": f"< {TARGETS['import_s']}",
            "value": startup["import_valveid"]["inner_s"]["median"],
            "pass": startup["import_valveid"]["inner_s"]["median"] < TARGETS["import_s"],
        },
        "hydraulic_over_paper_per_rev": {
            "target": f"<= {TARGETS['hydraulic_over_paper_per_rev']} at every speed",
            "value": max(row["ratio_per_rev"]["median"] for row in hydraulic),
            "pass": all(
                row["ratio_per_rev"]["median"] <= TARGETS["hydraulic_over_paper_per_rev"]
                for row in hydraulic
            ),
        },
    }
    res = {
        "benchmark": "valveid forward model",
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "command": shlex.join([Path(sys.executable).name, *sys.argv]),
        "python_executable": Path(sys.executable).name,
        "quick": args.quick,
        "cam_rpm": CAM_RPM,
        "valvetrain": "Valvetrain.default()",
        "valveid_version": valveid.__version__,
        "machine": machine_info(),
        "git": git_info(),
        "definitions": {
            "ms_per_rev": "median whole simulate() call of a settled solve / revolutions",
            "integrate_ms_per_rev": "median SimulationResult.wall_s / revolutions integrated",
            "batch_ms_per_set": "median simulate_batch call / sets",
            "batch_ms_per_set_rev": "median simulate_batch call / sum of revolutions over sets",
            "hydraulic ratio_per_rev": "median over alternated pairs of (hydraulic simulate() "
            "call / its revolutions) / (paper's call / its revolutions)",
        },
        "reference": reference,
        "python_lsoda": python,
        "compiled": compiled,
        "batch": batch,
        "speedups": speedups,
        "accuracy": accuracy,
        "settling": settling,
        "hydraulic_lash_adjuster": hydraulic,
        "startup": startup,
        "targets": targets,
    }
    res["cpu_pressure"] = {"start": pressure_start, "end": cpu_pressure()}
    res["load_average_1_5_15"] = {
        "start": list(load_start),
        "end": list(os.getloadavg()),
        "note": "other work on the machine during the run shows here",
    }
    res["total_wall_s"] = time.perf_counter() - t_start
    print_table(res)
    write_json(args.out, res)
    print(f"\nwrote {args.out} ({res['total_wall_s']:.0f} s total)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
