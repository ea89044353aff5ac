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
