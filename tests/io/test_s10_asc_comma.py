"""Session 10, finding 3: ASC lines whose time stamp has a decimal comma (an exporter's locale) were taken for
comments and their frames dropped without a word. Now each such line is read, with one note naming the first;
a file that changes locale part-way loses nothing. Reference: python-can reading the same log written with
decimal points (hypothesis over which lines carry a comma and over the chunk size)."""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcal.toolkit.io.readers import read_log

HEAD = ("date Sam Sep 30 15:06:13.191 2017\nbase hex  timestamps absolute\ninternal events logged\n"
        "// version 9.0.0\nBegin Triggerblock Sat Sep 30 10:06:13.191 PM 2017\n   0.000000 Start of measurement\n")


def _lines(n: int) -> list[str]:
    rng = np.random.default_rng(n)
    out = []
    for k in range(n):
        data = " ".join(f"{b:02X}" for b in rng.integers(0, 256, 8))
        ch = 1 + k % 2
        out.append(f"   {0.01 * (k + 1):.6f} {ch}  {0x100 + k % 5:X}             Rx   d 8 {data}")
    out.append(f"   {0.01 * (n + 1):.6f} CANFD   1 Rx        1A1  1 0 8  8 11 22 33 44 55 66 77 88   0    0   1000"
               "  0 0 0 0 0")
    return out


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(comma=st.lists(st.booleans(), min_size=41, max_size=41), chunk=st.sampled_from([7, 1000]))
def test_decimal_comma_lines_read_like_python_can_reads_the_dotted_file(tmp_path: Path, comma: list[bool],
                                                                         chunk: int) -> None:
    lines = _lines(40)
    dotted = tmp_path / "dot.asc"
    dotted.write_text(HEAD + "\n".join(lines) + "\nEnd TriggerBlock\n")
    mixed = tmp_path / "comma.asc"
    odd = [ln.replace(".", ",", 1) if c else ln for ln, c in zip(lines, comma, strict=True)]
    mixed.write_text(HEAD + "\n".join(odd) + "\nEnd TriggerBlock\n")
    ref = [m for m in can.ASCReader(str(dotted)) if not m.is_error_frame and not m.is_remote_frame]
    got = read_log(mixed, chunk_frames=chunk)
    assert len(got) == len(ref) == 41
    np.testing.assert_allclose(got.time - got.start_time, [m.timestamp for m in ref], atol=1e-6)  # epoch float64
    assert [int(i) for i in got.arbitration_id] == [m.arbitration_id for m in ref]
    assert [bytes(got.data[i, :got.dlc[i]]) for i in range(len(got))] == [bytes(m.data) for m in ref]
    assert [int(c) for c in got.channel] == [m.channel for m in ref]
    noted = [n for n in got.notes if "decimal comma" in n]
    if any(comma):
        first = comma.index(True) + 7  # 1-based line number after the 6 header lines
        assert noted == [f"line {first}: time stamp {odd[first - 7].split()[0]!r} has a decimal comma (the "
                         "exporting tool's locale): read as a decimal point, here and on every later such line"]
    else:
        assert not noted
