"""Property tests: random frames written by python-can's writers read back identically; BLF truncation."""

from __future__ import annotations

import tempfile
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcal.toolkit.errors import PartialDataError, TcalError
from tcal.toolkit.io.readers import iter_log_chunks, read_log

FD_LENGTHS = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64]
T0 = 1_650_000_000.0


@st.composite
def frame_lists(draw, fd: bool = False, specials: bool = True, max_size: int = 40):
    """Lists of python-can Messages, times increasing in whole microseconds from T0 (+ a whole ms)."""
    n = draw(st.integers(0, max_size))
    out = []
    t = T0 + draw(st.integers(0, 10_000)) * 1e-3
    for _ in range(n):
        t += draw(st.integers(1, 2_000_000)) * 1e-6
        kind = draw(st.sampled_from(["data"] * 6 + (["error", "remote"] if specials else [])))
        ext = draw(st.booleans())
        can_id = draw(st.integers(0, 0x1FFFFFFF if ext else 0x7FF))
        channel = draw(st.integers(0, 3))
        is_fd = fd and kind == "data" and draw(st.booleans())
        length = draw(st.sampled_from(FD_LENGTHS)) if is_fd else draw(st.integers(0, 8))
        data = draw(st.binary(min_size=length, max_size=length))
        if kind == "error":
            m = can.Message(timestamp=round(t, 6), is_error_frame=True, channel=channel)
        elif kind == "remote":
            m = can.Message(timestamp=round(t, 6), arbitration_id=can_id, is_extended_id=ext, is_remote_frame=True,
                            dlc=min(length, 8), channel=channel)
        else:
            m = can.Message(timestamp=round(t, 6), arbitration_id=can_id, is_extended_id=ext, data=data,
                            is_fd=is_fd, channel=channel, dlc=len(data))
        out.append(m)
    return out


def write(msgs: list, path: Path) -> None:
    name = path.name
    if name.endswith(".blf"):
        w = can.BLFWriter(str(path), max_container_size=512)  # small containers: objects straddle them
    elif name.endswith(".asc"):
        w = can.ASCWriter(str(path))
    elif name.endswith(".log"):
        w = can.CanutilsLogWriter(str(path))
    elif name.endswith(".trc"):
        w = can.TRCWriter(str(path))
    else:
        w = can.CSVWriter(str(path))
    for m in msgs:
        w.on_message_received(m)
    w.stop()


def check(msgs: list, fr, *, relative: bool, channels: bool = True) -> None:
    data = [m for m in msgs if not m.is_error_frame and not m.is_remote_frame]
    assert len(fr) == len(data)
    assert fr.n_error == sum(m.is_error_frame for m in msgs)
    assert fr.n_remote == sum(m.is_remote_frame for m in msgs)
    if not data:
        return
    want_t = np.array([m.timestamp for m in data])
    if relative:  # writers that restart the clock at the first message
        t0 = msgs[0].timestamp
        np.testing.assert_allclose(fr.time - fr.time[0], want_t - want_t[0], rtol=0, atol=2e-6)
        assert fr.time[0] - (fr.start_time or 0) == pytest.approx(want_t[0] - t0, abs=2e-6)
    else:
        np.testing.assert_allclose(fr.time, want_t, rtol=0, atol=2e-6)
    assert fr.arbitration_id.tolist() == [m.arbitration_id for m in data]
    assert fr.is_extended.tolist() == [m.is_extended_id for m in data]
    assert fr.dlc.tolist() == [len(m.data) for m in data]
    assert fr.is_fd.tolist() == [m.is_fd for m in data]
    if channels:
        assert fr.channel.tolist() == [m.channel for m in data]
    for i, m in enumerate(data):
        assert bytes(fr.data[i, : len(m.data)]) == bytes(m.data)
        assert not fr.data[i, len(m.data):].any()
    assert fr.data.shape[1] == (64 if any(m.is_fd for m in data) else 8)


SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(frame_lists(fd=True, max_size=120))
def test_blf_roundtrip(msgs):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.blf"
        write(msgs, p)
        check(msgs, read_log(p, allow_empty=True), relative=False)
        if msgs:
            chunks = list(iter_log_chunks(p, chunk_frames=7, allow_empty=True))
            assert all(len(c) <= 7 for c in chunks)
            assert sum(len(c) for c in chunks) == len(read_log(p, allow_empty=True))


@SETTINGS
@given(frame_lists(fd=True))
def test_asc_roundtrip(msgs):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.asc"
        write(msgs, p)
        check(msgs, read_log(p, allow_empty=True), relative=True)


@SETTINGS
@given(frame_lists(fd=True))
def test_candump_roundtrip(msgs):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.log"
        write(msgs, p)
        check(msgs, read_log(p, allow_empty=True), relative=False)


@SETTINGS
@given(frame_lists(specials=False))
def test_trc_roundtrip(msgs):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.trc"
        write(msgs, p)
        check(msgs, read_log(p, allow_empty=True), relative=True)


@SETTINGS
@given(frame_lists())
def test_csv_roundtrip(msgs):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.csv"
        write(msgs, p)
        # python-can CSV has no channel column
        check(msgs, read_log(p, allow_empty=True), relative=False, channels=False)


@settings(max_examples=60, deadline=None)
@given(frame_lists(fd=True, specials=False, max_size=60).filter(lambda m: len(m) > 0), st.floats(0.0, 1.0))
def test_blf_truncation_gives_offset_error_or_exact_prefix(msgs, frac):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.blf"
        write(msgs, p)
        full = read_log(p)
        raw = p.read_bytes()
        cut = int(frac * (len(raw) - 1))
        q = Path(d) / "cut.blf"
        q.write_bytes(raw[:cut])
        if cut == 0:  # nothing left: an empty file, refused with or without keep_going
            for kg in (False, True):
                with pytest.raises(TcalError, match="empty file"):
                    read_log(q, keep_going=kg)
            return
        try:
            got = read_log(q)
        except PartialDataError:
            raise AssertionError("keep_going=False must raise a plain TcalError") from None
        except TcalError as exc:
            assert "byte" in str(exc)
            with pytest.raises(PartialDataError) as pexc:
                read_log(q, keep_going=True)
            got = pexc.value.partial
            assert str(exc).split(": ", 1)[1] in " ".join(got.notes)
        else:
            assert cut == len(raw)  # only the whole file reads without error
        k = len(got)
        assert k <= len(full)
        np.testing.assert_array_equal(got.time, full.time[:k])
        np.testing.assert_array_equal(got.arbitration_id, full.arbitration_id[:k])
        np.testing.assert_array_equal(got.dlc, full.dlc[:k])
        np.testing.assert_array_equal(got.data[:, : full.data.shape[1]], full.data[:k, : got.data.shape[1]])


def test_asc_relative_timestamps_accumulate(tmp_path: Path):
    p = tmp_path / "rel.asc"
    p.write_text("date Mon Jan 01 00:00:00.000 2024\nbase hex  timestamps relative\nno internal events logged\n"
                 "   0.500000 1  100  Rx d 1 01\n   0.250000 1  100  Rx d 1 02\n   1.000000 2  1ABx Tx d 2 03 04\n")
    fr = read_log(p)
    start = 1704067200.0  # 2024-01-01T00:00:00Z
    np.testing.assert_allclose(fr.time - start, [0.5, 0.75, 1.75])
    assert fr.channel.tolist() == [0, 0, 1] and fr.is_extended.tolist() == [False, False, True]


CANDUMP_VARIANTS = (
    "(1700000000.000100) can0 123#DEADBEEF R\n"
    "\n"
    "(1700000000.000200) can1 18FEF100#0102030405060708 T\r\n"
    "(1700000000.000300) can0 7FF#R\n"
    "(1700000000.000400) can0 20000080#0000000000000000\n"
    "(1700000000.000500) vcan3 1AB##3000102030405060708090A0B\n"
    "(12345678901234.567891) can0 001#FF\n"  # mantissa above 2**53: the regex path
    "(1700000000.000700) can0 002#\n"
    "(1700000000.000800)   can2   003#AA    R\n"
)


