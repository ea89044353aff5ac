"""Log readers on every real file in shared/realdata/can, against python-can / asammdf as the reference."""

from __future__ import annotations

import gzip
import struct
import zlib
from datetime import datetime
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import pytest

from tcal.toolkit.errors import PartialDataError, TcalError
from tcal.toolkit.io.readers import SUPPORTED_FORMATS, detect_format, iter_log_chunks, read_log

CAN = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "can"
if not CAN.is_dir():
    pytest.skip("shared/realdata is absent", allow_module_level=True)

LOG_SUFFIXES = (".blf", ".asc", ".gz", ".trc", ".log", ".txt", ".mf4")
ALL_LOGS = sorted(p for p in CAN.rglob("*") if p.suffix.lower() in LOG_SUFFIXES)

# Files that must fail, with a fragment of the message (not -L candump: each line starts with a counter).
EXPECTED_FAIL = {"tests_test_priority.log": "line 1: not a candump -L line"}


def reference_messages(path: Path) -> list:
    """python-can's reading of the file (MF4 through python-can's asammdf-based reader)."""
    import can

    name = path.name.lower()
    if name.endswith(".asc.gz"):
        reader = can.ASCReader(gzip.open(path, "rt"))
    elif name.endswith(".txt"):
        reader = can.CanutilsLogReader(str(path))
    elif name.endswith(".mf4"):
        reader = can.MF4Reader(str(path))
    else:
        reader = can.LogReader(str(path))
    try:
        return list(reader)
    finally:
        reader.stop()


def reference_channel(path: Path, msg) -> int | None:
    ch = msg.channel
    if isinstance(ch, str):
        return None  # candump interface names: checked separately
    if path.suffix.lower() in (".trc", ".mf4"):
        return ch - 1  # 1-based on disk, python-can passes them through
    return ch  # BLF / ASC: python-can already shifts to 0-based


def test_every_real_file_is_listed():
    assert len(ALL_LOGS) >= 35  # the folder as documented in its README
    assert {p.suffix.lower() for p in ALL_LOGS} == set(LOG_SUFFIXES)


@pytest.mark.parametrize("path", ALL_LOGS, ids=[p.name for p in ALL_LOGS])
def test_real_file_outcome(path: Path):
    """Each real file reads with python-can's frame count, ids, data, channels and times, or fails clearly."""
    if path.name in EXPECTED_FAIL:
        with pytest.raises(TcalError, match=EXPECTED_FAIL[path.name]) as exc:
            read_log(path)
        assert path.name in str(exc.value)
        return
    fr = read_log(path)
    if path.name == "single_frame.asc":
        # "d 40": a 64-byte payload whose length is written in place of the DLC code. python-can keeps 8
        # bytes; tcal reads all 64 (the line's bytes 00 … 3F) as CAN FD and says so in a note.
        assert len(fr) == 1 and fr.is_fd.tolist() == [True] and int(fr.dlc[0]) == 64
        assert bytes(fr.data[0]) == bytes(range(64)) and any("DLC above 8" in n for n in fr.notes)
        return
    ref = reference_messages(path)
    data = [m for m in ref if not m.is_error_frame and not m.is_remote_frame]
    assert len(fr) == len(data)
    assert fr.n_error == sum(m.is_error_frame for m in ref)
    assert fr.n_remote == sum(m.is_remote_frame and not m.is_error_frame for m in ref)
    assert fr.data.shape[1] == (64 if any(m.is_fd for m in data) else 8)
    if not data:
        return
    # python-can's ASC reader gives times from the measurement start; ours are absolute where the header has a
    # date (checked in test_asc_absolute_times), so compare after removing the constant offset.
    offset = (fr.start_time or 0.0) if path.name.lower().endswith((".asc", ".asc.gz")) else 0.0
    np.testing.assert_allclose(fr.time - offset, [m.timestamp for m in data], rtol=0, atol=1e-6)
    assert fr.arbitration_id.tolist() == [m.arbitration_id for m in data]
    assert fr.is_extended.tolist() == [m.is_extended_id for m in data]
    assert fr.is_fd.tolist() == [m.is_fd for m in data]
    chans = [reference_channel(path, m) for m in data]
    if chans[0] is not None:
        assert fr.channel.tolist() == chans
    for i, m in enumerate(data):
        ref_bytes = bytes(m.data)
        k = int(fr.dlc[i])
        assert bytes(fr.data[i, :k]) == ref_bytes[:k]
        assert not ref_bytes[k:].strip(b"\0")  # only python-can's zero padding is dropped (TSMaster BLF)
        assert not fr.data[i, k:].any()


