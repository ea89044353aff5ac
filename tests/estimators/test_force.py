"""Push-force pipeline acceptance on synthetic runs from `synthesize_implement` (estimators.linkage).

The "true" machine differs from the nominal geometry the calibration starts from (masses, edge point,
attachment points off by manufacturing-size amounts), and the sensors have friction, lag and noise.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tcal.estimators.force import calibrate_force, estimate_force
from tcal.estimators.force_cal import (
    PRIOR,
    REQUIRED,
    calibration_from_dict,
    causal_rate,
    estimate_lag,
    machine_identity,
    ridge_to_prior,
)
from tcal.estimators.kalman import hf_variance
from tcal.toolkit.errors import TcalError
from tcal.toolkit.implement_params import ImplementParams
from tcal.toolkit.synth import implement as L

NOMINAL = ImplementParams()
TRUE = replace(NOMINAL, bucket_mass=280.0, boom_mass=330.0, edge_x=0.67, lift_boom_along=0.91, tilt_bucket_z=-0.305)
DT = 0.01


def _log(t: np.ndarray, truth: dict[str, np.ndarray], rng: np.random.Generator, ref: bool) -> pd.DataFrame:
    s = L.synthesize_implement(t, **truth, rng=rng, params=TRUE)
    s["time"] = t
    if ref:
        s["push_force_ref"] = truth["push_force"] + rng.normal(0.0, 50.0, len(t))  # load cell
    return pd.DataFrame(s)


@pytest.fixture(scope="module")
def cal():
    rng = np.random.default_rng(11)
    t = np.arange(0, 90, DT)
    return calibrate_force(_log(t, L.calibration_trajectory(t, rng=rng), rng, ref=True), NOMINAL)


def _push(seed: int, **kw):
    rng = np.random.default_rng(seed)
    t = np.arange(0, 8, DT)
    truth = L.push_trajectory(t, rng=rng, **kw)
    return t, truth["push_force"], _log(t, truth, rng, ref=False)


def _xcorr_lag(est: np.ndarray, truth: np.ndarray, max_lag: int = 20) -> float:
    """Delay (s) of est behind truth at the cross-correlation peak, parabola-refined."""
    a, b = est - est.mean(), truth - truth.mean()
    lags = np.arange(-max_lag, max_lag + 1)
    c = np.array([np.sum(a[max_lag + k: len(a) - max_lag + k] * b[max_lag: len(b) - max_lag]) for k in lags])
    i = int(np.argmax(c))
    off = 0.5 * (c[i - 1] - c[i + 1]) / (c[i - 1] - 2 * c[i] + c[i + 1]) if 0 < i < len(c) - 1 else 0.0
    return float((lags[i] + off) * DT)


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_push_rmse_within_5_percent_of_peak(cal, seed):
    """Acceptance (1): a pile push (not the calibration run), causal filter."""
    t, truth, log = _push(seed)
    est = estimate_force(log, cal)
    assert not est.warnings
    assert np.sqrt(np.mean((est.push_force - truth) ** 2)) <= 0.05 * truth.max()


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_filter_beats_static_with_small_lag_and_honest_sigma(cal, seed):
    """Acceptance (2): ≥ 30 % lower RMSE than the static estimate, lag ≤ 50 ms, 1σ holds truth 55–80 %."""
    t, truth, log = _push(seed)
    est = estimate_force(log, cal)
    rmse = np.sqrt(np.mean((est.push_force - truth) ** 2))
    rmse_static = np.sqrt(np.mean((est.static - truth) ** 2))
    assert rmse <= 0.7 * rmse_static
    assert abs(_xcorr_lag(est.push_force, truth)) <= 0.05
    cover = np.mean(np.abs(est.push_force - truth) <= est.push_force_std)
    assert 0.55 <= cover <= 0.80


def test_smoother_is_better_still_and_has_no_lag(cal):
    t, truth, log = _push(24)
    causal, smooth = estimate_force(log, cal), estimate_force(log, cal, smooth=True)
    rms = lambda x: np.sqrt(np.mean((x - truth) ** 2))  # noqa: E731
    assert rms(smooth.push_force) < rms(causal.push_force)
    assert abs(_xcorr_lag(smooth.push_force, truth)) <= 0.02


def test_calibration_beats_the_uncalibrated_model_on_held_out_data(cal):
    v = cal.validation
    assert v["rmse_N"] < 0.8 * v["rmse_physics_N"]
    assert 0.01 <= v["lag_s"] <= 0.04  # the sensors' 20 ms first-order lag, seen through the noise


def test_other_configuration_meets_the_target_or_warns(cal):
    """Acceptance (4): heavier payload, boom higher and bucket more curled than in calibration."""
    rng = np.random.default_rng(31)
    t = np.arange(0, 8, DT)
    truth = L.push_trajectory(t, rng=rng, payload_kg=1200.0, boom_start=-0.50, bucket_start=0.70, peak_force=30e3)
    est = estimate_force(_log(t, truth, rng, ref=False), cal)
    ok = np.sqrt(np.mean((est.push_force - truth["push_force"]) ** 2)) <= 0.05 * truth["push_force"].max()
    assert ok or est.warnings
    assert any("boom_angle leaves the calibrated range" in w for w in est.warnings)  # it does leave it
    assert ok  # and, shrunk towards the physics, it still meets the target


def test_far_outside_the_calibrated_range_warns(cal):
    rng = np.random.default_rng(32)
    t = np.arange(0, 8, DT)
    truth = L.push_trajectory(t, rng=rng, boom_start=0.1, bucket_start=0.2, boom_rise=0.0, bucket_curl=0.0)
    est = estimate_force(_log(t, truth, rng, ref=False), cal)
    assert any(w.startswith("boom_angle") for w in est.warnings)
    assert any(w.startswith("bucket_angle") for w in est.warnings)


def test_reference_in_the_log_gives_rmse(cal):
    rng = np.random.default_rng(33)
    t = np.arange(0, 8, DT)
    truth = L.push_trajectory(t, rng=rng)
    est = estimate_force(_log(t, truth, rng, ref=True), cal)
    s = est.to_dict()
    assert s["n"] == len(t)
    assert s["rmse_N"] == pytest.approx(np.sqrt(np.mean((est.push_force - est.reference) ** 2)))
    assert s["sigma_coverage"] == pytest.approx(np.mean(np.abs(est.push_force - est.reference) <= est.push_force_std))
    assert s["rmse_N"] < s["rmse_static_N"] and 0.0 <= s["lag_s"] <= 0.05


def test_calibration_recovers_the_pressure_sensor_noise(cal):
    """R / Σ(∂F̂_p/∂p_j)² is the pressure transducers' noise variance: the synthetic sensors' 0.7 bar."""
    sigma_p = np.sqrt(cal.filter.meas_var / cal.noise_gain_ref)
    assert sigma_p == pytest.approx(L.SensorNoise().pressure, rel=0.1)


def test_measurement_noise_follows_the_posture(cal):
    """At a held load the static estimate's noise is the filter's R_k = R·scale_k, in two postures."""
    rng = np.random.default_rng(35)
    t = np.arange(0, 20, DT)
    half = t < 10
    truth = {"push_force": np.full_like(t, 15e3), "vertical_load": np.full_like(t, 3e3),
             "boom_angle": np.where(half, -0.64, -0.42), "bucket_angle": np.where(half, 0.5, 0.95)}
    log = _log(t, truth, rng, ref=False)
    est = estimate_force(log, cal)
    sig = {c: log[c].to_numpy() for c in REQUIRED}  # every channel sampled at every row
    r_k = cal.filter.meas_var * cal.meas_scale(t, sig)
    quiet = [(t > 1) & half, (t > 11)]  # away from the posture change
    var = [hf_variance(est.static[m]) for m in quiet]
    model = [float(np.mean(r_k[m])) for m in quiet]
    assert max(model) > 4 * min(model)  # the two postures differ (σ 1.8 kN vs 0.6 kN)
    for v, m in zip(var, model, strict=True):
        assert v == pytest.approx(m, rel=0.15), (var, model)


def test_calibration_json_round_trip(cal):
    import json

    back = calibration_from_dict(json.loads(json.dumps(cal.to_dict())))
    assert back.machine_id == cal.machine_id == machine_identity("reference", NOMINAL)
    assert np.array_equal(back.weights, cal.weights) and back.filter == cal.filter and back.implement == NOMINAL
    assert back.noise_gain_ref == cal.noise_gain_ref > 0
    assert back.ranges == cal.ranges


def test_machine_identity_changes_with_geometry_and_name():
    a = machine_identity("reference", NOMINAL)
    assert machine_identity("reference", replace(NOMINAL, edge_x=0.66)) != a
    assert machine_identity("other", NOMINAL) != a
    assert machine_identity("reference", ImplementParams()) == a


@pytest.mark.parametrize("drop", ["bucket_rod_pressure", "boom_angle"])
def test_missing_channel_is_named(cal, drop):
    _, _, log = _push(41)
    with pytest.raises(TcalError, match=f"missing channel.*{drop}"):
        estimate_force(log.drop(columns=drop), cal, source="run.csv")


def test_calibration_needs_the_reference():
    _, _, log = _push(42)
    with pytest.raises(TcalError, match="push_force_ref"):
        calibrate_force(log, NOMINAL)


def test_decoded_wide_table_with_gaps_is_held_on_the_pressure_time_base(cal):
    """Angles at half the pressure rate (NaN between) give the same estimate as holding them by hand."""
    t, _, log = _push(43)
    gappy = log.copy()
    gappy.loc[1::2, ["boom_angle", "bucket_angle"]] = np.nan
    held = gappy.ffill()
    a, b = estimate_force(gappy, cal), estimate_force(held, cal)
    assert np.allclose(a.push_force, b.push_force)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-2.0, 2.0), min_size=len(PRIOR), max_size=len(PRIOR)), st.integers(0, 10**6))
def test_ridge_recovers_known_weights_and_shrinks_to_the_prior(w_true, seed):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(400, len(PRIOR))) * rng.uniform(0.1, 1e4, len(PRIOR))
    y = X @ np.array(w_true)
    assert np.allclose(ridge_to_prior(X, y, 1e-12), w_true, rtol=1e-5, atol=1e-6)
    assert np.allclose(ridge_to_prior(X, y, 1e9), PRIOR, atol=1e-5)


@given(st.floats(0.0, 0.15))
@settings(max_examples=20, deadline=None)
def test_estimate_lag_recovers_a_known_delay(delay):
    t = np.arange(0, 20, DT)
    ref = np.sin(2 * np.pi * 0.3 * t) + 0.5 * np.sin(2 * np.pi * 0.9 * t)
    est = np.interp(t - delay, t, ref)
    assert estimate_lag(t, est, ref) == pytest.approx(delay, abs=0.002)


def test_causal_rate_is_exact_on_a_ramp_and_causal():
    t = np.cumsum(np.random.default_rng(1).uniform(0.005, 0.015, 500))  # jittered sampling
    x = 3.0 * t
    v = causal_rate(t, x, 0.1)
    assert np.allclose(v, 3.0)
    x2 = x.copy()
    x2[300:] += 1.0
    assert np.array_equal(causal_rate(t, x2, 0.1)[:300], v[:300])


@settings(max_examples=15, deadline=None)
@given(st.lists(st.booleans(), min_size=800, max_size=800), st.sampled_from(["boom_angle", "bucket_rod_pressure"]))
def test_any_gap_pattern_equals_holding_the_last_sample(cal, gaps, channel):
    """A wide table with NaN gaps in one channel is read as sample-and-hold of that channel."""
    _, _, log = _push(44)
    gappy = log.copy()
    mask = np.array(gaps)
    mask[0] = False
    gappy.loc[mask, channel] = np.nan
    a = estimate_force(gappy, cal)
    b = estimate_force(gappy.ffill(), cal)
    assert np.allclose(a.push_force, b.push_force) and len(a.time) == len(log)
