"""Simulation-based calibration of the whole estimator: does it say what it knows?

Talts, Betancourt, Simpson, Vehtari and Gelman (2018, arXiv:1804.06788): draw a truth from the
prior, simulate records from the model at it, run the estimator exactly as a user would
(least squares, then MCMC to convergence), and note where the truth falls among the
posterior draws. When the estimator is calibrated, the rank of the truth is uniform over
replicates, parameter by parameter, and a ``level`` central credible interval covers the truth
in a fraction ``level`` of the replicates.

* :func:`replicate` is one replicate of a problem (a template :class:`Problem` whose records
  give the speeds, angles and channels): truths drawn from the problem's own priors (uniform,
  or log-uniform on a log scale, and the nuisance terms' boxes), noise sigmas log-uniform on
  ``sigma_range`` per record and channel (the fit's Jeffreys prior is the limit of these), and
  optionally errors of another kind than the fit assumes (``ar1``: a negative control).
* :func:`coverage_band` and :func:`band_power` size the acceptance test of a coverage: the
  band of hits that a calibrated method leaves with probability at most ``alpha``, and the
  probability that a method of another true coverage falls outside it.
* :func:`rank_uniformity` is the chi-square test of the rank histogram; :func:`table` the
  verdict of a study, per parameter and pooled.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from valveid import seeding
from valveid.defaults import ENSEMBLES
from valveid.errors import ConfigError
from valveid.identification.discrepancy import DiscrepancyLikelihood, fit_discrepancies
from valveid.identification.least_squares import minimize
from valveid.identification.likelihood import NoiseModel
from valveid.identification.mcmc import run_mcmc
from valveid.identification.posterior import Posterior
from valveid.identification.problem import Problem
from valveid.io.records import make_record
from valveid.pipeline.steps import sampling_start

__all__ = [
    "LEVELS",
    "Replicate",
    "band_power",
    "coverage_band",
    "prior_draw",
    "rank_uniformity",
    "replicate",
    "simulate_records",
    "table",
]

#: Credible levels whose coverage is checked.
LEVELS = (0.5, 0.9)
#: Posterior draws the rank of a truth is counted among.
RANK_DRAWS = 99


def prior_draw(problem: Problem, rng: np.random.Generator) -> np.ndarray:
    """One parameter vector from the problem's priors (uniform or log-uniform on their box).

    Raises
    ------
    ConfigError
        For another kind of prior.
    """
    out = np.empty(problem.k)
    for j, name in enumerate(problem.names):
        prior = problem.priors[name]
        if prior.dist == "uniform":
            out[j] = rng.uniform(prior.a, prior.b)
        elif prior.dist == "loguniform":
            out[j] = math.exp(rng.uniform(math.log(prior.a), math.log(prior.b)))
        else:
            raise ConfigError(
                f"calibration draws truths from box priors only; {name}: {prior.dist}"
            )
    return out


def simulate_records(
    problem: Problem,
    theta: np.ndarray,
    sigma: np.ndarray,
    rng: np.random.Generator,
    *,
    ar1: float = 0.0,
) -> list:
    """Records at the template's angles: the model at ``theta`` (with its nuisance terms) plus
    errors of standard deviation ``sigma`` per group (``problem.noise_groups``), white or, with
    ``ar1 > 0``, an AR(1) process in sample order with that lag-one correlation (the same
    marginal sigma)."""
    model = problem.predict_batch(np.asarray(theta, dtype=float)[None, :])
    records = []
    for i, rec in enumerate(problem.records):
        channels = {}
        for c, values in model[i].items():
            g = next(
                j
                for j, grp in enumerate(problem.noise_groups)
                if (grp.record, grp.channel) == (i, c)
            )
            e = rng.standard_normal(values.shape[1])
            if ar1:
                for t in range(1, e.size):
                    e[t] = ar1 * e[t - 1] + math.sqrt(1.0 - ar1 * ar1) * e[t]
            channels[c] = values[0] + sigma[g] * e
        records.append(make_record(rec.cam_angle_deg, rec.cam_rpm, channels, {"synthetic": True}))
    return records


@dataclass(frozen=True)
class Replicate:
    """One replicate: the truth, where it fell among the posterior draws, what covered it.

    Attributes
    ----------
    names : list of str
    truth : numpy.ndarray
    rank : numpy.ndarray
        Per parameter, how many of :data:`RANK_DRAWS` posterior draws lie below the truth.
    covered : dict of float to numpy.ndarray
        Per level, per parameter, whether the central credible interval holds the truth.
    converged : bool
    steps : int
    sigma_truth, sigma_fit : numpy.ndarray
        Noise sigmas per group: drawn, and estimated by least squares.
    width : numpy.ndarray
        Per parameter, the width of the 90 % credible interval.
    """

    names: list[str]
    truth: np.ndarray
    rank: np.ndarray
    covered: dict[float, np.ndarray]
    converged: bool
    steps: int
    sigma_truth: np.ndarray
    sigma_fit: np.ndarray
    width: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "names": self.names,
            "truth": self.truth.tolist(),
            "rank": self.rank.tolist(),
            "covered": {f"{lv:g}": v.tolist() for lv, v in self.covered.items()},
            "converged": self.converged,
            "steps": self.steps,
            "sigma_truth": self.sigma_truth.tolist(),
            "sigma_fit": self.sigma_fit.tolist(),
            "width_90": self.width.tolist(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Replicate:
        """The replicate :meth:`to_dict` wrote."""
        return cls(
            names=list(d["names"]),
            truth=np.asarray(d["truth"], dtype=float),
            rank=np.asarray(d["rank"], dtype=int),
            covered={float(lv): np.asarray(v, dtype=bool) for lv, v in d["covered"].items()},
            converged=bool(d["converged"]),
            steps=int(d["steps"]),
            sigma_truth=np.asarray(d["sigma_truth"], dtype=float),
            sigma_fit=np.asarray(d["sigma_fit"], dtype=float),
            width=np.asarray(d["width_90"], dtype=float),
        )


def replicate(
    template: Problem,
    rng: int | np.random.Generator | None,
    *,
    sigma_range: tuple[float, float],
    ar1: float = 0.0,
    discrepancy: bool = False,
    starts: int = 2,
    sample_options: Mapping[str, Any] | None = None,
    workdir: str | Path | None = None,
) -> Replicate:
    """One simulation-based calibration replicate of the estimator on ``template``'s layout.

    Parameters
    ----------
    template : Problem
        Its records give the speeds, angles and channels; its free names, priors, nuisance
        terms and noise kind are those of every fit.
    rng : int, numpy.random.Generator or None
    sigma_range : tuple of float
        Noise sigmas are drawn log-uniformly on it (channel units), per record and channel.
    ar1 : float
        Lag-one correlation of the errors (0: white, what the fit assumes).
    discrepancy : bool
        Sample with a discrepancy in every record and channel
        (:class:`~valveid.identification.discrepancy.DiscrepancyLikelihood`, its
        hyperparameters fitted at the least-squares optimum), as ``valveid identify`` does
        with ``[models] discrepancy = "gp"``.
    starts : int
        Least-squares starts.
    sample_options : mapping, optional
        Passed to :func:`valveid.identification.mcmc.run_mcmc` (walkers, ensembles,
        max_steps, check_every); the chain starts as :func:`valveid.pipeline.sample` starts one
        (:func:`~valveid.pipeline.steps.sampling_start`).
    workdir : path, optional
        Where the chain goes (a temporary folder by default).
    """
    rng, _ = seeding.generator(rng)
    truth = prior_draw(template, rng)
    groups = template.noise_groups
    lo, hi = (math.log(v) for v in sigma_range)
    sigma = np.exp(rng.uniform(lo, hi, size=len(groups)))
    records = simulate_records(template, truth, sigma, rng, ar1=ar1)
    problem = template.with_records(records)
    fit = minimize(problem, starts=starts, rng=rng, profile=False)
    fitted = problem.with_noise(NoiseModel.from_dict(problem.noise_groups, fit.noise))
    if discrepancy:
        theta = [fit.values[n] for n in fitted.names]
        table = {k: h.discrepancy for k, h in fit_discrepancies(fitted, theta).items()}
        fitted = fitted.with_likelihood(DiscrepancyLikelihood.of(fitted, table))
    options = dict(sample_options or {})
    target, start, scale = sampling_start(fit, fitted, options.get("ensembles", ENSEMBLES))
    own = workdir is None
    folder = Path(tempfile.mkdtemp(prefix="valveid-sbc-")) if own else Path(workdir)
    try:
        path = folder / "post.h5"
        result = run_mcmc(
            target, start, scale, path=path, rng=int(rng.integers(2**31)), overwrite=True, **options
        )
        post = Posterior.load(path)
    finally:
        if own:
            for p in folder.iterdir():
                p.unlink()
            folder.rmdir()
    # random kept samples: spread over steps, walkers and ensembles, so nearly independent
    draws = post.samples[rng.choice(len(post.samples), RANK_DRAWS, replace=False)]
    rank = np.sum(draws < truth[None, :], axis=0)
    covered = {}
    for level in LEVELS:
        q = np.quantile(post.samples, [(1 - level) / 2, (1 + level) / 2], axis=0)
        covered[level] = (q[0] <= truth) & (truth <= q[1])
    fitted_sigma = np.array([g["sigma"] for g in fit.noise["groups"]])
    width = np.diff(np.quantile(post.samples, [0.05, 0.95], axis=0), axis=0)[0]
    return Replicate(
        list(problem.names),
        truth,
        rank,
        covered,
        bool(result.converged),
        result.steps,
        sigma,
        fitted_sigma,
        width,
    )


def coverage_band(n: int, level: float, alpha: float = 0.01) -> tuple[int, int]:
    """Hits of ``n`` intervals of nominal ``level`` that a calibrated method stays within with
    probability at least ``1 - alpha``: ``[lo, hi]``, the ``alpha / 2`` and ``1 - alpha / 2``
    binomial quantiles."""
    lo, hi = stats.binom.ppf([alpha / 2, 1 - alpha / 2], n, level)
    return int(lo), int(hi)


def band_power(n: int, band: tuple[int, int], coverage: float) -> float:
    """Probability that ``n`` intervals of true ``coverage`` give a number of hits outside
    ``band`` (independent intervals): the test's power against that coverage."""
    lo, hi = band
    return float(stats.binom.cdf(lo - 1, n, coverage) + stats.binom.sf(hi, n, coverage))


