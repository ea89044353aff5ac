"""Audit 9, finding 22: candump's display format with a time stamp (-ta epoch, -tA local date) is read like
-L, checked against python-can reading the same frames written as -L; relative stamps (-td/-tz, which print
alike) and lines without a stamp are refused naming the line."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path
from zoneinfo import ZoneInfo

import can
import numpy as np
import pytest

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.readers import read_log, sniff_format


def _messages(n: int = 60) -> list[can.Message]:
    rng = np.random.default_rng(7)
    out = []
    for k in range(n):
        ext = bool(rng.integers(2))
        cid = int(rng.integers(0, 0x1FFFFFFF if ext else 0x7FF))
        data = bytes(rng.integers(0, 256, int(rng.integers(0, 9))).astype(np.uint8))
        out.append(can.Message(timestamp=1612543138.0 + 0.013 * k, arbitration_id=cid, is_extended_id=ext,
                               data=data, channel="can0"))
    return out


def _spaced(m: can.Message, stamp: str) -> str:
    sid = f"{m.arbitration_id:08X}" if m.is_extended_id else f"{m.arbitration_id:03X}"
    return f" ({stamp})  {m.channel}  {sid}   [{len(m.data)}]  {' '.join(f'{b:02X}' for b in m.data)}"


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> tuple[Path, list[can.Message]]:
    d = tmp_path_factory.mktemp("cd")
    msgs = _messages()
    with can.CanutilsLogWriter(str(d / "ref.log"), channel="can0") as w:  # python-can's -L writer
        for m in msgs:
            w.on_message_received(m)
    return d, msgs


def test_ta_reads_like_python_can_reads_the_L_copy(logs) -> None:
    d, msgs = logs
    ta = d / "ta.log"
    ta.write_text("\n".join(_spaced(m, f"{m.timestamp:.6f}") for m in msgs) + "\n")
    assert sniff_format(ta)[0] == "candump"
    got = read_log(ta)
    ref = list(can.LogReader(str(d / "ref.log")))
    assert len(got) == len(ref) == len(msgs)
    np.testing.assert_allclose(got.time, [m.timestamp for m in ref], atol=1e-6)
    assert got.arbitration_id.tolist() == [m.arbitration_id for m in ref]
    assert got.is_extended.tolist() == [m.is_extended_id for m in ref]
    assert [bytes(got.data[i, : got.dlc[i]]) for i in range(len(got))] == [bytes(m.data) for m in ref]
    assert got.start_time == pytest.approx(ref[0].timestamp)


def test_tA_local_dates_are_read_in_tz(logs, tmp_path: Path) -> None:
    _, msgs = logs
    zone = ZoneInfo("Europe/Berlin")
    p = tmp_path / "tA.log"
    p.write_text("\n".join(_spaced(m, datetime.fromtimestamp(m.timestamp, zone).strftime("%Y-%m-%d %H:%M:%S.%f"))
                           for m in msgs[:5]) + "\n")
    got = read_log(p, tz="Europe/Berlin")
    np.testing.assert_allclose(got.time, [m.timestamp for m in msgs[:5]], atol=1e-6)
    assert not any("--tz" in n or "local time" in n for n in got.notes)
    assert any("read as UTC" in n for n in read_log(p).notes)  # no zone given: UTC, and said so


@pytest.mark.parametrize(("line", "match"), [
    (" (000.100000)  can0  123   [1]  01", "relative time stamp"),
    ("  can0  123   [1]  01", "not a candump -L line"),
    ("can0 123#01", "not a candump -L line"),
    (" (1612543138.000000)  can0  123   [3]  01 02", r"\[3\] but 2 data bytes"),
])
def test_other_lines_are_refused_naming_the_line(tmp_path: Path, line: str, match: str) -> None:
    p = tmp_path / "x.log"
    p.write_text("(1612543138.000000) can0 123#01\n" + line + "\n")
    with pytest.raises(TcalError, match=rf"x\.log.*line 2: .*{match}"):
        read_log(p)