@pytest.mark.parametrize("compiled", [True, False])
def test_candump_line_variants_match_python_can(tmp_path: Path, compiled: bool, monkeypatch):
    from tcal.toolkit.io import _text

    if not compiled:
        if not _text.compile_scanners():
            pytest.skip("numba absent: the plain-Python scanner is what every test runs")
        monkeypatch.setattr(_text, "compile_scanners", lambda: True)
        for name in _text.JIT_HELPERS + _text.JIT_SCANNERS:
            monkeypatch.setattr(_text, name, getattr(_text, name).py_func)
    p = tmp_path / "v.log"
    p.write_bytes(CANDUMP_VARIANTS.encode())
    fr = read_log(p)
    ref = list(can.CanutilsLogReader(str(p)))
    check(ref, fr, relative=False, channels=False)
    assert fr.channel.tolist() == [0, 1, 3, 0, 0, 2]
    assert fr.time[3] == float("12345678901234.567891")


def test_candump_dotted_data_goes_through_the_regex_path(tmp_path: Path):
    p = tmp_path / "d.log"
    p.write_text("(1.5) can0 123#DE.AD.BE.EF\n(2.5) can0 124#0102\n")
    fr = read_log(p)
    assert fr.dlc.tolist() == [4, 2] and bytes(fr.data[0, :4]) == bytes.fromhex("DEADBEEF")
    np.testing.assert_array_equal(fr.time, [1.5, 2.5])


ASC_VARIANTS = (
    "date Mon Jan 01 00:00:00.000 2024\r\n"
    "base hex  timestamps absolute\r\n"
    "internal events logged\r\n"
    "Begin Triggerblock Mon Jan 01 00:00:00.000 2024\r\n"
    "   0.000000 Start of measurement\r\n"
    "   0.100000 1  123             Rx   d 8 01 02 03 04 05 06 07 08  Length = 228016 BitCount = 117 ID = 291\r\n"
    "   0.200000 2  1ABCDEFx        Tx   d 3 aa bb cc\r\n"
    "   0.300000 1  7FF             Rx   d D 55 AA 01 02 03 04 05 06\r\n"
    "   0.400000 1  12              Rx   d 0\r\n"
    "   0.500000 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%\r\n"
    "   0.600000 3  100             Tx   r\r\n"
    "   0.700000 1  ErrorFrame\r\n"
    "   0.800000 CANFD   2 Rx        300                                   1 0 9 12 01 02 03 04 05 06 07 08 09 0a 0b"
    " 0c   102203  133   303000 e0006659 46500250 4b140250 20011736 2001040d\r\n"
    "  12.250000 4  5               Rx   d 1 7\r\n"
    "End TriggerBlock\r\n"
)


@pytest.mark.parametrize("compiled", [True, False])
def test_asc_line_variants_match_python_can(tmp_path: Path, compiled: bool, monkeypatch):
    from tcal.toolkit.io import _text

    if not compiled:
        if not _text.compile_scanners():
            pytest.skip("numba absent: the plain-Python scanner is what every test runs")
        monkeypatch.setattr(_text, "compile_scanners", lambda: True)
        for name in _text.JIT_HELPERS + _text.JIT_SCANNERS:
            monkeypatch.setattr(_text, name, getattr(_text, name).py_func)
    p = tmp_path / "v.asc"
    p.write_bytes(ASC_VARIANTS.encode())
    fr = read_log(p)
    ref = list(can.ASCReader(str(p)))
    assert fr.start_time == 1704067200.0
    fr.time = fr.time - fr.start_time  # python-can: relative to the measurement start
    check(ref, fr, relative=False)
    assert fr.dlc.tolist() == [8, 3, 8, 0, 12, 1]


def test_asc_short_data_is_an_error_naming_the_line(tmp_path: Path):
    p = tmp_path / "s.asc"
    p.write_text(ASC_VARIANTS.replace("d 3 aa bb cc", "d 3 aa bb  Length = 5"))
    with pytest.raises(TcalError, match="line 7: DLC 3 needs 3 data bytes"):
        read_log(p)


