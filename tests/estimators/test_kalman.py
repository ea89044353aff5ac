"""Push-force Kalman filter: consistency on data drawn from its own model, likelihood, noise estimates."""

from __future__ import annotations

import numpy as np
import pytest

from tcal.estimators.kalman import (
    ForceFilterParams,
    PushForceFilter,
    correlation_time,
    estimate_noise,
    fit_accel_psd,
    hf_variance,
    slow_error_variance,
    steady_state_log_likelihood,
)

DT = 0.01


def _model_data(seed: int, q: float = 4e8, r: float = 1e6, n: int = 3000):
    """A white-acceleration force history and its noisy measurements (the filter's own model, no bias)."""
    rng = np.random.default_rng(seed)
    acc = rng.normal(0.0, np.sqrt(q / DT), n)
    vel = np.cumsum(acc) * DT
    force = 10e3 + np.cumsum(vel) * DT
    t = np.arange(n) * DT
    return t, force, force + rng.normal(0.0, np.sqrt(r), n)


def test_filter_is_consistent_on_its_own_model():
    t, f, z = _model_data(1)
    out = PushForceFilter(ForceFilterParams(meas_var=1e6, accel_psd=4e8)).run(t, z)
    err = (out.mean - f)[300:]
    cover = np.mean(np.abs(err) <= out.std[300:])
    assert 0.62 <= cover <= 0.74  # 1σ of a Gaussian: 68 %
    assert np.sqrt(np.mean(err**2)) < 0.6 * np.sqrt(1e6)  # well below the measurement noise


