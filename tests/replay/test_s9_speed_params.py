"""Replay's ground-speed estimate (a log without the radar) counts the wheels' slip error per the machine's own tyre
relaxation time B/|v| (eq. 13), not the reference's B."""

from dataclasses import replace
from pathlib import Path

import tcal.estimators.ground_speed as gs
from tcal.replay.pipeline import replay_log
from tcal.toolkit.params import MachineParams

LOG = Path(__file__).resolve().parents[2] / "sample_logs" / "push_no_radar.blf"


def test_the_speed_estimate_gets_the_machines_relaxation_length(monkeypatch):
    seen: list[float] = []
    real = gs.estimate_ground_speed

    def spy(*args, **kwargs):  # noqa: ANN002, ANN003
        seen.append(kwargs["params"].relaxation_length)
        return real(*args, **kwargs)

    monkeypatch.setattr(gs, "estimate_ground_speed", spy)
    ref = MachineParams()
    other = replace(ref, wheel=replace(ref.wheel, relaxation_length=0.4))
    replay_log(LOG, machine=other, feedback="ideal")
    assert seen and all(b == 0.4 for b in seen)
