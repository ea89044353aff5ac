"""Session 10, finding 11: a J1939 PDU1 message (PF < 240) sent to several destinations — TSC1 to the engine and
to a retarder are two commands — was decoded as one interleaved series. Now the DBC identifier's destination
is used when the log has it (else the most frequent), with a note; `destination_address` in the mapping
chooses. Reference: cantools decodes the frames of each destination on their own."""

from __future__ import annotations

import math
from pathlib import Path

import cantools
import numpy as np
import pytest

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.decode import decode_log

TSC1 = 0x8C000027  # PGN 0 (TSC1), DA 0x00, SA 0x27, extended
DBC = f'''VERSION ""
BS_:
BU_: ECU
BO_ {TSC1} TSC1: 8 ECU
 SG_ engine_speed : 8|16@1+ (0.125,0) [0|8031.875] "rpm" Vector__XXX
BO_ {0x98FEF100 | 0x27} CCVS1: 8 ECU
 SG_ WheelSpeed : 8|16@1+ (0.00390625,0) [0|250.996] "km/h" Vector__XXX
BA_DEF_  "ProtocolType" STRING ;
BA_ "ProtocolType" "J1939";
'''


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> tuple[Path, Path, dict[int, list[float]]]:
    d = tmp_path_factory.mktemp("da")
    (d / "t.dbc").write_text(DBC)
    msg = cantools.database.load_file(str(d / "t.dbc")).get_message_by_name("TSC1")
    rng = np.random.default_rng(11)
    lines, ref = [], {0x00: [], 0x0F: []}
    for k in range(30):
        for da, rpm in ((0x0F, 600), (0x00, 1500)) if k % 2 else ((0x00, 1500),):  # retarder: fewer frames
            data = msg.encode({"engine_speed": rpm + rng.uniform(-50, 50)})
            lines.append(f"({1.7e9 + 0.01 * k + 0.001 * da:.6f}) can0 {0x0C000027 | da << 8:08X}#{data.hex()}")
            ref[da].append(msg.decode(data)["engine_speed"] * 2 * math.pi / 60)
    (d / "t.log").write_text("\n".join(lines) + "\n")
    return d / "t.log", d / "t.dbc", ref


def test_dbc_destination_used_with_a_note(files) -> None:  # noqa: ANN001
    log, dbc, ref = files
    res = decode_log(log, dbc)
    np.testing.assert_allclose(res.series["engine_speed"][1], ref[0x00], rtol=1e-12)
    assert any("TSC1 sent to several destination addresses; using 0x00 (also 0x0F)" in n
               for n in res.stats["notes"])


def test_mapping_chooses_destination(files, tmp_path: Path) -> None:  # noqa: ANN001
    log, dbc, ref = files
    m = tmp_path / "m.toml"
    m.write_text('[channels]\nengine_speed = { signal = "TSC1.engine_speed", destination_address = 15 }\n')
    res = decode_log(log, dbc, m)
    np.testing.assert_allclose(res.series["engine_speed"][1], ref[0x0F], rtol=1e-12)
    m.write_text('[channels]\nvehicle_speed = { signal = "CCVS1.WheelSpeed", destination_address = 0 }\n')
    with pytest.raises(TcalError, match="CCVS1 is not a J1939 PDU1 message"):
        decode_log(log, dbc, m)