def test_channels_are_zero_based():
    trc = read_log(CAN / "python-can" / "test_CanMessage_V1_0_BUS1.trc")
    assert trc.channel.min() == 0  # "BUS1" → channel 0
    blf = read_log(CAN / "python-can" / "issue_1905.blf")
    import can

    assert blf.channel[0] == next(iter(can.BLFReader(str(CAN / "python-can" / "issue_1905.blf")))).channel
    cd = read_log(CAN / "pretty_j1939" / "tests_test_dm1.log")
    assert set(cd.channel.tolist()) == {0}  # vcan0


def test_candump_interface_without_number_gets_a_free_channel():
    fr = read_log(CAN / "pretty_j1939" / "multipacket_cts.txt")
    lines = (CAN / "pretty_j1939" / "multipacket_cts.txt").read_text().split("\n")
    ifaces = [ln.split()[1] for ln in lines if ln.strip()]
    assert [0 if i == "can0" else 1 for i in ifaces] == fr.channel.tolist()
    assert any("cano→1" in n for n in fr.notes)


def _tsmaster_stored_bytes(path: Path) -> list[tuple[int, int]]:
    """(valid_bytes, stored bytes) of each CAN_FD_MESSAGE_64 object, by walking the file with struct."""
    raw = path.read_bytes()
    pos = struct.unpack_from("<L", raw, 4)[0]
    stream = b""
    while pos + 16 <= len(raw):
        _sig, _hs, _hv, size, typ = struct.unpack_from("<4sHHLL", raw, pos)
        if typ == 10:
            method = struct.unpack_from("<H", raw, pos + 16)[0]
            body = raw[pos + 32:pos + size]
            stream += zlib.decompress(body) if method == 2 else body
        pos += size + size % 4
    out = []
    p = 0
    while p + 16 <= len(stream):
        p = stream.index(b"LOBJ", p)
        _sig, hs, _hv, size, typ = struct.unpack_from("<4sHHLL", stream, p)
        if typ == 101:
            valid = stream[p + hs + 2]
            ext_off = stream[p + hs + 35]
            out.append((valid, (ext_off or size) - hs - 40))
        p += size
    return out


def test_tsmaster_blf_keeps_only_stored_bytes():
    path = CAN / "python-can" / "issue_1905.blf"
    fr = read_log(path)
    objs = _tsmaster_stored_bytes(path)
    assert len(objs) == len(fr) == 22
    assert all(valid > stored for valid, stored in objs)  # the trap: DLC says more than is stored
    assert fr.dlc.tolist() == [stored for _v, stored in objs]
    assert any(n.startswith("22 CAN FD frame(s) store fewer") for n in fr.notes)


def test_blf_remote_and_error_frames_are_counted_not_stored():
    fd64 = read_log(CAN / "python-can" / "test_CanFdMessage64.blf")
    assert (len(fd64), fd64.n_remote) == (0, 2)
    err = read_log(CAN / "python-can" / "test_CanErrorFrameExt.blf")
    assert (len(err), err.n_error) == (0, 2)


