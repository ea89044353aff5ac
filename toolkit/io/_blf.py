"""Vector BLF reader straight into numpy columns (no python-can Message objects).

Layout (after python-can's can/io/blf.py, itself after Toby Lorenz' vector_blf):
file header "LOGG" (header_size bytes, usually 144) → top-level "LOBJ" objects; LOG_CONTAINER (type 10) objects
hold zlib-deflated (method 2) or stored (method 0) bytes which, joined, form a stream of inner "LOBJ" objects
(an object may straddle two containers). Each inner object has a 16-byte base header, then a v1 (16 bytes) or
v2 (24 bytes) header with the timestamp (flags 1 → 10 µs units, 2 → 1 ns units), then the payload.

The inner stream is walked by one compiled loop (numba, if importable; the same Python code otherwise).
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

# counters filled by the scanner
C_ERROR, C_REMOTE, C_SHORT, C_OTHER, C_BADVER, C_DLC_CLIP = range(6)
N_COUNTERS = 6
# scanner status
ST_NEED_MORE, ST_FULL, ST_BAD_SIGNATURE, ST_NEED_WIDE = 0, 1, 2, 3

_DLC2LEN = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], np.int64)


def _u16(b, p):
    return np.int64(b[p]) | (np.int64(b[p + 1]) << 8)


def _u32(b, p):
    return (np.int64(b[p]) | (np.int64(b[p + 1]) << 8) | (np.int64(b[p + 2]) << 16)
            | (np.int64(b[p + 3]) << 24))


def _scan(buf, pos, end, n, t_out, ch_out, id_out, ext_out, dlc_out, data_out, fd_out, cnt, dlc2len):
    """Walk inner objects of buf[pos:end]; write data frames from row n on.

    Returns (status, pos, n): status 0 → the object at pos is incomplete (needs more bytes), 1 → the output
    arrays are full, 2 → no "LOBJ" signature found at pos (corrupt), 3 → a CAN FD frame at pos needs
    64-byte data rows (data_out is 8 wide).
    """
    cap = t_out.shape[0]
    while True:
        # objects are padded to 4 bytes: find the signature within the next 4 positions (as python-can does)
        found = -1
        for k in range(4):
            q = pos + k
            if q + 4 > end:
                break
            if buf[q] == 76 and buf[q + 1] == 79 and buf[q + 2] == 66 and buf[q + 3] == 74:  # "LOBJ"
                found = q
                break
        if found < 0:
            if pos + 8 > end:
                return 0, pos, n
            return 2, pos, n
        if found + 16 > end:
            return 0, pos, n
        p = found
        header_size = _u16(buf, p + 4)
        header_version = _u16(buf, p + 6)
        obj_size = _u32(buf, p + 8)
        obj_type = _u32(buf, p + 12)
        if obj_size < 16:
            return 2, p, n
        nxt = p + obj_size
        if nxt > end:
            return 0, pos, n
        if obj_type == 1 or obj_type == 86 or obj_type == 100 or obj_type == 101 or obj_type == 73:
            if header_version == 1:
                hs = 32
            elif header_version == 2:
                hs = 40
            else:
                cnt[4] += 1
                pos = nxt
                continue
            if n >= cap:
                return 1, p, n
            tflags = _u32(buf, p + 16)
            ts = np.uint64(0)
            for k in range(8):
                ts |= np.uint64(buf[p + 24 + k]) << np.uint64(8 * k)
            if tflags == 1:
                t = np.float64(ts) / 1e5
            else:
                t = np.float64(ts) / 1e9
            q = p + hs
            if obj_type == 1 or obj_type == 86:
                if q + 16 > nxt:
                    return 2, p, n
                flags = buf[q + 2]
                if flags & 0x80:
                    cnt[1] += 1
                    pos = nxt
                    continue
                dlc = np.int64(buf[q + 3])
                if dlc > 8:
                    cnt[5] += 1
                    dlc = 8
                for k in range(8):
                    data_out[n, k] = buf[q + 8 + k]
                ch = _u16(buf, q)
                fd = False
            elif obj_type == 100:
                if q + 84 > nxt:
                    return 2, p, n
                flags = buf[q + 2]
                fd_flags = buf[q + 13]
                if flags & 0x80:
                    cnt[1] += 1
                    pos = nxt
                    continue
                if data_out.shape[1] < 64:
                    return 3, p, n
                dlc = np.int64(buf[q + 14])
                if dlc > 64:
                    cnt[5] += 1
                    dlc = 64
                for k in range(64):
                    data_out[n, k] = buf[q + 20 + k]
                ch = _u16(buf, q)
                fd = (fd_flags & 1) != 0
            elif obj_type == 101:
                if q + 40 > nxt:
                    return 2, p, n
                fd_flags = _u32(buf, q + 12)
                if fd_flags & 0x10:
                    cnt[1] += 1
                    pos = nxt
                    continue
                if data_out.shape[1] < 64:
                    return 3, p, n
                valid = np.int64(buf[q + 2])
                ext_off = np.int64(buf[q + 35])
                lim = ext_off if ext_off != 0 else obj_size
                stored = lim - header_size - 40
                if stored < 0:
                    stored = 0
                dlc = valid
                if dlc > stored:
                    dlc = stored
                    cnt[2] += 1
                if dlc > 64:
                    cnt[5] += 1
                    dlc = 64
                for k in range(dlc):
                    data_out[n, k] = buf[q + 40 + k]
                ch = np.int64(buf[q])
                fd = (fd_flags & 0x1000) != 0
            else:  # 73 CAN_ERROR_EXT
                cnt[0] += 1
                pos = nxt
                continue
            can_id = _u32(buf, q + 4)
            t_out[n] = t
            ch_out[n] = ch - 1
            id_out[n] = can_id & 0x1FFFFFFF
            ext_out[n] = (can_id & 0x80000000) != 0
            dlc_out[n] = dlc
            fd_out[n] = fd
            n += 1
        elif obj_type == 2 or obj_type == 104:  # CAN_ERROR, CAN_FD_ERROR_64
            cnt[0] += 1
        else:
            cnt[3] += 1
        pos = nxt


try:  # pragma: no cover - exercised implicitly
    import numba as _nb

    _u16 = _nb.njit(cache=True, inline="always")(_u16)
    _u32 = _nb.njit(cache=True, inline="always")(_u32)
    _scan = _nb.njit(cache=True, nogil=True)(_scan)
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False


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


class _Out:
    """Growable output columns of one chunk; data rows are 8 wide until a CAN FD frame asks for 64."""

    def __init__(self, cap: int, width: int = 8) -> None:
        self.cap = cap
        self.n = 0
        self.t = np.empty(cap)
        self.ch = np.empty(cap, np.int16)
        self.id = np.empty(cap, np.uint32)
        self.ext = np.empty(cap, np.bool_)
        self.dlc = np.empty(cap, np.uint8)
        self.data = np.zeros((cap, width), np.uint8)  # rows are written once; unwritten bytes stay 0
        self.fd = np.empty(cap, np.bool_)
        self.cnt = np.zeros(N_COUNTERS, np.int64)

    def grow(self, cap: int, width: int | None = None) -> None:
        for name in ("t", "ch", "id", "ext", "dlc", "fd", "data"):
            old = getattr(self, name)
            shape = (cap,) + old.shape[1:]
            if name == "data" and width is not None:
                shape = (cap, width)
            new = np.zeros(shape, old.dtype)
            if name == "data":
                new[: self.n, : old.shape[1]] = old[: self.n]
            else:
                new[: self.n] = old[: self.n]
            setattr(self, name, new)
        self.cap = cap

    def frames(self, source: str, start: float | None, notes: list[str]) -> Frames:
        k = self.n
        cols = [self.t, self.ch, self.id, self.ext, self.dlc, self.data, self.fd]
        cols = [c if k == self.cap else c[:k].copy() for c in cols]
        if start is not None:
            cols[0] += start
        c = self.cnt
        return Frames(*cols, int(c[C_ERROR]), int(c[C_REMOTE]), start, source, notes)


def _counter_notes(cnt: np.ndarray) -> list[str]:
    notes = []
    if cnt[C_SHORT]:
        notes.append(f"{int(cnt[C_SHORT])} CAN FD frame(s) store fewer data bytes than their valid-length field "
                     "(TSMaster BLF); kept the stored bytes and set dlc to that count")
    if cnt[C_DLC_CLIP]:
        notes.append(f"{int(cnt[C_DLC_CLIP])} frame(s) with a DLC above the frame's maximum; dlc clipped")
    if cnt[C_BADVER]:
        notes.append(f"{int(cnt[C_BADVER])} CAN object(s) with an unknown object-header version skipped")
    return notes


class _Fault(Exception):
    """A problem in the file; the message names the byte offset."""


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
            notes.append("BLF start time read as UTC (pass tz= the logger clock's IANA zone if it was local)")
        fh.seek(header_size)

        out = _Out(min(chunk_frames, 65536))
        yielded = 0
        fault: str | None = None
        tail = b""
        container_at = header_size

        def scan(data: bytes) -> Iterator[Frames]:
            """Parse the complete objects of `data`; keep the incomplete rest in `tail`."""
            nonlocal out, tail, yielded, notes
            buf = np.frombuffer(data, np.uint8)
            pos = 0
            while True:
                status, pos, out.n = _scan(buf, pos, buf.shape[0], out.n, out.t, out.ch, out.id, out.ext, out.dlc,
                                           out.data, out.fd, out.cnt, _DLC2LEN)
                if status == ST_NEED_WIDE:
                    out.grow(out.cap, 64)
                elif status == ST_FULL:
                    if out.cap < chunk_frames:
                        out.grow(min(chunk_frames, out.cap * 4))
                        continue
                    yield out.frames(src, start, notes + _counter_notes(out.cnt))
                    notes = []
                    yielded += out.n
                    out = _Out(chunk_frames, out.data.shape[1])
                elif status == ST_BAD_SIGNATURE:
                    raise _Fault(f"no LOBJ object signature at byte {pos} of the uncompressed stream of the log "
                                 f"container at file byte {container_at} (after {yielded + out.n} frames)")
                else:
                    break
            tail = data[pos:]

        try:
            pending: deque = deque()
            items = _containers(fh, size, header_size)
            exhausted = False
            while True:
                # keep a few containers inflating in the pool while the scanner works on the current one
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
                container_at = item[0]
                raw, problem = item[1].result()
                yield from scan(tail + raw if tail else raw)
                if problem:
                    fault = problem
                    break
            if fault is None and tail.strip(b"\x00"):
                fault = f"truncated: the last object of the log-container stream is incomplete ({len(tail)} bytes)"
            if fault is None and file_size and size < file_size:
                fault = f"truncated at file byte {size}: the header says the file has {file_size} bytes"
        except _Fault as exc:
            fault = str(exc)
        if fault is not None and not keep_going:
            raise TcalError(fault, path=path)
        if out.n or yielded == 0 or out.cnt.any():
            yield out.frames(src, start, notes + _counter_notes(out.cnt))
        if fault is not None:
            raise PartialDataError(fault, path=path)
