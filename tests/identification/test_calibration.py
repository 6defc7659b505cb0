"""Simulation-based calibration (Talts et al. 2018) of the whole estimator, small enough for CI.

Every replicate draws a truth from the prior and noise sigmas per record and channel, makes
records, and runs least squares and MCMC to convergence exactly as ``valveid fit`` and
``valveid sample`` do (sigmas estimated; the ensembles, the stopping rule). On the surrogate
valve train (``surrogate.py``: the real Problem, an explicit solution) so that a replicate
costs seconds. The code paths: sigmas estimated without nuisance terms, with a phase and
offsets per record, with shared ones. Pooled over them, the ranks of the truths must be
uniform and the 50 and 90 % intervals must cover at their nominal rates within a binomial
band whose power the test prints; a negative control (AR(1) errors, which the white-noise model
takes for independent ones) must fail the same band. The slow study
(``test_calibration_study_has_power``) repeats it with enough replicates that 85 % or 95 %
true coverage of the 90 % intervals is detected with probability at least 0.9; the study on
the real valve train is ``benchmarks/calibration.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from surrogate import surrogate_valvetrain

from valveid.identification.problem import Problem
from valveid.io.records import make_record
from valveid.pipeline.calibration import (
    LEVELS,
    RANK_DRAWS,
    band_power,
    coverage_band,
    rank_uniformity,
    replicate,
    table,
)

ROOT = Path(__file__).resolve().parents[2]
FREE = ["alpha", "beta", "c_cam"]
BOX = {"alpha": (0.45, 0.75), "beta": (0.25, 0.55)}
SIGMA_RANGE = (0.001, 0.004)  # mm
SAMPLE = {"max_steps": 4000, "check_every": 50}
PATHS = {
    "sigma estimated": False,
    "nuisance per record": {
        "phase": True,
        "offset": True,
        "offset_channels": ["valve_lift_mm"],
        "phase_bound_deg": 0.5,
        "offset_bound": 0.02,
    },
    "shared nuisance": {
        "phase": True,
        "offset": True,
        "shared": True,
        "phase_bound_deg": 0.5,
        "offset_bound": 0.02,
    },
}


def _template(nuisance) -> Problem:
    angles = np.arange(-180.0, 180.0, 3.0)
    zeros = {c: np.zeros(angles.size) for c in ("valve_lift_mm", "tappet_disp_mm")}
    records = [make_record(angles, rpm, zeros) for rpm in (1600.0, 3000.0)]
    return Problem(records, surrogate_valvetrain(), free=FREE, nuisance=nuisance, bounds=BOX)


def _study(replicates: dict[str, int], seed: int, *, ar1: float = 0.0, discrepancy: bool = False):
    out = []
    for i, (path, n) in enumerate(replicates.items()):
        template = _template(PATHS[path])
        for r in range(n):
            rep = replicate(
                template,
                np.random.default_rng([seed, i, r]),
                sigma_range=SIGMA_RANGE,
                ar1=ar1,
                discrepancy=discrepancy,
                sample_options=SAMPLE,
            )
            out.append((path, rep))
    return out


def _pooled(reps):
    ranks = np.concatenate([rep.rank for _, rep in reps])
    hits = {lv: int(sum(rep.covered[lv].sum() for _, rep in reps)) for lv in LEVELS}
    return ranks, hits, ranks.size


def _verdict(reps, alpha: float = 0.01) -> tuple[bool, str]:
    ranks, hits, n = _pooled(reps)
    p_rank = rank_uniformity(ranks, RANK_DRAWS, bins=10)
    lines, ok = [f"{n} intervals per level; rank uniformity p = {p_rank:.3g}"], p_rank > alpha
    for level in LEVELS:
        band = coverage_band(n, level, alpha)
        inside = band[0] <= hits[level] <= band[1]
        ok &= inside
        power = ""
        if level == 0.9:
            power = (
                f"; power against 85 % {band_power(n, band, 0.85):.2f}, "
                f"against 95 % {band_power(n, band, 0.95):.2f}"
            )
        lines.append(f"{100 * level:.0f} %: {hits[level]} hits, band {band}{power}")
    return ok, "\n".join(lines)


@pytest.fixture(scope="module")
def study():
    return _study({"sigma estimated": 12, "nuisance per record": 4, "shared nuisance": 4}, 19)


def test_replicates_converge_and_estimate_the_noise(study):
    for path, rep in study:
        assert rep.converged, (path, rep.steps)
        # each record's channel has its own sigma, estimated within 25 % of the one drawn
        np.testing.assert_allclose(rep.sigma_fit, rep.sigma_truth, rtol=0.25)
    names = {path: rep.names for path, rep in study}
    assert len(names["nuisance per record"]) == 3 + 2 * 2 and len(names["shared nuisance"]) == 6


def test_ranks_are_uniform_and_intervals_cover_at_their_rate(study):
    ok, text = _verdict(study)
    print("\n" + text)
    assert ok, text


def test_negative_control_correlated_errors_fail_the_same_test():
    """AR(1) errors with correlation 0.9: about 19 times fewer independent samples than the
    white-noise model counts, so its intervals are far too narrow; the test must say so."""
    control = _study({"sigma estimated": 4}, 23, ar1=0.9)
    ok, text = _verdict(control)
    print("\n" + text)
    assert not ok, text
    _, hits, n = _pooled(control)
    assert hits[0.9] < coverage_band(n, 0.9)[0]  # fails by covering too rarely


@pytest.mark.slow
def test_with_the_discrepancy_the_correlated_errors_are_covered():
    """The negative control's AR(1) errors (correlation 0.9, a smooth misfit the white model
    cannot see), sampled with the discrepancy of ``[models] discrepancy = "gp"``: the same
    verdict passes."""
    control = _study({"sigma estimated": 8}, 23, ar1=0.9, discrepancy=True)
    ok, text = _verdict(control)
    print("\n" + text)
    assert ok, text


@pytest.mark.slow
def test_on_white_errors_the_discrepancy_keeps_the_intervals_narrow():
    """Records without any misfit (white errors), the same replicates sampled without and with
    the discrepancy: every 90 % interval with it is at most 1.5 times as wide, and they cover."""
    plain = _study({"sigma estimated": 8}, 29)
    with_gp = _study({"sigma estimated": 8}, 29, discrepancy=True)
    ratios = np.array([b.width / a.width for (_, a), (_, b) in zip(plain, with_gp, strict=True)])
    print(f"\nwidth ratios: median {np.median(ratios):.3f}, max {ratios.max():.3f}")
    assert ratios.max() <= 1.5
    ok, text = _verdict(with_gp)
    assert ok, text


def test_coverage_band_and_its_power_are_binomial():
    lo, hi = coverage_band(700, 0.9, 0.01)
    assert (lo, hi) == (609, 650)
    assert band_power(700, (lo, hi), 0.9) <= 0.01 + 1e-12
    assert band_power(700, (lo, hi), 0.85) > 0.9 and band_power(700, (lo, hi), 0.95) > 0.9
    assert band_power(600, coverage_band(600, 0.9), 0.85) < 0.9  # 600 would not do
    # the old study's band: 90 pooled intervals, [73, 87], detected 85 or 95 % rarely
    assert band_power(90, (73, 87), 0.85) < 0.25 and band_power(90, (73, 87), 0.95) < 0.35
    rng = np.random.default_rng(0)
    assert rank_uniformity(rng.integers(0, RANK_DRAWS + 1, 500)) > 0.001
    assert rank_uniformity(np.minimum(rng.integers(0, 140, 500), RANK_DRAWS)) < 1e-6


def write_results(path: Path, results: dict) -> None:
    path.write_text(json.dumps(results, indent=2, default=float) + "\n")


@pytest.mark.slow
def test_calibration_study_has_power():
    """720 intervals per level (sigmas estimated; with shared nuisance terms): a band that
    85 % or 95 % true coverage leaves with probability above 0.9. Writes its table to
    benchmarks/results/calibration_surrogate.json."""
    reps = _study({"sigma estimated": 160, "shared nuisance": 40}, 29)
    ok, text = _verdict(reps)
    _, _, n = _pooled(reps)
    band = coverage_band(n, 0.9)
    print("\n" + text)
    rows = {path: table([rep for p, rep in reps if p == path]) for path in dict(reps)}
    write_results(
        ROOT / "benchmarks" / "results" / "calibration_surrogate.json",
        {"pooled": text, "tables": rows, "replicates": [(p, r.to_dict()) for p, r in reps]},
    )
    assert band_power(n, band, 0.85) > 0.9 and band_power(n, band, 0.95) > 0.9
    assert ok, text
