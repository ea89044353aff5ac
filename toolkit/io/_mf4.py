"""ASAM MDF 4.x CAN bus logging (CANedge, Vector, python-can / asammdf writers) → `Frames`: a native reader.

struct + numpy (asammdf is not imported; numba only for the record walk of unsorted data of 64 MiB and more).
Blocks read, after ASAM MDF 4.1/4.2 and its bus-logging appendix:

- ID (`MDF     ` / `UnFinMF `, version 4.x and the unfinalized flags), HD (start time in ns, the local-time
  flag), DG chain (record-id size), CG chain (record id, cycle count, data + invalidation bytes, flags VLSD and
  bus event), CN trees (composed channels: `CAN_DataFrame` with its children `BusChannel`, `ID`, `IDE`, `DLC`,
  `DataLength`, `DataBytes`, `EDL` …, found by name through TX blocks), CC identity and linear (the time
  master), other conversions only where not needed;
- data: DT, DZ (deflate and transposed deflate), DL lists, HL headers; VLSD values in SD blocks (also in DZ /
  DL) or in VLSD channel groups of an unsorted data group; sorted and unsorted (record-id walk) data groups.

Every block is checked before use: its id, that it lies inside the file, that its links and fields fit in its
length, that no chain loops and that an inflated DZ has the size it declares. A fault is a TcalError naming the
file byte (or the byte of inflated data and the DZ block it came from). Record counts are checked against the
channel groups' cycle counts (for unfinalized files, which have none, the walk over the data present counts
them). CAN_ErrorFrame / CAN_RemoteFrame groups are counted. Not supported (one-line TcalError): MDF 3.x,
column-oriented storage (4.2 DV/DI/LD blocks, remote masters), compression other than deflate, a time channel
with a conversion other than identity / linear. Invalidation bits are not used; conversions of the bus fields
(ID, DLC …) are ignored (their raw values are what bus logging defines).
"""

from __future__ import annotations

import mmap
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ..errors import PartialDataError, TcalError
from .frames import Frames

UNFINISHED_NOTE = ("unfinalized MF4 ('UnFinMF', as loggers write while recording): record counts come from the "
                   "data present, so a file cut at a record boundary reads as a shorter log")
LOCAL_TIME_NOTE = "MF4 start time is the logger's local time without a zone: read as UTC (set its IANA zone with --tz)"

_HEAD = struct.Struct("<4s4xQQ")
_FD_LEN = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], np.int64)
_UNFIN_CYCLES = 0x1  # ID block: cycle counters not updated
_UNFIN_LAST_DT = 0x4  # ID block: length of the last DT block not updated
_CG_VLSD, _CG_BUS_EVENT, _CG_REMOTE_MASTER = 0x1, 0x2, 0x8
_MAX_DEPTH = 8  # nesting of composed channels
_BUS_KINDS = ("CAN_DataFrame", "CAN_ErrorFrame", "CAN_RemoteFrame")


class _Bad(Exception):
    """A malformed or unsupported structure (the message names the byte); turned into a TcalError by the caller."""


class _Unsupported(_Bad):
    """A valid structure tcal does not read (never taken as damage to read around)."""


@dataclass(frozen=True)
class _Block:
    at: int
    kind: bytes
    length: int
    links: tuple[int, ...]
    data: int  # file offset of the data section
    end: int  # at + length


@dataclass
class _Chan:
    at: int
    name: str
    ctype: int  # 0 value, 1 VLSD, 2 master, 3 virtual master …
    sync: int
    dtype: int
    byte: int
    bit: int
    bits: int
    data_link: int
    cc: tuple[float, float] | None | str  # (a, b) of phys = a·raw + b; None: identity; str: unsupported type
    children: list[_Chan] = field(default_factory=list)
    array: bool = False  # composition is a CA block


@dataclass
class _Group:
    """One channel group (CG block) and what tcal needs of it."""

    gi: int  # index over all channel groups of the file (asammdf's group index)
    dgi: int
    at: int
    record_id: int
    cycles: int
    flags: int
    data_bytes: int
    inval_bytes: int
    chans: list[_Chan]
    kind: str | None = None  # one of _BUS_KINDS, "vlsd" or None

    @property
    def size(self) -> int:
        return self.data_bytes + self.inval_bytes


class _File:
    """The raw bytes of an MF4 file and checked access to its blocks."""

    def __init__(self, path: Path, buf) -> None:
        self.path = path
        self.buf = buf
        self.size = len(buf)
        self.u8 = np.frombuffer(buf, np.uint8) if self.size else np.zeros(0, np.uint8)
        self.addresses: set[int] = set()

    def block(self, at: int, kinds: tuple[bytes, ...], what: str, *, open_end: bool = False) -> _Block:
        size = self.size
        if at < 64 or at + 24 > size:
            raise _Bad(f"{what}: link to file byte {at}, outside the file ({size} bytes)")
        ident, length, nlinks = _HEAD.unpack_from(self.buf, at)
        if ident[:2] != b"##" or ident[2:] not in kinds:
            want = "/".join("##" + k.decode() for k in kinds)
            raise _Bad(f"{what}: no {want} block at file byte {at} (found {ident!r})")
        if nlinks > (size - at - 24) // 8:
            raise _Bad(f"##{ident[2:].decode()} block at file byte {at}: {nlinks} links do not fit in the file")
        if length < 24 + 8 * nlinks:
            raise _Bad(f"##{ident[2:].decode()} block at file byte {at}: length {length} is too small for its "
                       f"{nlinks} links")
        if at + length > size and not open_end:
            raise _Bad(f"##{ident[2:].decode()} block at file byte {at}: length {length} runs past the end of the "
                       f"file ({size - at} bytes left)")
        links = struct.unpack_from(f"<{nlinks}Q", self.buf, at + 24)
        self.addresses.add(at)
        return _Block(at, ident[2:], int(length), links, at + 24 + 8 * nlinks, at + int(length))

    def need(self, b: _Block, nbytes: int) -> None:
        """The block's data section holds at least `nbytes` bytes."""
        if b.data + nbytes > min(b.end, self.size):
            raise _Bad(f"##{b.kind.decode()} block at file byte {b.at}: length {b.length} is too small for its "
                       f"fields")

    def link(self, b: _Block, i: int, name: str) -> int:
        if len(b.links) <= i:
            raise _Bad(f"##{b.kind.decode()} block at file byte {b.at}: {len(b.links)} links, no {name} link")
        return int(b.links[i])

    def text(self, at: int, what: str) -> str:
        if at == 0:
            return ""
        b = self.block(at, (b"TX", b"MD"), what)
        raw = bytes(self.buf[b.data:min(b.end, b.data + 4096)])
        return raw.split(b"\0", 1)[0].decode("utf-8", "replace").strip()


