"""The verdict's sampling line for a chain that stopped short of the rule, also where the
diagnostics could not be computed yet (too few kept steps: R-hat and ESS are NaN)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pandas as pd

from valveid.reporting.verdict import _sampling


def data(rhat, ess):
    table = pd.DataFrame(
        {"parameter": ["alpha", "beta"], "rhat": rhat, "ess_bulk": ess, "ess_tail": ess}
    )
    mcmc = {"converged": False, "steps": 12, "ensembles": 2, "walkers": 12}
    return SimpleNamespace(provenance={"mcmc": mcmc}, diagnostics_table=table)


def test_an_unconverged_chain_names_its_worst_diagnostics():
    found = _sampling(data([1.2, 1.05], [30.0, 80.0]))
    assert found.status == "warning"
    assert "R-hat up to 1.2 (alpha" in found.text
    assert "effective sample size down to 30 (alpha" in found.text


def test_a_chain_too_short_for_its_diagnostics_says_so():
    """All NaN: pandas' idxmax raised here, and the report of a 12-step chain stopped."""
    found = _sampling(data([math.nan, math.nan], [math.nan, math.nan]))
    assert found.status == "warning"
    assert "no R-hat yet" in found.text and "no effective sample size yet" in found.text
    assert "Sample longer: valveid sample --resume" in found.text