def test_blf_signature_inside_payloads(tmp_path: Path):
    """Payloads that contain b"LOBJ" (false signature hits) still parse exactly like python-can."""
    rng = np.random.default_rng(5)
    msgs = []
    for i in range(3000):
        data = bytes(rng.integers(0, 256, 8, dtype=np.uint8))
        if i % 7 == 0:
            k = int(rng.integers(0, 5))
            data = data[:k] + b"LOBJ" + data[k + 4:]
        if i % 11 == 0:
            data = b"LOBJ" + bytes([0x30, 0, 0, 0])[: int(rng.integers(0, 5))]
        msgs.append(can.Message(timestamp=T0 + i * 1e-3, arbitration_id=i % 0x7FF, data=data, channel=i % 2,
                                is_fd=(i % 5 == 0), dlc=len(data)))
    p = tmp_path / "lobj.blf"
    write(msgs, p)
    check(msgs, read_log(p, allow_empty=True), relative=False)


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_blf_long_classic_runs(tmp_path: Path, seed: int, monkeypatch):
    """Long runs of classic frames (the strided fast path), broken by remote, error and FD frames; seed 4: long
    runs of CAN FD frames. The result equals python-can's and the general walk's."""
    from tcal.toolkit.io import _blf

    rng = np.random.default_rng(seed)
    msgs = []
    t = T0
    for i in range(6000):
        t += float(rng.integers(1, 3000)) * 1e-6
        r = rng.random()
        ext = bool(rng.integers(0, 2))
        cid = int(rng.integers(0, 0x1FFFFFFF if ext else 0x7FF))
        if seed == 4 and r < 0.9995:
            k = FD_LENGTHS[int(rng.integers(0, 16))]
            data = bytes(rng.integers(0, 256, k, dtype=np.uint8))
            msgs.append(can.Message(timestamp=t, arbitration_id=cid, is_extended_id=ext, data=data, is_fd=True,
                                    bitrate_switch=bool(r < 0.5), channel=int(rng.integers(0, 3))))
        elif seed == 2 and r < 0.002:
            msgs.append(can.Message(timestamp=t, is_error_frame=True, channel=1))
        elif seed == 3 and r < 0.001:
            msgs.append(can.Message(timestamp=t, arbitration_id=cid, data=bytes(range(12)), is_fd=True, channel=0))
        elif r > 0.995:
            msgs.append(can.Message(timestamp=t, arbitration_id=cid, is_extended_id=ext, is_remote_frame=True,
                                    channel=int(rng.integers(0, 3))))
        else:
            k = int(rng.integers(0, 9))
            data = bytes(rng.integers(0, 256, k, dtype=np.uint8))
            if i % 97 == 0 and k >= 4:
                data = b"LOBJ" + data[4:]
            msgs.append(can.Message(timestamp=t, arbitration_id=cid, is_extended_id=ext, data=data, dlc=k,
                                    channel=int(rng.integers(0, 3))))
    p = tmp_path / "runs.blf"
    w = can.BLFWriter(str(p))  # default 128 kB containers: runs of ~2700 objects per container
    for m in msgs:
        w.on_message_received(m)
    w.stop()
    taken = []
    real_run = _blf.regular_run

    def spy(*args):
        cols, at = real_run(*args)
        taken.append(0 if cols is None else len(cols["time"]))
        return cols, at

    monkeypatch.setattr(_blf, "regular_run", spy)
    fast = read_log(p)
    assert sum(taken) > len(fast) // 2  # the strided path really read most frames
    check(msgs, fast, relative=False)
    monkeypatch.setattr(_blf, "regular_run", lambda data, start, n, cnt: (None, start))
    general = read_log(p)
    for col in ("time", "channel", "arbitration_id", "is_extended", "dlc", "data", "is_fd"):
        np.testing.assert_array_equal(getattr(general, col), getattr(fast, col))
    assert (general.n_error, general.n_remote) == (fast.n_error, fast.n_remote)