# ------------------------------------------------------------------------------------------------ structure


@dataclass
class _Layout:
    version: int
    unfinished: bool
    unfin_flags: int
    start_ns: int
    local_time: bool
    groups: list[_Group]
    dgs: list[tuple[int, int, int, list[_Group]]]  # (DG address, record-id size, data link, its groups)


def _version(f: _File) -> int:
    if f.size < 64:
        raise _Bad(f"the file is {f.size} bytes, shorter than the 64-byte identification block")
    head = bytes(f.buf[:64])
    if head[:8] not in (b"MDF     ", b"UnFinMF "):
        raise _Bad(f"no MDF identification at byte 0 (found {head[:8]!r})")
    text = head[8:16].decode("latin-1").strip(" \0")
    ver = struct.unpack_from("<H", head, 28)[0]
    if not ver:
        try:
            ver = round(float(text) * 100)
        except ValueError:
            raise _Bad(f"unreadable MDF version {text!r} at byte 8") from None
    if ver < 400:
        raise _Unsupported(f"MDF version {text or ver} is not supported: tcal reads MDF 4.x bus logging (asammdf can "
                   f"convert: MDF(file).convert('4.10').save(...))")
    if ver >= 500:
        raise _Unsupported(f"MDF version {text or ver} is not supported (tcal reads MDF 4.x)")
    return ver


def _layout(f: _File) -> _Layout:
    ver = _version(f)
    unfinished = bytes(f.buf[:8]) == b"UnFinMF "
    unfin_flags = struct.unpack_from("<H", f.buf, 60)[0] if unfinished else 0
    hd = f.block(64, (b"HD",), "identification block → header")
    f.need(hd, 13)
    start_ns, _tz, _dst, time_flags = struct.unpack_from("<QhhB", f.buf, hd.data)
    groups: list[_Group] = []
    dgs = []
    seen_cn: set[int] = set()
    for dg_at, dg in _chain(f, f.link(hd, 0, "first DG"), b"DG", "the DG chain",
                            lambda: f"DG chain (data group {len(dgs)})"):
        f.need(dg, 1)
        rid_size = f.buf[dg.data]
        if rid_size not in (0, 1, 2, 4, 8):
            raise _Bad(f"##DG block at file byte {dg_at}: record id size {rid_size} (must be 0, 1, 2, 4 or 8)")
        mine: list[_Group] = []
        cg_what = f"CG chain of the DG block at file byte {dg_at}"
        for cg_at, cg in _chain(f, f.link(dg, 1, "first CG"), b"CG", f"the {cg_what}", cg_what):
            f.need(cg, 32)
            rid, cycles, flags, _sep, nbytes, ninval = struct.unpack_from("<QQHH4xII", f.buf, cg.data)
            if flags & _CG_REMOTE_MASTER:
                raise _Unsupported(f"##CG block at file byte {cg_at}: remote master (column-oriented storage, "
                                   f"MDF 4.2) is not supported")
            chans = [] if flags & _CG_VLSD else _chan_chain(f, f.link(cg, 1, "first CN"), seen_cn, 0)
            g = _Group(len(groups), len(dgs), cg_at, int(rid), int(cycles), int(flags), int(nbytes), int(ninval),
                       chans)
            g.kind = "vlsd" if flags & _CG_VLSD else _bus_kind(chans)
            groups.append(g)
            mine.append(g)
        if rid_size == 0 and len(mine) > 1:
            raise _Bad(f"##DG block at file byte {dg_at}: {len(mine)} channel groups in a sorted data group "
                       f"(record id size 0)")
        dgs.append((dg_at, int(rid_size), f.link(dg, 2, "data"), mine))
    return _Layout(ver, unfinished, int(unfin_flags), int(start_ns), bool(time_flags & 1), groups, dgs)


def _chain(f: _File, at: int, kind: bytes, chain: str, what: str | Callable[[], str],
           seen: set[int] | None = None) -> Iterator[tuple[int, _Block]]:
    """(file byte, block) of each block of a linked list of `kind` blocks (link 0 = the next one), checked by
    `f.block` (`what`, or what it returns, names the place); a list that loops back is an error naming the byte
    (`seen`: the blocks already met, shared by nested lists)."""
    seen = set() if seen is None else seen
    while at:
        if at in seen:
            raise _Bad(f"{chain} loops back to file byte {at}")
        seen.add(at)
        blk = f.block(at, (kind,), what() if callable(what) else what)
        yield at, blk
        at = f.link(blk, 0, f"next {kind.decode()}")


def _chan_chain(f: _File, first: int, seen: set[int], depth: int) -> list[_Chan]:
    out: list[_Chan] = []
    for at, cn in _chain(f, first, b"CN", "the CN chain", "CN chain", seen):
        f.need(cn, 24)
        ctype, sync, dtype, bit, byte, bits = struct.unpack_from("<BBBBII", f.buf, cn.data)
        name = f.text(f.link(cn, 2, "name"), f"name of the CN block at file byte {at}")
        cc_at = f.link(cn, 4, "conversion")
        ch = _Chan(at, name, ctype, sync, dtype, byte, bit, bits, f.link(cn, 5, "data"), _conversion(f, cc_at))
        comp = f.link(cn, 1, "composition")
        if comp:
            if depth >= _MAX_DEPTH:
                raise _Bad(f"##CN block at file byte {at}: composed channels nested more than {_MAX_DEPTH} deep")
            kind = f.block(comp, (b"CN", b"CA"), f"composition of the CN block at file byte {at}").kind
            if kind == b"CN":
                ch.children = _chan_chain(f, comp, seen, depth + 1)
            else:
                ch.array = True
        out.append(ch)
    return out


def _conversion(f: _File, at: int) -> tuple[float, float] | None | str:
    if not at:
        return None
    cc = f.block(at, (b"CC",), "conversion of a channel")
    f.need(cc, 24)
    ctype, _prec, _flags, _nref, nval = struct.unpack_from("<BBHHH", f.buf, cc.data)
    if ctype == 0:
        return None
    if ctype == 1:
        if nval < 2:
            raise _Bad(f"##CC block at file byte {at}: linear conversion with {nval} parameters")
        f.need(cc, 24 + 16)
        b, a = struct.unpack_from("<dd", f.buf, cc.data + 24)
        return (a, b)
    return f"conversion type {ctype} (CC block at file byte {at})"


