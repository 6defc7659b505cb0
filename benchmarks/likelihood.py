"""The sampler's likelihood on a published chain: the compiled solves and everything around them.

Run from the repository root::

    python benchmarks/likelihood.py [POSTERIOR.h5] [--draws 440] [--rounds 4] [--base TREE]
                                    [--out benchmarks/results/likelihood.json]

On a chain (default the published demo's, ``reports/demo/posterior.h5``), the sampling problem
that ``valveid sample`` builds for it (``pipeline.steps.sampling_start``: the start states of
the periodic solves predicted around the estimate) evaluates the log posterior of ``--draws``
of the chain's draws in batches of half its walkers, as emcee's red-blue moves evaluate them.
Per batch it counts the wall time of the compiled batch solves
(``compiled.solve_periodic_batch``, timed by a wrapper) and of the rest: building the solver
vectors, the start states, reading the channels off the dense solutions at the records' angles,
the discrepancy's Kalman filter and the priors. ``--base`` names another source tree (a
``git worktree`` or ``git archive`` of an earlier commit): each round then runs both trees in
alternating order (ABBA), each in a fresh process on its own ``src``, after a warm-up round that
fills both numba caches, and the table gives the median of the per-round ratios this / base
(below 1: this tree is faster). Prints a table and writes JSON atomically. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from common import ROOT, add_out_option, write_results

MEASURES = ("wall_ms_per_set", "compiled_ms_per_set", "other_ms_per_set")


def measure(posterior: Path, draws: int, repeats: int = 3) -> dict[str, float]:
    """The fastest of ``repeats`` passes over the draws (this process's ``valveid``)."""
    from valveid.dynamics.solvers import compiled
    from valveid.identification.posterior import Posterior
    from valveid.pipeline.steps import sampling_start

    post = Posterior.load(posterior)
    fit = post.fit_result()
    model, _, _ = sampling_start(fit, post.problem(), post.ensembles)
    rng = np.random.default_rng(0)
    theta = post.samples[rng.choice(len(post.samples), draws, replace=False)]
    batch = post.chains // 2
    solve = compiled.solve_periodic_batch
    spent = [0.0]

    def timed(*args, **kwargs):
        start = time.perf_counter()
        try:
            return solve(*args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - start

    compiled.solve_periodic_batch = timed
    try:
        model.log_posterior(theta[:batch])  # the first call loads the compiled code
        passes = []
        for _ in range(repeats):
            spent[0] = 0.0
            start = time.perf_counter()
            for i in range(0, draws, batch):
                model.log_posterior(theta[i : i + batch])
            passes.append((time.perf_counter() - start, spent[0]))
    finally:
        compiled.solve_periodic_batch = solve
    wall, inner = min(passes)
    return {
        "wall_ms_per_set": 1e3 * wall / draws,
        "compiled_ms_per_set": 1e3 * inner / draws,
        "other_ms_per_set": 1e3 * (wall - inner) / draws,
        "batch": batch,
        "parameters": len(model.names),
        "speeds": len(model.speeds),
    }


def _named(path: Path) -> str:
    """A path as the results name it: within the repository, relative to it."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else path.name


def _commit(tree: Path) -> str:
    """The commit a source tree is checked out at (its folder's name where git cannot say)."""
    done = subprocess.run(
        ["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    )
    return done.stdout.strip() if done.returncode == 0 else tree.name


def _worker(tree: Path, posterior: Path, draws: int) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree / "src")}
    command = [sys.executable, __file__, str(posterior), "--draws", str(draws), "--worker"]
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} ({tree}) failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "posterior", nargs="?", type=Path, default=ROOT / "reports" / "demo" / "posterior.h5"
    )
    parser.add_argument("--draws", type=int, default=440, help="posterior draws (default 440)")
    parser.add_argument("--rounds", type=int, default=4, help="counted rounds (default 4)")
    parser.add_argument("--base", type=Path, help="another source tree to compare with")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    add_out_option(parser, "likelihood")
    args = parser.parse_args(argv)
    posterior = args.posterior.resolve()
    if args.worker:
        print(json.dumps(measure(posterior, args.draws)))
        return 0
    trees = {"this": ROOT} | ({"base": args.base.resolve()} if args.base else {})
    runs: dict[str, list[dict[str, float]]] = {t: [] for t in trees}
    for round_ in range(args.rounds + 1):
        order = list(trees) if round_ % 2 else list(trees)[::-1]
        got = {t: _worker(trees[t], posterior, args.draws) for t in order}
        if round_ == 0:
            continue  # warm-up: the numba caches
        for t in trees:
            runs[t].append(got[t])
        print(f"round {round_}/{args.rounds} done", flush=True)

    rows = []
    print(f"\n{'ms per parameter set':24s} " + " ".join(f"{t:>8s}" for t in trees), end="")
    print(f" {'this/base':>10s} {'range':>11s}" if "base" in trees else "")
    for name in MEASURES:
        row = {"measure": name}
        for t in trees:
            row[t] = float(np.median([r[name] for r in runs[t]]))
        line = f"{name:24s} " + " ".join(f"{row[t]:8.3f}" for t in trees)
        if "base" in trees:
            ratios = [a[name] / b[name] for a, b in zip(runs["this"], runs["base"], strict=True)]
            row["ratio_median"] = float(np.median(ratios))
            row["ratios"] = ratios
            line += f" {row['ratio_median']:10.3f} {min(ratios):5.2f}-{max(ratios):.2f}"
        rows.append(row)
        print(line)
    first = runs["this"][0]
    write_results(
        args.out,
        {
            "benchmark": "likelihood",
            "posterior": _named(posterior),
            "draws": args.draws,
            "rounds": args.rounds,
            "batch": first["batch"],
            "parameters": first["parameters"],
            "speeds": first["speeds"],
            "base": _commit(trees["base"]) if "base" in trees else None,
            "results": rows,
            "runs": runs,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
