"""Before/after: the forward and identify benchmarks of two source trees, paired in one run.

Run from the repository root, with another checkout (e.g. ``git worktree add ../base main``
or ``git archive BASE | tar -x -C ../base``) as the "before"::

    python benchmarks/paired.py --base ../base [--rounds 3] [--out benchmarks/results/paired.json]

Each round runs ``benchmarks/forward.py --quick`` and ``benchmarks/identify.py --quick`` of the
base tree and of this tree, one after the other in alternating order (ABBA), each tree's
scripts on its own ``src`` (``PYTHONPATH``), so each script measures its own code with its own
API. A warm-up round fills both trees' numba caches first and is not counted. For every
measurement, the ratio this tree / base of each round is kept, and the table shows their
median: above 1 means this tree is slower. Ratios of runs made seconds apart do not depend
on how fast the shared machine happens to be; the spread over rounds shows how far to trust
them. Prints a table and writes JSON atomically. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from common import ROOT, add_out_option, write_results

#: What is compared: benchmark script -> name -> path to the value in its JSON (lower is better).
MEASURES = {
    "forward": {
        "compiled ms per solve (call)": ("compiled", "call_ms_per_solve", "median"),
        "compiled ms per solve (integrate)": ("compiled", "integrate_ms_per_solve", "median"),
        "batch of 32 ms (call)": ("batch", "call_ms_per_batch", "median"),
        "import valveid s": ("startup", "import_valveid", "inner_s", "median"),
    },
    "identify": {
        "likelihood of 32 sets s (fit)": ("results", "likelihood_batch32_s"),
        "likelihood of 32 sets s (sampling)": ("results", "sampling_likelihood_batch32_s"),
        "least squares wall s": ("results", "fit_wall_s"),
        "MCMC wall s per step": ("results", "sample_wall_s", "/", "results", "sample_steps"),
    },
}


def _value(data: dict, path: tuple) -> float:
    if "/" in path:
        i = path.index("/")
        return _value(data, path[:i]) / _value(data, path[i + 1 :])
    for key in path:
        data = data[key]
    return float(data)


def _run(tree: Path, script: str, out: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "VALVEID_NO_PROGRESS": "1"}
    command = [sys.executable, str(tree / "benchmarks" / f"{script}.py"), "--quick"]
    done = subprocess.run(
        [*command, "--out", str(out)], cwd=tree, env=env, capture_output=True, text=True
    )
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stderr[-3000:]}")
    return json.loads(out.read_text())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, required=True, help="the other source tree")
    parser.add_argument("--rounds", type=int, default=3, help="counted rounds (default 3)")
    add_out_option(parser, "paired")
    args = parser.parse_args(argv)
    trees = {"base": args.base.resolve(), "this": ROOT}
    work = Path(tempfile.mkdtemp(prefix="valveid-paired-"))
    ratios: dict[str, list[float]] = {m: [] for ms in MEASURES.values() for m in ms}
    values: dict[str, dict[str, list[float]]] = {t: {m: [] for m in ratios} for t in trees}
    for round_ in range(args.rounds + 1):
        order = ("base", "this") if round_ % 2 else ("this", "base")
        for script, measures in MEASURES.items():
            got = {t: _run(trees[t], script, work / f"{t}-{script}-{round_}.json") for t in order}
            if round_ == 0:
                continue  # warm-up: numba caches of both trees
            for name, path in measures.items():
                base, this = _value(got["base"], path), _value(got["this"], path)
                values["base"][name].append(base)
                values["this"][name].append(this)
                ratios[name].append(this / base)
        print(f"round {round_}/{args.rounds}{' (warm-up)' if round_ == 0 else ''} done")

    print(f"\n{'measurement':38s} {'base':>10s} {'this':>10s} {'this/base':>10s} {'range':>13s}")
    table = []
    for name, r in ratios.items():
        row = {
            "measurement": name,
            "base_median": float(np.median(values["base"][name])),
            "this_median": float(np.median(values["this"][name])),
            "ratio_median": float(np.median(r)),
            "ratios": r,
        }
        table.append(row)
        print(
            f"{name:38s} {row['base_median']:10.4g} {row['this_median']:10.4g} "
            f"{row['ratio_median']:10.3f} {min(r):6.2f}-{max(r):.2f}"
        )
    write_results(args.out, {"base": str(trees["base"]), "rounds": args.rounds, "results": table})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
