"""Vector BLF reader straight into numpy columns (no python-can Message objects, no per-object Python).

Layout (after python-can's can/io/blf.py, itself after Toby Lorenz' vector_blf):
file header "LOGG" (header_size bytes, usually 144) → top-level "LOBJ" objects; LOG_CONTAINER (type 10) objects
hold zlib-deflated (method 2) or stored (method 0) bytes which, joined, form a stream of inner "LOBJ" objects
(an object may straddle two containers). Each inner object has a 16-byte base header, then a v1 (16 bytes) or
v2 (24 bytes) header with the timestamp (flags 1 → 10 µs units, else 1 ns units), then the payload.

The inner stream is parsed a block (a few MB) at a time with numpy only: every "LOBJ" signature is found with
four aligned uint32 comparisons, the chain start + size → next start is checked for all of them at once, and
the fields are gathered as uint32 words. Only a block where the chain does not line up (a "LOBJ" inside a
payload, or corruption) is walked object by object in Python to find the true starts.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ..errors import PartialDataError, TcalError
from .frames import Frames

FILE_HEADER = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
OBJ_BASE = struct.Struct("<4sHHLL")
CONTAINER = struct.Struct("<H6xL4x")
LOG_CONTAINER = 10
CAN_MESSAGE, CAN_ERROR, CAN_ERROR_EXT, CAN_MESSAGE2, CAN_FD_MESSAGE, CAN_FD_MESSAGE_64, CAN_FD_ERROR_64 = (
    1, 2, 73, 86, 100, 101, 104)
_SIG = 0x4A424F4C  # b"LOBJ" read as little-endian uint32
_PAD = 256  # zero bytes appended to a block so that fixed-size gathers never leave it

# counters
C_ERROR, C_REMOTE, C_SHORT, C_OTHER, C_BADVER, C_DLC_CLIP = range(6)
N_COUNTERS = 6


class _Fault(Exception):
    """A problem in the file; the message names the byte offset."""


def systemtime_to_epoch(st: tuple[int, ...], tz: str | None) -> float | None:
    """Epoch seconds of a Windows SYSTEMTIME (year, month, weekday, day, h, m, s, ms) read in zone `tz` (UTC if None).

    None when the fields do not form a date (loggers write zeros when they have no clock).
    """
    year, month, _wd, day, hour, minute, second, ms = st
    if tz is None:
        tzinfo = UTC
    else:
        from zoneinfo import ZoneInfo

        tzinfo = ZoneInfo(tz)
    try:
        return datetime(year, month, day, hour, minute, second, ms * 1000, tzinfo=tzinfo).timestamp()
    except ValueError:
        return None


def frame_count_hint(path: Path) -> int | None:
    """Object count from the BLF file header, if it is plausible (used to preallocate `read_log`'s result)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(FILE_HEADER.size)
        h = FILE_HEADER.unpack(head)
    except (OSError, struct.error):
        return None
    if h[0] != b"LOGG":
        return None
    uncompressed, count = h[11], h[12]
    size = path.stat().st_size
    if count <= 0 or count * 32 > uncompressed + 4096 or uncompressed > size * 1100:
        return None
    return int(count)


def _counter_notes(cnt: np.ndarray) -> list[str]:
    notes = []
    if cnt[C_SHORT]:
        notes.append(f"{int(cnt[C_SHORT])} CAN FD frame(s) store fewer data bytes than their valid-length field "
                     "(TSMaster BLF); kept the stored bytes and set dlc to that count")
    if cnt[C_DLC_CLIP]:
        notes.append(f"{int(cnt[C_DLC_CLIP])} frame(s) with a DLC above the frame's maximum; dlc clipped")
    if cnt[C_OTHER]:
        notes.append(f"{int(cnt[C_OTHER])} non-CAN object(s) skipped (markers, LIN, Ethernet, statistics …)")
    if cnt[C_BADVER]:
        notes.append(f"{int(cnt[C_BADVER])} CAN object(s) with an unknown object-header version skipped")
    return notes


def _inflate(method: int, payload: bytes, offset: int, complete: bool) -> tuple[bytes, str | None]:
    """Decompressed bytes of one log container (and a fault message if it is cut short or corrupt)."""
    if method == 0:
        return payload, None if complete else f"truncated: log container at file byte {offset}"
    if method != 2:
        return b"", f"unknown compression method {method} in log container at file byte {offset}"
    z = zlib.decompressobj()
    try:
        raw = z.decompress(payload)
    except zlib.error as exc:
        return b"", f"corrupt zlib data in log container at file byte {offset}: {exc}"
    if not complete or not z.eof:
        return raw, f"truncated: log container at file byte {offset} is cut short"
    return raw, None


def _containers(fh, size: int, offset: int) -> Iterator[tuple[int, int, bytes, bool] | str]:
    """Top-level objects: yield (offset, method, payload, complete) per log container, or a fault message."""
    while True:
        if offset + 16 > size:
            if offset < size:
                rest = fh.read()
                if rest.strip(b"\x00"):
                    yield f"truncated: {size - offset} stray byte(s) at file byte {offset}"
            return
        base = fh.read(16)
        sig, _hs, _hv, obj_size, obj_type = OBJ_BASE.unpack(base)
        if sig != b"LOBJ":
            if not base.strip(b"\x00") and not fh.read().strip(b"\x00"):
                return  # zero padding at the end of the file
            yield f"no LOBJ object signature at file byte {offset}"
            return
        if obj_size < 16:
            yield f"object at file byte {offset} declares size {obj_size}"
            return
        body = fh.read(obj_size - 16)
        complete = len(body) == obj_size - 16
        if obj_type == LOG_CONTAINER:
            if len(body) < CONTAINER.size:
                yield f"truncated: log container at file byte {offset} ends after {len(body) + 16} bytes"
                return
            method, _usize = CONTAINER.unpack_from(body)
            yield offset, method, body[CONTAINER.size:], complete
        if not complete:
            if obj_type != LOG_CONTAINER:
                yield f"truncated: object at file byte {offset} declares {obj_size} bytes, file ends at {size}"
            return
        offset += obj_size + obj_size % 4
        if obj_size % 4:
            fh.read(obj_size % 4)


def find_signatures(data: bytes, n: int) -> np.ndarray:
    """Sorted byte positions p < n - 3 where data[p:p+4] == b"LOBJ"."""
    out = []
    for k in range(4):
        cnt = (n - k) // 4
        if cnt <= 0:
            continue
        idx = np.flatnonzero(np.frombuffer(data, "<u4", count=cnt, offset=k) == _SIG)
        if idx.size:
            out.append(idx * 4 + k)
    if not out:
        return np.zeros(0, np.int64)
    return out[0] if len(out) == 1 else np.sort(np.concatenate(out))


class _Words:
    """uint32 gathers at byte positions of a padded block (one view per 4-byte alignment)."""

    def __init__(self, data: bytes) -> None:
        n = len(data)
        self.views = [np.frombuffer(data, "<u4", count=(n - k) // 4, offset=k) for k in range(4)]

    def at(self, pos: np.ndarray, align: np.ndarray | int) -> np.ndarray:
        """Little-endian uint32 at each byte position (`align` = pos & 3, an int when all agree)."""
        if isinstance(align, int):
            return self.views[align][pos >> 2]
        out = np.empty(pos.shape, np.uint32)
        if align.ndim < pos.ndim:  # one alignment per row of a 2-D gather
            align = np.broadcast_to(align.reshape(align.shape + (1,) * (pos.ndim - align.ndim)), pos.shape)
        for k in range(4):
            m = align == k
            if m.any():
                out[m] = self.views[k][pos[m] >> 2]
        return out


def _walk(data: bytes, start: int, n: int) -> tuple[np.ndarray, int, str | None]:
    """Object start positions of the complete objects in data[start:n].

    Returns (starts, stop, problem): `stop` is where the unparsed rest begins (an incomplete object or the
    fault); `problem` is None, or a message for a missing signature / impossible size at `stop`.
    """
    c = find_signatures(data, n)
    c = c[c >= start]
    if c.size and c[0] - start <= 3:
        w = _Words(data)
        size = w.at(c + 8, c & 3).astype(np.int64)
        nxt = c + size
        gap = c[1:] - nxt[:-1]
        if (size >= 16).all() and ((gap >= 0) & (gap <= 3)).all():
            complete = nxt <= n
            k = int(np.argmin(complete)) if not complete.all() else c.size
            if k == c.size:  # every object complete: what follows the last one?
                last = int(nxt[-1])
                if n - last >= 8 and data.find(b"LOBJ", last, last + 8) < 0 and data[last:n].strip(b"\0"):
                    return c, last, f"no LOBJ object signature at byte {last}"
                return c, last, None
            return c[:k], int(c[k]), None
    return _walk_slow(data, start, n)


def _walk_slow(data: bytes, start: int, n: int) -> tuple[np.ndarray, int, str | None]:
    """Object by object (used only where the vectorised chain check fails)."""
    out = []
    pos = start
    find = data.find
    unpack = struct.Struct("<L").unpack_from
    while True:
        q = find(b"LOBJ", pos, min(pos + 7, n))
        if q < 0:
            if pos + 8 > n or not data[pos:n].strip(b"\0"):
                return np.array(out, np.int64), pos, None
            return np.array(out, np.int64), pos, f"no LOBJ object signature at byte {pos}"
        if q + 16 > n:
            return np.array(out, np.int64), q, None
        size = unpack(data, q + 8)[0]
        if size < 16:
            return np.array(out, np.int64), q, f"object at byte {q} declares size {size}"
        if q + size > n:
            return np.array(out, np.int64), q, None
        out.append(q)
        pos = q + size


def parse_block(data: bytes, starts: np.ndarray, cnt: np.ndarray) -> tuple[dict[str, np.ndarray], str | None]:
    """Data-frame columns of the objects at `starts` (all complete; data is padded).

    Error / remote / unknown objects update `cnt`. Returns (columns, problem) where problem names an object
    too short for its type (the columns then hold the frames before it).
    """
    w = _Words(data)
    al = starts & 3
    align = int(al[0]) if al.size and (al == al[0]).all() else al
    u = lambda off: w.at(starts + off, align)  # noqa: E731
    hv = u(4)
    header_size = (hv & 0xFFFF).astype(np.int64)
    version = hv >> 16
    size = u(8).astype(np.int64)
    typ = u(12)
    is_can = np.isin(typ, (CAN_MESSAGE, CAN_MESSAGE2, CAN_FD_MESSAGE, CAN_FD_MESSAGE_64))
    is_err = np.isin(typ, (CAN_ERROR, CAN_ERROR_EXT, CAN_FD_ERROR_64))
    good_ver = (version == 1) | (version == 2)
    cnt[C_BADVER] += int(((is_can | is_err) & ~good_ver).sum())
    cnt[C_ERROR] += int((is_err & good_ver).sum())
    cnt[C_OTHER] += int((~is_can & ~is_err).sum())
    sel = np.flatnonzero(is_can & good_ver)
    pos = starts[sel]
    a = al[sel] if not isinstance(align, int) else align
    g = lambda off: w.at(pos + off, a)  # noqa: E731
    t = sel.size
    q = pos + np.where(version[sel] == 1, 32, 40)
    ty = typ[sel]
    end = pos + size[sel]
    need = np.select([ty == CAN_FD_MESSAGE, ty == CAN_FD_MESSAGE_64], [84, 40], 16)
    short = np.flatnonzero(q + need > end)
    problem = None
    if short.size:
        i = int(short[0])
        problem = f"object at byte {int(pos[i])} (type {int(ty[i])}, size {int(size[sel][i])}) is too short"
        keep = slice(0, i)
        sel, pos, q, ty, end = sel[keep], pos[keep], q[keep], ty[keep], end[keep]
        a = a if isinstance(a, int) else a[keep]
        t = sel.size

    def f(k: int) -> np.ndarray:  # uint32 at payload offset k
        return w.at(q + k, a) if t else np.zeros(0, np.uint32)

    ts_lo = g(24).astype(np.uint64) if t else np.zeros(0, np.uint64)
    ts = ts_lo | (g(28).astype(np.uint64) << np.uint64(32)) if t else ts_lo
    tflag = g(16) if t else np.zeros(0, np.uint32)
    time = np.where(tflag == 1, ts / 1e5, ts / 1e9)
    w0 = f(0)
    can_id = f(4)
    classic = (ty == CAN_MESSAGE) | (ty == CAN_MESSAGE2)
    if t and classic.all():  # the common case, without masks
        return _classic_columns(time, w0, can_id, f(8), f(12), cnt), problem
    fd100 = ty == CAN_FD_MESSAGE
    fd101 = ty == CAN_FD_MESSAGE_64
    # channel: u16 for CAN_MESSAGE(2) / CAN_FD_MESSAGE, u8 for CAN_FD_MESSAGE_64
    channel = np.where(fd101, w0 & 0xFF, w0 & 0xFFFF).astype(np.int32) - 1
    remote = np.zeros(t, bool)
    dlc = np.zeros(t, np.int64)
    is_fd = np.zeros(t, bool)
    flags8 = (w0 >> 16) & 0xFF
    remote[classic | fd100] = (flags8[classic | fd100] & 0x80) != 0
    dlc[classic] = (w0[classic] >> 24).astype(np.int64)
    clip = classic & (dlc > 8)
    if fd100.any():
        w3 = f(12)
        dlc[fd100] = ((w3[fd100] >> 16) & 0xFF).astype(np.int64)
        is_fd[fd100] = ((w3[fd100] >> 8) & 1) != 0
        clip |= fd100 & (dlc > 64)
    if fd101.any():
        i101 = np.flatnonzero(fd101)
        fl = f(12)[i101]
        remote[i101] = (fl & 0x10) != 0
        is_fd[i101] = (fl & 0x1000) != 0
        valid = ((w0[i101] >> 16) & 0xFF).astype(np.int64)
        ext_off = (f(32)[i101] >> 24).astype(np.int64)
        hs = header_size[sel][i101]
        stored = np.maximum(np.where(ext_off != 0, ext_off, (end - pos)[i101]) - hs - 40, 0)
        short_fd = valid > stored
        cnt[C_SHORT] += int((short_fd & ~remote[i101]).sum())
        dlc[i101] = np.minimum(valid, stored)
        clip[i101] = dlc[i101] > 64
    cnt[C_DLC_CLIP] += int((clip & ~remote).sum())
    dlc = np.minimum(dlc, np.where(classic, 8, 64))
    cnt[C_REMOTE] += int(remote.sum())
    keep = ~remote
    wide = bool((is_fd & keep).any() or (dlc[keep] > 8).any())
    width = 64 if wide else 8
    nk = int(keep.sum())
    data_out = np.zeros((t, width // 4), np.uint32)
    data_out[classic, 0] = f(8)[classic]
    data_out[classic, 1] = f(12)[classic]
    if wide:
        words = 4 * np.arange(16)
        for mask, off in ((fd100, 20), (fd101, 40)):
            if mask.any():
                i = np.flatnonzero(mask)
                data_out[i] = w.at((q[i] + off)[:, None] + words, a if isinstance(a, int) else a[i])
    data_bytes = data_out.view(np.uint8)
    if fd100.any() or fd101.any():
        data_bytes[np.arange(width)[None, :] >= dlc[:, None]] = 0  # bytes past the valid length are not data
    cols = {
        "time": time[keep], "channel": channel[keep].astype(np.int16), "id": (can_id[keep] & 0x1FFFFFFF),
        "ext": (can_id[keep] & 0x80000000) != 0, "dlc": dlc[keep].astype(np.uint8),
        "data": np.ascontiguousarray(data_bytes[keep]) if nk != t else data_bytes, "fd": is_fd[keep],
    }
    return cols, problem


def _drop_remote(cols: dict[str, np.ndarray], remote: np.ndarray, clip: np.ndarray, cnt: np.ndarray
                 ) -> dict[str, np.ndarray]:
    """Count the remote frames and the kept frames' DLC clips in `cnt`; the columns without the remote frames."""
    cnt[C_REMOTE] += int(remote.sum())
    cnt[C_DLC_CLIP] += int((clip & ~remote).sum())
    return {k: v[~remote] for k, v in cols.items()} if remote.any() else cols


def _classic_columns(time: np.ndarray, w0: np.ndarray, can_id: np.ndarray, d0: np.ndarray, d1: np.ndarray,
                     cnt: np.ndarray) -> dict[str, np.ndarray]:
    """Columns when every object is a CAN_MESSAGE / CAN_MESSAGE2: u16 channel, u8 flags, u8 dlc, u32 id, 8 bytes."""
    remote = (w0 & 0x800000) != 0
    dlc = (w0 >> 24).astype(np.uint8)
    clip = dlc > 8
    data = np.empty((len(time), 2), np.uint32)
    data[:, 0] = d0
    data[:, 1] = d1
    cols = {"time": time, "channel": (w0 & 0xFFFF).astype(np.int16) - np.int16(1), "id": can_id & 0x1FFFFFFF,
            "ext": (can_id & 0x80000000) != 0, "dlc": np.minimum(dlc, 8), "data": data.view(np.uint8),
            "fd": np.zeros(len(time), bool)}
    return _drop_remote(cols, remote, clip, cnt)


_MIN_RUN = 256


def _run_dtype(kind: str, version: int) -> np.dtype:
    """Record layout of one CAN_MESSAGE(2) ("classic") or CAN_FD_MESSAGE ("fd") object with header v1/v2."""
    q = 32 if version == 1 else 40
    names = ["sig", "hv", "size", "type", "tflags", "ts", "ch", "fl", "dlc", "id"]
    formats = ["<u4", "<u4", "<u4", "<u4", "<u4", "<u8", "<u2", "u1", "u1", "<u4"]
    offsets = [0, 4, 8, 12, 16, 24, q, q + 2, q + 3, q + 4]
    if kind == "classic":
        names, formats, offsets = names + ["data"], formats + [("u1", 8)], offsets + [q + 8]
        itemsize = q + 16
    else:
        names += ["fdfl", "valid", "data"]
        formats += ["u1", "u1", ("u1", 64)]
        offsets += [q + 13, q + 14, q + 20]
        itemsize = q + 84
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": itemsize})


_RUN_DTYPES = {(k, v): _run_dtype(k, v) for k in ("classic", "fd") for v in (1, 2)}


def regular_run(data: bytes, start: int, n: int, cnt: np.ndarray) -> tuple[dict[str, np.ndarray] | None, int]:
    """Fast path: CAN_MESSAGE / CAN_MESSAGE2 (or CAN_FD_MESSAGE) objects of equal size and header version that
    follow each other at a fixed stride from `start`, read through one strided structured view (no gathers).

    Returns (columns, next position) — (None, start) when no run of at least _MIN_RUN objects starts there.
    """
    c0 = data.find(b"LOBJ", start, start + 4)
    if c0 < 0 or c0 + 16 > n:
        return None, start
    hv, size, typ = struct.unpack_from("<LLL", data, c0 + 4)
    version = hv >> 16
    kind = "classic" if typ in (CAN_MESSAGE, CAN_MESSAGE2) else "fd" if typ == CAN_FD_MESSAGE else None
    if kind is None or version not in (1, 2) or size < _RUN_DTYPES[kind, version].itemsize:
        return None, start
    c1 = data.find(b"LOBJ", c0 + size, c0 + size + 4)
    if c1 < 0:
        return None, start
    stride = c1 - c0
    count = (n - c0 - size) // stride + 1  # objects that end inside the block
    if count < _MIN_RUN:
        return None, start
    rec = np.ndarray((count,), _RUN_DTYPES[kind, version], buffer=data, offset=c0, strides=(stride,))

    def run_length(r: np.ndarray) -> int:
        ok = (r["sig"] == _SIG) & (r["size"] == size) & (r["hv"] == hv)
        ok &= ((r["type"] == CAN_MESSAGE) | (r["type"] == CAN_MESSAGE2)) if kind == "classic" else (
            r["type"] == CAN_FD_MESSAGE)
        return len(r) if ok.all() else int(np.argmin(ok))

    if run_length(rec[:_MIN_RUN]) < _MIN_RUN:  # cheap refusal before checking the whole block
        return None, start
    k = run_length(rec)
    rec = rec[:k]
    ts = rec["ts"]
    tflags = rec["tflags"]
    if (tflags == tflags[0]).all():
        time = ts / (1e5 if tflags[0] == 1 else 1e9)
    else:
        time = np.where(tflags == 1, ts / 1e5, ts / 1e9)
    can_id = rec["id"]
    remote = (rec["fl"] & 0x80) != 0
    if kind == "classic":
        dlc = rec["dlc"]
        clip = dlc > 8
        dlc = np.minimum(dlc, 8)
        frame_data = np.ascontiguousarray(rec["data"])
        is_fd = np.zeros(k, bool)
    else:
        dlc = rec["valid"]
        clip = dlc > 64
        dlc = np.minimum(dlc, 64)
        is_fd = (rec["fdfl"] & 1) != 0
        frame_data = np.array(rec["data"])
        frame_data[np.arange(64)[None, :] >= dlc[:, None]] = 0  # bytes past the valid length are not data
        if not (is_fd & ~remote).any() and not (dlc[~remote] > 8).any():
            frame_data = np.ascontiguousarray(frame_data[:, :8])  # classic frames in FD objects
    cols = {"time": time, "channel": rec["ch"].astype(np.int16) - np.int16(1), "id": can_id & 0x1FFFFFFF,
            "ext": (can_id & 0x80000000) != 0, "dlc": dlc, "data": frame_data, "fd": is_fd}
    return _drop_remote(cols, remote, clip, cnt), c0 + k * stride


class _Assembler:
    """Collects block columns and cuts chunks of exactly `chunk_frames` rows."""

    KEYS = ("time", "channel", "id", "ext", "dlc", "data", "fd")

    def __init__(self, chunk_frames: int) -> None:
        self.chunk_frames = chunk_frames
        self.parts: list[dict[str, np.ndarray]] = []
        self.n = 0

    def add(self, cols: dict[str, np.ndarray]) -> None:
        if len(cols["time"]):
            self.parts.append(cols)
            self.n += len(cols["time"])

    def take(self, k: int) -> dict[str, np.ndarray]:
        """The first k rows (k <= self.n) as one set of columns."""
        got: list[dict[str, np.ndarray]] = []
        left = k
        while left:
            p = self.parts[0]
            m = len(p["time"])
            if m <= left:
                got.append(self.parts.pop(0))
                left -= m
            else:
                got.append({key: v[:left] for key, v in p.items()})
                self.parts[0] = {key: v[left:] for key, v in p.items()}
                left = 0
        self.n -= k
        if not got:
            return {"time": np.zeros(0), "channel": np.zeros(0, np.int16), "id": np.zeros(0, np.uint32),
                    "ext": np.zeros(0, bool), "dlc": np.zeros(0, np.uint8), "data": np.zeros((0, 8), np.uint8),
                    "fd": np.zeros(0, bool)}
        wide = max(g["data"].shape[1] for g in got)
        out = {key: np.concatenate([g[key] for g in got]) for key in self.KEYS if key != "data"}
        out["data"] = np.concatenate([np.pad(g["data"], ((0, 0), (0, wide - g["data"].shape[1]))) for g in got])
        return out


def _frames(cols: dict[str, np.ndarray], start: float | None, src: str, cnt: np.ndarray, notes: list[str]) -> Frames:
    t = cols["time"] + start if start is not None else cols["time"]
    return Frames(t, cols["channel"], cols["id"], cols["ext"], cols["dlc"], cols["data"], cols["fd"],
                  int(cnt[C_ERROR]), int(cnt[C_REMOTE]), start, src, notes + _counter_notes(cnt))


def iter_blf(path: Path, *, tz: str | None, keep_going: bool, chunk_frames: int) -> Iterator[Frames]:
    """Yield `Frames` chunks of a BLF file (see readers.iter_log_chunks for the contract)."""
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    src = str(path)
    size = path.stat().st_size
    with open(path, "rb") as fh, ThreadPoolExecutor(2) as pool:
        head = fh.read(FILE_HEADER.size)
        if not b"LOGG".startswith(head[:4]) or (len(head) >= 4 and head[:4] != b"LOGG"):
            raise TcalError("not a BLF file (no LOGG signature at byte 0)", path=path)
        if len(head) < FILE_HEADER.size:
            msg = f"truncated at file byte {len(head)}: inside the BLF file header"
            raise (PartialDataError(msg, path=path) if keep_going else TcalError(msg, path=path))
        h = FILE_HEADER.unpack(head)
        header_size, file_size = h[1], h[10]
        if header_size < FILE_HEADER.size:
            raise TcalError(f"bad BLF header size {header_size}", path=path, where="byte 4")
        if header_size > size:
            msg = f"truncated at file byte {size}: inside the {header_size}-byte BLF file header"
            raise (PartialDataError(msg, path=path) if keep_going else TcalError(msg, path=path))
        start = systemtime_to_epoch(h[14:22], tz)
        notes: list[str] = []
        if start is not None and tz is None:
            notes.append("BLF start time read as UTC (if it was local, set the logger clock's IANA zone with --tz)")
        elif start is None:
            notes.append("BLF header has no start date: times are seconds from the logger's start")
        fh.seek(header_size)

        asm = _Assembler(chunk_frames)
        cnt = np.zeros(N_COUNTERS, np.int64)
        yielded = 0
        fault: str | None = None
        tail = b""
        pending_raw: list[bytes] = []
        pending_len = 0
        container_at = header_size

        def parse(final: bool) -> Iterator[Frames]:
            """Parse tail + pending containers; keep the incomplete rest in `tail`; yield full chunks."""
            nonlocal tail, pending_raw, pending_len, yielded, notes, cnt
            data = b"".join([tail, *pending_raw])
            n = len(data)
            pending_raw, pending_len = [], 0
            padded = data + bytes(_PAD)
            at = 0
            window = 4096
            problem = None
            # strided runs of classic frames where they exist; the general walk over a window (doubling while
            # no run starts) for whatever breaks a run
            while True:
                cols, at2 = regular_run(padded, at, n, cnt)
                if cols is not None:
                    asm.add(cols)
                    at, window = at2, 4096
                    continue
                end = min(n, at + window)
                starts, stop, problem = _walk(padded, at, end)
                if stop == at and end < n and problem is None:  # an object larger than the window
                    end = n
                    starts, stop, problem = _walk(padded, at, end)
                if starts.size:
                    cols, short = parse_block(padded, starts, cnt)
                    asm.add(cols)
                    problem = problem if short is None else short
                at = stop
                if problem is not None or end == n:
                    break
                window *= 2
            tail = data[at:]
            while asm.n >= chunk_frames:
                yield _frames(asm.take(chunk_frames), start, src, cnt, notes)
                notes = []
                cnt = np.zeros(N_COUNTERS, np.int64)
                yielded += chunk_frames
            if problem is not None:
                raise _Fault(f"{problem} of the uncompressed stream (log container at file byte {container_at}, "
                             f"after {yielded + asm.n} frames)")

        try:
            pending: deque = deque()
            items = _containers(fh, size, header_size)
            exhausted = False
            while True:
                # keep a few containers inflating in the pool while the current block is parsed
                while not exhausted and len(pending) < 6:
                    item = next(items, None)
                    if item is None:
                        exhausted = True
                    elif isinstance(item, str):
                        pending.append(item)
                        exhausted = True
                    else:
                        pending.append((item[0], pool.submit(_inflate, item[1], item[2], item[0], item[3])))
                if not pending:
                    break
                item = pending.popleft()
                if isinstance(item, str):
                    fault = item
                    break
                raw, problem = item[1].result()
                if not pending_raw:
                    container_at = item[0]
                pending_raw.append(raw)
                pending_len += len(raw)
                if problem:
                    yield from parse(True)
                    fault = problem
                    break
                if pending_len >= 4 << 20:
                    yield from parse(False)
            if pending_raw or tail:
                yield from parse(True)
            if fault is None and tail.strip(b"\0"):
                fault = f"truncated: the last object of the log-container stream is incomplete ({len(tail)} bytes)"
            if fault is None and file_size and size < file_size:
                fault = f"truncated at file byte {size}: the header says the file has {file_size} bytes"
        except _Fault as exc:
            fault = str(exc)
        if fault is not None and not keep_going:
            raise TcalError(fault, path=path)
        if asm.n or yielded == 0 or cnt.any():
            yield _frames(asm.take(asm.n), start, src, cnt, notes)
        if fault is not None:
            raise PartialDataError(fault, path=path)
