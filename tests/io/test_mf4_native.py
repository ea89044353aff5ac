"""The native MF4 reader (toolkit/io/_mf4.py) against asammdf, on real CANedge files, on files python-can's
asammdf-based MF4Writer writes (uncompressed, deflate, transposed deflate; CAN FD 64-byte frames, several bus
channels, extended ids, error and remote frames) and on files built here block by block in the layouts asammdf
does not write (unsorted data groups with VLSD channel groups, SD blocks, DL lists, HL headers, unfinalized
files) — asammdf reads those as the reference, which also checks the builder. Then cut, corrupted and
malformed files: one-line TcalError naming the byte, or with keep_going the exact prefix."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from tcal.toolkit.errors import PartialDataError, TcalError
from tcal.toolkit.io import _mf4
from tcal.toolkit.io.readers import iter_log_chunks, read_log

CSS = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "can" / "css-electronics"
REAL = sorted(CSS.glob("*.MF4")) if CSS.is_dir() else []
needs_real = pytest.mark.skipif(not REAL, reason="shared/realdata is absent")
COLS = ("time", "channel", "arbitration_id", "is_extended", "dlc", "data", "is_fd")


# ------------------------------------------------------------------------------------- asammdf reference


def asammdf_frames(path: Path) -> dict:
    """What tcal read through asammdf before the native reader (the former `_mf4._columns` / `_frames`)."""
    from asammdf import MDF
    from asammdf.blocks.v4_constants import FLAG_CG_BUS_EVENT

    mdf = MDF(str(path))
    try:
        start = mdf.header.start_time.timestamp()
        parts, n_error, n_remote = [], 0, 0
        for gi, group in enumerate(mdf.groups):
            cg = group.channel_group
            if not cg.flags & FLAG_CG_BUS_EVENT or cg.cycles_nr == 0:
                continue
            names = {c.name for c in group.channels}
            if "CAN_ErrorFrame" in names:
                n_error += int(cg.cycles_nr)
            elif "CAN_RemoteFrame" in names:
                n_remote += int(cg.cycles_nr)
            elif "CAN_DataFrame" in names:
                sig = mdf.get("CAN_DataFrame", gi)
                rec = sig.samples
                n = len(rec)

                def col(name, default, rec=rec, n=n):
                    key = f"CAN_DataFrame.{name}"
                    return np.asarray(rec[key]) if key in rec.dtype.names else np.full(n, default)

                raw_id = col("ID", 0).astype(np.uint32)
                data = np.asarray(rec["CAN_DataFrame.DataBytes"], np.uint8).reshape(n, -1)
                dlc = np.minimum(col("DataLength", data.shape[1]).astype(np.int64), data.shape[1])
                parts.append({"time": np.asarray(sig.timestamps, np.float64),
                              "channel": col("BusChannel", 1).astype(np.int16) - 1,
                              "arbitration_id": raw_id & 0x1FFFFFFF,
                              "is_extended": col("IDE", 0).astype(bool) | ((raw_id & 0x80000000) != 0),
                              "dlc": dlc.astype(np.uint8),
                              "data": (data * (np.arange(data.shape[1]) < dlc[:, None])).astype(np.uint8),
                              "is_fd": col("EDL", 0).astype(bool)})
    finally:
        mdf.close()
    width = max([p["data"].shape[1] for p in parts], default=8)
    for p in parts:
        p["data"] = np.pad(p["data"], ((0, 0), (0, width - p["data"].shape[1])))
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = np.argsort(cat["time"], kind="stable")
    cat = {k: v[order] for k, v in cat.items()}
    cat["time"] = cat["time"] + start
    w = 64 if cat["is_fd"].any() or cat["dlc"].max(initial=0) > 8 else 8
    data = np.zeros((len(order), w), np.uint8)
    data[:, :min(w, width)] = cat["data"][:, :w]
    cat["data"] = data
    return {**cat, "n_error": n_error, "n_remote": n_remote, "start": start}


def assert_same(path: Path, chunk_frames: int = 1_000_000) -> None:
    ref = asammdf_frames(path)
    got = read_log(path, chunk_frames=chunk_frames)
    for c in COLS:
        np.testing.assert_array_equal(getattr(got, c), ref[c], err_msg=c)
    assert (got.n_error, got.n_remote, got.start_time) == (ref["n_error"], ref["n_remote"], ref["start"])


# ----------------------------------------------------------------------------------- an MDF4 block builder


class Mdf4:
    """Minimal MDF 4.10 writer for CAN bus logging, block by block (8-byte aligned, links patched later)."""

    def __init__(self, *, unfinished: bool = False) -> None:
        self.buf = bytearray(64)
        self.buf[:8] = b"UnFinMF " if unfinished else b"MDF     "
        self.buf[8:16] = b"4.10    "
        self.buf[16:24] = b"tcaltest"
        struct.pack_into("<H", self.buf, 28, 410)
        if unfinished:
            struct.pack_into("<H", self.buf, 60, 0x25)  # cycle counters, last DT length, VLSD bytes not updated

    def block(self, kind: bytes, links: list[int], data: bytes, length: int | None = None) -> int:
        self.buf += b"\0" * (-len(self.buf) % 8)
        at = len(self.buf)
        n = len(links)
        size = 24 + 8 * n + len(data)
        self.buf += b"##" + kind + b"\0" * 4 + struct.pack("<QQ", size if length is None else length, n)
        self.buf += struct.pack(f"<{n}Q", *links) + data
        return at

    def link(self, at: int, i: int, value: int) -> None:
        struct.pack_into("<Q", self.buf, at + 24 + 8 * i, value)

    def tx(self, text: str) -> int:
        return self.block(b"TX", [], text.encode() + b"\0")

    def cn(self, name: str, ctype: int, dtype: int, byte: int, bit: int, bits: int, *, sync: int = 0,
           cc: int = 0, data: int = 0, comp: int = 0) -> int:
        body = struct.pack("<BBBBIIIIBBH6d", ctype, sync, dtype, bit, byte, bits, 0x400, 0, 0, 0, 0, *[0.0] * 6)
        return self.block(b"CN", [0, comp, self.tx(name), 0, cc, data, 0, 0], body)

    def chain(self, blocks: list[int]) -> int:
        for a, b in zip(blocks, blocks[1:], strict=False):
            self.link(a, 0, b)
        return blocks[0] if blocks else 0

    def cg(self, rid: int, cycles: int, flags: int, nbytes: int, first_cn: int, ninval: int = 0) -> int:
        return self.block(b"CG", [0, first_cn, 0, 0, 0, 0], struct.pack("<QQHH4xII", rid, cycles, flags, 0, nbytes,
                                                                         ninval))

    def time_cn(self) -> int:
        cc = self.block(b"CC", [0, 0, 0, 0], struct.pack("<BBHHHdddd", 1, 0, 0, 0, 2, 0.0, 0.0, 0.0, 1e-9))
        return self.cn("Timestamp", 2, 0, 0, 0, 64, sync=1, cc=cc)

    def save(self, path: Path) -> Path:
        path.write_bytes(bytes(self.buf))
        return path


# CAN_DataFrame record (after the record id): t_ns u64 | ID u32 (29 bits, IDE in bit 31) | BusChannel u8 |
# DLC 4 bits, EDL bit 4, BRS bit 5, Dir bit 6 | DataLength u8 | DataBytes: VLSD offset u64 (or 64 fixed bytes)
REC = 23


def frames_for_build(n: int, seed: int) -> list[tuple[int, int, bool, int, bool, bytes]]:
    """(t_ns, id, ext, bus 1-based, fd, payload)."""
    rng = np.random.default_rng(seed)
    out = []
    t = 0
    for _i in range(n):
        t += int(rng.integers(1, 2_000_000))
        ext = bool(rng.random() < 0.4)
        fd = bool(rng.random() < 0.25)
        length = int(rng.choice(_mf4._FD_LEN)) if fd else int(rng.integers(0, 9))
        out.append((t, int(rng.integers(0, 1 << 29 if ext else 1 << 11)), ext, int(rng.integers(1, 4)), fd,
                    bytes(rng.integers(0, 256, length, dtype=np.uint8))))
    return out


def _data_channels(m: Mdf4, vlsd_target: int, fixed: bool = False) -> int:
    kids = [m.cn("CAN_DataFrame.ID", 0, 0, 8, 0, 29), m.cn("CAN_DataFrame.IDE", 0, 0, 11, 7, 1),
            m.cn("CAN_DataFrame.BusChannel", 0, 0, 12, 0, 8), m.cn("CAN_DataFrame.DLC", 0, 0, 13, 0, 4),
            m.cn("CAN_DataFrame.EDL", 0, 0, 13, 4, 1), m.cn("CAN_DataFrame.BRS", 0, 0, 13, 5, 1),
            m.cn("CAN_DataFrame.Dir", 0, 0, 13, 6, 1), m.cn("CAN_DataFrame.DataLength", 0, 0, 14, 0, 8),
            m.cn("CAN_DataFrame.DataBytes", 0, 10, 15, 0, 512) if fixed else
            m.cn("CAN_DataFrame.DataBytes", 1, 10, 15, 0, 64, data=vlsd_target)]
    top = m.cn("CAN_DataFrame", 0, 10, 8, 0, 8 * (REC - 8), comp=m.chain(kids))
    return m.chain([m.time_cn(), top])


def _record(t: int, fid: int, ext: bool, bus: int, fd: bool, payload: bytes, tail: bytes) -> bytes:
    code = int(np.searchsorted(_mf4._FD_LEN, len(payload))) if fd else len(payload)
    return struct.pack("<QIBBB", t, fid | (ext << 31), bus, code | (fd << 4), len(payload)) + tail


def _data_blocks(m: Mdf4, stream: bytes, layout: str, kind: bytes = b"DT", rec: int = REC) -> int:
    """`stream` stored as one DT (or SD), a DL of pieces cut mid-record, or an HL → DL of DZ blocks."""
    if layout == "dt":
        return m.block(kind, [], stream)
    cuts = [0, len(stream) // 3 + 1, 2 * len(stream) // 3 + 5, len(stream)]
    pieces = [stream[a:b] for a, b in zip(cuts, cuts[1:], strict=False)]
    if layout == "dl":
        refs = [m.block(kind, [], p) for p in pieces]
    else:
        refs = []
        for i, p in enumerate(pieces):
            zip_type = 1 if (layout == "hl-transposed" and i != 1) else 0
            raw = p
            if zip_type:
                lines = len(p) // rec
                raw = np.frombuffer(p[:lines * rec], np.uint8).reshape(lines, rec).T.tobytes() + p[lines * rec:]
            z = zlib.compress(raw)
            refs.append(m.block(b"DZ", [], kind + struct.pack("<BBIQQ", zip_type, 0, rec if zip_type else 0, len(p),
                                                              len(z)) + z))
    offsets = np.cumsum([0] + [len(p) for p in pieces[:-1]])
    dl = m.block(b"DL", [0, *refs], struct.pack("<B3xI", 0, len(refs)) + struct.pack(f"<{len(refs)}Q", *offsets))
    if layout.startswith("hl"):
        return m.block(b"HL", [dl], struct.pack("<HB5x", 1, 0))
    return dl


def build_unsorted(path: Path, n: int = 300, *, layout: str = "dt", seed: int = 1, n_error: int = 5,
                   unfinished: bool = False) -> Path:
    """Unsorted data group (record id 1 byte): CAN_DataFrame (id 1), its VLSD DataBytes (id 2, a VLSD
    channel group), CAN_ErrorFrame (id 3) — records interleaved in time order, as loggers write."""
    m = Mdf4(unfinished=unfinished)
    hd = m.block(b"HD", [0, 0, 0, 0, 0, 0], struct.pack("<QhhBBBxdd", 1_622_547_829_000_000_000, 120, 0, 2, 0, 0,
                                                        0.0, 0.0))
    frames = frames_for_build(n, seed)
    stream = bytearray()
    offset = 0
    err_at = set(np.linspace(0, n - 1, n_error).astype(int).tolist()) if n_error else set()
    for i, (t, fid, ext, bus, fd, payload) in enumerate(frames):
        stream += b"\x02" + struct.pack("<I", len(payload)) + payload
        stream += b"\x01" + _record(t, fid, ext, bus, fd, payload, struct.pack("<Q", offset))
        offset += 4 + len(payload)
        if i in err_at:
            stream += b"\x03" + struct.pack("<QBB", t + 1, bus, 7)
    vlsd_cg = m.cg(2, 0 if unfinished else n, 0x1, offset & 0xFFFFFFFF, 0, offset >> 32)
    first = _data_channels(m, vlsd_cg)
    data_cg = m.cg(1, 0 if unfinished else n, 0x2, REC, first)
    ekids = m.chain([m.cn("CAN_ErrorFrame.BusChannel", 0, 0, 8, 0, 8), m.cn("CAN_ErrorFrame.ErrorType", 0, 0, 9, 0, 8)])
    efirst = m.chain([m.time_cn(), m.cn("CAN_ErrorFrame", 0, 10, 8, 0, 16, comp=ekids)])
    err_cg = m.cg(3, 0 if unfinished else len(err_at), 0x2, 10, efirst)
    m.chain([data_cg, vlsd_cg, err_cg])
    dg = m.block(b"DG", [0, data_cg, 0, 0], struct.pack("<B7x", 1))
    m.link(hd, 0, dg)
    if unfinished:
        m.link(dg, 2, m.block(b"DT", [], bytes(stream), length=24))  # length not written yet (CANedge)
    else:
        m.link(dg, 2, _data_blocks(m, bytes(stream), layout, rec=1))
    return m.save(path)


def build_sorted(path: Path, n: int = 200, *, sd: str = "dt", fixed: bool = False, seed: int = 2) -> Path:
    """Sorted data group of CAN_DataFrame records, DataBytes VLSD in an SD block (plain, DL or DZ) or 64 fixed
    bytes."""
    m = Mdf4()
    hd = m.block(b"HD", [0, 0, 0, 0, 0, 0], struct.pack("<QhhBBBxdd", 1_700_000_000_123_456_789, 0, 0, 2, 0, 0,
                                                        0.0, 0.0))
    frames = frames_for_build(n, seed)
    recs, sdata = bytearray(), bytearray()
    for t, fid, ext, bus, fd, payload in frames:
        tail = payload.ljust(64, b"\0") if fixed else struct.pack("<Q", len(sdata))
        recs += _record(t, fid, ext, bus, fd, payload, tail)
        sdata += struct.pack("<I", len(payload)) + payload
    rec = REC - 8 + 64 if fixed else REC
    sd_at = 0 if fixed else _data_blocks(m, bytes(sdata), sd, kind=b"SD", rec=1)
    first = _data_channels(m, sd_at, fixed=fixed)
    cg = m.cg(0, n, 0x2, rec, first)
    dg = m.block(b"DG", [0, cg, 0, 0], struct.pack("<B7x", 0))
    m.link(hd, 0, dg)
    m.link(dg, 2, _data_blocks(m, bytes(recs), "dt", rec=rec))  # the records are the last block
    return m.save(path)


def python_can_mf4(path: Path, compression: int, n: int = 250, seed: int = 3) -> Path:
    """python-can's MF4Writer (asammdf): classic, CAN FD up to 64 bytes, extended ids, buses 0–2, error and
    remote frames."""
    import can

    rng = np.random.default_rng(seed)
    w = can.MF4Writer(str(path), compression_level=compression)
    for i in range(n):
        fd = i % 4 == 1
        length = int(rng.choice([12, 24, 48, 64, 5])) if fd else int(rng.integers(0, 9))
        ext = i % 3 == 0
        fid = int(rng.integers(0, 1 << (29 if ext else 11)))
        msg = can.Message(timestamp=1_700_000_000.0 + 0.013 * i, arbitration_id=fid, is_extended_id=ext, is_fd=fd,
                          dlc=length, channel=int(i % 3) + 1,  # BusChannel is 1-based
                          data=bytes(rng.integers(0, 256, length, dtype=np.uint8)),
                          is_error_frame=i % 17 == 5, is_remote_frame=i % 23 == 7 and not fd)
        w.on_message_received(msg)
    w.stop()
    return path


# ------------------------------------------------------------------------------------------------- equality


@needs_real
@pytest.mark.parametrize("path", REAL, ids=[p.name for p in REAL])
def test_real_canedge_files_equal_asammdf(path: Path):
    assert_same(path)
    assert_same(path, chunk_frames=777)  # chunked decoding joins to the same columns


@pytest.mark.parametrize("compression", [0, 1, 2], ids=["dt", "dz-deflate", "dz-transposed"])
def test_python_can_writer_layouts_equal_asammdf(tmp_path: Path, compression: int):
    p = python_can_mf4(tmp_path / f"pc{compression}.mf4", compression)
    assert_same(p)
    fr = read_log(p)
    assert fr.is_fd.any() and fr.dlc.max() == 64 and fr.is_extended.any() and set(fr.channel.tolist()) == {0, 1, 2}
    assert fr.n_error > 0 and fr.n_remote > 0


@pytest.mark.parametrize("layout", ["dt", "dl", "hl-deflate", "hl-transposed"])
def test_unsorted_vlsd_channel_group_equals_asammdf(tmp_path: Path, layout: str):
    p = build_unsorted(tmp_path / f"u_{layout}.mf4", layout=layout)
    assert_same(p)
    fr = read_log(p)
    frames = frames_for_build(300, 1)
    assert len(fr) == 300 and fr.n_error == 5
    assert [bytes(fr.data[i, :fr.dlc[i]]) for i in range(len(fr))] == [f[5] for f in frames]
    np.testing.assert_array_equal(fr.arbitration_id, [f[1] for f in frames])


@pytest.mark.parametrize("sd,fixed", [("dt", False), ("dl", False), ("hl-deflate", False), ("dt", True)])
def test_sorted_sd_and_fixed_bytes_equal_asammdf(tmp_path: Path, sd: str, fixed: bool):
    assert_same(build_sorted(tmp_path / f"s_{sd}_{fixed}.mf4", sd=sd, fixed=fixed))


@needs_real
def test_asammdf_concatenated_css_file_equals_asammdf(tmp_path: Path):
    """The benchmark's file shape: asammdf's concatenation of the CANedge log (sorted, written by asammdf)."""
    import datetime

    from asammdf import MDF

    src = CSS / "FCBF0606_00003482_00000001-60B621D9.MF4"
    parts = []
    for k in range(2):
        mm = MDF(str(src))
        mm.header.start_time = mm.header.start_time + datetime.timedelta(seconds=190 * k)
        parts.append(mm)
    out = tmp_path / "cat.mf4"
    MDF.concatenate(parts, sync=True).save(out, overwrite=True)
    assert_same(out)
    assert len(read_log(out)) == 2 * len(read_log(src))


def test_unfinalized_unsorted_file_counts_from_the_walk(tmp_path: Path):
    p = build_unsorted(tmp_path / "unfin.mf4", unfinished=True)
    assert_same(p)
    fr = read_log(p)
    assert len(fr) == 300 and fr.n_error == 5 and fr.notes[0] == _mf4.UNFINISHED_NOTE


def _walk_both(data: np.ndarray, rid_size: int, table: np.ndarray) -> None:
    ref = _mf4._walk_py(data, rid_size, table)
    for fast in (_mf4._walk(data, rid_size, table), _mf4._walk_jit(data, rid_size, table)):
        assert fast[2:] == ref[2:]
        np.testing.assert_array_equal(fast[0], ref[0])
        np.testing.assert_array_equal(fast[1], ref[1])


@needs_real
def test_vectorised_walk_equals_the_plain_loop_on_real_and_synthetic_streams(monkeypatch):
    """The walk (numpy skip table, periodic runs taken at once; compiled by numba for big data) finds the records
    the byte-by-byte loop of the standard finds: on both CANedge files (J1939: long runs), on irregular
    synthetic streams (every frame its own length), on streams cut anywhere and with garbage, across window
    borders."""
    monkeypatch.setattr(_mf4, "_WINDOW", 4096)  # many window borders
    for path in REAL:
        f = _mf4._open(path)
        lay = _mf4._layout(f)
        _at, rid_size, link, groups = lay.dgs[0]
        data = _mf4._stream(f, link, b"DT", "t", True).data
        table = _mf4._table(groups, rid_size, 0)
        _walk_both(data, rid_size, table)
        for cut in (len(data) - 1, len(data) // 2 + 3, 17):
            _walk_both(data[:cut], rid_size, table)
    rng = np.random.default_rng(4)
    table = np.array([-2, 23, -1, 10], np.int64)  # ids 1 fixed 23 bytes, 2 VLSD, 3 fixed 10 bytes
    for regular in (0.0, 0.9, 1.0):
        out = bytearray()
        for _i in range(3000):
            n = 8 if rng.random() < regular else int(rng.integers(0, 65))
            out += b"\x02" + struct.pack("<I", n) + bytes(n) + b"\x01" + bytes(23)
            if rng.random() < 0.01:
                out += b"\x03" + bytes(10)
        data = np.frombuffer(bytes(out), np.uint8)
        _walk_both(data, 1, table)
        bad = data.copy()
        bad[len(bad) // 2] = 7  # lands inside a record or on an id
        _walk_both(bad, 1, table)
        _walk_both(data[: len(data) - 5], 1, table)
    wide = np.frombuffer(b"".join(struct.pack("<H", 300) + bytes(5) for _ in range(500)), np.uint8)
    table2 = np.full(301, -2, np.int64)
    table2[300] = 5
    _walk_both(wide, 2, table2)


# ------------------------------------------------------------------------------------------ faults


def _fails(path: Path, match: str) -> str:
    with pytest.raises(TcalError) as exc:
        read_log(path)
    msg = str(exc.value)
    assert msg.startswith(str(path)) and "\n" not in msg and match in msg, msg
    return msg


def test_cut_finalized_file_names_the_first_missing_frame_and_keeps_the_prefix(tmp_path: Path):
    full_path = build_sorted(tmp_path / "full.mf4", n=200, sd="dt", fixed=True)
    full = read_log(full_path)
    raw = full_path.read_bytes()
    dt_at = raw.rindex(b"##DT")  # the records are the last block
    cut = tmp_path / "cut.mf4"
    cut.write_bytes(raw[: dt_at + 24 + 79 * 70 + 10])  # 70 whole records of 79 bytes and a bit
    msg = _fails(cut, "declares 200 records, only 70 are readable (frame 71)")
    assert f"file byte {dt_at}" in msg
    with pytest.raises(PartialDataError) as exc:
        read_log(cut, keep_going=True)
    part = exc.value.partial
    assert len(part) == 70
    for c in COLS:
        np.testing.assert_array_equal(getattr(part, c), getattr(full, c)[:70])


def test_cut_unfinalized_file_names_the_byte_of_the_cut_record(tmp_path: Path):
    p = build_unsorted(tmp_path / "u.mf4", unfinished=True)
    full = read_log(p)
    raw = p.read_bytes()
    p.write_bytes(raw[:-7])
    msg = _fails(p, "is cut")
    assert "truncated or corrupt: record" in msg and "at file byte" in msg
    with pytest.raises(PartialDataError) as exc:
        read_log(p, keep_going=True)
    part = exc.value.partial
    assert 0 < len(part) <= len(full) and any("is cut" in n for n in part.notes)
    np.testing.assert_array_equal(part.data, full.data[: len(part)])
    chunks = []
    with pytest.raises(PartialDataError):
        for c in iter_log_chunks(p, keep_going=True, chunk_frames=64):
            chunks.append(c)
    assert sum(len(c) for c in chunks) == len(part)


def _patch(path: Path, at: int, fmt: str, value) -> None:
    b = bytearray(path.read_bytes())
    struct.pack_into(fmt, b, at, value)
    path.write_bytes(bytes(b))


def test_malformed_structures_are_one_line_errors_naming_the_byte(tmp_path: Path):
    base = build_unsorted(tmp_path / "base.mf4", layout="hl-deflate")
    raw = base.read_bytes()
    p = tmp_path / "x.mf4"
    dg = raw.index(b"##DG")
    # a DG chain that loops onto itself
    p.write_bytes(raw)
    _patch(p, dg + 24, "<Q", dg)
    _fails(p, f"the DG chain loops back to file byte {dg}")
    # a link outside the file
    p.write_bytes(raw)
    _patch(p, dg + 24 + 8, "<Q", len(raw) + 800)
    _fails(p, f"link to file byte {len(raw) + 800}, outside the file")
    # a block that is not what the link promises
    p.write_bytes(raw)
    _patch(p, dg + 24 + 8, "<Q", dg)
    _fails(p, f"no ##CG block at file byte {dg} (found b'##DG')")
    # a length that runs past the end of the file
    p.write_bytes(raw)
    _patch(p, dg + 8, "<Q", 1 << 40)
    _fails(p, f"##DG block at file byte {dg}: length {1 << 40} runs past the end of the file")
    # an absurd link count
    p.write_bytes(raw)
    _patch(p, dg + 16, "<Q", 1 << 60)
    _fails(p, f"##DG block at file byte {dg}: {1 << 60} links do not fit in the file")
    # corrupt deflate data
    dz = raw.index(b"##DZ")
    b = bytearray(raw)
    b[dz + 24 + 24 + 5] ^= 0xFF
    p.write_bytes(bytes(b))
    _fails(p, f"DZ block at file byte {dz}")
    # an inflated size that deflate cannot give
    p.write_bytes(raw)
    _patch(p, dz + 24 + 8, "<Q", 1 << 50)
    _fails(p, "more than deflate can give")
    # an unknown record id
    p.write_bytes(raw)
    ub = build_unsorted(tmp_path / "u.mf4", layout="dt")
    b = bytearray(ub.read_bytes())
    dt = b.index(b"##DT")
    b[dt + 24] = 9
    p.write_bytes(bytes(b))
    _fails(p, f"corrupt: unknown record id 9 at file byte {dt + 24} (record 1 of data group 0)")
    # a VLSD offset pointing inside a value
    b = bytearray(ub.read_bytes())
    first_rec = dt + 24 + 1 + 4 + len(frames_for_build(300, 1)[0][5])
    struct.pack_into("<Q", b, first_rec + 1 + 15, 3)
    p.write_bytes(bytes(b))
    _fails(p, "record 1: VLSD data of channel 'CAN_DataFrame.DataBytes'")
    # MDF 3 and other unsupported things
    p.write_bytes(b"MDF     3.30    " + bytes(12) + struct.pack("<H", 330) + bytes(200))
    _fails(p, "MDF version 3.30 is not supported")
    p.write_bytes(raw)
    _patch(p, dz + 24 + 2, "<B", 2)
    _fails(p, "compression type 2 is not supported")


def test_a_fault_in_one_chunk_keeps_the_chunks_before_it(tmp_path: Path):
    ub = build_unsorted(tmp_path / "u.mf4", layout="dt", n_error=0)
    b = bytearray(ub.read_bytes())
    dt = b.index(b"##DT")
    frames = frames_for_build(300, 1)
    # record 201's DataBytes offset: walk the stream as written (VLSD record, then the data record)
    pos = dt + 24
    for t in frames[:200]:
        pos += 1 + 4 + len(t[5]) + 1 + REC
    pos += 1 + 4 + len(frames[200][5])
    struct.pack_into("<Q", b, pos + 1 + 15, 1 << 40)
    ub.write_bytes(bytes(b))
    _fails(ub, "record 201:")
    with pytest.raises(PartialDataError) as exc:
        read_log(ub, keep_going=True, chunk_frames=64)
    assert len(exc.value.partial) == 200


@needs_real
def test_reading_mf4_imports_neither_asammdf_nor_numba():
    import subprocess
    import sys

    code = ("import sys; from tcal.toolkit.io.readers import read_log; "
            f"assert len(read_log({str(REAL[0])!r})) > 0; "
            "print(sorted(m for m in ('asammdf', 'numba', 'can', 'cantools') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