@pytest.fixture(scope="module")
def long_blf(tmp_path_factory) -> Path:
    rng = np.random.default_rng(9)
    p = tmp_path_factory.mktemp("blf") / "long.blf"
    w = can.BLFWriter(str(p), max_container_size=16 * 1024)
    for i in range(8000):
        w.on_message_received(can.Message(timestamp=T0 + i * 1e-3, arbitration_id=int(rng.integers(0, 0x7FF)),
                                          data=bytes(rng.integers(0, 256, 8, dtype=np.uint8)), channel=i % 2))
    w.stop()
    return p


@pytest.mark.parametrize("frac", [0.05, 0.31, 0.5, 0.77, 0.999])
def test_long_blf_truncation(long_blf: Path, tmp_path: Path, frac: float):
    full = read_log(long_blf)
    raw = long_blf.read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(raw[: int(frac * len(raw))])
    with pytest.raises(TcalError, match=r"byte \d+"):
        read_log(cut)
    with pytest.raises(PartialDataError) as exc:
        read_log(cut, keep_going=True)
    got = exc.value.partial
    assert 0 < len(got) < len(full)
    np.testing.assert_array_equal(got.time, full.time[: len(got)])
    np.testing.assert_array_equal(got.data, full.data[: len(got)])


def test_blf_markers_are_skipped_with_a_note(tmp_path: Path):
    p = tmp_path / "m.blf"
    w = can.BLFWriter(str(p))
    w.on_message_received(can.Message(timestamp=T0, arbitration_id=1, data=b"\x01"))
    w.log_event("start of push", T0 + 0.5)  # a GLOBAL_MARKER object
    w.on_message_received(can.Message(timestamp=T0 + 1, arbitration_id=2, data=b"\x02"))
    w.stop()
    fr = read_log(p)
    assert fr.arbitration_id.tolist() == [1, 2]
    assert any(n.startswith("1 non-CAN object(s) skipped") for n in fr.notes)


def test_asc_decimal_base_matches_python_can(tmp_path: Path):
    p = tmp_path / "dec.asc"
    p.write_text("date Mon Jan 01 00:00:00.000 2024\nbase dec  timestamps absolute\nno internal events logged\n"
                 "   0.100000 1  291             Rx   d 3 1 2 255\n   0.200000 2  1000x           Tx   d 2 16 17\n")
    fr = read_log(p)
    ref = list(can.ASCReader(str(p)))
    fr.time = fr.time - fr.start_time
    check(ref, fr, relative=False)
    assert fr.arbitration_id.tolist() == [291, 1000]


def test_truncated_csv_names_the_line(tmp_path: Path):
    msgs = [can.Message(timestamp=T0 + i, arbitration_id=i, data=bytes(range(8))) for i in range(5)]
    p = tmp_path / "x.csv"
    write(msgs, p)
    text = p.read_text()
    p.write_text(text[: text.rindex(",") + 5])  # 4 of the 12 base64 characters of the last row (line 6)
    with pytest.raises(TcalError, match="line 6: DLC 8 needs 8 data bytes"):
        read_log(p)
    p.write_text(text[: text.rindex(",") - 2])  # inside the dlc field: too few columns
    with pytest.raises(TcalError, match="line 6: cannot parse"):
        read_log(p)
    with pytest.raises(PartialDataError) as exc:
        read_log(p, keep_going=True)
    assert len(exc.value.partial) == 4


@pytest.mark.parametrize("hint", ["header", "too small", "too large"])
def test_read_log_preallocated_join_equals_single_chunk(long_blf: Path, monkeypatch, hint: str):
    from tcal.toolkit.io import _blf

    whole = read_log(long_blf)  # one chunk: no joining
    true_hint = _blf.frame_count_hint(long_blf)
    assert true_hint == len(whole)  # python-can's writer counts its objects in the header
    if hint != "header":
        wrong = true_hint // 3 if hint == "too small" else 3 * true_hint
        monkeypatch.setattr(_blf, "frame_count_hint", lambda p: wrong)
    joined = read_log(long_blf, chunk_frames=700)
    for col in ("time", "channel", "arbitration_id", "is_extended", "dlc", "data", "is_fd"):
        np.testing.assert_array_equal(getattr(joined, col), getattr(whole, col))
        assert getattr(joined, col).base is None or hint != "too large"  # no big buffer kept behind a view


