"""Bayesian intervals on data with known truth: they cover it, at about the stated rate.

Records are made by the model itself at three camshaft speeds with seeded noise; the free
parameters are alpha, beta and c_cam (c_cam is only weakly identified, so its interval is
wide: covering it is easy, but it must still be honest). The default run checks one data set;
the slow study repeats it over 30 noise seeds and checks that the 90 % intervals cover the truth
at a rate consistent with 90 % (binomial, 99 % acceptance band).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from valveid.identification.least_squares import minimize
from valveid.identification.posterior import Posterior
from valveid.identification.problem import Problem
from valveid.io.records import make_record
from valveid.pipeline import sample

TRUTH = {"alpha": 0.6, "beta": 0.4, "c_cam": 250.0}
SIGMA = {"valve_lift_mm": 0.003, "tappet_disp_mm": 0.001}
SPEEDS = (1000.0, 2000.0, 3000.0)
FREE = list(TRUTH)


def _records(vt, seed: int, step: float = 2.0):
    rng = np.random.default_rng(seed)
    angles = np.arange(-180.0, 180.0, step)
    out = []
    for rpm in SPEEDS:
        frame = vt.simulate(rpm, params=TRUTH, angles_deg=angles).frame
        channels = {
            c: frame[c].to_numpy() + rng.normal(0.0, s, angles.size) for c, s in SIGMA.items()
        }
        out.append(make_record(angles, rpm, channels, {"synthetic": True, "seed": seed}))
    return out


def _intervals(vt, seed: int, path, *, steps: int) -> dict[str, tuple[float, float]]:
    problem = Problem(_records(vt, seed), vt, free=FREE, noise=SIGMA)
    result = minimize(problem, starts=2, rng=seed, profile=False)
    sample(result, path, walkers=12, max_steps=steps, check_every=100, rng=seed)
    summary = Posterior.load(path).to_dict()["parameters"]
    return {n: (summary[n]["q05"], summary[n]["q95"]) for n in FREE}


def test_90_percent_intervals_cover_the_truth(default_vt, tmp_path):
    intervals = _intervals(default_vt, 21, tmp_path / "post.h5", steps=500)
    for name, (lo, hi) in intervals.items():
        assert lo <= TRUTH[name] <= hi, f"{name}: truth {TRUTH[name]} outside [{lo}, {hi}]"
    assert intervals["alpha"][1] - intervals["alpha"][0] < 0.05  # well identified: narrow


@pytest.mark.slow
def test_coverage_study_is_consistent_with_90_percent(default_vt, tmp_path):
    replicates = 30
    hits = 0
    for r in range(replicates):
        intervals = _intervals(default_vt, 100 + r, tmp_path / f"post{r}.h5", steps=1500)
        hits += sum(lo <= TRUTH[n] <= hi for n, (lo, hi) in intervals.items())
    n = replicates * len(FREE)
    lo, hi = stats.binom.ppf([0.005, 0.995], n, 0.9)
    print(f"\n{hits} of {n} 90 % intervals cover the truth (99 % band {lo:.0f}-{hi:.0f})")
    assert lo <= hits <= hi, f"{hits} of {n} intervals cover the truth; expected {lo}-{hi}"
