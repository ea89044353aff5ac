"""A machine without its own force calibration: replay says so and how to make one, instead of blaming the
default (built-in or next-to-the-log) reference calibration the user never named."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LOG = ROOT / "sample_logs" / "push_high_mu.blf"
OTHER = ROOT / "tests" / "toolkit" / "data" / "machine_12t.toml"
CAL = ROOT / "sample_logs" / "reference_force_cal.json"


def _replay(folder: Path, *args: str) -> subprocess.CompletedProcess:
    log = folder / LOG.name  # alone in its folder: no tcal.toml or reference files next to it
    shutil.copy(LOG, log)
    return subprocess.run([sys.executable, "-m", "tcal.cli.main", "replay", str(log), "--machine", str(OTHER),
                           "--no-rerun", *args], capture_output=True, text=True, timeout=300, cwd=folder)


def test_no_cal_for_another_machine_names_the_missing_calibration(tmp_path):
    p = _replay(tmp_path)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    line = p.stderr.strip().splitlines()[-1]
    assert "no force calibration for machine 'scaled-12t'" in line
    assert "tcal calibrate-force" in line and "--cal" in line


def test_a_named_cal_of_another_machine_keeps_the_mismatch_message(tmp_path):
    p = _replay(tmp_path, "--cal", str(CAL))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "calibrated for machine 'reference'" in p.stderr and str(CAL.name) in p.stderr


def test_config_lists_a_calibration_of_another_machine_as_a_problem(tmp_path):
    log = tmp_path / LOG.name
    shutil.copy(LOG, log)
    p = subprocess.run([sys.executable, "-m", "tcal.cli.main", "config", str(log), "--machine", str(OTHER),
                        "--json"], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert p.returncode == 2
    import json

    cal = json.loads(p.stdout)["settings"]["cal"]
    # the built-in calibration the user never named: the machine has none yet, as replay says
    assert "no force calibration for machine 'scaled-12t'" in cal["problem"] and "calibrate-force" in cal["problem"]
    named = subprocess.run([sys.executable, "-m", "tcal.cli.main", "config", str(log), "--machine", str(OTHER),
                            "--cal", str(CAL), "--json"], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert named.returncode == 2
    assert "calibrated for machine 'reference'" in json.loads(named.stdout)["settings"]["cal"]["problem"]
    ok = subprocess.run([sys.executable, "-m", "tcal.cli.main", "config", str(log), "--json"],
                        capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert ok.returncode == 0 and json.loads(ok.stdout)["settings"]["cal"]["problem"] is None


def test_a_friction_no_tyre_has_warns_of_the_calibration(tmp_path):
    """A calibration that overstates the pushing force threefold (another machine's map on the same implement)
    makes the push's friction μ* ≈ 3 × 0.62: replay must say that no tyre has it, not report it silently."""
    import json

    d = json.loads(CAL.read_text())
    d["weights"] = [3.0 * w for w in d["weights"]]
    bad = tmp_path / "cal3.json"
    bad.write_text(json.dumps(d))
    from tcal.replay.pipeline import PILE_MU_MAX, replay_log

    rep = replay_log(LOG, cal=bad)
    assert rep.surface.nominal.mu_peak > PILE_MU_MAX
    assert any("above any tyre" in w and "--cal" in w for w in rep.warnings)
    good = replay_log(LOG)
    assert not any("above any tyre" in w for w in good.warnings)


def test_a_heavy_machines_log_with_the_builtin_machine_leads_with_the_mismatch(tmp_path):
    """A 19 t machine's push replayed without its machine file: the built-in 3.6 t machine is named in a note and
    the log's drive torque (the 19 t converter's, ≈ 4 × the reference's stall torque) leads the warnings."""
    import numpy as np

    from tcal.estimators.force import run_calibrate_force
    from tcal.replay.pipeline import TORQUE_OVER_STALL_MAX, replay_log
    from tcal.toolkit.es_tune import scaled_machine
    from tcal.toolkit.params import MachineParams, machine_to_toml
    from tcal.toolkit.synth.runs import synth_log

    heavy = scaled_machine(MachineParams(), 19000.0, np.random.default_rng(19))
    ratio = heavy.drive.stall_torque / MachineParams().drive.stall_torque
    assert ratio > 2 * TORQUE_OVER_STALL_MAX  # the heavy converter's stall torque, well beyond the margin
    log = tmp_path / "heavy.blf"
    synth_log("push-high-mu", log, duration=5.0, machine=heavy)
    rep = replay_log(log)  # no reference files next to it: the built-in machine and its calibration
    assert rep.notes[0].startswith("machine: the built-in 3.6 t reference machine")
    assert "× the machine file's stall torque" in rep.warnings[0], rep.warnings
    cal = tmp_path / "cal.json"
    synth_log("force-calibration", tmp_path / "cal.blf", duration=30.0, machine=heavy)
    m_file = tmp_path / "heavy.toml"
    m_file.write_text(machine_to_toml(heavy))
    run_calibrate_force(tmp_path / "cal.blf", cal, machine=str(m_file))
    own = replay_log(log, machine=heavy, cal=cal)
    assert not any("stall torque" in w for w in own.warnings)
    assert not any(n.startswith("machine: the built-in") for n in own.notes)


def test_a_torque_signal_in_the_wrong_unit_and_an_unidentified_peak():
    """machine_mismatch: a push torque at a thousandth of the stall torque (kN·m read as N·m) leads the warnings; a
    κ* that is not finite (the wheels never passed the peak) is no 'beyond full slip' mismatch."""
    from types import SimpleNamespace

    import numpy as np

    from tcal.replay.pipeline import machine_mismatch
    from tcal.toolkit.params import MachineParams

    m = MachineParams()
    stall = m.drive.stall_torque
    push = np.linspace(0.0, 0.6 * stall, 500)  # what the sample pushes reach
    assert machine_mismatch(push, m, None) == []
    w = machine_mismatch(push / 1000.0, m, None)
    assert len(w) == 1 and "unit and scale" in w[0] and "stall torque" in w[0]
    assert machine_mismatch(-push, m, None) == []  # a sign convention is not a unit error
    assert machine_mismatch(push, m, SimpleNamespace(kappa_peak=float("inf"))) == []
    assert "beyond full slip" in machine_mismatch(push, m, SimpleNamespace(kappa_peak=1.3))[0]
