"""Audit 13, finding 7: DBC unit spellings pint reads as another unit were converted silently wrong — `nm`
(N·m in a DBC) as nanometres (×1e-9), `pct` (percent) as pico-carats (a mass, ×2e-16), `Hz` on a rotational
speed as 1 rad/s (a revolution per second is 2π rad/s, as rpm is 2π/60 rad/s), `pps` (pulses per second) as a
typographic point, `kn` as a knot where it may be kN, `mg` as milligram where an accelerometer means milli-g,
and `kWh` (an energy) as a torque. Factors here come from the units' definitions; the values from cantools."""

from __future__ import annotations

import math
from pathlib import Path

import cantools
import numpy as np
import pytest

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.decode import decode_log
from tcal.toolkit.units import si_factor

SIGS = [("Tq", "nm"), ("Pedal", "pct"), ("WheelHz", "Hz"), ("Eng", "rev/min"), ("Spd", "kn"), ("Acc", "mg"),
        ("Pulses", "pps"), ("Energy", "kWh")]
DBC = 'VERSION ""\nBS_:\nBU_: ECU\nBO_ 256 M: 8 ECU\n' + "".join(
    f' SG_ {name} : {8 * k}|8@1+ (1,0) [0|250] "{unit}" Vector__XXX\n' for k, (name, unit) in enumerate(SIGS))

REV = 2 * math.pi  # rad per revolution
#: (unit, SI target, factor from the definitions)
MEANT = [("nm", "newton * meter", 1.0), ("Nm", "newton * meter", 1.0), ("N-m", "newton * meter", 1.0),
         ("pct", "dimensionless", 0.01), ("PCT", "dimensionless", 0.01),
         ("Hz", "radian / second", REV), ("rev/s", "radian / second", REV),
         ("rpm", "radian / second", REV / 60), ("rev/min", "radian / second", REV / 60),
         ("r/min", "radian / second", REV / 60), ("1/min", "radian / second", REV / 60),
         ("U/min", "radian / second", REV / 60),
         ("kph", "meter / second", 1000 / 3600), ("mph", "meter / second", 1609.344 / 3600),
         ("deg", "radian", math.pi / 180), ("bar", "pascal", 1e5), ("kPa", "pascal", 1e3),
         ("psi", "pascal", 4.4482216152605 / 0.0254 ** 2), ("ms", "second", 1e-3), ("s", "second", 1.0),
         ("g0", "meter / second ** 2", 9.80665), ("mg0", "meter / second ** 2", 9.80665e-3)]


@pytest.mark.parametrize(("unit", "target", "factor"), MEANT)
def test_factor_from_the_definition(unit: str, target: str, factor: float) -> None:
    assert si_factor(unit, target)[0] == pytest.approx(factor, rel=1e-9)


@pytest.mark.parametrize(("unit", "off"), [("degC", 273.15), ("deg C", 273.15), ("°C", 273.15)])
def test_celsius(unit: str, off: float) -> None:
    assert si_factor(unit, "kelvin") == pytest.approx((1.0, off, "kelvin"))


@pytest.mark.parametrize(("unit", "what"), [("kn", "knot or kilonewton"), ("mg", "milli-g"),
                                            ("pps", "pulses per second")])
def test_ambiguous(unit: str, what: str) -> None:
    with pytest.raises(TcalError, match=f"ambiguous unit '{unit}'.*{what}"):
        si_factor(unit)


@pytest.mark.parametrize("unit", ["kWh", "Wh", "J", "kJ"])
def test_energy_is_not_a_torque(unit: str) -> None:
    with pytest.raises(TcalError, match="energy, not a torque"):
        si_factor(unit, "newton * meter")
    with pytest.raises(TcalError, match="no SI target"):  # --all-signals keeps it as written
        si_factor(unit)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> tuple[Path, Path, dict[str, np.ndarray]]:
    d = tmp_path_factory.mktemp("spell")
    (d / "m.dbc").write_text(DBC)
    db = cantools.database.load_file(str(d / "m.dbc"))
    msg = db.get_message_by_name("M")
    rng = np.random.default_rng(11)
    lines, ref = [], {n: [] for n, _ in SIGS}
    for k in range(25):
        data = msg.encode({n: int(rng.integers(1, 250)) for n, _ in SIGS})
        for n, v in db.decode_message(0x100, data).items():
            ref[n].append(v)
        lines.append(f"({1.7e9 + 0.01 * k:.6f}) can0 100#{data.hex()}")
    (d / "m.log").write_text("\n".join(lines) + "\n")
    return d / "m.log", d / "m.dbc", {n: np.array(v, float) for n, v in ref.items()}


def test_all_signals(files) -> None:  # noqa: ANN001
    log, dbc, ref = files
    res = decode_log(log, dbc, all_signals=True)
    units = res.stats["units"]
    np.testing.assert_allclose(res.series["M.Tq"][1], ref["Tq"], rtol=1e-12)  # N·m, not ×1e-9
    assert units["M.Tq"] == "N·m"
    np.testing.assert_allclose(res.series["M.Eng"][1], ref["Eng"] * REV / 60, rtol=1e-12)
    for name in ("Pedal", "WheelHz", "Spd", "Acc", "Pulses", "Energy"):  # kept as the DBC writes them
        np.testing.assert_allclose(res.series[f"M.{name}"][1], ref[name], rtol=1e-12)
        assert units[f"M.{name}"] == dict(SIGS)[name], name


def test_mapped(files, tmp_path: Path) -> None:  # noqa: ANN001
    log, dbc, ref = files
    m = tmp_path / "map.toml"
    m.write_text('[channels]\ndrive_torque = "M.Tq"\naccelerator_pedal = "M.Pedal"\nwheel_speed_fl = "M.WheelHz"\n'
                 'engine_speed = "M.Eng"\n')
    res = decode_log(log, dbc, m)
    np.testing.assert_allclose(res.series["drive_torque"][1], ref["Tq"], rtol=1e-12)
    np.testing.assert_allclose(res.series["accelerator_pedal"][1], ref["Pedal"] / 100, rtol=1e-12)
    np.testing.assert_allclose(res.series["wheel_speed_fl"][1], ref["WheelHz"] * REV, rtol=1e-12)
    np.testing.assert_allclose(res.series["engine_speed"][1], ref["Eng"] * REV / 60, rtol=1e-12)


@pytest.mark.parametrize(("channel", "sig", "msg"), [
    ("vehicle_speed", "Spd", "ambiguous unit 'kn'"), ("accel_x", "Acc", "ambiguous unit 'mg'"),
    ("drive_torque", "Energy", "energy, not a torque"),
])
def test_mapped_refused_in_one_line(files, tmp_path: Path, channel: str, sig: str, msg: str) -> None:  # noqa: ANN001
    log, dbc, _ = files
    m = tmp_path / "map.toml"
    m.write_text(f'[channels]\n{channel} = "M.{sig}"\n')
    with pytest.raises(TcalError, match=f"{channel}.*{msg}") as exc:
        decode_log(log, dbc, m)
    assert "\n" not in str(exc.value)