def rank_uniformity(ranks: Sequence[int], draws: int = RANK_DRAWS, bins: int = 10) -> float:
    """p-value of the chi-square test that ranks in ``0 .. draws`` are uniform, in ``bins``
    equal bins (Talts et al. 2018)."""
    ranks = np.asarray(ranks, dtype=int)
    counts = np.bincount((ranks * bins) // (draws + 1), minlength=bins)
    return float(stats.chisquare(counts).pvalue)


def table(reps: Sequence[Replicate], alpha: float = 0.01) -> dict[str, dict[str, Any]]:
    """Per parameter and ``pooled``: intervals, the rank-uniformity p-value, and per level the
    hits, the binomial band of probability ``1 - alpha`` and whether the hits are inside it;
    for the 90 % intervals the band's power against 85 % and 95 % true coverage."""
    names = reps[0].names
    out: dict[str, dict[str, Any]] = {}
    for j, name in enumerate([*names, "pooled"]):
        cols = list(range(len(names))) if name == "pooled" else [j]
        ranks = [int(r.rank[c]) for r in reps for c in cols]
        n = len(ranks)
        row: dict[str, Any] = {"intervals": n, "rank_uniformity_p": rank_uniformity(ranks)}
        for level in LEVELS:
            hits = int(sum(bool(r.covered[level][c]) for r in reps for c in cols))
            band = coverage_band(n, level, alpha)
            row[f"hits_{level:g}"] = hits
            row[f"coverage_{level:g}"] = hits / n
            row[f"band_{level:g}"] = list(band)
            row[f"inside_{level:g}"] = band[0] <= hits <= band[1]
        band = coverage_band(n, 0.9, alpha)
        row["power_vs_0.85"] = band_power(n, band, 0.85)
        row["power_vs_0.95"] = band_power(n, band, 0.95)
        row["calibrated"] = bool(
            row["rank_uniformity_p"] > alpha and all(row[f"inside_{lv:g}"] for lv in LEVELS)
        )
        out[name] = row
    return out


def format_table(rows: Mapping[str, Mapping[str, Any]]) -> str:
    """:func:`table` as text, one line per parameter."""
    lines = [
        f"{'parameter':30s} {'n':>4s} {'rank p':>7s} {'50 % hits':>16s} {'90 % hits':>16s}"
        "  power vs 85 / 95 %"
    ]
    for name, row in rows.items():
        cells = [f"{name:30s} {row['intervals']:4d} {row['rank_uniformity_p']:7.3f}"]
        for level in LEVELS:
            lo, hi = row[f"band_{level:g}"]
            cells.append(f"{row[f'hits_{level:g}']:5d} [{lo:3d}, {hi:3d}]")
        cells.append(f" {row['power_vs_0.85']:.2f} / {row['power_vs_0.95']:.2f}")
        lines.append(" ".join(cells))
    return "\n".join(lines)