def _bus_kind(chans: list[_Chan]) -> str | None:
    names = {c.name for c in chans} | {k.name for c in chans for k in c.children}
    for kind in ("CAN_ErrorFrame", "CAN_RemoteFrame", "CAN_DataFrame"):  # asammdf-era order of the checks
        if kind in names:
            return kind
    return None


# ---------------------------------------------------------------------------------------------- data blocks


@dataclass
class _Stream:
    """The concatenated data of a DT/SD list: `data` (uint8) and where each piece came from."""

    data: np.ndarray
    pieces: list[tuple[int, int, int | None]]  # (stream offset, block address, file offset of the data or None)
    fault: str | None = None  # the first problem: the data after `len(data)` is missing

    def where(self, off: int) -> str:
        """A stream offset as a place in the file."""
        for start, at, file_at in reversed(self.pieces):
            if off >= start:
                if file_at is not None:
                    return f"file byte {file_at + off - start}"
                return f"byte {off - start} of the data inflated from the DZ block at file byte {at}"
        return f"byte {off} of the data"


def _stream(f: _File, link: int, kind: bytes, what: str, unfinished_dt: bool) -> _Stream:
    """The data of a data group (kind DT) or a VLSD channel (SD), whatever list it is stored in."""
    parts: list[np.ndarray] = []
    pieces: list[tuple[int, int, int | None]] = []
    total = 0
    fault = None
    refs: list[int] = []
    if link:
        head = f.block(link, (kind, b"DZ", b"DL", b"HL", b"DV", b"DI", b"LD"), what, open_end=True)
        if head.kind in (b"DV", b"DI", b"LD"):
            raise _Unsupported(f"{what}: ##{head.kind.decode()} block at file byte {link}: column-oriented storage "
                       f"(MDF 4.2) is not supported")
        refs = _list_refs(f, head, what) if head.kind in (b"DL", b"HL") else [link]
    for k, at in enumerate(refs):
        last = k == len(refs) - 1
        try:
            b = f.block(at, (kind, b"DZ"), f"{what} (data block {k})", open_end=True)
            if b.kind == b"DZ":
                chunk = _inflate(f, b, kind)
                file_at = None
            else:
                end = b.end
                if unfinished_dt and last and kind == b"DT":  # length not written yet: up to the next block
                    end = min((a for a in f.addresses if a > b.at), default=f.size)
                if end > f.size:
                    fault = (f"##{kind.decode()} block at file byte {at} declares {b.length - 24} data bytes, the "
                             f"file ends after {f.size - b.data}")
                    end = f.size
                chunk = f.u8[b.data:max(end, b.data)]
                file_at = b.data
        except _Unsupported:
            raise
        except _Bad as exc:
            fault = str(exc)
            break
        parts.append(chunk)
        pieces.append((total, at, file_at))
        total += len(chunk)
        if fault:
            break
    if not parts:
        data = np.zeros(0, np.uint8)
    elif len(parts) == 1:
        data = parts[0]
    else:
        data = np.concatenate(parts)
    return _Stream(data, pieces, fault)


def _list_refs(f: _File, head: _Block, what: str) -> list[int]:
    """Data block addresses of an HL / DL chain, in order (unused null links of an unfinalized list dropped)."""
    at = head.at
    if head.kind == b"HL":
        f.need(head, 3)
        at = f.link(head, 0, "first DL")
    refs: list[int] = []
    for dl_at, dl in _chain(f, at, b"DL", f"{what}: the DL chain", what):
        f.need(dl, 8)
        count = struct.unpack_from("<I", f.buf, dl.data + 4)[0]
        if count > len(dl.links) - 1:
            raise _Bad(f"##DL block at file byte {dl_at}: {count} data blocks listed, {len(dl.links) - 1} links")
        refs.extend(x for x in dl.links[1:1 + count] if x)
        if len(refs) > f.size // 24:
            raise _Bad(f"##DL block at file byte {dl_at}: more data blocks listed than the file can hold")
    return refs


def _inflate(f: _File, b: _Block, kind: bytes) -> np.ndarray:
    f.need(b, 24)
    org, zip_type, _res, param, org_len, zlen = struct.unpack_from("<2sBBIQQ", f.buf, b.data)
    if org != kind:
        raise _Bad(f"##DZ block at file byte {b.at}: holds a ##{org.decode('latin-1')} block, expected "
                   f"##{kind.decode()}")
    if zip_type not in (0, 1):
        raise _Unsupported(f"##DZ block at file byte {b.at}: compression type {zip_type} is not supported "
                           f"(deflate and transposed deflate are)")
    start = b.data + 24
    if start + zlen > f.size:
        raise _Bad(f"##DZ block at file byte {b.at}: {zlen} compressed bytes declared, the file ends after "
                   f"{f.size - start}")
    if start + zlen > b.end:
        raise _Bad(f"##DZ block at file byte {b.at}: {zlen} compressed bytes do not fit in its length {b.length}")
    if org_len > 1100 * zlen + 1024:
        raise _Bad(f"##DZ block at file byte {b.at}: {org_len} bytes declared from {zlen} compressed ones (more "
                   f"than deflate can give)")
    z = zlib.decompressobj()
    try:
        raw = z.decompress(bytes(f.buf[start:start + zlen]), org_len or 1)  # max_length 0 would be unlimited
    except zlib.error as exc:
        raise _Bad(f"##DZ block at file byte {b.at}: corrupt deflate data ({exc})") from None
    if len(raw) != org_len or z.unconsumed_tail or not z.eof:
        raise _Bad(f"##DZ block at file byte {b.at}: inflates to {'more than ' if z.unconsumed_tail else ''}"
                   f"{len(raw)} bytes{'' if z.eof else ' (deflate stream cut)'}, the block declares {org_len}")
    out = np.frombuffer(raw, np.uint8)
    if zip_type == 1:
        if param == 0:
            raise _Bad(f"##DZ block at file byte {b.at}: transposition with 0 columns")
        lines = org_len // param
        m = lines * param
        out = np.concatenate([out[:m].reshape(param, lines).T.ravel(), out[m:]])
    return out


# ---------------------------------------------------------------------------------------------- record walk


_WINDOW = 1 << 20  # bytes of record-start candidates evaluated at once by the walk