def test_blf_start_time_tz():
    """The logger writes its local wall clock; tz= reinterprets it (python-can reads it as UTC)."""
    import can

    path = CAN / "python-can" / "issue_1905.blf"
    r = can.BLFReader(str(path))
    pc_start = r.start_timestamp
    r.stop()
    utc = read_log(path)
    ber = read_log(path, tz="Europe/Berlin")
    assert utc.start_time == pytest.approx(pc_start, abs=1e-6)
    assert any("read as UTC" in n for n in utc.notes)
    # 2024-12-31 is winter time in Berlin (UTC+1): the same wall clock is one hour earlier in UTC
    assert ber.start_time == pytest.approx(pc_start - 3600, abs=1e-6)
    np.testing.assert_allclose(ber.time, utc.time - 3600, rtol=0, atol=1e-6)
    with pytest.raises(TcalError, match="unknown time zone"):
        read_log(path, tz="Mars/Olympus")


def test_asc_absolute_times():
    """ASC times = date header (in tz) + the seconds written on the line."""
    path = CAN / "python-can" / "logfile.asc"
    fr = read_log(path)
    start = datetime(2017, 9, 30, 15, 6, 13, 191000, tzinfo=ZoneInfo("UTC")).timestamp()
    assert fr.start_time == pytest.approx(start, abs=1e-6)
    first = next(ln for ln in path.read_text().splitlines() if ln.strip().startswith("3.098426"))
    assert fr.time[0] == pytest.approx(start + float(first.split()[0]), abs=1e-6)
    ber = read_log(path, tz="Europe/Berlin")  # summer time: UTC+2
    np.testing.assert_allclose(ber.time, fr.time - 7200, rtol=0, atol=1e-6)
    pm = read_log(CAN / "python-can" / "issue_1256.asc")  # "Tue May 27 04:09:35.000 pm 2014"
    assert pm.start_time == pytest.approx(datetime(2014, 5, 27, 16, 9, 35, tzinfo=ZoneInfo("UTC")).timestamp())
    am = read_log(CAN / "python-can" / "issue_1299.asc")  # "Thu Apr 28 10:44:52.480 am 2022"
    assert am.start_time == pytest.approx(
        datetime(2022, 4, 28, 10, 44, 52, 480000, tzinfo=ZoneInfo("UTC")).timestamp())


def test_asc_gz_equals_plain():
    a = read_log(CAN / "python-can" / "test_CanMessage.asc")
    b = read_log(CAN / "python-can" / "test_CanMessage.asc.gz")
    np.testing.assert_array_equal(a.data, b.data)
    np.testing.assert_array_equal(a.time, b.time)


def test_trc_start_time_tz():
    path = CAN / "python-can" / "test_CanMessage_V2_1.trc"
    utc = read_log(path)
    ber = read_log(path, tz="Europe/Berlin")  # 2021-12-18: UTC+1
    np.testing.assert_allclose(ber.time, utc.time - 3600, rtol=0, atol=1e-6)


def test_mf4_matches_asammdf_columns():
    from asammdf import MDF

    path = CAN / "css-electronics" / "FCBF0606_00003482_00000001-60B621D9.MF4"
    fr = read_log(path)
    mdf = MDF(str(path))
    sig = mdf.get("CAN_DataFrame", 0)
    start = mdf.header.start_time.timestamp()
    mdf.close()
    np.testing.assert_allclose(fr.time, sig.timestamps + start, rtol=0, atol=1e-9)
    assert fr.arbitration_id.tolist() == (sig.samples["CAN_DataFrame.ID"] & 0x1FFFFFFF).tolist()
    np.testing.assert_array_equal(fr.data, sig.samples["CAN_DataFrame.DataBytes"])
    assert fr.channel.tolist() == (sig.samples["CAN_DataFrame.BusChannel"].astype(int) - 1).tolist()


def test_mf4_and_derived_candump_agree():
    a = read_log(CAN / "css-electronics" / "FCBF0606_00003482_00000001-60B621D9.MF4")
    b = read_log(CAN / "css-electronics" / "derived_FCBF0606_j1939.log")
    np.testing.assert_allclose(a.time, b.time, rtol=0, atol=1e-5)
    np.testing.assert_array_equal(a.arbitration_id, b.arbitration_id)
    np.testing.assert_array_equal(a.data, b.data)


# ----------------------------------------------------------------------------------------- faults


