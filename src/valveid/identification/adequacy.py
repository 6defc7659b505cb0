"""Does the model fit the records? Residual diagnostics per record and channel.

For each record and channel, at a parameter vector (the least-squares optimum, or the posterior
median):

* **residual RMS against an independent noise estimate.** The estimate does not use the model:
  the cycle-to-cycle standard error of a record made by ``valveid import`` when the record says
  it (``mean_stderr_<channel>``), else the record's own scatter on the base circle, from second
  differences of the data, ``sum (y[i+1] - 2 y[i] + y[i-1])^2 / (6 m)``, which a smooth signal
  (a valve at rest, a slow surge of the seat) does not enter. Under an adequate model the ratio
  of the squares follows an F distribution; the RMS ratio and its p-value are reported.
* **residual autocorrelation** at lags 1 to :data:`LAGS`, with its null band ``+-1.96/sqrt(n)``
  and the Ljung-Box statistic and p-value (white residuals under an adequate model).
* **where the misfit is**: windows of about :data:`WINDOW_DEG` cam degrees, one starting every
  half window, whose mean square residual exceeds the noise estimate beyond chance (an F test
  per window, the estimate's own degrees of freedom counted, at the test's level shared by the
  record's windows: Bonferroni), merged into cam-angle ranges.

A record and channel is a *misfit* when the residual RMS exceeds the noise by more than
:data:`RMS_RATIO_RELEVANT` beyond chance, when the residuals are autocorrelated (Ljung-Box), or
when a window is flagged; the verdict names the speed, the channel and the cam-angle ranges.
The verdict is one test of the whole fit: :func:`assess` shares :data:`ALPHA`, the probability
that it calls a correct model a misfit, among the three tests of every record channel
(Bonferroni), so that a fit of many records is not called a misfit by chance alone.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd
from scipy import stats

#: Family-wise level of the verdict: the largest probability that it calls a correct model
#: (white residuals at the noise level) a misfit, over every record channel and test.
ALPHA = 0.05
#: The tests of a record channel that share the level (RMS, Ljung-Box, windows).
TESTS = 3
LAGS = 10
WINDOW_DEG = 10.0
RMS_RATIO_RELEVANT = 1.1
#: Cam degrees left out of the base-circle noise estimate after the kinematic valve closing
#: (the seat impact rings) and before its opening.
BASE_CIRCLE_MARGIN_DEG = (10.0, 30.0)
#: The second-difference variance estimator's effective degrees of freedom per sample
#: (its variance is 35/9 sigma^4 / m, that of a chi-square with 18 m / 35 degrees of freedom).
SECOND_DIFFERENCE_DOF = 18.0 / 35.0


@dataclass(frozen=True)
class ChannelAdequacy:
    """The diagnostics of one record's channel.

    Attributes
    ----------
    record : str
        The record's name (its file name, or its index).
    cam_rpm : float
    channel : str
    n : int
        Samples.
    residual_rms : float
        In the channel's unit.
    noise_estimate : float
        The independent noise estimate (channel unit), ``nan`` if none could be made.
    noise_dof : float
        Its effective degrees of freedom.
    noise_source : str
    rms_ratio, rms_p : float
        Residual RMS over the noise estimate, and the p-value of its square under an adequate
        model.
    acf : list of float
        Residual autocorrelation at lags 1 to :data:`LAGS`.
    acf_band : float
        The null band ``1.96 / sqrt(n)``.
    ljung_box_q, ljung_box_p : float
    misfit_ranges_deg : list of tuple
        Cam-angle ranges (record angles) where the misfit exceeds the noise beyond chance.
    verdict : str
        ``"adequate"``, ``"misfit"`` or ``"not assessed"`` (no noise estimate).
    reasons : list of str
    """

    record: str
    cam_rpm: float
    channel: str
    n: int
    residual_rms: float
    noise_estimate: float
    noise_dof: float
    noise_source: str
    rms_ratio: float
    rms_p: float
    acf: list[float]
    acf_band: float
    ljung_box_q: float
    ljung_box_p: float
    misfit_ranges_deg: list[tuple[float, float]]
    verdict: str
    reasons: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Adequacy:
    """Adequacy of a fit over every record and channel."""

    channels: list[ChannelAdequacy]

    @property
    def adequate(self) -> bool:
        """No record and channel is a misfit."""
        return all(c.verdict != "misfit" for c in self.channels)

    @property
    def verdict(self) -> str:
        """One line: "adequate", or every misfit with its speed, channel and angle ranges."""
        bad = [c for c in self.channels if c.verdict == "misfit"]
        if not bad:
            assessed = sum(c.verdict == "adequate" for c in self.channels)
            return f"adequate: the residuals look like the noise in {assessed} record channels"
        parts = []
        for c in bad:
            where = ", ".join(f"{a:.0f} to {b:.0f} deg" for a, b in c.misfit_ranges_deg)
            parts.append(
                f"{c.channel} at {c.cam_rpm:g} camshaft rpm ({'; '.join(c.reasons)}"
                + (f"; at {where}" if where else "")
                + ")"
            )
        return "misfit: " + "; ".join(parts)

    def to_pandas(self) -> pd.DataFrame:
        """One row per record and channel."""
        rows = []
        for c in self.channels:
            d = asdict(c)
            d["acf_lag1"] = d["acf"][0] if d["acf"] else math.nan
            d["misfit_ranges_deg"] = "; ".join(f"{a:.1f}..{b:.1f}" for a, b in c.misfit_ranges_deg)
            d["reasons"] = "; ".join(c.reasons)
            del d["acf"]
            rows.append(d)
        return pd.DataFrame(rows)

    def to_dict(self) -> dict:
        """JSON form."""
        return {
            "verdict": self.verdict,
            "adequate": self.adequate,
            "channels": [asdict(c) for c in self.channels],
        }


def base_circle_noise(
    angle_deg: np.ndarray, values: np.ndarray, at_rest: np.ndarray
) -> tuple[float, float]:
    """Noise standard deviation from second differences of ``values`` where ``at_rest``, and its
    effective degrees of freedom; ``(nan, 0)`` with fewer than 20 usable points."""
    keep = at_rest[:-2] & at_rest[1:-1] & at_rest[2:]
    d2 = values[2:] - 2.0 * values[1:-1] + values[:-2]
    d2 = d2[keep]
    if d2.size < 20:
        return math.nan, 0.0
    return math.sqrt(float(np.mean(d2 * d2)) / 6.0), SECOND_DIFFERENCE_DOF * d2.size


def autocorrelation(r: np.ndarray, lags: int) -> np.ndarray:
    """Sample autocorrelation of ``r`` about its mean at lags ``1 .. lags``."""
    x = r - r.mean()
    den = float(x @ x)
    if den == 0.0:
        return np.zeros(lags)
    return np.array([float(x[k:] @ x[:-k]) / den for k in range(1, lags + 1)])


def _misfit_ranges(
    angle_deg: np.ndarray, r: np.ndarray, sigma: float, dof: float, level: float
) -> list[tuple[float, float]]:
    """Cam-angle ranges whose windowed mean square exceeds ``sigma^2`` beyond chance: an F test
    per window (``sigma`` is itself an estimate with ``dof`` degrees of freedom), the windows
    of ``w`` samples starting every ``w // 2``, at ``level`` shared by all of them (Bonferroni:
    valid however the overlapping windows depend on each other); overlapping flagged windows
    are merged."""
    spacing = float(np.median(np.diff(angle_deg)))
    w = max(5, int(round(WINDOW_DEG / spacing)))
    if r.size < 2 * w:
        return []
    starts = np.arange(0, r.size - w + 1, w // 2)
    ms = np.convolve(r * r, np.ones(w) / w, mode="valid")[starts]
    limit = stats.f.ppf(1.0 - level / starts.size, w, dof) * sigma * sigma
    ranges: list[list[int]] = []
    for i in starts[ms > limit]:
        if ranges and i <= ranges[-1][1] + 1:
            ranges[-1][1] = i + w - 1
        else:
            ranges.append([int(i), int(i + w - 1)])
    return [(float(angle_deg[a]), float(angle_deg[b])) for a, b in ranges]


def assess_channel(
    record: str,
    cam_rpm: float,
    channel: str,
    angle_deg: np.ndarray,
    data: np.ndarray,
    residuals: np.ndarray,
    at_rest: np.ndarray,
    *,
    stated_noise: float | None = None,
    dof: int = 0,
    level: float = ALPHA / TESTS,
) -> ChannelAdequacy:
    """Diagnostics of one record's channel.

    Parameters
    ----------
    angle_deg, data, residuals : numpy.ndarray
        The record's angles (increasing), its measured values and the residuals there.
    at_rest : numpy.ndarray
        Boolean, where the record is on the base circle away from the lift event.
    stated_noise : float, optional
        The noise of the record itself when its maker stated it (an imported record's
        cycle-to-cycle standard error); it replaces the base-circle estimate.
    dof : int
        Free parameters of the fit, taken from the residuals' degrees of freedom.
    level : float
        The level of each of the channel's three tests (:func:`assess` shares :data:`ALPHA`
        among the tests of every record channel).
    """
    n = residuals.size
    rms = float(np.sqrt(np.mean(residuals * residuals)))
    if stated_noise is not None and math.isfinite(stated_noise) and stated_noise > 0:
        sigma, nu2, source = float(stated_noise), 1e6, "cycle-to-cycle standard error (import)"
    else:
        sigma, nu2 = base_circle_noise(angle_deg, data, at_rest)
        source = "base-circle second differences"
    acf = autocorrelation(residuals, LAGS)
    lb_q = float(n * (n + 2) * np.sum(acf * acf / (n - np.arange(1, LAGS + 1))))
    lb_p = float(stats.chi2.sf(lb_q, LAGS))
    reasons = []
    if not math.isfinite(sigma):
        ratio, p_rms, ranges, verdict = math.nan, math.nan, [], "not assessed"
        reasons.append("no independent noise estimate (too few base-circle samples)")
    else:
        ratio = rms / sigma
        nu1 = max(n - dof, 1)
        p_rms = float(stats.f.sf(ratio * ratio, nu1, nu2))
        ranges = _misfit_ranges(angle_deg, residuals - residuals.mean(), sigma, nu2, level)
        if p_rms < level and ratio > RMS_RATIO_RELEVANT:
            reasons.append(f"residual rms {ratio:.2f} x the noise")
        if lb_p < level:
            reasons.append(f"correlated residuals (lag-1 {acf[0]:.2f})")
        if ranges:
            reasons.append("local misfit")
        verdict = "misfit" if reasons else "adequate"
    return ChannelAdequacy(
        record=record,
        cam_rpm=float(cam_rpm),
        channel=channel,
        n=int(n),
        residual_rms=rms,
        noise_estimate=float(sigma),
        noise_dof=float(nu2),
        noise_source=source,
        rms_ratio=float(ratio),
        rms_p=float(p_rms),
        acf=[float(a) for a in acf],
        acf_band=float(1.96 / math.sqrt(n)),
        ljung_box_q=lb_q,
        ljung_box_p=lb_p,
        misfit_ranges_deg=ranges,
        verdict=verdict,
        reasons=reasons,
    )


def at_rest_mask(kinematic_lift_m: np.ndarray, angle_deg: np.ndarray) -> np.ndarray:
    """Where the kinematic valve lift is zero, :data:`BASE_CIRCLE_MARGIN_DEG` away from the lift
    event (before its opening, after its closing), for angles over at most one revolution."""
    lifted = kinematic_lift_m > 1e-9
    if not lifted.any():
        return np.ones(angle_deg.size, dtype=bool)
    before, after = BASE_CIRCLE_MARGIN_DEG
    open_deg, close_deg = angle_deg[lifted][0], angle_deg[lifted][-1]
    return ~lifted & ((angle_deg < open_deg - before) | (angle_deg > close_deg + after))


def assess(problem, theta: Sequence[float]) -> Adequacy:
    """Adequacy of ``problem``'s records at ``theta``.

    Parameters
    ----------
    problem : valveid.identification.problem.Problem
    theta : sequence of float
        Free parameters and nuisance terms, as the problem orders them.
    """
    raw = problem.raw_residuals(theta)
    values = problem.values(theta)
    fm = problem.valvetrain.forward_model
    kin = fm.kinematics
    grid = np.append(kin.cam_angle_rad, kin.cam_angle_rad[0] + 2 * np.pi)
    lift = np.append(kin.valve_lift_m, kin.valve_lift_m[0])
    out = []
    level = ALPHA / (TESTS * sum(len(res) for res in raw))
    for i, (rec, res) in enumerate(zip(problem.records, raw, strict=True)):
        name = rec.path.rsplit("/", 1)[-1] if rec.path else f"record {i}"
        cols = problem.nuisance_columns(i)
        phase = float(np.asarray(theta)[cols["phase"]]) if "phase" in cols else 0.0
        angle = np.radians(rec.cam_angle_deg + phase)
        kin_lift = np.interp(np.mod(angle - grid[0], 2 * np.pi) + grid[0], grid, lift)
        rest = at_rest_mask(kin_lift, rec.cam_angle_deg)
        for c, r in res.items():
            stated = rec.metadata.get(f"mean_stderr_{c}")
            out.append(
                assess_channel(
                    name,
                    rec.cam_rpm,
                    c,
                    rec.cam_angle_deg,
                    rec.channels[c],
                    -r,
                    rest,
                    stated_noise=float(stated) if stated is not None else None,
                    dof=len(values),
                    level=level,
                )
            )
    return Adequacy(out)
