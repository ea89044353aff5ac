"""Replay of what field logs contain (issue 13): operator throttle, payload on the axles, no ground-speed radar."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tcal.replay.pipeline import replay_log
from tcal.toolkit.params import MachineParams
from tcal.toolkit.synth.runs import SAMPLE_VARIANTS, push_signals

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
SCENARIO = {"push-high-mu": "paper-high-mu", "push-low-mu": "paper-low-mu"}


def _truth(stem: str) -> dict:
    run, options = SAMPLE_VARIANTS[stem] if stem in SAMPLE_VARIANTS else (stem.replace("_", "-"), None)
    _, truth, _, _ = push_signals(SCENARIO[run], MachineParams(), seed=0, options=options)
    return truth


def test_throttle_lift_gain_within_005_of_truth():
    # the operator lifts the pedal to 80 % over the last 3 s; the replay drives its converter with the logged
    # engine speed, so prediction and baseline see the same operator
    truth = _truth("push_throttle_lift")
    rep = replay_log(SAMPLES / "push_throttle_lift.blf")
    g = truth["traction_gain_true"]
    assert abs(rep.traction_gain - g) <= 0.05
    lo, hi = rep.traction_gain_ci95
    assert lo <= g <= hi
    assert rep.drive.engine_ref == pytest.approx(230.0, rel=0.01)  # full-pedal governed speed
    assert rep.drive.stall_torque == pytest.approx(900.0, rel=0.02) and rep.drive.r2 > 0.98


def test_heavy_payload_identifies_mu_within_3_percent():
    # 600 kg (50 % of the 1200 kg rated load) carried on top of the fill: ΣF_z = m g + F_v ≈ 47 kN at the end
    truth = _truth("push_heavy_payload")
    assert truth["vertical_load_end_N"] > 11e3
    rep = replay_log(SAMPLES / "push_heavy_payload.blf")
    assert rep.surface.nominal.mu_peak == pytest.approx(truth["mu_peak_true"], rel=0.03)
    assert rep.baseline_force_N == pytest.approx(truth["baseline_force_true_N"], rel=0.03)


def _map_without_radar(tmp_path: Path) -> Path:
    lines = (SAMPLES / "reference_map.toml").read_text().splitlines()
    kept = [ln for ln in lines if not ln.startswith("vehicle_speed")]
    assert len(kept) == len(lines) - 1
    out = tmp_path / "no_radar_map.toml"
    out.write_text("\n".join(kept) + "\n")
    return out


@pytest.mark.parametrize("stem", ["push_high_mu", "push_low_mu"])
def test_shipped_pushes_without_vehicle_speed(stem, tmp_path):
    truth = _truth(stem)
    rep = replay_log(SAMPLES / f"{stem}.blf", mapping=str(_map_without_radar(tmp_path)))
    assert rep.ground_speed["source"] == "estimate"
    g = truth["traction_gain_true"]
    assert abs(rep.traction_gain - g) <= 0.10
    lo, hi = rep.traction_gain_ci95
    assert lo <= g <= hi
    # the estimate tracks the simulated ground speed (the radar's truth) over the replayed rows
    t_true, v_true = truth["vehicle_speed_series_m_s"]
    rec = rep.recording
    err = rec.vehicle_speed - np.interp(rec.time, t_true, v_true)
    assert np.sqrt(np.mean(err ** 2)) < 0.015


def test_shipped_no_radar_log():
    truth = _truth("push_no_radar")
    rep = replay_log(SAMPLES / "push_no_radar.blf")
    assert rep.ground_speed["source"] == "estimate"
    g = truth["traction_gain_true"]
    assert abs(rep.traction_gain - g) <= 0.10
    lo, hi = rep.traction_gain_ci95
    assert lo <= g <= hi
    assert any("no radar" in n for n in rep.notes)
    # nothing about the speed estimate or the log is wrong; with the estimated force as the ES's objective the
    # setpoint may still be moving at the end of the push, which the report says (issue 11)
    assert [w for w in rep.warnings if "had not settled" not in w] == []


def _run(*args):
    return subprocess.run([sys.executable, "-m", "tcal.cli.main", *args], capture_output=True, text=True,
                          timeout=600)


def _one_line_exit_2(p) -> str:
    assert p.returncode == 2, p.stdout + p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr
    return lines[0]


def test_missing_engine_speed_and_speed_sources(tmp_path):
    lines = (SAMPLES / "reference_map.toml").read_text().splitlines()
    no_engine = tmp_path / "no_engine.toml"
    no_engine.write_text("\n".join(ln for ln in lines if not ln.startswith("engine_speed")) + "\n")
    line = _one_line_exit_2(_run("replay", str(SAMPLES / "push_high_mu.blf"), "--map", str(no_engine),
                                 "--no-rerun"))
    assert "engine_speed" in line and "vehicle_speed" not in line
    # the no-radar log decoded without its accelerometer: neither radar nor IMU → both named
    text = "\n".join(lines)
    no_imu = tmp_path / "no_imu.toml"
    start = text.index("accel_x")
    end = text.index("]", start) + 1
    no_imu.write_text(text[:start] + text[end:] + "\n")
    line = _one_line_exit_2(_run("replay", str(SAMPLES / "push_no_radar.blf"), "--map", str(no_imu),
                                 "--no-rerun"))
    assert "vehicle_speed" in line and "accel_x" in line and "engine_speed" not in line
