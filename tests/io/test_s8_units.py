"""Audit 9, finding 20: unit "g" on an acceleration channel is standard gravity (with a note), unit names are
matched whatever their case where that is unambiguous ('Bar'), and a unit that does not fit says what to write.
Reference: cantools' own decode of the same frames."""

from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import pytest

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.decode import decode_log
from tcal.toolkit.units import si_factor

DBC = '''VERSION ""
BS_:
BU_: IMU
BO_ 291 Imu: 8 IMU
 SG_ AX : 0|16@1- (0.001,0) [-30|30] "g" Vector__XXX
 SG_ P : 16|16@1+ (0.01,0) [0|600] "Bar" Vector__XXX
 SG_ AY : 32|16@1- (0.001,0) [-30|30] "G" Vector__XXX
'''


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> tuple[Path, Path, cantools.database.Database]:
    d = tmp_path_factory.mktemp("u")
    (d / "imu.dbc").write_text(DBC)
    db = cantools.database.load_file(str(d / "imu.dbc"))
    msg = db.get_message_by_name("Imu")
    rng = np.random.default_rng(3)
    lines = []
    for k in range(40):
        data = msg.encode({"AX": round(rng.uniform(-2, 2), 3), "P": round(rng.uniform(0, 300), 2),
                           "AY": round(rng.uniform(-2, 2), 3)})
        lines.append(f"({1.7e9 + 0.01 * k:.6f}) can0 123#{data.hex().upper()}")
    (d / "imu.log").write_text("\n".join(lines) + "\n")
    return d / "imu.log", d / "imu.dbc", db


def test_g_on_accel_x_is_standard_gravity_and_bar_any_case_is_bar(files, tmp_path: Path) -> None:
    log, dbc, db = files
    mp = tmp_path / "map.toml"
    mp.write_text('[channels]\naccel_x = "Imu.AX"\nboom_head_pressure = "Imu.P"\n')
    res = decode_log(log, dbc, mp)
    msg = db.get_message_by_name("Imu")
    raw = [msg.decode(bytes.fromhex(ln.split("#")[1])) for ln in log.read_text().splitlines()]
    np.testing.assert_allclose(res.series["accel_x"][1], [r["AX"] * 9.80665 for r in raw], rtol=1e-12)
    np.testing.assert_allclose(res.series["boom_head_pressure"][1], [r["P"] * 1e5 for r in raw], rtol=1e-12)
    assert any("accel_x (Imu.AX): unit 'g' read as standard gravity" in n for n in res.stats["notes"])


def test_all_signals_converts_Bar_and_notes_the_g_columns(files) -> None:
    log, dbc, _ = files
    res = decode_log(log, dbc, all_signals=True)
    assert res.stats["units"]["Imu.P"] == "Pa"
    assert res.stats["units"]["Imu.AX"] == "g"  # ambiguous without a channel: kept, with a note
    assert any("kept in unit 'g'" in n and "Imu.AX" in n and "Imu.AY" in n for n in res.stats["notes"])


@pytest.mark.parametrize(("unit", "factor"), [("Bar", 1e5), ("BAR", 1e5), ("KPA", 1e3), ("Km/h", 1 / 3.6)])
def test_caseless_units(unit: str, factor: float) -> None:
    assert si_factor(unit)[0] == pytest.approx(factor, rel=1e-12)


@pytest.mark.parametrize("unit", ["MBAR", "KN", "NM"])
def test_ambiguous_case_variants_are_not_guessed(unit: str) -> None:
    k = None
    try:
        k = si_factor(unit)
    except TcalError:
        return
    assert k[2] not in ("pascal", "newton", "newton * meter"), k  # pint's own reading, if any, not a guess


def test_a_unit_that_does_not_fit_says_what_to_write(files, tmp_path: Path) -> None:
    log, dbc, _ = files
    mp = tmp_path / "map.toml"
    mp.write_text('[channels]\nvehicle_speed = { signal = "Imu.P", unit = "furlong" }\n')
    with pytest.raises(TcalError, match=r"vehicle_speed needs a unit such as 'km/h', 'm/s'.*"
                                        r'vehicle_speed = \{ signal = "Imu.P", unit = "km/h" \}'):
        decode_log(log, dbc, mp)
