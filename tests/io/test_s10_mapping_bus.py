"""Audit 13, finding 4: a mapping `bus = N` naming a bus on which the log has none of the channel's message (the
message is on other buses) was a note and a NaN column; replay then said "log lacks channel(s) drive_torque" and
validate "no samples of drive_torque", neither naming the bus. Now it is one line naming the mapping, the
channel, the bus and the buses the message is on — like `--bus N` on a bus the log lacks. Reference for the
buses: python-can reading the shipped BLF."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import can
import numpy as np
import pytest
from helpers import run_cli

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.decode import decode_log
from tcal.toolkit.io.load import load_log

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
LOG = SAMPLES / "push_high_mu.blf"
TORQUE = 'drive_torque         = { signal = "DriveTorque.DriveTorque", unit = "Nm" }'
WHEEL = 'wheel_speed_fl       = { signal = "WheelSpeeds.WheelSpeedFL", unit = "rpm" }'


def _buses() -> set[int]:
    torque_id = _torque_id()  # once: loading the DBC per message took a minute
    return {m.channel for m in can.BLFReader(str(LOG)) if m.arbitration_id & 0x1FFFFFFF == torque_id}


def _torque_id() -> int:
    import cantools

    return cantools.database.load_file(str(SAMPLES / "reference_machine.dbc")).get_message_by_name(
        "DriveTorque").frame_id


def _folder(tmp_path: Path, old: str, new: str) -> Path:
    """The shipped log, DBC and mapping in a folder, the mapping's line `old` replaced by `new`."""
    text = (SAMPLES / "reference_map.toml").read_text()
    assert old in text
    (tmp_path / "reference_map.toml").write_text(text.replace(old, new))
    for name in ("reference_machine.dbc", "reference_machine.toml", LOG.name):
        shutil.copy(SAMPLES / name, tmp_path / name)
    return tmp_path / LOG.name


def test_python_can_sees_one_bus() -> None:
    assert _buses() == {0}


@pytest.mark.parametrize("bus", [1, 5])
def test_decode_names_the_bus(tmp_path: Path, capsys, bus: int) -> None:  # noqa: ANN001
    log = _folder(tmp_path, TORQUE, TORQUE.replace(' }', f', bus = {bus} }}'))
    out = tmp_path / "o.parquet"
    code, _, err = run_cli(["decode", str(log), "-o", str(out)], capsys)
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert str(tmp_path / "reference_map.toml") in err
    assert re.search(rf"drive_torque: bus {bus}: no DriveTorque frame on it .*on bus 0\b", err), err
    assert not out.exists()


def test_replay_loader_names_the_bus(tmp_path: Path) -> None:
    log = _folder(tmp_path, TORQUE, TORQUE.replace(" }", ", bus = 1 }"))
    with pytest.raises(TcalError, match=r"reference_map\.toml: channel drive_torque: bus 1: .*on bus 0"):
        load_log(log, rate=100.0)


def test_replay_and_validate_name_the_bus(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    log = _folder(tmp_path, TORQUE, TORQUE.replace(" }", ", bus = 1 }"))
    for cmd in ("replay", "validate"):
        code, _, err = run_cli([cmd, str(log)], capsys)
        assert code == 2 and "bus 1" in err and "lacks channel" not in err and "no samples" not in err, err


def test_every_channel_of_the_message_is_named(tmp_path: Path) -> None:
    text = (SAMPLES / "reference_map.toml").read_text()
    for w in ("FL", "FR"):
        line = WHEEL.replace("FL", w).replace("_fl", f"_{w.lower()}")
        assert line in text
        text = text.replace(line, line.replace(" }", ", bus = 2 }"))
    m = tmp_path / "m.toml"
    m.write_text(text)
    with pytest.raises(TcalError) as exc:
        decode_log(LOG, SAMPLES / "reference_machine.dbc", m)
    assert "wheel_speed_fl: bus 2" in str(exc.value) and "wheel_speed_fr: bus 2" in str(exc.value)


def test_an_alternative_on_the_right_bus_is_used(tmp_path: Path) -> None:
    alt = ('drive_torque = [{ signal = "DriveTorque.DriveTorque", unit = "Nm", bus = 1 },\n'
           '                { signal = "DriveTorque.DriveTorque", unit = "Nm", bus = 0 }]')
    log = _folder(tmp_path, TORQUE, alt)
    got = decode_log(log, tmp_path / "reference_machine.dbc", tmp_path / "reference_map.toml")
    ref = decode_log(LOG)
    np.testing.assert_array_equal(got.series["drive_torque"][1], ref.series["drive_torque"][1])
    assert got.series["drive_torque"][1].size > 100


def test_a_message_not_in_the_log_stays_a_note(tmp_path: Path) -> None:
    """A bus on a message the log lacks altogether (a machine without the sensor) is not a bus mistake."""
    text = (SAMPLES / "reference_map.toml").read_text()
    m = tmp_path / "m.toml"
    line = 'vehicle_speed        = { signal = "GroundSpeed.RadarSpeed", unit = "m/s" }'
    assert line in text
    m.write_text(text.replace(line, line.replace(" }", ", bus = 1 }")))
    log = SAMPLES / "push_no_radar.blf"
    assert _torque_id() in {f.arbitration_id & 0x1FFFFFFF for f in can.BLFReader(str(log))}
    res = decode_log(log, SAMPLES / "reference_machine.dbc", m)
    assert res.series["vehicle_speed"][1].size == 0 and res.series["drive_torque"][1].size > 100
