"""Channels lagged against each other (session 10): the wheel speeds against the radar (where the wheels roll), the
drive torque against the wheel speeds (the converter characteristic), the cylinder pressures against the drive's
torque balance (the pile-contact step) — each found, aligned and said in a note; the replay then covers the
synthetic truth again. Before: a 150 ms pressure lag gave gains 0.13–0.23 low (every interval missing), a 100 ms
torque lag +1.18 for +0.47, an 80 ms wheel lag κ* 0.68 for 0.50 — silently."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tcal.replay.identify import best_shift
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

GROUPS = {
    "pressures": (("boom_head_pressure", "boom_rod_pressure", "bucket_head_pressure", "bucket_rod_pressure",
                   "boom_angle", "bucket_angle"), 0.15, "cylinder pressures"),
    "torque": (("drive_torque", "engine_speed"), 0.10, "drive_torque and engine_speed"),
    "wheels": (tuple(f"wheel_speed_{w}" for w in ("fl", "fr", "rl", "rr")), 0.08, "wheel speeds"),
}


@pytest.fixture(scope="module")
def cycle():
    m = MachineParams()
    pushes = [CyclePush(s, options=o) for s, o in zip(LOADING_CYCLE, LOADING_CYCLE_OPTIONS, strict=True)]
    table, truth, _, _ = cycle_signals(m, pushes, seed=0)
    return add_sensor_noise(table, 1, RunScale.of(m)), truth["pushes"]


@pytest.mark.parametrize("group", sorted(GROUPS))
def test_a_lagged_channel_group_is_aligned_and_the_replay_covers_the_truth(cycle, group, tmp_path):
    table, truth = cycle
    cols, lag, words = GROUPS[group]
    table = table.copy()
    t = table["time"].to_numpy(float)
    for c in cols:  # the channel as a late message would log it: the value of `lag` s earlier
        table[c] = np.interp(t - lag, t, table[c].to_numpy(float))
    log = tmp_path / f"{group}.blf"
    write_log(table, log, seed=1, start_time=LOG_START_EPOCH)
    r = replay_log(log)
    d = r.to_dict()
    assert len(d["pushes"]) == 3
    for p, tr in zip(d["pushes"], truth, strict=True):
        lo, hi = p["traction_gain_ci95"]
        k_lo, k_hi = p["surface"]["ci95"]["kappa_peak"]
        assert lo <= tr["traction_gain_true"] <= hi and k_lo <= tr["kappa_peak_true"] <= k_hi, p["index"]
        assert abs(p["traction_gain"] - tr["traction_gain_true"]) <= 0.05, p["index"]
    notes = [n for n in d["notes"] + [n for q in r.pushes for n in q.notes] if words in n and " lag " in n]
    assert notes, d["notes"]
    found = [float(x) / 1e3 for x in re.findall(r"lag .*? by (\d+) ms", " ".join(notes))]
    # the pressures' own 20 ms sensor lag (synth's implement) comes on top of the applied one
    assert all(abs(f - lag) <= 0.03 for f in found), found


def test_the_shipped_cycle_is_not_shifted():
    """No alignment note on the shipped loading cycle (its channels are simultaneous but for the implement sensors'
    20 ms, which the force calibration models), so its numbers are the ones docs/replay.md lists."""
    from pathlib import Path

    r = replay_log(Path(__file__).resolve().parents[2] / "sample_logs" / "loading_cycle.blf")
    assert not any(" ms " in n for q in r.pushes for n in q.notes + r.notes)


@settings(max_examples=40, deadline=None)
@given(lag_steps=st.integers(min_value=-25, max_value=25), seed=st.integers(0, 2 ** 16))
def test_best_shift_recovers_a_known_lag(lag_steps, seed):
    """A band-limited random signal and its copy `lag` later: the least-squares shift is the lag (10 ms grid)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 6.0, 0.01)
    y = np.convolve(rng.standard_normal(len(t) + 60), np.hanning(30), mode="same")[30:30 + len(t)]
    lag = lag_steps * 0.01
    x = np.interp(t - lag, t, y)  # x(t + lag) = y(t)
    fit = best_shift(t, x, y, (t > 1.0) & (t < 5.0), 0.03)
    assert fit.lag_s == pytest.approx(lag, abs=1e-9)
    assert fit.significant == (abs(lag_steps) >= 3)


def test_a_single_push_with_a_late_torque_is_aligned_and_says_the_wheels_were_not_checked(tmp_path):
    """push-high-mu (approached at constant speed: no rolling speed change to time the wheels against the radar)
    with the drive torque 100 ms late: aligned by the converter characteristic, the gain inside its interval and
    within 0.05 of the truth, and the note says the wheels' own timing could not be checked."""
    from tcal.toolkit.synth.runs import synth_table

    table, truth, _, _ = synth_table("push-high-mu", seed=0)
    t = table["time"].to_numpy(float)
    for c in ("drive_torque", "engine_speed"):
        table[c] = np.interp(t - 0.1, t, table[c].to_numpy(float))
    log = tmp_path / "single.blf"
    write_log(table, log, seed=1, start_time=LOG_START_EPOCH)
    r = replay_log(log)
    lo, hi = r.traction_gain_ci95
    assert lo <= truth["traction_gain_true"] <= hi and abs(r.traction_gain - truth["traction_gain_true"]) <= 0.05
    note = [n for n in r.notes if n.startswith("drive_torque and engine_speed lag the wheel speeds by 100 ms")]
    assert len(note) == 1 and "cannot check the wheel speeds" in note[0]