def test_posture_dependent_noise_keeps_the_band_honest_in_both_regimes():
    """R_k = R·scale_k (the pressure noise's gain into F̂_p changes with posture): with the scale given,
    the 1σ band holds ~68 % in the quiet and in the noisy half; with one R for both it cannot."""
    rng = np.random.default_rng(5)
    t, f, _ = _model_data(4, n=8000)
    scale = np.where(t < t[len(t) // 2], 0.3, 3.0)
    z = f + rng.normal(0.0, 1.0, len(t)) * np.sqrt(1e6 * scale)
    p = ForceFilterParams(meas_var=1e6, accel_psd=4e8, adapt_r=False)
    halves = (slice(300, len(t) // 2), slice(len(t) // 2 + 300, len(t)))
    out = PushForceFilter(p).run(t, z, meas_scale=scale)
    for h in halves:
        assert 0.62 <= np.mean(np.abs(out.mean[h] - f[h]) <= out.std[h]) <= 0.74
        assert np.mean(out.innovation[h] ** 2 / out.innovation_var[h]) == pytest.approx(1.0, abs=0.1)
    blind = PushForceFilter(p).run(t, z)
    cover = [np.mean(np.abs(blind.mean[h] - f[h]) <= blind.std[h]) for h in halves]
    assert cover[0] > 0.85 and cover[1] < 0.5


def test_slow_error_variance_separates_slow_error_from_white_noise():
    rng = np.random.default_rng(6)
    t = np.arange(0, 60, DT)
    white_var = np.where(t < 30, 0.5e6, 2e6)  # per-sample white variance, as the posture model gives it
    noise = rng.normal(0.0, 1.0, len(t)) * np.sqrt(white_var)
    v0, _ = slow_error_variance(noise, DT, white_var)
    assert v0 < 0.01 * np.mean(white_var)  # white noise alone: (almost) no slow error
    slow = 400.0 * np.sin(2 * np.pi * 0.05 * t) + 150.0
    v1, part = slow_error_variance(slow + noise, DT, white_var)
    assert v1 == pytest.approx(np.mean(slow**2), rel=0.15)
    assert np.sqrt(np.mean((part - slow)[500:-500] ** 2)) < 100.0  # the slow part itself is recovered


def test_smoother_beats_filter_and_is_not_causal():
    t, f, z = _model_data(2)
    p = ForceFilterParams(meas_var=1e6, accel_psd=4e8)
    filt = PushForceFilter(p).run(t, z)
    smooth = PushForceFilter(p).run(t, z, smooth=True)
    rms = lambda x: np.sqrt(np.mean((x - f)[300:] ** 2))  # noqa: E731
    assert rms(smooth.mean) < 0.85 * rms(filt.mean)
    assert np.all(smooth.std[300:-300] < filt.std[300:-300])
    z2 = z.copy()
    z2[2000:] += 5e3  # a future change moves the smoothed past, not the filtered past
    assert np.allclose(PushForceFilter(p).run(t, z2).mean[:2000], filt.mean[:2000])
    assert not np.allclose(PushForceFilter(p).run(t, z2, smooth=True).mean[1900:2000], smooth.mean[1900:2000])


def test_steady_state_likelihood_equals_filterpy_after_convergence():
    t, _, z = _model_data(3, n=6000)
    p = ForceFilterParams(meas_var=1e6, accel_psd=4e8, bias_var=1e5, bias_tau=2.0, meas_lag=0.02)
    out = PushForceFilter(p).run(t, z)
    burn = int(5.0 / DT)  # the same burn-in as steady_state_log_likelihood
    e, s = out.innovation[burn:], out.innovation_var[burn:]
    ll_kf = -0.5 * np.sum(np.log(2 * np.pi * s) + e**2 / s)
    assert steady_state_log_likelihood(t, z, p) == pytest.approx(ll_kf, rel=2e-3)


def test_fit_accel_psd_recovers_q_within_a_factor_two():
    t, _, z = _model_data(4, q=4e8, n=6000)
    q = fit_accel_psd(t, z, ForceFilterParams(meas_var=1e6, accel_psd=1.0), q_guess=1e7)
    assert 2e8 < q < 8e8


def test_measurement_lag_term_removes_the_sensor_delay():
    t = np.arange(0, 10, DT)
    f = 10e3 * np.sin(2 * np.pi * 0.5 * t)
    lag = 0.05
    z = 10e3 * np.sin(2 * np.pi * 0.5 * (t - lag)) + np.random.default_rng(5).normal(0, 300, len(t))
    base = ForceFilterParams(meas_var=300.0**2, accel_psd=1e9)
    plain = PushForceFilter(base).run(t, z).mean
    comp = PushForceFilter(ForceFilterParams(meas_var=300.0**2, accel_psd=1e9, meas_lag=lag)).run(t, z).mean
    rms = lambda x: np.sqrt(np.mean((x - f)[200:] ** 2))  # noqa: E731
    assert rms(comp) < 0.6 * rms(plain)


def test_noise_helpers():
    rng = np.random.default_rng(6)
    t = np.arange(0, 60, DT)
    smooth = 5e3 * np.sin(2 * np.pi * 0.3 * t)
    assert hf_variance(smooth + rng.normal(0, 200, len(t))) == pytest.approx(200.0**2, rel=0.05)
    # AR(1) with a 2 s correlation time, 300 correlation times long
    from scipy.signal import lfilter

    x = lfilter([1.0], [1.0, -np.exp(-DT / 2.0)], rng.normal(size=60000))
    assert 1.5 < correlation_time(x, DT) < 2.6


def test_estimate_noise_finds_white_variance_and_bias():
    rng = np.random.default_rng(7)
    t = np.arange(0, 60, DT)
    ref = 15e3 + 10e3 * np.sin(2 * np.pi * 0.2 * t)
    bias = 600.0 * np.sin(2 * np.pi * 0.05 * t + 1.0)  # slow model error the filter cannot remove
    z = ref + bias + rng.normal(0, 800, len(t))
    p = estimate_noise(t, z, ref, meas_lag=0.0, validation=slice(4500, len(t)))
    assert p.meas_var == pytest.approx(800.0**2, rel=0.1)
    assert 0.3 * 600**2 / 2 < p.bias_var < 3 * 600**2 / 2
