"""Open-loop validation (fig. 9) and machine calibration: metrics, input handling, analytic runs, the sample log."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tcal.fit.validate import (
    SPEED_CHANNELS,
    calibrate,
    channel_metrics,
    fit_keys,
    prepare_log,
    resample,
    simulate_log,
    tire_surfaces,
)
from tcal.toolkit.errors import TcalError
from tcal.toolkit.params import G, MachineParams
from tcal.toolkit.vehicle import WHEELS

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_logs" / "drive_cycle.blf"
REALDATA = REPO / ".." / "shared" / "realdata"
M = MachineParams()
SURF = tire_surfaces(None, M)[0]


def table(duration=4.0, rate=100.0, torque=0.0, v0=0.0, calipers=None, foot=None, drop=()):
    """A decoded-log-like table: constant inputs, speeds constant at the initial state."""
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate)
    cols = {"time": t, "drive_torque": np.full(t.size, torque), "vehicle_speed": np.full(t.size, v0)}
    for w in WHEELS:
        cols[f"wheel_speed_{w}"] = np.full(t.size, v0 / M.wheel.dynamic_radius)
    if calipers is not None:
        for w, p in zip(WHEELS, calipers, strict=True):
            cols[f"brake_pressure_{w}"] = np.full(t.size, p)
    if foot is not None:
        cols["foot_brake_pressure"] = np.full(t.size, foot)
    for c in drop:
        cols.pop(c)
    return pd.DataFrame(cols)


def slope(inputs, pred, t0, t1):
    t = inputs.measured["vehicle_speed"][0]
    sel = (t >= t0) & (t <= t1)
    return np.polyfit(t[sel], pred["vehicle_speed"][0][sel], 1)[0]


# ------------------------------------------------------------------------------------------ metrics
def test_metrics_on_known_errors():
    t = np.linspace(0.0, 10.0, 1001)
    y = np.sin(t)
    e = np.full(t.size, 0.1)
    e[437] = -0.5
    m = channel_metrics(t, y, y - e)
    assert m.rmse == pytest.approx(np.sqrt((1000 * 0.01 + 0.25) / 1001))
    assert m.nrmse == pytest.approx(m.rmse / (y.max() - y.min()))
    assert m.max_error == pytest.approx(0.5) and m.t_max_error == pytest.approx(t[437])
    assert m.fit_pct == pytest.approx(100 * (1 - m.rmse / np.std(y)))
    flat = channel_metrics(t, np.ones(t.size), np.zeros(t.size))
    assert np.isnan(flat.fit_pct) and np.isnan(flat.nrmse) and flat.rmse == pytest.approx(1.0)


@settings(max_examples=60, deadline=None)
@given(arrays(float, st.integers(5, 200), elements=st.floats(-100, 100)), st.floats(-5, 5))
def test_metrics_properties(y, offset):
    if np.std(y) < 1e-3:
        return
    t = np.arange(y.size) * 0.01
    assert channel_metrics(t, y, y).fit_pct == pytest.approx(100.0)
    assert channel_metrics(t, y, np.full(y.size, y.mean())).fit_pct == pytest.approx(0.0, abs=1e-9)
    m = channel_metrics(t, y, y + offset)
    assert m.rmse == pytest.approx(abs(offset)) and m.max_error == pytest.approx(abs(offset))
    assert m.fit_pct == pytest.approx(100 * (1 - abs(offset) / np.std(y)))


@settings(max_examples=60, deadline=None)
@given(arrays(float, st.integers(2, 50), elements=st.floats(0.001, 1.0)), st.floats(-3, 3), st.floats(-3, 3))
def test_resample_linear_exact_on_lines_and_zoh_holds(steps, a, b):
    t = np.cumsum(steps)
    grid = np.linspace(t[0], t[-1], 97)
    assert np.allclose(resample(t, a * t + b, grid, "linear"), a * grid + b, atol=1e-9)
    held = resample(t, np.arange(t.size, dtype=float), grid, "zoh")
    k = held.astype(int)
    assert np.all(t[k] <= grid + 1e-12)
    assert np.all((k == t.size - 1) | (t[np.minimum(k + 1, t.size - 1)] > grid))


# ------------------------------------------------------------------------------------------ inputs
def test_missing_channels_are_named():
    with pytest.raises(TcalError, match=r"log\.blf: no samples of drive_torque, wheel_speed_rr"):
        prepare_log(table(drop=("drive_torque", "wheel_speed_rr")), M, source="log.blf")
    nan_torque = table()
    nan_torque["drive_torque"] = np.nan
    with pytest.raises(TcalError, match="drive_torque"):
        prepare_log(nan_torque, M)


def test_short_log_rejected():
    with pytest.raises(TcalError, match="at least 1 s"):
        prepare_log(table(duration=0.8), M)
    assert prepare_log(table(duration=1.2), M).duration == pytest.approx(1.2)


def test_window_starts_where_every_used_channel_has_samples():
    tab = table(duration=3.0, calipers=[0, 0, 0, 0])
    tab.loc[tab.time < 0.25, "brake_pressure_rl"] = np.nan
    tab.loc[tab.time > 2.5, "vehicle_speed"] = np.nan
    inp = prepare_log(tab, M)
    assert inp.t0 == pytest.approx(0.25) and inp.t0 + inp.duration == pytest.approx(2.5, abs=1e-3)
    assert inp.measured["wheel_speed_fl"][0].min() >= inp.t0


def test_brake_input_choice():
    assert "mean of the four calipers" in prepare_log(table(calipers=[1, 2, 3, 4], foot=9), M).brake_source
    inp = prepare_log(table(calipers=[1e6, 2e6, 3e6, 4e6], foot=9e6), M)
    assert np.allclose(inp.brake, 2.5e6)
    assert prepare_log(table(foot=9e6), M).brake_source == "foot_brake_pressure"
    none = prepare_log(table(), M)
    assert none.brake_source == "none" and np.all(none.brake == 0) and "released" in none.notes[0]


def test_input_gaps_are_noted():
    tab = table(duration=4.0, foot=0.0)
    tab.loc[(tab.time > 1.0) & (tab.time < 2.2), "drive_torque"] = np.nan
    notes = prepare_log(tab, M).notes
    assert len(notes) == 1 and "drive_torque has no samples for 1.20 s from t = 1.000 s" in notes[0]
    assert prepare_log(table(duration=4.0, foot=0.0), M).notes == ()


def test_initial_slip_guarded_at_standstill():
    tab = table(v0=0.0)
    tab["wheel_speed_fl"] = 0.01  # 4 mm/s of wheel-speed noise must not become a slip of 0.2
    inp = prepare_log(tab, M)
    assert inp.kappa0[0] == pytest.approx(0.01 * M.wheel.dynamic_radius / 1.0)
    fast = table(v0=4.0)
    fast["wheel_speed_fl"] = 4.4 / M.wheel.dynamic_radius
    assert prepare_log(fast, M).kappa0[0] == pytest.approx(0.1)


# ------------------------------------------------------------------------------------------ model runs
def test_constant_torque_accelerates_as_newton_says():
    """R T_E / r_d − f_rr m g = (m + 4 I_w / r_d²) a (slip ≈ constant, its few-% effect on the inertia ignored)."""
    inp = prepare_log(table(torque=110.0), M)
    pred = simulate_log(inp, M, SURF)
    r, m = M.wheel.dynamic_radius, M.chassis.mass
    a = (M.driveline.diff_ratio * 110.0 / r - M.chassis.rolling_resistance * m * G) / (m + 4 * M.wheel.inertia / r**2)
    assert slope(inp, pred, 1.5, 4.0) == pytest.approx(a, rel=5e-3)


@pytest.mark.parametrize("calipers, foot", [([2e6] * 4, None), ([1e6, 3e6, 2.5e6, 1.5e6], 0.0), (None, 2e6)])
def test_caliper_pressure_brakes_as_newton_says(calipers, foot):
    """−(4 k_b p / r_d + f_rr m g) = (m + 4 I_w / r_d²) a with p the mean caliper (or the foot) pressure."""
    inp = prepare_log(table(duration=2.0, v0=4.0, calipers=calipers, foot=foot), M)
    pred = simulate_log(inp, M, SURF)
    r, m = M.wheel.dynamic_radius, M.chassis.mass
    a = -(4 * M.brake.torque_per_pressure * 2e6 / r + M.chassis.rolling_resistance * m * G) / (
        m + 4 * M.wheel.inertia / r**2)
    assert slope(inp, pred, 0.3, 1.5) == pytest.approx(a, rel=5e-3)


def test_batch_rows_are_independent_machines():
    inp = prepare_log(table(torque=110.0, duration=2.0), M)
    P = [M.with_values({"mass": m}) for m in (M.chassis.mass, 3000.0, 4500.0)]
    pred = simulate_log(inp, P, SURF)["vehicle_speed"]
    single = simulate_log(inp, P[2:3], SURF)["vehicle_speed"]
    assert np.array_equal(pred[2], single[0])
    assert pred[1, -1] > pred[0, -1] > pred[2, -1]


def test_coarse_record_and_chunks_match_the_fine_record(monkeypatch):
    import tcal.fit.validate as val

    inp = prepare_log(table(torque=110.0, duration=4.0), M)
    P = [M.with_values({"mass": m}) for m in (3000.0, 3600.0, 4500.0)]
    fine = simulate_log(inp, P, SURF)
    assert val.record_every(inp.n_steps) == 1 and val.record_every(4 * 3600 * 1000) > 1
    monkeypatch.setattr(val, "MAX_RECORD_BYTES", 1.0e6)  # → every 4th step, chunks of 2 scenarios
    assert val.record_every(inp.n_steps) == 4  # ceil(2·4000·47·8 / 1e6)
    coarse = simulate_log(inp, P, SURF)
    for c in SPEED_CHANNELS:  # wheels carry the ~40 Hz driveshaft mode, which a 4 ms record interpolates
        assert np.max(np.abs(coarse[c] - fine[c])) < (2e-3 if c == "vehicle_speed" else 1e-2), c


def test_tire_loads_are_the_static_wheel_loads():
    surf, source, coeffs = tire_surfaces(None, M)
    assert "HIGH_MU" in source and coeffs["front"]["B"] == pytest.approx(3.18)
    c = M.chassis
    assert coeffs["front"]["fz_N"] == pytest.approx(c.mass * G * 0.79 / 1.74 / 2)
    assert 2 * (coeffs["front"]["fz_N"] + coeffs["rear"]["fz_N"]) == pytest.approx(c.mass * G)
    tir = REALDATA / "tir" / "chrono__335_65R22_5_G275MSA_95psi.tir"
    if not tir.is_file():
        pytest.skip("realdata absent")
    from tcal.fit.tire_io import load_tire

    surf, source, coeffs = tire_surfaces(tir, M)
    front = load_tire(tir, fz=coeffs["front"]["fz_N"]).coefficients
    rear = load_tire(tir, fz=coeffs["rear"]["fz_N"]).coefficients
    assert np.allclose(surf[0], [front.B, front.C, front.D, front.E])
    assert np.allclose(surf[3], [rear.B, rear.C, rear.D, rear.E]) and source == str(tir)


# ------------------------------------------------------------------------------------------ calibration
def test_fit_keys():
    assert fit_keys(["mass", " rolling_resistance", "wheel.inertia"]) == [
        "chassis.mass", "chassis.rolling_resistance", "wheel.inertia"]
    with pytest.raises(TcalError, match="does not act on the open-loop"):
        fit_keys(["stall_torque"])
    with pytest.raises(TcalError, match="unknown machine parameter"):
        fit_keys(["weight"])
    with pytest.raises(TcalError, match="twice"):
        fit_keys(["mass", "chassis.mass"])


@settings(max_examples=4, deadline=None)
@given(st.floats(2800.0, 4800.0), st.floats(0.01, 0.04))
def test_calibration_recovers_mass_and_rolling_resistance(mass, frr):
    """A noise-free 10 s drive cycle of a machine of known mass and f_rr: the fit from the reference recovers both."""
    from tcal.toolkit.synth.runs import drive_cycle_signals

    truth = M.with_values({"mass": mass, "rolling_resistance": frr})
    signals = drive_cycle_signals(truth, seed=0, duration=10.0)[0]
    inp = prepare_log(signals, M)
    cal = calibrate(inp, M, SURF, ["mass", "rolling_resistance"])
    assert cal.values[0] == pytest.approx(mass, rel=5e-3)
    assert cal.values[1] == pytest.approx(frr, rel=3e-2)
    assert cal.machine.chassis.mass == cal.values[0]
    assert cal.metrics_after["vehicle_speed"].fit_pct > 99.0
    assert np.all(cal.stderr > 0) and np.all(np.isfinite(cal.stderr))


# ------------------------------------------------------------------------------------------ the sample log
@pytest.fixture(scope="module")
def sample_signals():
    if not SAMPLE.is_file():
        pytest.skip("sample log absent")
    from tcal.toolkit.io.decode import decode_log

    return decode_log(SAMPLE).signals


def test_sample_log_fit_and_wrong_mass(sample_signals):
    inp = prepare_log(sample_signals, M)
    assert "calipers" in inp.brake_source
    good = simulate_log(inp, M, SURF)
    heavy = M.with_values({"mass": 4500.0})
    bad = simulate_log(inp, heavy, SURF)
    for c in SPEED_CHANNELS:
        t, y = inp.measured[c]
        fit_good = channel_metrics(t, y, good[c][0]).fit_pct
        fit_bad = channel_metrics(t, y, bad[c][0]).fit_pct
        assert fit_good >= 90.0, c
        assert fit_good - fit_bad >= 10.0, c  # 25 % too heavy: the fit drops by ~33 points
    brakes = calibrate(inp, M.with_values({"torque_per_pressure": 3.5e-4}), SURF, ["torque_per_pressure"])
    assert brakes.values[0] == pytest.approx(2.5e-4, rel=0.02)  # the stops in the log set the brake gain
    cal = calibrate(inp, heavy, SURF, ["mass"])
    assert cal.values[0] == pytest.approx(3600.0, rel=0.05)
    assert cal.metrics_before["vehicle_speed"].fit_pct < 80.0 < 90.0 <= cal.metrics_after["vehicle_speed"].fit_pct
    # an adequate model leaves a residual near the speed sensor noise (σ = 3 mm/s in the synth)
    assert cal.cost_after < 0.05
