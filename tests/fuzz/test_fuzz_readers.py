"""Fuzz: every CAN log reader on random bytes, truncations at random offsets and bit flips of a valid log.

A reader either raises TcalError (one line for the CLI) or returns frames that hold together: finite times,
lengths within the row width, zero padding past each length, at least one frame. A truncated log that still
reads must be an exact prefix of the whole one, and a shorter one must say so in a note unless the cut fell
on a frame boundary that no format can tell from a shorter recording (a line end, an MF4 record end).
A sample goes through `tcal decode` itself: exit 0 or 2, never a traceback. MF4 is also fuzzed on a
deflate-compressed file (python-can's writer): a flipped bit inside a DZ block's compressed data must be an
error (zlib's checksum) or, in the padding bits deflate ignores, read the same frames — never other data.
"""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path

import numpy as np
import pytest
from helpers import run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.frames import Frames
from tcal.toolkit.io.readers import read_log

ROOT = Path(__file__).resolve().parents[2]
MF4_REAL = ROOT / ".." / "shared" / "realdata" / "can" / "css-electronics" / "FCBF0606_00003482_00000001-60B621D9.MF4"
FORMATS = ("blf", "asc", "candump", "trc", "csv", "mf4")
SUFFIX = {"blf": ".blf", "asc": ".asc", "candump": ".log", "trc": ".trc", "csv": ".csv", "mf4": ".mf4"}
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                    suppress_health_check=list(HealthCheck))


def _messages(n: int = 40) -> list:
    import can

    rng = np.random.default_rng(7)
    out = []
    for i in range(n):
        ext = bool(i % 3 == 0)
        dlc = int(rng.integers(0, 9))
        out.append(can.Message(timestamp=1_700_000_000.0 + 0.01 * i, arbitration_id=int(rng.integers(0, 0x7FF)) |
                               (0x18FE0000 if ext else 0), is_extended_id=ext, dlc=dlc,
                               data=bytes(rng.integers(0, 256, dlc, dtype=np.uint8)), channel=int(i % 2)))
    return out


@functools.cache
def seeds() -> dict[str, bytes]:
    """One valid small log per format, written by python-can (or the real CANedge MF4 when present)."""
    import can

    d = Path(tempfile.mkdtemp(prefix="tcal-fuzz-seeds-"))
    msgs = _messages()
    out = {}
    for fmt in FORMATS:
        p = d / f"seed{SUFFIX[fmt]}"
        if fmt == "mf4" and MF4_REAL.is_file():
            out[fmt] = MF4_REAL.read_bytes()
            continue
        if fmt == "candump":
            p.write_text("".join(f"({m.timestamp:.6f}) can{m.channel} "
                                 f"{m.arbitration_id:08X}#{m.data.hex().upper()}\n" if m.is_extended_id else
                                 f"({m.timestamp:.6f}) can{m.channel} {m.arbitration_id:03X}#{m.data.hex().upper()}\n"
                                 for m in msgs))
        else:
            writer = {"blf": can.BLFWriter, "asc": can.ASCWriter, "trc": can.TRCWriter, "csv": can.CSVWriter,
                      "mf4": can.MF4Writer}[fmt]
            w = writer(str(p))
            for m in msgs:
                w.on_message_received(m)
            w.stop()
        out[fmt] = p.read_bytes()
        assert len(read_log(p)) == len(msgs), fmt
    return out


def check_frames(fr: Frames) -> None:
    """What any successful read must satisfy."""
    n = len(fr)
    assert n + fr.n_error + fr.n_remote > 0
    for col in (fr.channel, fr.arbitration_id, fr.is_extended, fr.dlc, fr.is_fd):
        assert col.shape == (n,)
    assert fr.data.shape[0] == n and fr.data.shape[1] in (8, 64)
    assert np.all(np.isfinite(fr.time))
    assert np.all(fr.dlc <= fr.data.shape[1]) and np.all(fr.arbitration_id <= 0x1FFFFFFF)
    past = np.arange(fr.data.shape[1])[None, :] >= fr.dlc[:, None]
    assert not np.any(fr.data[past])


def _read(raw: bytes, fmt: str) -> Frames | None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"x{SUFFIX[fmt]}"
        p.write_bytes(raw)
        try:
            fr = read_log(p)
        except TcalError as exc:
            assert str(exc).startswith(str(p)) and "\n" not in str(exc)
            return None
    check_frames(fr)
    return fr


@pytest.mark.parametrize("fmt", FORMATS)
@SETTINGS
@given(raw=st.binary(min_size=0, max_size=600))
def test_random_bytes(fmt, raw):
    _read(raw, fmt)


