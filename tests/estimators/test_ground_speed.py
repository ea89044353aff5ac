"""Ground speed without a radar (estimators/ground_speed.py): IMU + slowest free wheel, bias state, RTS."""

import numpy as np
import pytest

from tcal.estimators.ground_speed import (
    GroundSpeedParams,
    estimate_ground_speed,
    pile_speed_measurement,
    traction_demand,
)

R_D = 0.4


def _run(seed=0, bias=0.05, spin=(3.0, 6.0)):
    """Truth: speed 1 + 0.2 sin(0.5 t); accelerometer reads a + bias + noise; wheels spin during `spin`."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 10.0, 0.01)
    v = 1.0 + 0.2 * np.sin(0.5 * t)
    a = 0.1 * np.cos(0.5 * t)
    acc = a + bias + rng.normal(0, 0.02, t.size)
    omega = np.repeat((v / R_D)[:, None], 4, axis=1) + rng.normal(0, 0.003, (t.size, 4))
    demand = np.full(t.size, 0.02)
    s = (t >= spin[0]) & (t < spin[1])
    omega[s] *= 1.5  # all four wheels spin: no wheel measures the ground
    demand[s] = 0.5
    return t, v, acc, omega, demand, s


def test_bias_is_learnt_and_bridges_a_spin_phase():
    t, v, acc, omega, demand, spin = _run(bias=0.05)
    est = estimate_ground_speed(t, omega, acc, R_D, demand=demand)
    assert np.median(est.bias) == pytest.approx(0.05, abs=0.01)
    assert not est.measured[spin].any() and est.measured[~spin].mean() > 0.95
    err = est.speed - v
    assert np.sqrt(np.mean(err ** 2)) < 0.01
    # without the bias state, 3 s of integration at 0.05 m/s² would be off by 0.15 m/s
    assert np.abs(err[spin]).max() < 0.03
    # the 1σ covers the error; the forward filter's 1σ grows in the gap (the smoother ties it to both ends)
    assert np.mean(np.abs(err) <= 2.5 * est.speed_std) > 0.9
    fwd = estimate_ground_speed(t, omega, acc, R_D, demand=demand, smooth=False)
    before = (t >= t[spin][0] - 0.5) & (t < t[spin][0])
    assert fwd.speed_std[spin].max() > 2 * fwd.speed_std[before].mean()


def test_braked_locked_wheel_is_not_the_slowest_measurement():
    t, v, acc, omega, demand, _ = _run(bias=0.0, spin=(20.0, 21.0))
    omega[:, 0] = 0.0  # front-left braked to a stop while the machine rolls on
    brake = np.zeros((t.size, 4))
    brake[:, 0] = 5e6
    est = estimate_ground_speed(t, omega, acc, R_D, demand=demand, brake_pressure=brake)
    assert np.abs(est.speed - v).max() < 0.03
    naive = estimate_ground_speed(t, omega, acc, R_D, demand=demand)  # without the brake signal
    assert np.abs(naive.speed - v).max() > 0.5  # the locked wheel (ω = 0) drags the estimate: why brakes matter


def test_zero_velocity_update_at_standstill():
    t = np.arange(0.0, 5.0, 0.01)
    acc = np.full(t.size, 0.08)  # a biased accelerometer at rest
    est = estimate_ground_speed(t, np.zeros((t.size, 4)), acc, R_D, demand=np.zeros(t.size))
    assert np.abs(est.speed).max() < 0.01
    assert np.median(est.bias) == pytest.approx(0.08, abs=0.01)


def test_pile_measurement_recovers_speed_of_eq5():
    # eq. 5 truth: F_p = k x + c v with x = ∫v; v decays as the machine stalls against the pile
    t = np.arange(0.0, 6.0, 0.01)
    v = 0.8 * np.exp(-t / 0.7)
    a = np.gradient(v, t)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    k, c = 1e5, 1e4
    fp = k * x + c * v
    z, r = pile_speed_measurement(t, fp, np.full(t.size, 100.0), a, k, c, np.ones(t.size, bool))
    ok = np.isfinite(z)
    assert ok.mean() > 0.8
    assert np.abs(z[ok] - v[ok]).max() < 0.01
    # a pile twice as stiff as assumed: the error scales with v, small while stalled
    z2, _ = pile_speed_measurement(t, 2 * fp, np.full(t.size, 100.0), a, k, c, np.ones(t.size, bool))
    late = ok & (t > 3.0)
    assert np.abs(z2[late] - v[late]).max() < 0.02


def test_traction_demand_from_torque_and_accel():
    d = traction_demand(np.array([0.0, 100.0]), np.array([0.981, 0.0]), 15.0, 0.4, 1000.0)
    assert d == pytest.approx([0.1, 15 * 100 / (0.4 * 1000 * 9.81)])


def test_bad_params_and_inputs():
    from tcal.toolkit.errors import TcalError

    with pytest.raises(TcalError, match="accel_noise"):
        GroundSpeedParams(accel_noise=0.0)
    with pytest.raises(TcalError, match="finite"):
        estimate_ground_speed(np.arange(3.0), np.full((3, 4), np.nan), np.zeros(3), R_D)


def test_decode_writes_speed_estimate(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    import pandas as pd

    samples = Path(__file__).resolve().parents[2] / "sample_logs"
    out = tmp_path / "dc.csv"
    cmd = [sys.executable, "-m", "tcal.cli.main", "decode", str(samples / "drive_cycle.blf"), "-o", str(out),
           "--speed-estimate", "--json"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "vehicle_speed_est" in json.loads(p.stdout)["channels"]
    d = pd.read_csv(out)
    ok = d["vehicle_speed"].notna()
    err = d["vehicle_speed_est"][ok] - d["vehicle_speed"][ok]  # drive cycle: accelerations and braked stops
    assert np.sqrt(np.mean(err ** 2)) < 0.03
    # a mapping without the accelerometer: one line naming it, exit 2, nothing written
    lines = (samples / "reference_map.toml").read_text()
    start = lines.index("accel_x")
    mp = tmp_path / "no_imu.toml"
    mp.write_text(lines[:start] + lines[lines.index("]", start) + 1:])
    out2 = tmp_path / "x.csv"
    p = subprocess.run(cmd[:6] + [str(out2), "--speed-estimate", "--map", str(mp)], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 2 and "accel_x" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not out2.exists()
