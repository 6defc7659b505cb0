"""The residual diagnostics on residuals made here, with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from valveid.identification.adequacy import (
    assess_channel,
    autocorrelation,
    base_circle_noise,
)


def test_base_circle_noise_ignores_a_smooth_signal():
    """Noise sd 2 on a slow oscillation of amplitude 50 (a surge of the seat) sampled every
    0.25 deg: the second-difference estimate is 2 within 10 %; the plain standard deviation of
    the same samples would be 18 times too large."""
    rng = np.random.default_rng(1)
    angle = np.arange(-180.0, -80.0, 0.25)
    smooth = 50.0 * np.sin(np.radians(angle) * 3.0)
    y = smooth + rng.normal(0.0, 2.0, angle.size)
    sigma, dof = base_circle_noise(angle, y, np.ones(angle.size, dtype=bool))
    assert sigma == pytest.approx(2.0, rel=0.1)
    assert np.std(y) > 10 * 2.0
    assert 0.4 * angle.size < dof < 0.6 * angle.size


def test_autocorrelation_of_an_ar1_series():
    rng = np.random.default_rng(2)
    e = np.zeros(20000)
    for i in range(1, e.size):
        e[i] = 0.6 * e[i - 1] + rng.normal()
    acf = autocorrelation(e, 3)
    np.testing.assert_allclose(acf, [0.6, 0.36, 0.216], atol=0.03)


def channel(residuals, data=None, **kw):
    n = residuals.size
    angle = np.linspace(-180.0, 180.0, n, endpoint=False)
    rest = (angle < -100.0) | (angle > 110.0)
    if data is None:
        data = np.random.default_rng(9).normal(0.0, 1.0, n)
    return assess_channel("r", 3000.0, "tappet_disp_mm", angle, data, residuals, rest, **kw)


def test_white_residuals_at_the_noise_are_adequate_and_a_local_misfit_is_found():
    """Residuals of the data's own noise level are adequate; a bump of 4 noise sd over 10 deg
    at 60 deg is a local misfit whose range holds 60 deg; residuals twice the noise are a
    misfit by their RMS; AR(1) residuals are a misfit by their correlation."""
    rng = np.random.default_rng(3)
    n = 1440
    angle = np.linspace(-180.0, 180.0, n, endpoint=False)
    white = rng.normal(0.0, 1.0, n)
    ok = channel(white)
    assert ok.verdict == "adequate" and ok.rms_ratio == pytest.approx(1.0, abs=0.15)
    bump = white + 4.0 * np.exp(-0.5 * ((angle - 60.0) / 3.0) ** 2)
    local = channel(bump)
    assert local.verdict == "misfit" and "local misfit" in local.reasons
    assert any(a <= 60.0 <= b for a, b in local.misfit_ranges_deg)
    loud = channel(2.0 * white)
    assert loud.verdict == "misfit" and loud.rms_ratio == pytest.approx(2.0, rel=0.15)
    ar = np.zeros(n)
    for i in range(1, n):
        ar[i] = 0.5 * ar[i - 1] + rng.normal(0.0, np.sqrt(0.75))
    corr = channel(ar)
    assert corr.verdict == "misfit" and corr.ljung_box_p < 1e-6


def test_a_stated_noise_replaces_the_base_circle_estimate():
    res = np.random.default_rng(4).normal(0.0, 1.0, 500)
    c = channel(res, stated_noise=0.5)
    assert c.noise_estimate == 0.5 and "import" in c.noise_source
    assert c.rms_ratio == pytest.approx(2.0, rel=0.1) and c.verdict == "misfit"


def test_a_correct_model_is_called_a_misfit_at_most_at_the_family_level():
    """The verdict is one test of the whole fit: on residuals that are the records' own white
    noise (a correct model), in the six record channels of rig A's three records (their cam
    angles, 400 to 750 samples each), ``assess`` calls the fit a misfit in at most ALPHA of
    1000 replicates (with three binomial standard errors). Each channel tested at a level of
    its own (0.01 a test) said misfit in about 18 % of them."""
    from types import SimpleNamespace

    from valveid import datasets
    from valveid.identification.adequacy import ALPHA, assess
    from valveid.io.records import read_record
    from valveid.valvetrain import Valvetrain

    records = [read_record(p) for p in datasets.records("rig_synthetic_A")[1:]]
    sigma = {"valve_lift_mm": 0.003, "tappet_disp_mm": 0.001}
    rng = np.random.default_rng(11)
    vt = Valvetrain.default()
    reps, misfits = 1000, 0
    for _ in range(reps):
        noise = [
            {c: rng.normal(0.0, s, r.cam_angle_deg.size) for c, s in sigma.items()} for r in records
        ]
        problem = SimpleNamespace(
            records=[
                SimpleNamespace(
                    path=r.path,
                    cam_rpm=r.cam_rpm,
                    cam_angle_deg=r.cam_angle_deg,
                    channels=e,
                    metadata={},
                )
                for r, e in zip(records, noise, strict=True)
            ],
            raw_residuals=lambda theta, noise=noise: [{c: -v for c, v in e.items()} for e in noise],
            values=lambda theta: dict.fromkeys(range(16), 0.0),
            valvetrain=vt,
            nuisance_columns=lambda i: {},
        )
        misfits += not assess(problem, []).adequate
    assert misfits / reps <= ALPHA + 3.0 * np.sqrt(ALPHA * (1.0 - ALPHA) / reps)
