"""Scale-out benchmark: a batch of fits on 1 and 2 workers, process pool and Dask.

Run from the repository root::

    python benchmarks/scaleout.py [--out benchmarks/results/scaleout.json]

Makes 6 engines' synthetic records (one record each, 2 deg, 1500-2750 camshaft rpm, known
alpha), then fits every engine (free alpha and beta, 2 starts) with ``valveid.scaleout.fit_many``
serially, on a process pool of 1 and of 2 workers, and on a local Dask cluster of 2 workers.
Wall time includes starting the workers (numba loads its cache in each). Prints a table and
writes JSON; nothing is asserted. Results are identical on every executor (the tests check).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

import valveid
from valveid.io.atomic import atomic_write_text
from valveid.io.records import make_record, write_record
from valveid.scaleout import fit_many, group_records, make_executor

ROOT = Path(__file__).resolve().parents[1]
ENGINES = 6


def _records(folder: Path) -> dict[str, list[str]]:
    vt = valveid.Valvetrain.default()
    rng = np.random.default_rng(0)
    for i in range(ENGINES):
        alpha = 0.55 + 0.05 * i
        res = vt.simulate(1500.0 + 250.0 * i, params={"alpha": alpha}, step_deg=2.0)
        lift = res.frame["valve_lift_mm"].to_numpy() + rng.normal(0, 0.003, len(res.frame))
        (folder / f"engine{i}").mkdir(parents=True)
        write_record(
            folder / f"engine{i}" / "rec.csv",
            make_record(res.frame["cam_angle_deg"], res.cam_rpm, {"valve_lift_mm": lift}),
        )
    return group_records(folder, by="subfolder")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/scaleout.json")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="valveid-scaleout-"))
    groups = _records(work / "records")
    runs = {
        "serial": ("serial", None),
        "process x1": ("process", 1),
        "process x2": ("process", 2),
        "dask x2": ("dask", 2),
    }
    wall = {}
    for label, (kind, workers) in runs.items():
        start = time.perf_counter()
        with make_executor(kind, workers=workers) as executor:
            fit_many(
                groups,
                out_dir=work / label.replace(" ", "_"),
                free=["alpha", "beta"],
                starts=2,
                seed=1,
                executor=executor,
            )
        wall[label] = time.perf_counter() - start
        print(f"{label:12s} {wall[label]:7.2f} s")
    speedup = {
        "process x2 vs x1": wall["process x1"] / wall["process x2"],
        "dask x2 vs process x1": wall["process x1"] / wall["dask x2"],
        "process x2 vs serial": wall["serial"] / wall["process x2"],
    }
    for key, value in speedup.items():
        print(f"{key:24s} {value:5.2f}x")
    out = {
        "wall_s": wall,
        "speedup": speedup,
        "groups": ENGINES,
        "free": ["alpha", "beta"],
        "starts": 2,
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
