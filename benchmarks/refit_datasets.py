"""Least-squares fit of a dataset folder with the demo's setting: alpha and beta as the model
sees them.

Run from the repository root::

    python benchmarks/refit_datasets.py --data src/valveid/datasets/rig_synthetic_A [--out F.json]

The fit is the demo's first step (records at 1600, 2400 and 3000 camshaft rpm; alpha, beta,
c_cam, c_tappet and c_valve free; a phase and an offset per channel shared by the records;
noise estimated; 4 starts, seed 1). It uses only the identification API that older checkouts
have too, so ``PYTHONPATH=OLD/src python benchmarks/refit_datasets.py --data OLD/datasets/...``
fits with an older model (how the before/after tables of model changes are made). Prints each
free parameter with its standard error and the truth from the folder's ``../truth.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import valveid

try:  # the layout since the pipeline layer
    from valveid.identification.least_squares import minimize as fit
    from valveid.pipeline.demo import DEMO_FREE
    from valveid.pipeline.steps import build_problem
except ImportError:  # older checkouts
    from valveid.identification.workflow import DEMO_FREE, build_problem

    from valveid.identification.least_squares import fit


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="folder of rec_*.csv records")
    ap.add_argument("--out", type=Path, default=None, help="JSON result")
    args = ap.parse_args()
    records = sorted(args.data.glob("rec_*.csv"))[1:]
    problem = build_problem(
        records,
        valveid.Valvetrain.default(),
        free=DEMO_FREE,
        nuisance={"phase": True, "offset": True, "shared": True},
    )
    try:
        result = fit(problem, starts=4, rng=1)
    except TypeError:  # older checkouts name the seed seed
        result = fit(problem, starts=4, seed=1)
    truth_file = args.data.parent / "truth.json"
    truth = json.loads(truth_file.read_text())["parameters"] if truth_file.exists() else {}
    rows = {
        name: {
            "value": result.values[name],
            "stderr": result.stderr[name],
            "truth": truth.get(name),
        }
        for name in result.values
    }
    print(f"{args.data}  ({valveid.__file__})")
    for name, row in rows.items():
        t = row["truth"]
        dist = f"{(row['value'] - t) / row['stderr']:+.1f} se" if t is not None else ""
        print(f"  {name:28s} {row['value']:12.6g} +- {row['stderr']:.3g}  truth {t}  {dist}")
    print(f"  noise {result.channel_sigma()}")
    if args.out:
        args.out.write_text(
            json.dumps(
                {"data": str(args.data), "rows": rows, "noise": result.channel_sigma()}, indent=2
            )
            + "\n"
        )


if __name__ == "__main__":
    main()
