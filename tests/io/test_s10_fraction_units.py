"""Session 10, finding 9: a fraction channel (accelerator_pedal, engine torque: 100 % → 1.0) from a DBC signal
without a unit but a 0..100 range came out 100× too large without a word. Now that is one line saying to set
the unit; with unit "%" the values are cantools' / 100, and an explicit unit "" is taken at its word."""

from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import pytest

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.decode import decode_log

DBC = '''VERSION ""
BS_:
BU_: ECU
BO_ 256 Ped: 8 ECU
 SG_ accelerator_pedal : 0|8@1+ (0.4,0) [0|100] "" Vector__XXX
 SG_ engine_torque_actual : 8|8@1+ (1,-125) [0|0] "-" Vector__XXX
 SG_ engine_torque_demand : 16|8@1+ (0.004,0) [0|1] "" Vector__XXX
'''


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> tuple[Path, Path, dict[str, np.ndarray]]:
    d = tmp_path_factory.mktemp("frac")
    (d / "p.dbc").write_text(DBC)
    db = cantools.database.load_file(str(d / "p.dbc"))
    rng = np.random.default_rng(9)
    lines, ref = [], {s.name: [] for s in db.messages[0].signals}
    for k in range(20):
        data = bytes(rng.integers(0, 250, 8, dtype=np.uint8))
        lines.append(f"({1.7e9 + 0.05 * k:.6f}) can0 100#{data.hex()}")
        for name, v in db.decode_message(0x100, data).items():
            ref[name].append(v)
    (d / "p.log").write_text("\n".join(lines) + "\n")
    return d / "p.log", d / "p.dbc", {k: np.array(v, float) for k, v in ref.items()}


def test_blank_unit_with_percent_range_refused(files) -> None:  # noqa: ANN001
    log, dbc, _ = files
    with pytest.raises(TcalError, match=r"accelerator_pedal.*no unit but a range up to 100.*unit = \"%\""):
        decode_log(log, dbc)


def test_percent_and_explicit_blank(files, tmp_path: Path) -> None:  # noqa: ANN001
    log, dbc, ref = files
    m = tmp_path / "m.toml"
    m.write_text('[channels]\naccelerator_pedal = { signal = "Ped.accelerator_pedal", unit = "%" }\n'
                 'engine_torque_actual = { signal = "Ped.engine_torque_actual", unit = "" }\n'
                 'engine_torque_demand = "Ped.engine_torque_demand"\n')  # 0..1 in the DBC: a fraction
    res = decode_log(log, dbc, m)
    np.testing.assert_allclose(res.series["accelerator_pedal"][1], ref["accelerator_pedal"] / 100, rtol=1e-12)
    np.testing.assert_allclose(res.series["engine_torque_actual"][1], ref["engine_torque_actual"], rtol=1e-12)
    np.testing.assert_allclose(res.series["engine_torque_demand"][1], ref["engine_torque_demand"], rtol=1e-12)
    m.write_text('[channels]\nengine_torque_actual = "Ped.engine_torque_actual"\n')  # "-", raw span 125
    with pytest.raises(TcalError, match="range up to 130"):
        decode_log(log, dbc, m)
