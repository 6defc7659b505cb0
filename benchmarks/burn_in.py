"""How much of a chain the burn-in rule costs: the stopping rule replayed on a stored chain.

    python benchmarks/burn_in.py [POSTERIOR.h5] [--fractions 0.5,0.3,0.25,0.2] [--out FILE.json]

The sampler discards the first ``burn_fraction`` of a chain (stored with it;
:data:`~valveid.identification.diagnostics.BURN_FRACTION` for a new chain) and checks the
stopping rule (:func:`~valveid.identification.diagnostics.convergence`) every ``check_every``
steps. This replays those checks on the stored chain (default: the published demo,
``reports/demo/posterior.h5``) with other burn-in fractions and prints, for each, the first
check at which the rule holds and the forward solves it would have cost (steps x walkers). A
chain that stopped at the rule can only say where a smaller fraction would have stopped
*earlier* (a larger one may not hold within the chain: ``-``); the rule itself (R-hat, bulk
and tail ESS, quantile MCSE) is unchanged. Writes ``benchmarks/results/burn_in.json``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from common import ROOT, add_out_option, write_results

sys.path.insert(0, str(ROOT / "src"))

from valveid.identification import checkpoint, diagnostics  # noqa: E402


def first_converged(chain, ensembles: int, names: list[str], every: int, fraction: float):
    """The first check (a multiple of ``every``) at which the rule holds with ``fraction``
    burnt, and the rule's facts there (or at the chain's end when it never holds)."""
    facts = ""
    for steps in range(every, chain.shape[0] + 1, every):
        d = diagnostics.chain_diagnostics(
            chain[:steps], ensembles, burn=diagnostics.burn_in(steps, fraction)
        )
        ok, facts = diagnostics.convergence(d, names)
        if ok:
            return steps, facts
    return None, facts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "posterior", nargs="?", type=Path, default=ROOT / "reports" / "demo" / "posterior.h5"
    )
    parser.add_argument("--fractions", default="0.5,0.3,0.25,0.2")
    add_out_option(parser, "burn_in")
    args = parser.parse_args()
    t0 = time.perf_counter()
    header = checkpoint.read_header(args.posterior)
    chain, _ = checkpoint.read_chain(args.posterior)
    steps, walkers, _ = chain.shape
    print(
        f"{args.posterior}: {steps} steps x {walkers} walkers, {header.ensembles} ensembles, "
        f"sampled with burn-in {header.burn_fraction:g}"
    )
    print(f"{'burn-in':>8} {'stops at':>9} {'solves':>8}  the rule's facts there")
    rows = []
    for fraction in (float(f) for f in args.fractions.split(",")):
        stop, facts = first_converged(
            chain, header.ensembles, list(header.names), header.check_every, fraction
        )
        solves = None if stop is None else stop * walkers
        rows.append({"burn_fraction": fraction, "stops_at": stop, "solves": solves, "facts": facts})
        print(f"{fraction:8.2f} {stop or '-':>9} {solves or '-':>8}  {facts}")
    write_results(
        args.out,
        {
            "posterior": str(
                args.posterior.relative_to(ROOT)
                if args.posterior.is_relative_to(ROOT)
                else args.posterior
            ),
            "steps": steps,
            "walkers": walkers,
            "ensembles": header.ensembles,
            "check_every": header.check_every,
            "burn_fraction": header.burn_fraction,
            "rows": rows,
            "wall_s": time.perf_counter() - t0,
        },
    )


if __name__ == "__main__":
    main()