@pytest.mark.parametrize("fmt", FORMATS)
@SETTINGS
@given(data=st.data())
def test_truncation_is_an_error_or_an_exact_prefix(fmt, data):
    raw = seeds()[fmt]
    cut = data.draw(st.integers(0, len(raw) - 1))
    full = _read(raw, fmt)
    got = _read(raw[:cut], fmt)
    if got is None:
        return
    k = len(got)
    assert k <= len(full)
    # a last line without end-of-line that still parses (candump "ID#11" of "ID#1122") is kept with a note
    exact = k - 1 if any("no end-of-line" in n for n in got.notes) else k
    np.testing.assert_array_equal(got.time[:exact], full.time[:exact])
    np.testing.assert_array_equal(got.arbitration_id[:exact], full.arbitration_id[:exact])
    w = min(got.data.shape[1], full.data.shape[1])
    np.testing.assert_array_equal(got.data[:exact, :w], full.data[:exact, :w])
    if k < len(full) and not got.notes:
        # only a cut exactly between two frames can pass unremarked
        assert fmt in ("asc", "candump", "trc", "csv") and raw[cut - 1:cut] == b"\n", (fmt, cut)


@pytest.mark.parametrize("fmt", FORMATS)
@SETTINGS
@given(data=st.data())
def test_bit_flips(fmt, data):
    raw = bytearray(seeds()[fmt])
    for _ in range(data.draw(st.integers(1, 8))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] ^= 1 << data.draw(st.integers(0, 7))
    _read(bytes(raw), fmt)


@settings(max_examples=30, deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))
@given(fmt=st.sampled_from(FORMATS), data=st.data())
def test_decode_cli_exits_0_or_2_in_one_line(capsys, fmt, data):
    raw = bytearray(seeds()[fmt])
    kind = data.draw(st.sampled_from(["cut", "flip", "random"]))
    if kind == "cut":
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    elif kind == "flip":
        for _ in range(4):
            raw[data.draw(st.integers(0, len(raw) - 1))] ^= 0xFF
    else:
        raw = bytearray(data.draw(st.binary(max_size=400)))
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"x{SUFFIX[fmt]}"
        p.write_bytes(bytes(raw))
        out = Path(d) / "o.csv"
        code, stdout, err = run_cli(["decode", str(p), "-o", str(out)], capsys)
        assert p.read_bytes() == bytes(raw)
        assert code in (0, 2), (code, err)
        assert "Traceback" not in err and "Traceback" not in stdout
        if code == 2:
            assert len(err.strip().splitlines()) == 1 and not out.exists()
        else:
            assert out.exists()


@functools.cache
def mf4_dz_seed() -> tuple[bytes, list[tuple[int, int]]]:
    """A transposed-deflate MF4 from python-can's writer, and the (start, end) file bytes of its compressed data."""
    import struct

    import can

    with tempfile.TemporaryDirectory(prefix="tcal-fuzz-dz-") as d:
        p = Path(d) / "dz.mf4"
        w = can.MF4Writer(str(p), compression_level=2)
        for m in _messages(120):
            w.on_message_received(m)
        w.stop()
        raw = p.read_bytes()
        assert len(read_log(p)) == 120
    spans = []
    at = raw.find(b"##DZ")
    while at >= 0:
        zlen = struct.unpack_from("<Q", raw, at + 24 + 16)[0]
        spans.append((at + 48, at + 48 + zlen))
        at = raw.find(b"##DZ", at + 4)
    assert spans
    return raw, spans


@SETTINGS
@given(data=st.data())
def test_mf4_deflate_bit_flips_and_cuts(data):
    raw, spans = mf4_dz_seed()
    b = bytearray(raw)
    if data.draw(st.booleans()):
        lo, hi = spans[data.draw(st.integers(0, len(spans) - 1))]
        i = data.draw(st.integers(lo, hi - 1))
        b[i] ^= 1 << data.draw(st.integers(0, 7))
        got = _read(bytes(b), "mf4")
        if got is not None:  # checksummed: only a flip in the ignored padding bits of the last deflate byte reads
            full = _read(raw, "mf4")
            np.testing.assert_array_equal(got.data, full.data)
            np.testing.assert_array_equal(got.time, full.time)
        return
    if data.draw(st.booleans()):
        for _ in range(data.draw(st.integers(1, 8))):
            b[data.draw(st.integers(0, len(b) - 1))] ^= 1 << data.draw(st.integers(0, 7))
        _read(bytes(b), "mf4")
    else:
        _read(bytes(b[: data.draw(st.integers(0, len(b) - 1))]), "mf4")
