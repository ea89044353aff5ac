"""`tcal replay` on a log without brake-pressure frames: no TC was active, so it replays (no traceback)."""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest

from tcal.replay.pipeline import replay_log
from tcal.toolkit.params import MachineParams
from tcal.toolkit.synth.runs import push_signals

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
BRAKE_PRESSURES = 0x0CFF1327  # BrakePressures in sample_logs/reference_machine.dbc (BO_ 2365526823)


def test_replay_of_a_log_without_brake_pressure_frames(tmp_path):
    log = tmp_path / "no_brakes.blf"
    kept = 0
    with can.BLFWriter(str(log)) as w:
        for m in can.BLFReader(str(SAMPLES / "push_high_mu.blf")):
            if m.arbitration_id != BRAKE_PRESSURES:
                w.on_message_received(m)
                kept += 1
    assert kept == 7701 - 1000  # the 100 Hz BrakePressures frames are gone
    _, truth, _, _ = push_signals("paper-high-mu", MachineParams(), seed=0)
    report = replay_log(log)
    assert math.isfinite(report.traction_gain) and abs(report.traction_gain - truth["traction_gain_true"]) < 0.08


def test_channel_noise_recovers_white_noise_and_resolution():
    """The torque-balance feedback's sensor noise in a replay comes from the log's channels (channel_noise)."""
    import numpy as np

    from tcal.replay.pipeline import channel_noise

    t = np.arange(0.0, 8.0, 0.01)
    signal = 850.0 + 40.0 * np.sin(2 * np.pi * 0.5 * t)  # a push's slow torque change
    x = np.round((signal + 2.0 * np.random.default_rng(0).standard_normal(len(t))) / 0.1) * 0.1
    sigma, quantum = channel_noise(x)
    assert sigma == pytest.approx(2.0, rel=0.1)
    assert quantum == pytest.approx(0.1, rel=1e-6)
    assert all(np.isnan(channel_noise(x[:10])))
