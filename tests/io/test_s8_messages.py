"""Audit 9, findings 27 and 28: a calibration refused for another machine names the [implement] value that
differs; a TRC's unterminated last line is named by the file's own message number (python-can's count skips
status and event lines)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from tcal.estimators.force_cal import load_calibration_for
from tcal.toolkit.errors import TcalError
from tcal.toolkit.implement_params import ImplementParams
from tcal.toolkit.io.readers import read_log

CAL = Path(__file__).resolve().parents[2] / "sample_logs" / "reference_force_cal.json"

TRC = """;$FILEVERSION=2.1
;$STARTTIME=43890.6
;$COLUMNS=N,O,T,I,d,l,D
      1      100.000 DT 0100 Rx 2 01 02
      2      110.000 ST Rx 00000004
      3      120.000 DT 0100 Rx 2 03 04
      4      130.000 DT 0100 Rx 2 05 06"""


def test_the_differing_implement_value_is_named() -> None:
    ref = ImplementParams()
    other = replace(ref, lift_bore=ref.lift_bore * 1.25)
    load_calibration_for(CAL, "reference", ref)  # the shipped calibration is the reference machine's
    with pytest.raises(TcalError, match=rf"differ in \[implement\] lift_bore {ref.lift_bore:g} → "
                                        rf"{other.lift_bore:g}; recalibrate"):
        load_calibration_for(CAL, "reference", other)
    with pytest.raises(TcalError, match=r"differ in the name;"):
        load_calibration_for(CAL, "other", ref)


def test_trc_last_line_note_uses_the_file_s_message_number(tmp_path: Path) -> None:
    p = tmp_path / "x.trc"
    p.write_text(TRC)  # no end-of-line after message 4; line 2 is a status line python-can skips
    fr = read_log(p)
    assert len(fr) == 3
    assert any("the last line (message 4) has no end-of-line" in n for n in fr.notes), fr.notes
