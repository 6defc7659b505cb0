"""The paper variant's cost per revolution at the bundled speeds, to compare two checkouts.

Run from the repository root, alternating the checkouts in one session (the machine's speed
drifts)::

    git archive c342f54 src | tar -x -C /tmp/base
    for i in 1 2 3; do
        PYTHONPATH=/tmp/base/src python benchmarks/paper_cost.py
        python benchmarks/paper_cost.py
    done

Each run prints one line: the checkout, and per camshaft speed the fastest of 30 settled
``Valvetrain.default().simulate()`` integrations per revolution (``SimulationResult.wall_s``,
the least disturbed by other work), with the steps and right-hand-side evaluations of a solve:
equal counts and times mean an unchanged cost. It uses only the API older checkouts have.
"""

from __future__ import annotations

import sys

import valveid

SPEEDS = (800.0, 1600.0, 2400.0, 3000.0)
REPEATS = 30


def main() -> int:
    vt = valveid.Valvetrain.default()
    cells = []
    for rpm in SPEEDS:
        vt.simulate(rpm)
        runs = [vt.simulate(rpm) for _ in range(REPEATS)]
        best = min(r.wall_s / r.revolutions for r in runs)
        r = runs[-1]
        cells.append(
            f"{rpm:.0f} rpm {best * 1e3:.3f} ms/rev ({r.revolutions} revs, {r.nsteps} steps, "
            f"{r.nfev} evaluations)"
        )
    print(f"{valveid.__file__}: " + "; ".join(cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
