"""Session 10, finding 4: a DBC with two messages on one identifier loaded without a word (tcal decoded such
frames as the first, cantools as the last, and cantools' log line leaked to stderr). Now it is one line naming
both messages and their lines, exit 2. The same number as an 11-bit and a 29-bit identifier is two messages:
decoded apart, each equal to cantools' decode of that message."""

from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import pytest
from helpers import run_cli

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.dbc import load_plan
from tcal.toolkit.io.decode import decode_log

HEAD = 'VERSION ""\n\nNS_ :\n\nBS_:\n\nBU_:\n\n'
A = 'BO_ 256 A: 8 Vector__XXX\n SG_ Sa : 0|16@1+ (1,0) [0|65535] "" Vector__XXX\n\n'
B = 'BO_ 256 B: 8 Vector__XXX\n SG_ Sb : 0|16@1+ (2,0) [0|65535] "" Vector__XXX\n\n'
C = 'BO_ 2147483904 C: 8 Vector__XXX\n SG_ Sc : 8|16@0- (3,1) [0|0] "" Vector__XXX\n\n'


def test_duplicate_identifier_is_one_line(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    dbc = tmp_path / "dup.dbc"
    dbc.write_text(HEAD + A + B)
    db = cantools.database.load_file(str(dbc))  # the reference: cantools loads it and picks the last
    assert [m.name for m in db.messages] == ["A", "B"] and db.get_message_by_frame_id(0x100).name == "B"
    capsys.readouterr()
    with pytest.raises(TcalError, match=r"messages A \(line 9\) and B \(line 12\) have the same 11-bit identifier "
                                        r"0x100"):
        load_plan(dbc)
    log = tmp_path / "x.log"
    log.write_text("(1700000000.000000) can0 100#E803000000000000\n")
    code, out, err = run_cli(["decode", str(log), "--dbc", str(dbc), "--all-signals", "-o",
                              str(tmp_path / "o.csv")], capsys)
    assert code == 2 and err.count("\n") == 1 and "same 11-bit identifier" in err and "Overwriting" not in err


def test_same_number_standard_and_extended_decode_apart(tmp_path: Path) -> None:
    dbc = tmp_path / "se.dbc"
    dbc.write_text(HEAD + A + C)
    db = cantools.database.load_file(str(dbc))
    rng = np.random.default_rng(2)
    lines, want = [], {"A.Sa": [], "C.Sc": []}
    for k in range(20):
        data = bytes(rng.integers(0, 256, 8, dtype=np.uint8))
        ext = k % 2 == 1
        lines.append(f"({1.7e9 + 0.01 * k:.6f}) can0 {'00000100' if ext else '100'}#{data.hex()}")
        msg = db.get_message_by_name("C" if ext else "A")
        want["C.Sc" if ext else "A.Sa"].append(msg.decode(data)["Sc" if ext else "Sa"])
    log = tmp_path / "se.log"
    log.write_text("\n".join(lines) + "\n")
    res = decode_log(log, dbc, all_signals=True)
    for col, vals in want.items():
        np.testing.assert_array_equal(res.series[col][1], vals)
