"""Session 10 leftovers: `[chassis] rated_load = 0` is refused (it switched the payload checks off), and a drive
torque 1000 × off its scale is named as the reason when no push shows in the tractive force."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tcal.toolkit.errors import TcalError
from tcal.toolkit.params import MachineParams, load_machine, tipping_load

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "tcal.cli.main", *map(str, args)], capture_output=True, text=True,
                          timeout=600)


@pytest.mark.parametrize("value", ["0", "0.0"])
def test_a_rated_load_of_zero_is_refused_naming_the_file_and_key(tmp_path, value):
    """0 kg is no rated load: before, it passed and turned `synth --payload`'s overload warning and plausibility's
    tipping ratio off (`payload > rated > 0`). Refused in one line naming the file and the key."""
    f = tmp_path / "m.toml"
    f.write_text(f"[chassis]\nmass = 3600.0\nrated_load = {value}\n")
    with pytest.raises(TcalError) as exc:
        load_machine(f)
    msg = str(exc.value)
    assert str(f) in msg and "[chassis] rated_load" in msg and "\n" not in msg
    p = run_cli("synth", "push-high-mu", "--machine", f, "--payload", 1500, "-o", tmp_path / "x.blf")
    assert p.returncode == 2 and "rated_load" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.blf").exists()


def test_a_positive_or_unstated_rated_load_still_loads(tmp_path):
    """Any positive rated load is taken as written; without the key the machine gets half its own static tipping
    load (ISO 14397-1), computed here from the front-axle moment balance's `tipping_load`."""
    f = tmp_path / "m.toml"
    f.write_text("[chassis]\nmass = 3600.0\nrated_load = 1.0\n")
    assert load_machine(f).chassis.rated_load == 1.0
    f.write_text("[chassis]\nmass = 3600.0\n")
    m = load_machine(f)
    assert m.chassis.rated_load == pytest.approx(0.5 * tipping_load(MachineParams()), rel=1e-9)


def _scaled_map(tmp_path: Path, scale: float) -> Path:
    text = (SAMPLES / "reference_map.toml").read_text()
    old = 'signal = "DriveTorque.DriveTorque", unit = "Nm" }'
    assert old in text
    out = tmp_path / "map.toml"
    out.write_text(text.replace(old, f'signal = "DriveTorque.DriveTorque", unit = "Nm", scale = {scale:g} }}'))
    return out


def test_a_drive_torque_1000x_too_large_is_named_not_no_push(tmp_path):
    """A DBC/map factor 1000 too large makes the wheels' torque balance R T_E / r_d 1000 × too large, so the
    fused tractive force shows no push against the pile. Before: 'no push phase: the longest push lasts only
    0.65 s'. Now the message names the torque scale, with the ratio read independently of tcal (cantools +
    python-can: the 99th percentile of |DriveTorque| × 1000 over the machine's 900 N·m stall torque)."""
    import can
    import cantools

    db = cantools.database.load_file(SAMPLES / "reference_machine.dbc")
    msg = db.get_message_by_name("DriveTorque")
    with can.BLFReader(str(SAMPLES / "push_high_mu.blf")) as reader:
        tq = [db.decode_message(m.arbitration_id, m.data)["DriveTorque"] for m in reader
              if m.arbitration_id == msg.frame_id]
    stall = MachineParams().drive.stall_torque
    p = run_cli("replay", SAMPLES / "push_high_mu.blf", "--map", _scaled_map(tmp_path, 1000.0), "--no-rerun")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    err = p.stderr
    assert "no push phase in the tractive force" in err and "drive torque" in err and "unit and scale" in err
    ratio = float(err.split(" × the machine file's stall torque")[0].rsplit(", ", 1)[1])
    # the log's pushes only: tcal takes the percentile over the push's rows, cantools over the whole log
    assert ratio == pytest.approx(1000.0 * np.percentile(np.abs(tq), 99) / stall, rel=0.1)
    assert "Traceback" not in err


def test_kappa_peak_interval_stays_on_the_traction_side():
    """κ* of eq. 10 is positive for every curve with a traction-side peak (B > 0, C > 1); a small κ* with a wide
    parameter part (0.05 ± 1.96 × 0.1, seen on a push replayed from mid-push: −0.009 … 0.043) must not report a
    negative lower end, while the upper end and an interval away from 0 are the plain combination."""
    from hypothesis import given
    from hypothesis import strategies as st

    from tcal.replay.pipeline import kappa_peak_interval
    from tcal.toolkit.tire import MagicFormula

    assert MagicFormula(B=40.0, C=1.9, D=0.5, E=0.0).kappa_peak > 0  # even a very early peak
    lo, hi = kappa_peak_interval(0.05, 0.04, 0.06, 0.1)
    assert lo == 0.0 and hi == pytest.approx(0.05 + np.hypot(0.01, 0.196))

    @given(k=st.floats(0.05, 0.8), w=st.floats(0.0, 0.2), s=st.floats(0.0, 0.2))
    def check(k, w, s):
        a, b = kappa_peak_interval(k, k - w, k + w, s)
        assert 0.0 <= a <= k <= b
        if k - np.hypot(w, 1.96 * s) > 0:
            assert a == pytest.approx(k - np.hypot(w, 1.96 * s))

    check()
