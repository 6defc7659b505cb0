"""Rig-import accuracy under speed ripple, for every kind of angle source.

Run from the repository root::

    python benchmarks/rig_accuracy.py [--out benchmarks/results/rig_accuracy.json] [--docs]

The DAQ-like files are those of the tests (``tests/io/rig/daqsim.py``): speed steps at 800,
1600 and 2400 camshaft rpm joined by 1.6 s S-shaped ramps, 20 revolutions a step; a
100 kHz digital group (360-pulse cam encoder with index, Hall cam trigger), a 100 kHz hardware
counter, a 50 kHz analog group (valve lift in uint16 counts with 4 µm white noise, 0.3 %
per-cycle gain and 0.05 deg per-cycle angle jitter; a 50 kHz tachometer), a 100 Hz dyno speed
(10 ms gate), the groups started 0, 1.3, 2.5 and 4 ms apart. For each ripple (relative speed
amplitude at cam orders 2 and 4) each angle source imports the same MDF4 file with the
default channel map settings, and is compared with the truth:

- angle: the imported cam angle of every lift sample inside the records' revolutions, minus
  the true angle (max and rms, degrees);
- lift: each record minus the true lift at the record's own angles (rms and max, µm, over
  the three records);
- speed variation: the records' ``speed_variation_within_rev`` (least to largest), and the
  true peak relative deviation of the speed from its revolution mean;
- warned: whether the import warned about the angle.

Prints a Markdown table, writes the numbers as JSON atomically, and with ``--docs`` puts the
table into docs/rig-import.md between its markers. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "io" / "rig"))

import daqsim  # noqa: E402  (the tests' DAQ simulator)

import valveid  # noqa: E402
from valveid.io.atomic import atomic_write_text  # noqa: E402
from valveid.io.rig import analyse_rig_file  # noqa: E402
from valveid.io.rig.channel_map import parse_channel_map  # noqa: E402

RIPPLES = {
    "none": (),
    "0.2 % at 2x": (daqsim.Ripple(2, 0.002, 30.0),),
    "0.8 % at 2x, 0.4 % at 4x (issue 20)": daqsim.ISSUE_RIPPLE,
    "1.6 % at 2x, 0.8 % at 4x": (daqsim.Ripple(2, 0.016, 30.0), daqsim.Ripple(4, 0.008, 100.0)),
}
SOURCES = {
    "encoder": "encoder 360/rev, 100 kHz",
    "counter": "counter 360/rev, 100 kHz",
    "trigger": "trigger (period profile)",
    "trigger_dyno": "trigger + 100 Hz dyno speed",
    "trigger_tacho": "trigger + 50 kHz tacho",
}
OFFSETS = {"digital": 0.0, "counter": 0.0013, "analog": 0.0025, "slow": 0.004}
BEGIN, END = "<!-- rig_accuracy.py: begin -->", "<!-- rig_accuracy.py: end -->"


def measure(run: daqsim.DaqRun, path: Path, source: str) -> dict:
    """Import ``path`` with the angle from ``source`` and compare it with ``run``'s truth."""
    cmap = parse_channel_map(tomllib.loads(daqsim.channel_map(source)))
    result = analyse_rig_file(path, cmap)
    t = run.channels["LIFT"].time_s
    used = np.zeros(t.size, dtype=bool)
    for step in result.steps:
        for i in step.kept:
            used |= (t >= result.cycles.start_s[i]) & (t <= result.cycles.end_s[i])
    angle = result.angle_at(t[used])
    error = angle - run.theta(t[used])
    error -= 360.0 * np.round(np.median(error) / 360.0)
    lift = np.concatenate(
        [
            s.record.channels["valve_lift_mm"] - daqsim.lift_mm(s.record.cam_angle_deg)
            for s in result.steps
        ]
    )
    variation = [s.speed_variation for s in result.steps]
    return {
        "records": len(result.records),
        "cam_rpm": [round(s.cam_rpm, 3) for s in result.steps],
        "angle_error_max_deg": float(np.max(np.abs(error))),
        "angle_error_rms_deg": float(np.sqrt(np.mean(error**2))),
        "lift_error_rms_um": float(1e3 * np.sqrt(np.mean(lift**2))),
        "lift_error_max_um": float(1e3 * np.max(np.abs(lift))),
        "speed_variation": None
        if not np.all(np.isfinite(variation))
        else [float(v) for v in variation],
        "warned": bool(result.warnings),
    }


def table(results: dict) -> str:
    """The Markdown table of ``results['cases']``."""
    head = (
        "| ripple | angle source | angle error max / rms, deg | lift error rms / max, µm "
        "| speed variation (true) | warned |\n| --- | --- | --- | --- | --- | --- |"
    )
    rows = [head]
    for ripple, case in results["cases"].items():
        bound = case["trigger_bound_deg"]
        for key, label in SOURCES.items():
            m = case["sources"][key]
            got, true = m["speed_variation"], case["true_speed_variation"]
            shown = "-" if got is None else f"{min(got):.4f} to {max(got):.4f} ({true:.4f})"
            name = f"{label} (bound {bound:.2f})" if key == "trigger" else label
            rows.append(
                f"| {ripple} | {name} | {m['angle_error_max_deg']:.3f} / "
                f"{m['angle_error_rms_deg']:.3f} | {m['lift_error_rms_um']:.1f} / "
                f"{m['lift_error_max_um']:.0f} | {shown} | {'yes' if m['warned'] else 'no'} |"
            )
    return "\n".join(rows)


def git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True)
    except OSError:
        return None
    return out.stdout.decode().strip() or None


def write_docs(text: str) -> None:
    docs = ROOT / "docs" / "rig-import.md"
    page = docs.read_text()
    start, end = page.index(BEGIN) + len(BEGIN), page.index(END)
    atomic_write_text(docs, page[:start] + "\n" + text + "\n" + page[end:])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/rig_accuracy.json")
    parser.add_argument("--docs", action="store_true", help="update docs/rig-import.md")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    results: dict = {
        "benchmark": "valveid rig import accuracy under speed ripple",
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "command": "python benchmarks/rig_accuracy.py",
        "valveid_version": valveid.__version__,
        "git_commit": git_commit(),
        "spec": {
            "steps_rpm": list(daqsim.DaqSpec().steps_rpm),
            "step_revs": daqsim.DaqSpec().step_revs,
            "sample_rates_hz": daqsim.DaqSpec().fs,
            "group_start_s": OFFSETS,
        },
        "cases": {},
    }
    with tempfile.TemporaryDirectory() as folder:
        for ripple_name, ripple in RIPPLES.items():
            run = daqsim.simulate(ripple=ripple, tacho=True, start_s=OFFSETS)
            path = daqsim.write_mdf(Path(folder) / "run.mf4", run)
            results["cases"][ripple_name] = {
                "ripple": [[r.order, r.amplitude, r.phase_deg] for r in ripple],
                "true_speed_variation": run.speed_variation(),
                "trigger_bound_deg": run.trigger_angle_error_deg(),
                "sources": {key: measure(run, path, key) for key in SOURCES},
            }
    results["wall_s"] = round(time.perf_counter() - started, 1)
    text = table(results)
    print(text)
    print(
        "\n(bound: the largest error of an angle linear in time between triggers under that "
        "ripple, from the truth)"
    )
    atomic_write_text(args.out, json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")
    if args.docs:
        write_docs(text)
        print("updated docs/rig-import.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
