"""Session 10, finding 5: frames shorter than their DBC message were only counted as errors (a table of NaN,
no word why). decode now names the message, how many frames and their length; `tcal info` marks the id with
the DBC's length. Reference: cantools refuses exactly those frames and decodes the others to the same values."""

from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import pytest

from tcal.toolkit.io.decode import decode_log
from tcal.toolkit.io.info import log_info

DBC = '''VERSION ""
BS_:
BU_: ECU
BO_ 256 Speed: 8 ECU
 SG_ engine_speed : 0|16@1+ (0.125,0) [0|8000] "rpm" Vector__XXX
 SG_ Load : 56|8@1+ (1,0) [0|250] "" Vector__XXX
'''


def test_short_frames_named_and_the_rest_equal_cantools(tmp_path: Path) -> None:
    (tmp_path / "s.dbc").write_text(DBC)
    db = cantools.database.load_file(str(tmp_path / "s.dbc"))
    rng = np.random.default_rng(4)
    lines, ok, refused = [], [], 0
    for k in range(30):
        n = 8 if k % 3 else int(rng.integers(2, 8))
        data = bytes(rng.integers(0, 200, n, dtype=np.uint8))
        lines.append(f"({1.7e9 + 0.01 * k:.6f}) can0 100#{data.hex()}")
        try:
            ok.append(db.decode_message(0x100, data)["engine_speed"] * 2 * np.pi / 60)
        except cantools.database.errors.DecodeError:
            refused += 1
    (tmp_path / "s.log").write_text("\n".join(lines) + "\n")
    res = decode_log(tmp_path / "s.log", tmp_path / "s.dbc")
    np.testing.assert_allclose(res.series["engine_speed"][1], ok, rtol=1e-12)
    assert res.stats["errors"] == refused == 10
    note = next(n for n in res.stats["notes"] if n.startswith("Speed: "))
    assert note.startswith(f"Speed: {refused} of 30 frame(s) have ") and "the DBC says 8: not decoded" in note
    info = log_info(tmp_path / "s.log", tmp_path / "s.dbc")
    assert info["ids"][0]["dbc_length"] == 8 and any("shorter than their DBC message" in n for n in info["notes"])


NMEA = Path("/work/shared/realdata/can/css-electronics")


@pytest.mark.skipif(not (NMEA / "tp_nmea.dbc").is_file(), reason="realdata not present")
def test_fast_packet_message_not_also_called_absent() -> None:
    """Session 10, finding 6: the NMEA 2000 log's gnssPositionData fragments were noted as not reassembled and
    then as 'no frames in the log'. The count is python-can's (frames of PGN 129029)."""
    import can

    log = NMEA / "94C49784_00000005_00000002.MF4"
    want = sum(1 for m in can.MF4Reader(str(log)) if (m.arbitration_id >> 8) & 0x3FFFF == 129029)
    notes = decode_log(log, NMEA / "tp_nmea.dbc", all_signals=True).stats["notes"]
    assert any(f"gnssPositionData ({want} frame(s)) were not decoded" in n for n in notes)
    assert not any(n.startswith("no frames in the log for gnssPositionData") for n in notes)


BLF_1905 = Path("/work/shared/realdata/can/python-can/issue_1905.blf")


@pytest.mark.skipif(not BLF_1905.is_file(), reason="realdata not present")
def test_fd_frames_stored_short_decode_the_signals_present(tmp_path: Path) -> None:
    """TSMaster's BLF stores 48 of a CAN FD frame's 64 bytes: the signals in those 48 are decoded (equal to
    cantools' allow_truncated decode of python-can's bytes), the one beyond is NaN, with a note; before, every
    frame was a decode error and the table empty."""
    import can

    dbc = tmp_path / "fd.dbc"
    dbc.write_text('VERSION ""\nBS_:\nBU_: ECU\nBO_ 1705 Big: 64 ECU\n'
                   ' SG_ First : 0|16@1+ (0.5,-3) [0|0] "" Vector__XXX\n'
                   ' SG_ Mid : 375|12@0- (1,0) [0|0] "" Vector__XXX\n'
                   ' SG_ Last : 496|16@1+ (1,0) [0|0] "" Vector__XXX\n')
    db = cantools.database.load_file(str(dbc))
    msgs = list(can.BLFReader(str(BLF_1905)))
    ref = [db.decode_message(0x6A9, bytes(m.data[:48]), allow_truncated=True) for m in msgs]
    res = decode_log(BLF_1905, dbc, all_signals=True)
    np.testing.assert_array_equal(res.series["Big.First"][1], [r["First"] for r in ref])
    np.testing.assert_array_equal(res.series["Big.Mid"][1], [r["Mid"] for r in ref])
    assert all("Last" not in r for r in ref) and res.series["Big.Last"][1].size == 0  # NaN: no own samples
    assert res.stats["errors"] == 0 and res.stats["decoded"] == len(msgs) == 22
    assert any(n.startswith("Big: 22 of 22 frame(s) have 48 data bytes, the DBC says 64: only the signals")
               for n in res.stats["notes"])