def test_merge_notes_sums_per_chunk_counts():
    from tcal.toolkit.io.readers import merge_notes

    notes = ["BLF start time read as UTC", "3 frame(s) with a DLC above 8", "2 frame(s) with a DLC above 8",
             "BLF start time read as UTC", "1 non-CAN object(s) skipped"]
    assert merge_notes(notes) == ["BLF start time read as UTC", "5 frame(s) with a DLC above 8",
                                  "1 non-CAN object(s) skipped"]


def _to_header_v2(src: Path, dst: Path, ten_us: bool = False) -> None:
    """Rewrite a python-can BLF with v2 object headers (+8-byte original time stamp), one container per 64 kB;
    `ten_us`: time stamps in 10 µs units (flag 1) instead of ns."""
    import struct
    import zlib

    raw = src.read_bytes()
    pos = struct.unpack_from("<L", raw, 4)[0]
    stream = b""
    while pos + 16 <= len(raw):
        size, typ = struct.unpack_from("<LL", raw, pos + 8)
        if typ == 10:
            method = struct.unpack_from("<H", raw, pos + 16)[0]
            body = raw[pos + 32:pos + size]
            stream += zlib.decompress(body) if method == 2 else body
        pos += size + size % 4
    out = bytearray()
    p = 0
    while p + 16 <= len(stream):
        _sig, hs, _hv, size, typ = struct.unpack_from("<4sHHLL", stream, p)
        flags, _client, objver, ts = struct.unpack_from("<LHHQ", stream, p + 16)
        payload = stream[p + hs:p + size]
        if ten_us:
            flags, ts = 1, ts // 10_000
        out += struct.pack("<4sHHLL", b"LOBJ", 40, 2, size + 8, typ)
        out += struct.pack("<LBxHQQ", flags, 0, objver, ts, 0) + payload + bytes(len(payload) % 4)
        p += size + len(payload) % 4
    body = bytearray(raw[:144])
    for i in range(0, len(out), 65536):
        part = bytes(out[i:i + 65536])
        comp = zlib.compress(part)
        size = 32 + len(comp)
        body += struct.pack("<4sHHLL", b"LOBJ", 16, 1, size, 10) + struct.pack("<H6xL4x", 2, len(part)) + comp
        body += bytes(size % 4)
    struct.pack_into("<Q", body, 16, len(body))
    dst.write_bytes(bytes(body))


@pytest.mark.parametrize("fd, ten_us", [(False, False), (True, False), (False, True)])
def test_blf_object_header_v2(tmp_path: Path, fd: bool, ten_us: bool, monkeypatch):
    from tcal.toolkit.io import _blf

    rng = np.random.default_rng(11)
    msgs = [can.Message(timestamp=T0 + i * 1e-3, arbitration_id=int(rng.integers(0, 0x7FF)), channel=i % 2,
                        is_fd=fd, data=bytes(rng.integers(0, 256, 12 if fd else 8, dtype=np.uint8)))
            for i in range(2000)]
    msgs[700] = can.Message(timestamp=msgs[700].timestamp, is_error_frame=True)  # breaks the run once
    v1 = tmp_path / "v1.blf"
    write(msgs, v1)
    v2 = tmp_path / "v2.blf"
    _to_header_v2(v1, v2, ten_us)
    ref = list(can.BLFReader(str(v2)))  # python-can reads v2 headers: the independent reference
    assert len(ref) == len(msgs)
    taken = []
    real_run = _blf.regular_run

    def spy(*args):
        cols, at = real_run(*args)
        taken.append(0 if cols is None else len(cols["time"]))
        return cols, at

    monkeypatch.setattr(_blf, "regular_run", spy)
    fr = read_log(v2)
    assert sum(taken) > 1000  # the strided v2 layout was used
    check(ref, fr, relative=False)
    monkeypatch.setattr(_blf, "regular_run", lambda data, start, n, cnt: (None, start))
    general = read_log(v2)
    np.testing.assert_array_equal(general.data, fr.data)
    np.testing.assert_array_equal(general.time, fr.time)
