"""`tcal decode --speed-estimate` on machines that accelerate into the pile (audit 11, finding 4).

A 20 t family machine's unloaded speed is above the push's 1 m/s start: it accelerates during the approach, its
driven wheels spin up ahead of the chassis at the torque step, and then it stands against the pile with all wheels
spinning. The estimate must follow the simulation's true speed within its reported 1σ and read ~0 while standing.
"""

import numpy as np
import pytest

from tcal.estimators.ground_speed import (
    GroundSpeedParams,
    drive_balance_push_force,
    estimate_from_signals,
    estimate_ground_speed,
    rolls_with_chassis,
)


@pytest.fixture(scope="module")
def push20t(tmp_path_factory):
    """A 20 t family push (high μ), written and decoded as `tcal synth push-high-mu --machine` + `tcal decode`."""
    from tcal.toolkit.es_tune import scaled_machine
    from tcal.toolkit.io.decode import decode_log
    from tcal.toolkit.io.reference import decode_files
    from tcal.toolkit.params import MachineParams
    from tcal.toolkit.synth import synth_log

    machine = scaled_machine(MachineParams(), 20000.0, np.random.default_rng(20000))
    log = tmp_path_factory.mktemp("s9e") / "p20t.blf"
    res = synth_log("push-high-mu", log, seed=1, machine=machine)
    dbc, mapping = decode_files(log, None, None)
    sig = decode_log(log, dbc, mapping).signals.drop(columns=["vehicle_speed"])  # no radar
    return machine, sig, res.truth, log


def test_20t_push_estimate_within_its_sigma_and_zero_when_standing(push20t):
    machine, sig, truth, _ = push20t
    t_true, v_true = truth["vehicle_speed_series_m_s"]
    est = estimate_from_signals(sig, machine)
    v = np.interp(est.time, t_true, v_true)
    err = est.speed - v
    z = err / est.speed_std
    assert np.all(np.abs(z) <= 3.0), f"worst {np.max(np.abs(z)):.1f} σ"
    assert np.mean(np.abs(z) <= 2.0) >= 0.9  # a 1σ covers about as often as it claims (95 % within 2σ)
    # standing against the pile (the truth below 2 cm/s over the last 3 s): the estimate reads ~0, not −1.5 m/s
    stand = est.time > est.time[-1] - 3.0
    assert np.abs(v[stand]).max() < 0.02
    assert np.abs(est.speed[stand]).max() < 0.03
    assert abs(est.to_dict()["accel_bias_m_s2"]) < 0.02  # the synthetic accelerometer has no bias
    # the pile measurement needs the torque's changes, not its scale: a torque signal 30 % low still stands still
    low = estimate_from_signals(sig.assign(drive_torque=0.7 * sig["drive_torque"]), machine)
    assert np.abs(low.speed[stand]).max() < 0.03
    assert np.all(np.abs(low.speed - v) <= 3.0 * low.speed_std)


def test_drive_balance_force_is_the_pile_force(push20t):
    """eq. 1 with eq. 2 summed, from the drive torque, a_x and the wheels, against the simulated pile force."""
    machine, sig, truth, _ = push20t
    t_f, f_pile = truth["push_force_series_N"]
    t = np.arange(0.0, float(sig["time"].iloc[-1]), 0.01)

    def on(c):
        ok = sig[c].notna().to_numpy()
        return np.interp(t, sig["time"].to_numpy(float)[ok], sig[c].to_numpy(float)[ok])

    omega = np.stack([on(f"wheel_speed_{w}") for w in ("fl", "fr", "rl", "rr")], axis=1)
    f, f_std = drive_balance_push_force(t, omega, on("accel_x"), on("drive_torque"), None, machine)
    stall = t > t[-1] - 5.0  # against the pile, torque and force slowly varying
    truth_f = np.interp(t, t_f, f_pile)
    assert np.median(np.abs(f[stall] - truth_f[stall])) < 0.03 * truth_f[stall].mean()
    approach = t < truth["t_contact_s"] - 0.1
    assert np.abs(np.median(f[approach])) < 0.05 * machine.chassis.mass * 9.81  # no pile, no resistance
    assert 0 < f_std[0] < 0.01 * truth_f.max()


