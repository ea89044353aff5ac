"""`tcal replay` on the shipped sample pushes (issue 6 acceptance 1, 2, 4, 5) and its rerun recording."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tcal.replay.pipeline import replay_log
from tcal.toolkit.params import MachineParams
from tcal.toolkit.synth.runs import push_signals
from tcal.toolkit.tire import HIGH_MU, LOW_MU

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
CASES = {"push_high_mu": ("paper-high-mu", HIGH_MU), "push_low_mu": ("paper-low-mu", LOW_MU)}


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    name = request.param
    scenario, surface = CASES[name]
    # The truth comes from the simulator run that made the log: Σ μ_peak F_z,i over the last second / baseline − 1.
    _, truth, _, _ = push_signals(scenario, MachineParams(), seed=0)
    report = replay_log(SAMPLES / f"{name}.blf")
    return name, surface, truth, report


def test_gain_within_008_of_truth_and_interval_contains_it(case):
    _, _, truth, report = case
    g_true = truth["traction_gain_true"]
    assert abs(report.traction_gain - g_true) <= 0.08
    lo, hi = report.traction_gain_ci95
    assert lo <= g_true <= hi
    assert lo < report.traction_gain < hi


def test_report_plot_writes_a_png_and_to_dict_is_json(case, tmp_path):
    _, _, _, report = case
    png = tmp_path / "replay.png"
    report.plot(png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    d = json.loads(json.dumps(report.to_dict()))
    assert d["traction_gain"] == report.traction_gain and d["surface"]["B"] == report.surface.nominal.B


def test_final_setpoint_near_surface_optimum(case):
    """On the ideal ΣF_x the replayed ES ends near the surface's optimum; on the estimated force (the default)
    κ̂ still wanders at the end of these 8 s pushes (docs/model.md, "ES on an estimated force")."""
    name, surface, _, _ = case
    report = replay_log(SAMPLES / f"{name}.blf", feedback="ideal")
    assert report.feedback == "ideal"
    assert abs(report.kappa_setpoint_final - surface.kappa_peak) <= 0.05


def test_baseline_matches_simulated_force(case):
    _, _, truth, report = case
    assert report.baseline_force_N == pytest.approx(truth["baseline_force_true_N"], rel=0.03)


def test_identified_surface_and_machine(case):
    _, surface, _, report = case
    s = report.surface.nominal
    assert s.mu_peak == pytest.approx(surface.mu_peak, rel=0.03)
    assert report.drive.identified and report.drive.stall_torque == pytest.approx(900.0, rel=0.02)
    assert report.pile.identified and report.pile.stiffness == pytest.approx(1e5, rel=0.1)
    assert report.push.t_start == pytest.approx(0.94, abs=0.05)
    assert report.open_loop["vehicle_speed"]["fit_pct"] > 50.0


def test_contract_keys(case):
    _, _, _, report = case
    d = report.to_dict()
    for key in ("baseline_force_N", "predicted_force_N", "traction_gain", "kappa_setpoint_final", "surface",
                "tire_source"):
        assert key in d
    assert d["tire_source"] == "log"
    # a clean synthetic log: nothing is wrong with it. The one diagnostic allowed is the ES's own "not settled"
    # (on these 8 s pushes with the implement's F_v on the axles κ̂ still drifts ≈ 0.05 at the end; docs/replay.md)
    assert [w for w in d["warnings"] if not w.startswith("the ES setpoint had not settled")] == []
    assert d["es_active_fraction"] > 0.8
    assert d["traction_gain"] == pytest.approx(d["predicted_force_N"] / d["baseline_force_N"] - 1)
    json.dumps(d, allow_nan=False)


def test_true_tire_gives_gain_within_003(tmp_path):
    fit = tmp_path / "true_high.json"
    fit.write_text(json.dumps(HIGH_MU.to_dict()))
    _, truth, _, _ = push_signals("paper-high-mu", MachineParams(), seed=0)
    # the pipeline's own bias with the true tyre: on the ideal ΣF_x (the estimated force's noise adds its own)
    report = replay_log(SAMPLES / "push_high_mu.blf", tire=str(fit), feedback="ideal")
    assert report.surface.source == str(fit)
    assert abs(report.traction_gain - truth["traction_gain_true"]) <= 0.03


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "tcal.cli.main", *args], capture_output=True, text=True,
                          timeout=600, cwd=cwd)


def test_cli_main_job_json_and_rerun(tmp_path):
    out, rrd = tmp_path / "report.json", tmp_path / "run.rrd"
    p = run_cli("replay", str(SAMPLES / "push_low_mu.blf"), "-o", str(out), "--rerun", str(rrd), "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert json.loads(out.read_text())["traction_gain"] == d["traction_gain"]
    from tcal.replay.recording import inspect_rrd, read_scalars

    info = inspect_rrd(rrd)
    for entity in ("/speeds/vehicle/measured", "/speeds/vehicle/replayed", "/slips/kappa_hat",
                   "/forces/total/replayed", "/brakes/pressure/replayed"):
        assert entity in info.entities
    assert {"/speeds", "/slips", "/forces", "/brakes", "/world"} <= set(info.views)
    # The setpoint written to the recording ends where the report says.
    t, k_hat = read_scalars(rrd, "slips/kappa_hat")
    finite = np.isfinite(k_hat[:, 0])
    assert k_hat[finite, 0][-1] == pytest.approx(d["kappa_setpoint_final"], abs=0.01)


def test_cli_human_output_prints_gain():
    p = run_cli("replay", str(SAMPLES / "push_high_mu.blf"), "--no-rerun")
    assert p.returncode == 0, p.stderr
    assert "traction gain" in p.stdout and "%" in p.stdout


def _write(table: pd.DataFrame, path: Path) -> None:
    from tcal.toolkit.io.writer import write_log

    write_log(table, path)


def _expect_error(log: Path, needle: str, tmp_path: Path) -> None:
    out = tmp_path / "report.json"
    p = run_cli("replay", str(log), "-o", str(out), "--no-rerun")
    assert p.returncode == 2, p.stdout + p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in p.stderr
    assert not out.exists()


def test_no_push_phase(tmp_path):
    # A run whose implement never feels the pile: cylinder pressures and angles stay as before contact.
    table, _, _, _ = push_signals("paper-high-mu", MachineParams(), seed=0, duration=3.0)
    for col in ("boom_head_pressure", "boom_rod_pressure", "bucket_head_pressure", "bucket_rod_pressure",
                "boom_angle", "bucket_angle"):
        table[col] = table[col].iloc[0]
    log = tmp_path / "no_push.blf"
    _write(table, log)
    _expect_error(log, "no push phase", tmp_path)


def test_log_without_implement_channels(tmp_path):
    _expect_error(SAMPLES / "drive_cycle.blf", "boom_head_pressure", tmp_path)


def test_missing_channels(tmp_path):
    # A mapping that does not provide the front-left wheel speed nor the drive torque.
    lines = (SAMPLES / "reference_map.toml").read_text().splitlines()
    kept = [ln for ln in lines if not ln.startswith(("wheel_speed_fl", "drive_torque"))]
    assert len(kept) == len(lines) - 2
    mapping = tmp_path / "map.toml"
    mapping.write_text("\n".join(kept) + "\n")
    out = tmp_path / "report.json"
    p = run_cli("replay", str(SAMPLES / "push_high_mu.blf"), "--map", str(mapping), "-o", str(out), "--no-rerun")
    assert p.returncode == 2 and not out.exists()
    line = p.stderr.strip()
    assert "\n" not in line and "wheel_speed_fl" in line and "drive_torque" in line


def test_log_shorter_than_a_second(tmp_path):
    table, _, _, _ = push_signals("paper-high-mu", MachineParams(), seed=0, duration=3.0)
    log = tmp_path / "short.blf"
    _write(table[table.time < 0.6], log)
    _expect_error(log, "at least 1 s", tmp_path)


def test_missing_log(tmp_path):
    _expect_error(tmp_path / "nope.blf", "not found", tmp_path)


@pytest.mark.parametrize("name", sorted(CASES))
def test_gain_from_poor_start_setpoints_within_008_and_es_diagnostics(name):
    """Issue 11: from κ0 = 0.15, 0.4 and 0.70 the replayed ES — on the estimated force, replay's default — still
    predicts the gain within 0.08 of the truth, and the report says what the ES did (it updated for most of the
    push and settled)."""
    scenario, _ = CASES[name]
    _, truth, _, _ = push_signals(scenario, MachineParams(), seed=0)
    for k0 in (0.15, 0.4, 0.70):
        report = replay_log(SAMPLES / f"{name}.blf", setpoint0=k0)
        assert report.feedback == "estimated"
        assert abs(report.traction_gain - truth["traction_gain_true"]) <= 0.08, (k0, report.traction_gain)
        d = report.to_dict()
        assert 0.5 < d["es_active_fraction"] <= 1.0
        assert isinstance(d["es_settled"], bool)
        frozen = [w for w in d["warnings"] if "frozen" in w]
        assert not frozen


def test_es_diagnostics_warn_when_frozen_or_moving():
    from tcal.replay.pipeline import es_diagnostics

    t = np.arange(0, 8, 0.01)
    braked = np.zeros((len(t), 4))
    braked[t > 6.0, 0] = 1.0  # braked only over the last 2 s
    d = es_diagnostics(t, np.full(len(t), 0.4), braked, 0.2)
    assert d["active_fraction"] == pytest.approx((2.0 - 0.2) / 8.0, abs=0.01)
    assert d["settled"] and any("frozen" in w for w in d["warnings"])
    d = es_diagnostics(t, 0.3 + 0.02 * t, np.ones((len(t), 4)), 0.2)  # still climbing at the end
    assert d["active_fraction"] > 0.95 and not d["settled"]
    assert any("not settled" in w for w in d["warnings"])
    assert not any("noise" in w for w in d["warnings"])
    from tcal.toolkit.control import FeedbackParams

    noisy = es_diagnostics(t, 0.3 + 0.02 * t, np.ones((len(t), 4)), 0.2, FeedbackParams(source="estimated"))
    assert any("not settled" in w and "3.0% of the machine's weight" in w for w in noisy["warnings"])
    quiet = es_diagnostics(t, 0.3 + 0.02 * t, np.ones((len(t), 4)), 0.2,
                           FeedbackParams(source="estimated", noise=0.002))
    assert not any("noise" in w for w in quiet["warnings"])