def _skip_table(rid_size: int, table: np.ndarray, dtype: type) -> np.ndarray:
    """Record length (id + body) by record id for `_skips`: 0 unknown, −3 VLSD (length read from the data); one
    extra last entry (unknown) for ids clipped to it."""
    size = 256 if rid_size == 1 else 1 << 16 if rid_size == 2 else len(table) + 1
    tab = np.zeros(size, dtype)
    fixed = table >= 0
    tab[:len(table)][fixed] = rid_size + table[fixed]
    tab[:len(table)][table == -1] = -3
    return tab


def _skips(data: np.ndarray, lo: int, hi: int, rid_size: int, tab: np.ndarray) -> np.ndarray:
    """For every offset lo..hi-1 of `data`, the length (id + body) of a record starting there: 0 where the
    record id is unknown, −1 where the record's header (id, VLSD uint32 length) runs past the end of the data."""
    n = len(data)
    m = hi - lo
    if hi + rid_size + 4 <= n:
        seg = data[lo:hi + rid_size + 4]
    else:
        seg = np.zeros(m + rid_size + 4, np.uint8)
        seg[:n - lo] = data[lo:n]
    if rid_size == 1:
        ids = seg[:m]
    else:
        ids = np.lib.stride_tricks.as_strided(seg, shape=(m, rid_size), strides=(1, 1)).view(f"<u{rid_size}")[:, 0]
        if rid_size > 2:
            ids = np.minimum(ids, len(tab) - 1)
    sk = tab[ids]
    vl = np.flatnonzero(sk == -3)
    if len(vl):
        vlen = np.lib.stride_tricks.as_strided(seg[rid_size:], shape=(m, 4), strides=(1, 1)).view("<u4")[:, 0]
        top = np.iinfo(sk.dtype).max - rid_size - 4
        sk[vl] = rid_size + 4 + np.minimum(vlen[vl], top)
    if hi + rid_size + 4 > n:  # the last window: headers that do not fit
        at = np.arange(lo, hi)
        sk[(at + rid_size > n) | ((tab[ids] == -3) & (at + rid_size + 4 > n))] = -1
    return sk


def _run(sk: np.ndarray, base: int, end: int, p: int, pattern: list[int]) -> int:
    """How many whole periods of `pattern` (record lengths) the records starting at p repeat, within the
    window sk[base:end] — checked on strided slices, 16, 256, 4096 … periods at a time."""
    period = sum(pattern)
    most = (end - p) // period
    offs = np.cumsum([0, *pattern[:-1]])
    done = 0
    want = 16
    while done < most:
        upto = min(most, done + want)
        ok = np.ones(upto - done, bool)
        for o, s in zip(offs.tolist(), pattern, strict=True):
            start = p - base + o + done * period
            ok &= sk[start:start + (upto - done) * period:period] == s
        if not ok.all():
            return done + int(np.argmin(ok))
        done = upto
        want *= 16
    return done


_JIT_BYTES = 64 << 20  # from this much unsorted data on the walk is compiled (numba's ≈ 0.8 s start-up pays off)


def _walk_kernel(buf, rid_size, table, pos_out):  # pragma: no cover - compiled by numba (tests run it)
    """`_walk_py` for numba: record starts into `pos_out`; returns (records, stop offset, status)."""
    n = buf.shape[0]
    p = 0
    k = 0
    while p < n:
        if p + rid_size > n:
            return k, p, 1
        rid = 0
        for j in range(rid_size):
            rid |= np.int64(buf[p + j]) << (8 * j)
        if rid < 0 or rid >= table.shape[0] or table[rid] == -2:
            return k, p, 2
        size = table[rid]
        body = p + rid_size
        if size == -1:
            if body + 4 > n:
                return k, p, 1
            size = 4 + (np.int64(buf[body]) | (np.int64(buf[body + 1]) << 8) | (np.int64(buf[body + 2]) << 16)
                        | (np.int64(buf[body + 3]) << 24))
        if body + size > n:
            return k, p, 1
        pos_out[k] = p
        k += 1
        p = body + size
    return k, p, 0


_KERNEL = None