def test_wheel_spun_up_by_a_torque_step_is_no_ground_measurement():
    """The start of a push: the drive spins the wheels 60 % ahead of the ground within 50 ms while the traction
    demand is small, and the tyre force (lagging the slip by its relaxation length, eq. 13) pulls them back over
    0.5 s; the chassis accelerates at up to 0.5 m/s² meanwhile."""
    t = np.arange(0.0, 2.0, 0.01)
    v = 1.0 + 0.5 * np.minimum(t, 1.0) ** 2 / 2 + 0.5 * np.maximum(t - 1.0, 0.0)
    a = np.gradient(v, t)
    excess = 0.6 * np.clip(t / 0.05, 0, 1) * np.clip(1.0 - (t - 0.05) / 0.5, 0, 1)
    rim = v * (1.0 + excess)
    r_d = 0.5
    omega = np.repeat((rim / r_d)[:, None], 4, axis=1)
    demand = np.full(t.size, 0.05)
    p = GroundSpeedParams()
    rolls = rolls_with_chassis(t, rim, a, demand / p.slip_stiffness + p.slip_floor, p)
    assert not rolls[(t > 0.1) & (t < 0.5)].any() and rolls[t > 0.7].all()
    est = estimate_ground_speed(t, omega, a, r_d, demand=demand)
    assert np.abs(est.speed - v).max() < 0.05, "the spun-up wheel was taken for the ground"
    assert not est.measured[excess > 0.2].any()


def test_decode_writes_the_estimate_and_its_sigma(push20t, tmp_path):
    """`tcal decode --speed-estimate` writes vehicle_speed_est_std beside the estimate; against the log's own radar
    (3 mm/s of noise, not used by the estimate) the error stays within 3σ."""
    import pandas as pd

    from tcal.estimators.ground_speed import decode_with_speed_estimate

    machine, _, _, log = push20t
    out = tmp_path / "d.csv"
    stats = decode_with_speed_estimate(log, out, machine=machine)
    assert {"vehicle_speed_est", "vehicle_speed_est_std"} <= set(stats["channels"])
    d = pd.read_csv(out)
    ok = d["vehicle_speed"].notna()
    err = (d["vehicle_speed_est"] - d["vehicle_speed"])[ok].to_numpy()
    std = d["vehicle_speed_est_std"][ok].to_numpy()
    assert np.all(std > 0) and np.all(np.abs(err) <= 3.0 * np.hypot(std, 0.003))


def _braked_stop():
    """2 m/s braked to a stop at 2 m/s² (t = 1 s), then the chassis rocks on its tyres with the wheels held
    (±0.1 m/s, 1.5 Hz, decaying in 0.4 s), then stands; brakes released at 3 s. The accelerometer reads 3 % high
    (its sensitivity error), so the integration is 6 cm/s off when the machine stops."""
    t = np.arange(0.0, 6.0, 0.01)
    v = np.where(t < 1.0, 2.0 - 2.0 * t, 0.0)
    late = t >= 1.0
    v[late] = 0.1 * np.sin(2 * np.pi * 1.5 * (t[late] - 1.0)) * np.exp(-(t[late] - 1.0) / 0.4)
    a = np.gradient(v, t)
    r_d = 0.5
    omega = np.repeat((np.where(t < 1.0, v, 0.0) / r_d)[:, None], 4, axis=1)
    brake = np.zeros((t.size, 4))
    brake[(t > 0.0) & (t < 3.0)] = 3e6
    return t, v, 1.03 * a, omega, brake, r_d


def test_standstill_after_a_braked_stop_reads_zero():
    t, v, acc, omega, brake, r_d = _braked_stop()
    est = estimate_ground_speed(t, omega, acc, r_d, demand=np.abs(acc) / 9.81, brake_pressure=brake)
    standing = t > 3.0
    assert np.abs(est.speed[standing]).max() < 0.01
    rocking = (t > 1.0) & (t < 2.0)  # wheels held, chassis moving: no zero-velocity update here
    assert not est.measured[rocking & (np.abs(v) > 0.02)].any()
