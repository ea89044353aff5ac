"""A late radar (session 10, audit 13 finding 1): the radar's ground speed 100 ms late, every other channel on time.
Before, replay read "the wheel speeds lead the radar", moved the four wheel speeds onto it and then the drive torque
onto them: push 1's gain 1.19 (0.52–1.64) for a true 0.47, no warning. Now the accelerometer a_x, a third reference,
tells which of the two is late; without it nothing is moved and a warning says the two are offset."""

from __future__ import annotations

import numpy as np
import pytest

from tcal.replay.identify import accel_shift
from tcal.replay.pipeline import replay_log
from tcal.toolkit.io.writer import write_log
from tcal.toolkit.params import MachineParams
from tcal.toolkit.synth.runs import (
    LOADING_CYCLE,
    LOADING_CYCLE_OPTIONS,
    LOG_START_EPOCH,
    CyclePush,
    RunScale,
    add_sensor_noise,
    cycle_signals,
)

LAG = 0.1


@pytest.fixture(scope="module")
def radar_late():
    m = MachineParams()
    pushes = [CyclePush(s, options=o) for s, o in zip(LOADING_CYCLE, LOADING_CYCLE_OPTIONS, strict=True)]
    table, truth, _, _ = cycle_signals(m, pushes, seed=3)
    table = add_sensor_noise(table, 2, RunScale.of(m))
    t = table["time"].to_numpy(float)
    table["vehicle_speed"] = np.interp(t - LAG, t, table["vehicle_speed"].to_numpy(float))
    return table, truth["pushes"]


def test_a_late_radar_is_the_channel_moved_and_every_push_covers_the_truth(radar_late, tmp_path):
    table, truth = radar_late
    log = tmp_path / "radar_late.blf"
    write_log(table, log, seed=2, start_time=LOG_START_EPOCH)
    r = replay_log(log)
    d = r.to_dict()
    assert len(d["pushes"]) == 3
    for p, tr in zip(d["pushes"], truth, strict=True):
        lo, hi = p["traction_gain_ci95"]
        k_lo, k_hi = p["surface"]["ci95"]["kappa_peak"]
        assert lo <= tr["traction_gain_true"] <= hi and k_lo <= tr["kappa_peak_true"] <= k_hi, p["index"]
        assert abs(p["traction_gain"] - tr["traction_gain_true"]) <= 0.06, p["index"]
    every = d["notes"] + [n for q in r.pushes for n in q.notes]
    assert any(n.startswith("the radar's ground speed lags the wheel speeds by 100 ms") for n in every), every
    assert not any(n.startswith("the wheel speeds l") or n.startswith("drive_torque and engine_speed l")
                   for n in every), every


def test_without_an_accelerometer_nothing_is_moved_and_a_warning_names_the_offset(radar_late, tmp_path):
    """The table without `accel_x`: the log's ACCS message then reads a_x 0 throughout (a flat accelerometer)."""
    table, truth = radar_late
    log = tmp_path / "radar_late_no_ax.blf"
    write_log(table.drop(columns=["accel_x"]), log, seed=2, start_time=LOG_START_EPOCH)
    r = replay_log(log)
    d = r.to_dict()
    warn = [w for w in d["warnings"] if "the wheel speeds and the radar's ground speed are offset by 100 ms" in w]
    assert len(warn) == 1 and "nothing shifted" in warn[0] and "biased" in warn[0]
    assert "the accelerometer a_x is flat" in warn[0]
    for p, tr in zip(d["pushes"], truth, strict=True):  # biased, but the intervals still hold the truth
        lo, hi = p["traction_gain_ci95"]
        assert lo <= tr["traction_gain_true"] <= hi, p["index"]
    every = d["notes"] + [n for q in r.pushes for n in q.notes]
    assert not any(" ms " in n and ("aligned" in n) for n in every), every


@pytest.mark.parametrize("lag_steps", [-10, 0, 5, 12])
def test_accel_shift_times_a_speed_against_its_own_acceleration(lag_steps):
    """A speed whose derivative is a known acceleration, logged `lag` late: the shift is the lag (10 ms grid)."""
    rng = np.random.default_rng(lag_steps + 20)
    t = np.arange(0.0, 20.0, 0.01)
    a = np.convolve(rng.standard_normal(len(t)), np.hanning(80), mode="same") * 0.05
    v = np.cumsum(a) * 0.01 + 2.0
    lag = lag_steps * 0.01
    fit = accel_shift(t, np.interp(t - lag, t, v), a + 0.05 * rng.standard_normal(len(t)), (t > 1) & (t < 19))
    assert fit.lag_s == pytest.approx(lag, abs=0.011)