def test_unknown_suffix(tmp_path: Path):
    p = tmp_path / "x.pcap"
    p.write_bytes(b"")
    with pytest.raises(TcalError) as exc:
        read_log(p)
    msg = str(exc.value)
    assert "x.pcap" in msg and all(s in msg for s in SUPPORTED_FORMATS)
    assert detect_format("A.ASC.GZ") == "asc" and detect_format("b.MF4") == "mf4"
    assert read_log(CAN / "python-can" / "test_CanMessage.asc", fmt="asc").n_error == 0
    with pytest.raises(TcalError, match="unknown CAN log format"):
        read_log(CAN / "python-can" / "test_CanMessage.asc", fmt="pcap")
    with pytest.raises(TcalError, match="no such file"):
        iter_log_chunks(tmp_path / "missing.blf")  # raised at the call, not at the first next()
    assert read_log(CAN / "python-can" / "test_CanMessage.trc", fmt=".trc").channel.tolist() == [1, 0]  # buses 2, 1


def test_blf_read_as_asc_fails_clearly(tmp_path: Path):
    p = tmp_path / "wrong.blf"
    p.write_text("date Sam Sep 30 15:06:13.191 2017\n")
    with pytest.raises(TcalError, match="no LOGG signature at byte 0"):
        read_log(p)


def test_truncated_real_blf(tmp_path: Path):
    src = (CAN / "python-can" / "issue_1905.blf").read_bytes()
    full = read_log(CAN / "python-can" / "issue_1905.blf")
    p = tmp_path / "cut.blf"
    p.write_bytes(src[:300])  # inside the first of three log containers (it holds all 22 frames)
    with pytest.raises(TcalError, match=r"truncated: .*file byte \d+") as exc:
        read_log(p)
    assert not isinstance(exc.value, PartialDataError)
    with pytest.raises(PartialDataError) as pexc:
        read_log(p, keep_going=True)
    part = pexc.value.partial
    assert 0 < len(part) < len(full)
    np.testing.assert_array_equal(part.data, full.data[: len(part)])
    np.testing.assert_array_equal(part.time, full.time[: len(part)])
    assert any("truncated" in n for n in part.notes)


def test_corrupt_real_blf_container(tmp_path: Path):
    src = bytearray((CAN / "python-can" / "issue_1905.blf").read_bytes())
    src[144 + 40] ^= 0xFF  # inside the zlib stream of the first container
    p = tmp_path / "bad.blf"
    p.write_bytes(bytes(src))
    with pytest.raises(TcalError, match=r"file byte 144"):
        read_log(p)


def test_truncated_real_asc(tmp_path: Path):
    text = (CAN / "python-can" / "logfile.asc").read_text()
    lines = text.splitlines(keepends=True)
    k = next(i for i, ln in enumerate(lines) if "3.148421" in ln)
    p = tmp_path / "cut.asc"
    p.write_text("".join(lines[:k]) + lines[k][:45])  # cut inside the data bytes
    with pytest.raises(TcalError, match=rf"line {k + 1}: DLC 8 needs 8 data bytes"):
        read_log(p)
    with pytest.raises(PartialDataError) as exc:
        read_log(p, keep_going=True)
    assert len(exc.value.partial) == 1  # the 3.098426 frame before it


def test_truncated_real_trc(tmp_path: Path):
    lines = (CAN / "python-can" / "test_CanMessage_V2_1.trc").read_text().splitlines(keepends=True)
    p = tmp_path / "cut.trc"
    p.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2 + 12])
    with pytest.raises(TcalError, match=r"message \d+"):
        read_log(p)


def test_truncated_candump(tmp_path: Path):
    lines = (CAN / "css-electronics" / "derived_FCBF0606_j1939.log").read_text().splitlines(keepends=True)
    p = tmp_path / "cut.log"
    p.write_text("".join(lines[:40]) + lines[40][:30])  # "(1622547830.xxxxxx) can1 0CF0" — cut in the id
    with pytest.raises(TcalError, match=r"line 41: not a candump -L line"):
        read_log(p)
    p.write_text("".join(lines[:40]) + lines[40][:46])  # cut inside the data field, even digit count
    fr = read_log(p)
    assert len(fr) == 41 and any("line 41 (the last) has no end-of-line" in n for n in fr.notes)


