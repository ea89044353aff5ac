"""Session 10, finding 2: unit spellings that pint reads with an SI prefix ("kmph" = kilo-mile per hour,
"Grad" = gigaradian, "Mbar" = megabar …) never give a factor of 10^3..10^11 silently. kmph/kNm/daNm are read as
meant (factors from their definitions, not from pint); the ambiguous ones are refused on a canonical channel
(one line saying what to write) and kept unscaled with a note by --all-signals (values = cantools' decode)."""

from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import pytest

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.decode import decode_log
from tcal.toolkit.units import AMBIGUOUS, si_factor

DBC = '''VERSION ""
BS_:
BU_: ECU
BO_ 256 Machine: 8 ECU
 SG_ vehicle_speed : 0|16@1+ (0.01,0) [0|100] "kmph" Vector__XXX
 SG_ boom_angle : 16|16@1- (0.01,0) [-90|90] "Grad" Vector__XXX
 SG_ drive_torque : 32|16@1- (0.01,0) [-300|300] "kNm" Vector__XXX
 SG_ Baro : 48|16@1+ (0.1,0) [0|2000] "Mbar" Vector__XXX
'''


@pytest.mark.parametrize(("unit", "target", "factor"), [
    ("kmph", "meter / second", 1000 / 3600), ("Kmph", "meter / second", 1000 / 3600),
    ("KMPH", "meter / second", 1000 / 3600), ("kNm", "newton * meter", 1000.0),
    ("daNm", "newton * meter", 10.0), ("km/h", "meter / second", 1000 / 3600),
])
def test_prefix_spellings_read_as_meant(unit: str, target: str, factor: float) -> None:
    assert si_factor(unit, target)[0] == pytest.approx(factor, rel=1e-12)


@pytest.mark.parametrize("unit", sorted(AMBIGUOUS))
def test_ambiguous_spellings_refused(unit: str) -> None:
    with pytest.raises(TcalError, match="ambiguous unit"):
        si_factor(unit)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> tuple[Path, Path, cantools.database.Database]:
    d = tmp_path_factory.mktemp("pfx")
    (d / "m.dbc").write_text(DBC)
    db = cantools.database.load_file(str(d / "m.dbc"))
    msg = db.get_message_by_name("Machine")
    rng = np.random.default_rng(5)
    lines = []
    for k in range(30):
        data = msg.encode({"vehicle_speed": rng.uniform(0, 30), "boom_angle": rng.uniform(-40, 40),
                           "drive_torque": rng.uniform(-50, 50), "Baro": rng.uniform(950, 1050)})
        lines.append(f"({1.7e9 + 0.01 * k:.6f}) can0 100#{data.hex()}")
    (d / "m.log").write_text("\n".join(lines) + "\n")
    return d / "m.log", d / "m.dbc", db


def _cantools(files: tuple[Path, Path, cantools.database.Database], sig: str) -> np.ndarray:
    log, _, db = files
    out = []
    for line in log.read_text().splitlines():
        out.append(db.decode_message(0x100, bytes.fromhex(line.split("#")[1]))[sig])
    return np.array(out)


def test_mapped_kmph_and_knm_in_si(files, tmp_path: Path) -> None:  # noqa: ANN001
    m = tmp_path / "map.toml"
    m.write_text('[channels]\nvehicle_speed = "Machine.vehicle_speed"\ndrive_torque = "Machine.drive_torque"\n')
    res = decode_log(files[0], files[1], m)
    np.testing.assert_allclose(res.series["vehicle_speed"][1], _cantools(files, "vehicle_speed") / 3.6, rtol=1e-12)
    np.testing.assert_allclose(res.series["drive_torque"][1], _cantools(files, "drive_torque") * 1e3, rtol=1e-12)


def test_mapped_grad_is_one_line_saying_what_to_write(files, tmp_path: Path) -> None:  # noqa: ANN001
    m = tmp_path / "map.toml"
    m.write_text('[channels]\nboom_angle = "Machine.boom_angle"\n')
    with pytest.raises(TcalError, match=r"boom_angle.*ambiguous unit 'Grad'.*write 'deg'") as exc:
        decode_log(files[0], files[1], m)
    assert "\n" not in str(exc.value)
    m.write_text('[channels]\nboom_angle = { signal = "Machine.boom_angle", unit = "deg" }\n')
    res = decode_log(files[0], files[1], m)
    np.testing.assert_allclose(res.series["boom_angle"][1], np.radians(_cantools(files, "boom_angle")), rtol=1e-12)


def test_all_signals_keeps_ambiguous_units_unscaled_with_a_note(files) -> None:  # noqa: ANN001
    res = decode_log(files[0], files[1], all_signals=True)
    for sig in ("boom_angle", "Baro"):
        np.testing.assert_allclose(res.series[f"Machine.{sig}"][1], _cantools(files, sig), rtol=1e-12)
    np.testing.assert_allclose(res.series["Machine.vehicle_speed"][1], _cantools(files, "vehicle_speed") / 3.6,
                               rtol=1e-12)
    assert res.stats["units"]["Machine.boom_angle"] == "Grad" and res.stats["units"]["Machine.Baro"] == "Mbar"
    note = next(n for n in res.stats["notes"] if "ambiguous DBC unit" in n)
    assert "Machine.boom_angle ('Grad'" in note and "Machine.Baro ('Mbar'" in note
