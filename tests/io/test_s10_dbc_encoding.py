"""Session 10, finding 14: a UTF-8 DBC (as many tools now write) was read as cp1252, cantools' default, so "°"
became "Â°": a mapped angle was refused as an unknown unit and --all-signals wrote degrees unscaled under a
mojibake label; a UTF-8 byte-order mark was a syntax error. Reference: cantools loading the file with
encoding="utf-8"; a cp1252 DBC with the same units reads as before (hypothesis over unit texts and
encodings)."""

from __future__ import annotations

import math
from pathlib import Path

import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tcal.toolkit.io.dbc import dbc_text, load_plan
from tcal.toolkit.io.decode import decode_log

DBC = '''VERSION ""

NS_ :

BS_:

BU_: ECU

BO_ 256 Ang: 8 ECU
 SG_ boom_angle : 0|16@1- (0.01,0) [-90|90] "°" ECU
 SG_ Temp : 16|8@1- (1,0) [-40|120] "°C" ECU

CM_ SG_ 256 Temp "Öltemperatur vor Kühler";
'''


@pytest.mark.parametrize(("encoding", "bom"), [("utf-8", False), ("utf-8", True), ("cp1252", False)])
def test_degree_units_whatever_the_encoding(tmp_path: Path, encoding: str, bom: bool) -> None:
    dbc = tmp_path / "a.dbc"
    dbc.write_bytes((b"\xef\xbb\xbf" if bom else b"") + DBC.encode(encoding))
    ref_db = cantools.database.load_file(str(dbc), encoding="utf-8-sig" if encoding == "utf-8" else encoding)
    assert {s.unit for s in ref_db.messages[0].signals} == {"°", "°C"}
    plan = load_plan(dbc)
    assert {s.unit for s in plan.messages[0].signals} == {"°", "°C"}
    log = tmp_path / "a.log"
    rng = np.random.default_rng(1)
    rows = [bytes(rng.integers(0, 256, 8, dtype=np.uint8)) for _ in range(10)]
    log.write_text("".join(f"({1.7e9 + 0.01 * k:.6f}) can0 100#{d.hex()}\n" for k, d in enumerate(rows)))
    res = decode_log(log, dbc, all_signals=True)
    ref = [ref_db.decode_message(0x100, d) for d in rows]
    np.testing.assert_allclose(res.series["Ang.boom_angle"][1], [r["boom_angle"] * math.pi / 180 for r in ref],
                               rtol=1e-12)
    np.testing.assert_allclose(res.series["Ang.Temp"][1], [r["Temp"] + 273.15 for r in ref], rtol=1e-12)
    assert res.stats["units"]["Ang.boom_angle"] == "rad" and res.stats["units"]["Ang.Temp"] == "K"


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.text(alphabet=st.characters(codec="cp1252", exclude_characters='"\\\r\n'), max_size=12),
       st.sampled_from(["utf-8", "cp1252"]))
def test_dbc_text_round_trips_the_encoding_written(unit: str, encoding: str) -> None:
    body = f'BO_ 1 M: 8 ECU\n SG_ S : 0|8@1+ (1,0) [0|0] "{unit}" ECU\n'
    raw = body.encode(encoding)
    if encoding == "cp1252" and not raw.isascii():
        try:  # cp1252 bytes that happen to be valid UTF-8 (e.g. "Ã©"): read as UTF-8 by design, skip
            raw.decode("utf-8")
            return
        except UnicodeDecodeError:
            pass
    assert dbc_text(raw) == body