def test_chunks_concatenate_to_the_whole():
    path = CAN / "css-electronics" / "derived_FCBF0606_j1939.log"
    whole = read_log(path)
    chunks = list(iter_log_chunks(path, chunk_frames=500))
    assert [len(c) for c in chunks] == [500, 500, 500, 315]
    np.testing.assert_array_equal(np.concatenate([c.data for c in chunks]), whole.data)
    blf = CAN / "python-can" / "issue_1905.blf"
    small = read_log(blf, chunk_frames=5)  # joined into arrays preallocated from the header's object count
    np.testing.assert_array_equal(small.data, read_log(blf).data)
    assert small.notes == read_log(blf).notes
    parts = list(iter_log_chunks(blf, chunk_frames=5))
    assert [len(c) for c in parts] == [5, 5, 5, 5, 2]
    np.testing.assert_array_equal(np.concatenate([c.time for c in parts]), read_log(blf).time)
    mf4 = CAN / "css-electronics" / "94C49784_00000005_00000002.MF4"
    parts = list(iter_log_chunks(mf4, chunk_frames=4000))
    assert [len(c) for c in parts] == [4000, 4000, 1600]
    whole = read_log(mf4)
    np.testing.assert_array_equal(np.concatenate([c.data for c in parts]), whole.data)
    np.testing.assert_array_equal(np.concatenate([c.time for c in parts]), whole.time)


def test_blf_object_by_object_walk_equals_vectorised(monkeypatch):
    """The per-object fallback walk (used where the vectorised chain check fails) finds the same objects."""
    from tcal.toolkit.io import _blf

    for name in ("issue_1905.blf", "test_CanFdMessage.blf", "test_CanMessage2.blf", "test_CanErrorFrameExt.blf"):
        path = CAN / "python-can" / name
        fast = read_log(path)
        with monkeypatch.context() as m:
            m.setattr(_blf, "_walk", _blf._walk_slow)
            slow = read_log(path)
        for col in ("time", "channel", "arbitration_id", "is_extended", "dlc", "data", "is_fd"):
            np.testing.assert_array_equal(getattr(slow, col), getattr(fast, col))
        assert (slow.notes, slow.n_error, slow.n_remote) == (fast.notes, fast.n_error, fast.n_remote)


def test_truncated_real_mf4(tmp_path: Path):
    """The CANedge files are unfinalized MF4 (record counts from the data present): a cut file reads as the
    exact prefix with a note saying so; a cut inside a compressed block or the header is a TcalError."""
    src = CAN / "css-electronics" / "FCBF0606_00003482_00000001-60B621D9.MF4"
    assert src.read_bytes()[:8] == b"UnFinMF "
    full = read_log(src)
    assert any(n.startswith("unfinalized MF4") for n in full.notes)
    raw = src.read_bytes()
    p = tmp_path / "cut.MF4"
    p.write_bytes(raw[: len(raw) // 2])  # cut inside a record: an error naming the byte
    with pytest.raises(TcalError, match=r"truncated or corrupt: record \d+ of data group 0 at file byte \d+ is cut"):
        read_log(p)
    with pytest.raises(PartialDataError) as exc:
        read_log(p, keep_going=True)
    got = exc.value.partial
    assert 0 < len(got) < len(full) and any(n.startswith("unfinalized MF4") for n in got.notes)
    assert any("is cut" in n for n in got.notes)
    np.testing.assert_array_equal(got.data, full.data[: len(got)])
    np.testing.assert_array_equal(got.time, full.time[: len(got)])
    p.write_bytes(raw[: int(len(raw) * 0.9)])
    with pytest.raises(TcalError, match="cannot read CAN_DataFrame group 0|is cut"):
        read_log(p)
    p.write_bytes(raw[:1000])
    with pytest.raises(TcalError, match="cannot open MF4 file"):
        read_log(p)
