"""Push-force filter adaptation: GLR step detection through the sensor lag, covariance-matched R, RTS consistency."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from tcal.estimators.force_cal import estimate_sensor_lag
from tcal.estimators.kalman import (
    ForceFilterParams,
    PushForceFilter,
    empirical_step_threshold,
    step_threshold,
    step_window,
)
from tcal.toolkit.implement import first_order_lag

DT = 0.01
TAU = 0.03


def _step_data(seed: int, step: float = 10e3, r: float = 1e6, n: int = 1000, k0: int = 500):
    """A smooth force with a step of `step` N at sample k0, seen through a first-order sensor lag plus noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    f = 5e3 + 2e3 * np.sin(2 * np.pi * 0.2 * t) + np.where(np.arange(n) >= k0, step, 0.0)
    z = first_order_lag(t, f, TAU) + rng.normal(0.0, np.sqrt(r), n)
    return t, f, z


P = ForceFilterParams(meas_var=1e6, accel_psd=2e7, meas_lag=TAU)


def test_step_is_detected_at_its_time_and_followed():
    t, f, z = _step_data(1)
    out = PushForceFilter(P).run(t, z)
    plain = PushForceFilter(replace(P, step_alpha=0.0)).run(t, z)
    w = step_window(TAU, DT)
    assert len(out.steps) >= 1 and out.steps[0] == 500  # the ML jump time is the step's sample
    k_det = int(out.detected_at[0])  # the sample at which it was detected: within the window after it
    assert out.steps[0] < k_det <= 500 + w - 1
    after = slice(500 + w - 1, 500 + w + 30)
    assert np.sqrt(np.mean((out.mean - f)[after] ** 2)) < 0.35 * np.sqrt(np.mean((plain.mean - f)[after] ** 2))
    # causal: the detection does not change what was output before it
    assert np.array_equal(out.mean[:k_det], plain.mean[:k_det])
    assert not np.array_equal(out.mean[k_det:], plain.mean[k_det:])


def test_jump_time_is_the_maximum_likelihood_one():
    """Through the lag a step fits a start a sample early nearly as well; the ML time is the right one."""
    placed = []
    for seed in range(1, 21):
        t, _, z = _step_data(seed)
        steps = PushForceFilter(P).run(t, z).steps
        placed.append(int(steps[np.argmin(np.abs(steps - 500))]))
    placed = np.array(placed)
    assert np.all(np.abs(placed - 500) <= 2)
    assert np.mean(placed == 500) >= 0.8


def test_false_alarm_rate_matches_alpha_on_gaussian_data():
    rng = np.random.default_rng(2)
    n = 20000
    t = np.arange(n) * DT
    f = 5e3 + np.cumsum(np.cumsum(rng.normal(0.0, np.sqrt(2e7 / DT), n)) * DT) * DT
    z = first_order_lag(t, f, TAU) + rng.normal(0.0, 1e3, n)
    p = replace(P, step_alpha=1e-2, adapt_r=False)
    out = PushForceFilter(replace(p, step_alpha=0.0)).run(t, z)
    stat = out.step_statistic[200:]
    # without steps the GLR statistic is χ²(1): its 99 % quantile is 6.63
    assert np.quantile(stat, 0.99) == pytest.approx(chi2.isf(0.01, 1), rel=0.15)
    alarms = len(PushForceFilter(p).run(t, z).steps)
    assert 0.3 * 0.01 * n < alarms < 2.0 * 0.01 * n


def test_empirical_threshold_is_at_least_chi2_and_follows_heavy_tails():
    rng = np.random.default_rng(3)
    n = 6000
    t = np.arange(n) * DT
    f = 10e3 + 3e3 * np.sin(2 * np.pi * 0.1 * t)
    gauss = first_order_lag(t, f, TAU) + rng.normal(0.0, 1e3, n)
    heavy = first_order_lag(t, f, TAU) + 1e3 * rng.standard_t(3, n) / np.sqrt(3.0)  # same variance, t(3) tails
    base = chi2.isf(P.step_alpha, 1)
    g = empirical_step_threshold(t, gauss, P)
    h = empirical_step_threshold(t, heavy, P)
    assert g >= base and h >= base
    assert h > 1.2 * g  # heavier tails → higher threshold at the same false-alarm rate
    assert step_threshold(replace(P, step_threshold=h)) == h
    assert step_threshold(replace(P, step_alpha=0.0)) == np.inf


def test_adaptive_r_converges_to_the_inputs_noise_level():
    rng = np.random.default_rng(4)
    n = 4000
    t = np.arange(n) * DT
    f = 10e3 + 3e3 * np.sin(2 * np.pi * 0.2 * t)
    z = first_order_lag(t, f, TAU) + rng.normal(0.0, 500.0, n)  # R = 2.5e5, a quarter of the prior
    out = PushForceFilter(P).run(t, z)
    assert np.median(out.meas_var[2000:]) == pytest.approx(500.0**2, rel=0.3)
    fixed = PushForceFilter(replace(P, adapt_r=False)).run(t, z)
    cover = lambda o: np.mean(np.abs(o.mean - f)[500:] <= o.std[500:])  # noqa: E731
    assert 0.60 <= cover(out) <= 0.78  # honest 1σ after adapting
    assert cover(fixed) > 0.85  # the prior R is too wide for this input


def test_smoother_uses_the_forward_passes_step_inflation():
    t, f, z = _step_data(5)
    sm = PushForceFilter(P).run(t, z, smooth=True)
    sm_plain = PushForceFilter(replace(P, step_alpha=0.0)).run(t, z, smooth=True)
    near = slice(495, 530)
    rms = lambda x: np.sqrt(np.mean((x - f)[near] ** 2))  # noqa: E731
    assert rms(sm.mean) < 0.5 * rms(sm_plain.mean)  # the smoothed step is sharp (jump variance in Q_500)
    assert np.all(np.isfinite(sm.std)) and np.all(sm.std > 0)
    # before the step, the smoother does not pull the step backwards in time
    assert np.sqrt(np.mean((sm.mean - f)[450:498] ** 2)) < 1.5e3


def test_sensor_lag_estimate_recovers_a_first_order_lag():
    rng = np.random.default_rng(6)
    t = np.arange(0, 60, DT)
    ref = 15e3 + 10e3 * np.sin(2 * np.pi * 0.3 * t) + 3e3 * np.sin(2 * np.pi * 1.3 * t)
    est = first_order_lag(t, ref, 0.03) + rng.normal(0, 300, len(t))
    assert estimate_sensor_lag(t, est, ref) == pytest.approx(0.03, abs=0.004)


def test_params_round_trip_through_dict():
    p = replace(P, step_threshold=17.5, adapt_r=False, bias_var=3e4)
    assert ForceFilterParams.from_dict(p.to_dict()) == p
    old = {"meas_var": 1e6, "accel_psd": 1e8, "bias_var": 0.0, "bias_tau": 0.5, "meas_lag": 0.02}
    assert ForceFilterParams.from_dict(old).step_alpha > 0  # a calibration without the new keys still loads