def _walk_jit(data: np.ndarray, rid_size: int, table: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int] | None:
    """The walk compiled by numba (cached on disk), or None without numba."""
    global _KERNEL
    if _KERNEL is None:
        try:
            import numba
        except ImportError:  # pragma: no cover
            return None
        _KERNEL = numba.njit(cache=True, nogil=True)(_walk_kernel)
    smallest = rid_size + max(0, min(4 if t == -1 else t for t in table.tolist() if t != -2))
    pos = np.empty(len(data) // max(smallest, 1) + 1, np.int64)
    k, stop, status = _KERNEL(data, rid_size, table, pos)
    pos = pos[:k].copy()
    return pos, _rids(data, pos, rid_size), int(stop), int(status)


def _rids(data: np.ndarray, pos: np.ndarray, rid_size: int) -> np.ndarray:
    rid = data[pos].astype(np.int64) if len(pos) else np.zeros(0, np.int64)
    for j in range(1, rid_size):
        rid |= data[pos + j].astype(np.int64) << (8 * j)
    return rid


def _walk(data: np.ndarray, rid_size: int, table: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Record starts of an unsorted data group: `rid_size`-byte record id, then `table[rid]` bytes (−1: a VLSD
    record, uint32 length + bytes; −2: unknown id). Returns (starts, record ids, stop offset, status: 0 the
    data ends on a record, 1 a record is cut, 2 an unknown id at `stop`).

    Record lengths at every candidate offset come from numpy (`_skips`, 1 MiB at a time); the chain through
    them is followed record by record, except where the records repeat a pattern of 1–4 lengths (as loggers
    write: a frame record and its VLSD bytes): such runs are verified and taken with numpy at once."""
    n = len(data)
    if n >= _JIT_BYTES and (jit := _walk_jit(data, rid_size, table)) is not None:
        return jit
    parts: list[np.ndarray] = []
    buf: list[int] = []
    p = 0
    status = 0
    countdown = backoff = 8
    tab = _skip_table(rid_size, table, np.int32 if n < 1 << 30 else np.int64)
    while p < n and not status:
        base = p
        end = min(n, p + _WINDOW)
        sk = _skips(data, base, end, rid_size, tab)
        mv = memoryview(sk)
        while p < end:
            s = mv[p - base]
            if s <= 0 or p + s > n:
                status = 2 if s == 0 else 1
                break
            buf.append(p)
            p += s
            countdown -= 1
            if countdown == 0 and len(buf) >= 4:
                recent = [b - a for a, b in zip(buf[-4:], [*buf[-3:], p], strict=True)]
                best, pat = 0, recent
                for k in (1, 2, 3, 4):
                    r = _run(sk, base, end, p, recent[-k:])
                    if r * k > best * len(pat):
                        best, pat = r, recent[-k:]
                if best >= 16:
                    parts.append(np.array(buf, np.int64))
                    buf = []
                    period = sum(pat)
                    offs = np.cumsum([0, *pat[:-1]])
                    parts.append((p + np.arange(best, dtype=np.int64)[:, None] * period + offs).ravel())
                    p += best * period
                    backoff = 8
                else:
                    backoff = min(backoff * 2, 4096)
                countdown = backoff
    parts.append(np.array(buf, np.int64))
    pos = np.concatenate(parts)
    return pos, _rids(data, pos, rid_size), p, status


def _walk_py(data: np.ndarray, rid_size: int, table: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int]:
    """`_walk` as the plain byte-by-byte loop of the standard (the reference the tests compare with)."""
    raw = data.tobytes()
    tab = table.tolist()
    n = len(raw)
    p = 0
    pos: list[int] = []
    rids: list[int] = []
    status = 0
    while p < n:
        if p + rid_size > n:
            status = 1
            break
        rid = int.from_bytes(raw[p:p + rid_size], "little")
        size = tab[rid] if rid < len(tab) else -2
        if size == -2:
            status = 2
            break
        body = p + rid_size
        if size == -1:
            if body + 4 > n:
                status = 1
                break
            size = 4 + int.from_bytes(raw[body:body + 4], "little")
        if body + size > n:
            status = 1
            break
        pos.append(p)
        rids.append(rid)
        p = body + size
    return np.array(pos, np.int64), np.array(rids, np.int64), p, status


def _table(groups: list[_Group], rid_size: int, dg_at: int) -> np.ndarray:
    top = max(g.record_id for g in groups) if groups else 0
    if rid_size < 8 and top >= 1 << (8 * rid_size):
        raise _Bad(f"##DG block at file byte {dg_at}: record id {top} does not fit in {rid_size} byte(s)")
    if top >= 1 << 16:
        raise _Unsupported(f"##DG block at file byte {dg_at}: record id {top} is not supported (ids up to 65535 "
                           f"are)")
    table = np.full(top + 1, -2, np.int64)
    for g in groups:
        if table[g.record_id] != -2:
            raise _Bad(f"##DG block at file byte {dg_at}: record id {g.record_id} is used by two channel groups")
        table[g.record_id] = -1 if g.flags & _CG_VLSD else g.size
    return table


# ------------------------------------------------------------------------------------------------ records


@dataclass
class _Records:
    """Where the records of one channel group are: `body` (stream offsets of each record's bytes after the
    record id) or, for a sorted group, records back to back from offset 0."""

    stream: _Stream
    size: int
    n: int
    body: np.ndarray | None
    fault: str | None

    def rows(self, lo: int, hi: int) -> np.ndarray:
        """The bytes of records lo..hi-1 (after the record id) as an (m, record size) uint8 array: a strided
        read-only view of the data for a sorted group, gathered for an unsorted one."""
        data = self.stream.data
        m = hi - lo
        if self.body is None:
            return np.lib.stride_tricks.as_strided(data[lo * self.size:], shape=(m, self.size),
                                                   strides=(self.size, 1), writeable=False)
        if m == 0 or self.size == 0:
            return np.zeros((m, self.size), np.uint8)
        return np.lib.stride_tricks.sliding_window_view(data, self.size)[self.body[lo:hi]]


def _dg_records(f: _File, lay: _Layout, dgi: int) -> dict[int, _Records]:
    """Records of every channel group of data group `dgi` (by group index), with the first fault if any."""
    dg_at, rid_size, link, groups = lay.dgs[dgi]
    unfin_dt = lay.unfinished and bool(lay.unfin_flags & _UNFIN_LAST_DT)
    counted = lay.unfinished and bool(lay.unfin_flags & _UNFIN_CYCLES)
    st = _stream(f, link, b"DT", f"data of the DG block at file byte {dg_at}", unfin_dt)
    out: dict[int, _Records] = {}
    if rid_size == 0:
        if not groups:
            return out
        g = groups[0]
        size = max(g.size, 1)
        avail = len(st.data) // size if g.size else 0
        fault = None
        if counted:
            n = avail
            if len(st.data) % size:
                fault = (f"truncated or corrupt: record {n + 1} of data group {dgi} at {st.where(n * size)} is cut "
                         f"({len(st.data) - n * size} of {size} bytes present)")
        else:
            n = min(avail, g.cycles)
            if avail < g.cycles:
                fault = _short(g, avail)
        if st.fault and (fault or counted):
            fault = f"{fault}: {st.fault}" if fault else f"data group {dgi}: {st.fault}"
        out[g.gi] = _Records(st, size, n, None, fault)
        return out
    table = _table(groups, rid_size, dg_at)
    data = st.data
    pos, rids, stop, status = _walk(data, rid_size, table)
    k = len(pos)
    fault = None
    if status == 1:
        body = stop + rid_size
        rid = int.from_bytes(data[stop:min(body, len(data))].tobytes(), "little")
        size = int(table[rid]) if rid < len(table) else 0
        if size == -1 and body + 4 <= len(data):
            size = 4 + int.from_bytes(data[body:body + 4].tobytes(), "little")
        have = max(0, len(data) - body)
        fault = (f"truncated or corrupt: record {k + 1} of data group {dgi} at {st.where(stop)} is cut"
                 + (f" ({have} of {size} bytes present)" if size > 0 and body <= len(data) else ""))
    elif status == 2:
        rid = int.from_bytes(data[stop:stop + rid_size].tobytes(), "little")
        fault = f"corrupt: unknown record id {rid} at {st.where(stop)} (record {k + 1} of data group {dgi})"
    if fault and st.fault:
        fault = f"{fault}: {st.fault}"
    elif st.fault and not fault:
        fault = f"data group {dgi}: {st.fault}"
    for g in groups:
        body = pos[rids == g.record_id] + rid_size
        n = len(body)
        gfault = fault
        if not counted and not g.flags & _CG_VLSD:
            if n < g.cycles:
                gfault = _short(g, n) + (f": {fault}" if fault else "")
            n = min(n, g.cycles)
            body = body[:n]
            if n == g.cycles and fault and not st.fault:
                gfault = None  # a cut after the declared records: nothing of this group is missing
        out[g.gi] = _Records(st, g.size, n, body, gfault)
    return out


def _short(g: _Group, got: int) -> str:
    return (f"truncated: {g.kind or 'channel'} group {g.gi} declares {g.cycles} records, only {got} are readable "
            f"(frame {got + 1})")


# ----------------------------------------------------------------------------------------------- decoding


def _child(ch: _Chan, key: str) -> _Chan | None:
    for c in ch.children:
        if c.name == key or c.name.rsplit(".", 1)[-1] == key:
            return c
    return None


def _check_field(c: _Chan, rec_bytes: int, gi: int, *, payload: bool = False) -> None:
    """A channel tcal reads from the records: a layout it decodes, inside the record. `payload`: DataBytes
    (bytes in the record, or a VLSD offset)."""
    where = f"channel {c.name!r} (CN block at file byte {c.at}) of group {gi}"
    if c.array:
        raise _Unsupported(f"{where}: array channels (CA) are not supported here")
    if payload:
        if c.ctype not in (0, 1) or c.bit or c.bits % 8 or not c.bits:
            raise _Unsupported(f"{where}: DataBytes of channel type {c.ctype}, {c.bits} bits at bit {c.bit} are "
                               f"not supported")
        if c.ctype == 1 and c.bits not in (32, 64):
            raise _Unsupported(f"{where}: a VLSD offset of {c.bits} bits is not supported")
        nbytes = c.bits // 8
    else:
        if c.ctype not in (0, 2) or c.dtype > 5:
            raise _Unsupported(f"{where}: channel type {c.ctype} / data type {c.dtype} is not supported here")
        if not 1 <= c.bits <= 64 or c.bit > 7 or c.bit + c.bits > 64:
            raise _Unsupported(f"{where}: {c.bits} bits at bit offset {c.bit} are not supported")
        if c.dtype in (4, 5) and (c.bits not in (32, 64) or c.bit):
            raise _Unsupported(f"{where}: a {c.bits}-bit float at bit {c.bit} is not supported")
        nbytes = (c.bit + c.bits + 7) // 8
    if c.byte + nbytes > rec_bytes:
        raise _Bad(f"{where}: bytes {c.byte}..{c.byte + nbytes - 1} lie outside its {rec_bytes}-byte record")


def _values(rows: np.ndarray, c: _Chan) -> np.ndarray:
    """Raw values of channel `c` in the record bytes `rows` (m, record bytes; any strides): an unsigned
    integer, int64 or float64 array (a fresh array, never a view of the file)."""
    m = rows.shape[0]
    if c.dtype in (4, 5):
        nb = c.bits // 8
        raw = _bytes_view(rows[:, c.byte:c.byte + nb])
        return raw.view(("<" if c.dtype == 4 else ">") + f"f{nb}")[:, 0].astype(np.float64)
    nbytes = (c.bit + c.bits + 7) // 8
    raw = rows[:, c.byte:c.byte + nbytes]
    big = c.dtype in (1, 3)
    if nbytes in (1, 2, 4, 8):
        v = _bytes_view(raw).view(("<" if not big else ">") + f"u{nbytes}")[:, 0]
        if not c.bit and c.bits == 8 * nbytes and c.dtype in (0, 1):
            return v.astype(f"u{nbytes}")  # native order, a copy
        v = v.astype(np.uint64)
    else:
        v = np.zeros(m, np.uint64)
        for k in range(nbytes):
            j = nbytes - 1 - k if big else k
            v |= raw[:, j].astype(np.uint64) << np.uint64(8 * k)
    if c.bit:
        v >>= np.uint64(c.bit)
    if c.bits < 64:
        v &= np.uint64((1 << c.bits) - 1)
    if c.dtype in (2, 3):
        if c.bits < 64:
            sign = np.uint64(1 << (c.bits - 1))
            return (v ^ sign).astype(np.int64) - np.int64(1 << (c.bits - 1))
        return v.view(np.int64)
    return v


def _bytes_view(raw: np.ndarray) -> np.ndarray:
    """`raw` (m, k) uint8 with its last axis contiguous (so that it can be viewed as k-byte values)."""
    return raw if raw.strides[1] == 1 or raw.shape[0] == 0 else np.ascontiguousarray(raw)


@dataclass
class _Vlsd:
    """Values of a VLSD channel: offsets in the fixed records → (start in `stream.data`, length)."""

    stream: _Stream
    starts: np.ndarray | None  # VLSD channel group: stream offset of each value's uint32 length, in order
    what: str


class _DataGroupReader:
    """The CAN_DataFrame records of one channel group, decoded `lo..hi` at a time into Frames columns."""

    def __init__(self, f: _File, lay: _Layout, g: _Group, recs: _Records, vlsd_recs: dict[int, _Records]) -> None:
        self.g, self.recs = g, recs
        self.path = f.path
        top = next((c for c in g.chans if c.name == "CAN_DataFrame" and c.children), None)
        if top is None:
            top = next((c for c in g.chans if c.children and _child(c, "ID") is not None), None)
        fields = {k: _child(top, k) if top is not None else None
                  for k in ("ID", "DataBytes", "BusChannel", "IDE", "DLC", "DataLength", "EDL")}
        if fields["ID"] is None or fields["DataBytes"] is None:
            raise TcalError(f"CAN_DataFrame group {g.gi} has no ID/DataBytes channels", path=f.path)
        try:
            for key, c in fields.items():
                if c is not None:
                    _check_field(c, g.data_bytes, g.gi, payload=key == "DataBytes")
            self.time = self._master(g)
            self.vlsd = self._vlsd(f, lay, fields["DataBytes"], vlsd_recs) if fields["DataBytes"].ctype == 1 else None
        except _Bad as exc:
            raise TcalError(f"cannot read CAN_DataFrame group {g.gi}: {exc}", path=f.path) from None
        self.fields = fields

    @staticmethod
    def _master(g: _Group) -> _Chan | None:
        m = next((c for c in g.chans if c.ctype in (2, 3) and c.sync == 1), None)
        if m is None:
            return None
        if isinstance(m.cc, str):
            raise _Bad(f"time channel {m.name!r}: {m.cc} is not supported (identity and linear are)")
        if m.ctype == 2:
            if m.dtype > 5:
                raise _Bad(f"time channel {m.name!r} (CN block at file byte {m.at}): data type {m.dtype} is not "
                           f"supported")
            _check_field(m, g.data_bytes, g.gi)
        return m

    @staticmethod
    def _vlsd(f: _File, lay: _Layout, c: _Chan, vlsd_recs: dict[int, _Records]) -> _Vlsd:
        what = f"VLSD data of channel {c.name!r} (CN block at file byte {c.at})"
        if not c.data_link:
            return _Vlsd(_Stream(np.zeros(0, np.uint8), []), None, what)
        b = f.block(c.data_link, (b"SD", b"DZ", b"DL", b"HL", b"CG"), what, open_end=True)
        if b.kind == b"CG":
            target = next((g for g in lay.groups if g.at == c.data_link), None)
            if target is None or target.gi not in vlsd_recs or not target.flags & _CG_VLSD:
                raise _Bad(f"{what}: the CG block at file byte {c.data_link} is not a VLSD channel group of the "
                           f"same data group")
            r = vlsd_recs[target.gi]
            body = r.body if r.body is not None else np.zeros(0, np.int64)
            data = r.stream.data
            lens = _u32(data)[body].astype(np.int64) if len(data) >= 4 else np.zeros(len(body), np.int64)
            cum = np.zeros(len(body), np.int64)
            np.cumsum(4 + lens[:-1], out=cum[1:])
            return _Vlsd(r.stream, np.stack([cum, body]), what)
        return _Vlsd(_stream(f, c.data_link, b"SD", what, False), None, what)

    def columns(self, lo: int, hi: int) -> tuple[dict[str, np.ndarray], str | None]:
        """Frames columns of records lo..hi-1, and a fault if a record's VLSD value is unreadable (the columns
        then stop before that record)."""
        fl = self.fields
        rows = self.recs.rows(lo, hi)
        db = fl["DataBytes"]
        fault = None
        if self.vlsd is None:
            data = np.array(rows[:, db.byte:db.byte + db.bits // 8], np.uint8)
            stored = np.full(len(rows), data.shape[1], np.int64)
        else:
            offs = _values(rows, db).astype(np.int64)
            data, stored, bad = self._vlsd_values(offs, lo)
            if bad is not None:
                fault = (f"cannot read CAN_DataFrame group {self.g.gi}: record {lo + bad + 1}: {self.vlsd.what}: "
                         f"offset {int(offs[bad])} does not point at a value"
                         + (f" ({self.vlsd.stream.fault})" if self.vlsd.stream.fault else ""))
                rows, data, stored = rows[:bad], data[:bad], stored[:bad]
        m = len(rows)
        t = self._time(rows, lo)

        def val(key: str, default: int) -> np.ndarray:
            c = fl[key]
            return _values(rows, c) if c is not None else np.full(m, default, np.uint64)

        raw_id = val("ID", 0).astype(np.uint32)
        width = data.shape[1]
        edl = val("EDL", 0).astype(bool)
        if fl["DataLength"] is not None:
            dlen = val("DataLength", 0).astype(np.int64)
        elif fl["DLC"] is not None:
            code = np.minimum(val("DLC", 0).astype(np.int64), 15)
            dlen = np.where(edl, _FD_LEN[code], np.minimum(code, 8))
        else:
            dlen = stored.copy()
        dlc = np.minimum(np.minimum(dlen, stored), 64)
        cut = np.flatnonzero(dlc < stored)  # (bytes past the stored ones are zero already)
        if len(cut):  # bytes past DataLength are not data
            data[cut] *= np.arange(width) < dlc[cut, None]
        return {
            "time": t,
            "channel": val("BusChannel", 1).astype(np.int16) - 1,
            "id": raw_id & 0x1FFFFFFF,
            "ext": val("IDE", 0).astype(bool) | ((raw_id & 0x80000000) != 0),
            "dlc": dlc.astype(np.uint8),
            "data": data,
            "fd": edl,
            "short": dlen > stored,
        }, fault

    def _time(self, rows: np.ndarray, lo: int) -> np.ndarray:
        m = self.time
        if m is None or m.ctype == 3:
            v = np.arange(lo, lo + len(rows), dtype=np.float64)
            if m is None:
                return v
        else:
            v = _values(rows, m)
        if isinstance(m.cc, tuple):
            a, b = m.cc
            if (a, b) != (1, 0):
                v = v * a
                if b:
                    v += b
        return np.asarray(v, np.float64)

    def _vlsd_values(self, offs: np.ndarray, lo: int) -> tuple[np.ndarray, np.ndarray, int | None]:
        """(data (m, width), stored lengths, index of the first record whose offset is bad or None) of records
        lo.. whose VLSD offsets are `offs`."""
        v = self.vlsd
        data = v.stream.data
        m = len(offs)
        if v.starts is None:
            at = offs
            ok = (offs >= 0) & (offs + 4 <= len(data))
        else:
            cum, body = v.starts
            if lo + m <= len(cum) and np.array_equal(cum[lo:lo + m], offs):
                idx = np.arange(lo, lo + m)  # the usual case: the k-th frame's bytes are the k-th VLSD record
            else:
                idx = np.searchsorted(cum, offs)
            idx_c = np.minimum(idx, max(len(cum) - 1, 0))
            ok = (idx < len(cum)) & (cum[idx_c] == offs) if len(cum) else np.zeros(m, bool)
            at = body[idx_c] if len(cum) else np.zeros(m, np.int64)
        safe = np.where(ok, at, 0)
        lens = _u32(data)[safe].astype(np.int64) if len(data) >= 4 else np.zeros(m, np.int64)
        ok &= safe + 4 + lens <= len(data)
        bad = None if ok.all() else int(np.argmin(ok))
        lens = np.where(ok, lens, 0)
        width = int(min(lens.max(initial=0), 64))
        out = np.zeros((m, width), np.uint8)
        if width:
            # rows grouped by stored length (a radix sort of small ints): each group one 2-D gather of the bytes
            # that exist, so the work is the payload bytes, not rows × 64
            take = np.minimum(lens, width).astype(np.uint8)
            order = np.argsort(take, kind="stable")
            bounds = np.concatenate([[0], np.cumsum(np.bincount(take, minlength=width + 1))])
            src = safe + 4
            for length in range(1, width + 1):
                rows = order[bounds[length]:bounds[length + 1]]
                if len(rows):
                    out[rows, :length] = np.lib.stride_tricks.sliding_window_view(data, length)[src[rows]]
        return out, lens, bad


def _u32(data: np.ndarray) -> np.ndarray:
    """The little-endian uint32 starting at every offset of `data` (a view; len(data) − 3 values)."""
    return np.lib.stride_tricks.as_strided(data, shape=(len(data) - 3, 4), strides=(1, 1)).view("<u4")[:, 0]


def _frames(cols: dict[str, np.ndarray], start: float | None, src: str, n_error: int, n_remote: int) -> Frames:
    width = 64 if cols["fd"].any() or cols["dlc"].max(initial=0) > 8 else 8
    n = len(cols["time"])
    data = cols["data"]
    if data.shape[1] != width:
        data = np.zeros((n, width), np.uint8)
        w = min(width, cols["data"].shape[1])
        data[:, :w] = cols["data"][:, :w]
    notes = []
    if cols["short"].any():
        notes.append(f"{int(cols['short'].sum())} frame(s) with DataLength above the stored bytes; dlc clipped")
    return Frames(cols["time"] + (start or 0.0), cols["channel"], cols["id"], cols["ext"], cols["dlc"], data,
                  cols["fd"], n_error, n_remote, start, src, notes)


# ---------------------------------------------------------------------------------------------------- API


def _open(path: Path) -> _File:
    with open(path, "rb") as fh:
        try:
            buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        except (ValueError, OSError):  # empty or not mappable
            buf = fh.read()
    return _File(path, buf)


def _start_time(lay: _Layout, tz: str | None, path: Path) -> tuple[float, list[str]]:
    """Epoch seconds of the HD start (rounded to the microsecond, as asammdf's datetime is) and notes."""
    try:
        if lay.local_time:
            from ._text import zone

            wall = datetime.fromtimestamp(lay.start_ns / 1e9, UTC).replace(tzinfo=zone(tz))
            return wall.timestamp(), [] if tz else [LOCAL_TIME_NOTE]
        unused = [f"--tz {tz} is not used: the MF4 header gives its start time in UTC"] if tz else []
        return datetime.fromtimestamp(lay.start_ns / 1e9, UTC).timestamp(), unused
    except (OverflowError, ValueError, OSError):
        raise TcalError(f"cannot open MF4 file: header (file byte 64) start time {lay.start_ns} ns is out of range",
                        path=path) from None


def iter_mf4(path: Path, *, tz: str | None, keep_going: bool, chunk_frames: int) -> Iterator[Frames]:
    """Data frames of every CAN_DataFrame channel group; CAN_ErrorFrame / CAN_RemoteFrame groups are counted.

    BusChannel is 1-based in MDF bus logging and is shifted to 0-based. Times: the MDF header start time (UTC
    unless the header's local-time flag is set; then it is read in `tz`, or as UTC with a note) plus the
    group's time stamps. One CAN_DataFrame group (the usual case) is decoded `chunk_frames` records at a time;
    several are decoded whole and merged by time (stable). A file cut short or corrupt in its data is an error
    naming the first missing frame or the file byte; with `keep_going` the records before it are yielded,
    then PartialDataError. A malformed block structure is always an error.
    """
    path = Path(path)
    try:
        f = _open(path)
    except OSError as exc:
        raise TcalError(f"cannot read the file: {exc.strerror or exc}", path=path) from None
    try:
        lay = _layout(f)
    except _Bad as exc:
        raise TcalError(f"cannot open MF4 file: {exc}", path=path) from None
    start, notes = _start_time(lay, tz, path)
    if lay.unfinished:
        notes.insert(0, UNFINISHED_NOTE)
    src = str(path)
    readers: list[_DataGroupReader] = []
    n_error = n_remote = 0
    faults: list[str] = []
    counted = lay.unfinished and bool(lay.unfin_flags & _UNFIN_CYCLES)
    for dgi, (_at, _rid, _link, groups) in enumerate(lay.dgs):
        bus = [g for g in groups if g.kind in _BUS_KINDS and g.size]
        if not bus or (not counted and not any(g.cycles for g in bus)):
            continue  # no bus-logging records here: its data is not read
        try:
            recs = _dg_records(f, lay, dgi)
        except _Bad as exc:
            raise TcalError(f"cannot read data group {dgi}: {exc}", path=path) from None
        vlsd = {g.gi: recs[g.gi] for g in groups if g.kind == "vlsd"}
        for g in groups:
            r = recs[g.gi]
            if g.kind == "CAN_ErrorFrame":
                n_error += r.n
            elif g.kind == "CAN_RemoteFrame":
                n_remote += r.n
            elif g.kind == "CAN_DataFrame" and r.n + (1 if r.fault else 0):
                readers.append(_DataGroupReader(f, lay, g, r, vlsd))
            if r.fault and g.kind in _BUS_KINDS and r.fault not in faults:
                faults.append(r.fault)
    if faults and not keep_going:
        raise TcalError(faults[0], path=path)
    if not readers:
        out = Frames.empty(source=src)
        out.n_error, out.n_remote, out.start_time, out.notes = n_error, n_remote, start, notes
        yield out
        if faults:
            raise PartialDataError(faults[0], path=path)
        return
    if len(readers) == 1:
        rd = readers[0]
        total = rd.recs.n
        for lo in range(0, max(total, 1), chunk_frames):
            cols, fault = rd.columns(lo, min(lo + chunk_frames, total))
            out = _frames(cols, start, src, n_error if lo == 0 else 0, n_remote if lo == 0 else 0)
            if lo == 0:
                out.notes[:0] = notes
            if fault:
                if not keep_going:
                    raise TcalError(fault, path=path)
                yield out
                raise PartialDataError(fault, path=path)
            yield out
        if faults:
            raise PartialDataError(faults[0], path=path)
        return
    parts = []
    for rd in readers:
        cols, fault = rd.columns(0, rd.recs.n)
        if fault:
            if not keep_going:
                raise TcalError(fault, path=path)
            faults.append(fault)
        parts.append(cols)
    width = max(p["data"].shape[1] for p in parts)
    for p in parts:
        p["data"] = np.pad(p["data"], ((0, 0), (0, width - p["data"].shape[1])))
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = np.argsort(cat["time"], kind="stable")
    cat = {k: v[order] for k, v in cat.items()}
    n = len(order)
    for lo in range(0, max(n, 1), chunk_frames):
        sl = slice(lo, lo + chunk_frames)
        out = _frames({k: v[sl] for k, v in cat.items()}, start, src, n_error if lo == 0 else 0,
                      n_remote if lo == 0 else 0)
        if lo == 0:
            out.notes[:0] = notes
        yield out
    if faults:
        raise PartialDataError(faults[0], path=path)
