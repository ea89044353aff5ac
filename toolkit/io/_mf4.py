"""ASAM MDF4 CAN bus logging (CANedge and others) → `Frames`, through asammdf, column-wise."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..errors import PartialDataError, TcalError
from .frames import Frames


def _columns(sig, path: Path, gi: int) -> dict[str, np.ndarray]:
    """Frames columns of one asammdf Signal of the CAN_DataFrame structure (records of one group)."""
    rec = sig.samples
    fields = rec.dtype.names or ()
    n = len(rec)

    def col(name: str, default) -> np.ndarray:
        key = f"CAN_DataFrame.{name}"
        return np.asarray(rec[key]) if key in fields else np.full(n, default)

    if "CAN_DataFrame.DataBytes" not in fields or "CAN_DataFrame.ID" not in fields:
        raise TcalError(f"CAN_DataFrame group {gi} has no ID/DataBytes channels", path=path)
    raw_id = col("ID", 0).astype(np.uint32)
    data = np.asarray(rec["CAN_DataFrame.DataBytes"], np.uint8)
    if data.ndim == 1:
        data = data.reshape(n, -1)
    stored = data.shape[1]
    dlen = col("DataLength", stored).astype(np.int64)
    dlc = np.minimum(dlen, stored)
    data = data * (np.arange(stored) < dlc[:, None])  # bytes past DataLength are not data
    return {
        "time": np.asarray(sig.timestamps, np.float64),
        "channel": col("BusChannel", 1).astype(np.int16) - 1,
        "id": raw_id & 0x1FFFFFFF,
        "ext": col("IDE", 0).astype(bool) | ((raw_id & 0x80000000) != 0),
        "dlc": dlc.astype(np.uint8),
        "data": data.astype(np.uint8),
        "fd": col("EDL", 0).astype(bool),
        "short": dlen > stored,
    }


UNFINISHED_NOTE = ("unfinalized MF4 ('UnFinMF', as loggers write while recording): record counts come from the "
                   "data present, so a file cut at a record boundary reads as a shorter log")


def _frames(cols: dict[str, np.ndarray], start: float | None, src: str, n_error: int, n_remote: int) -> Frames:
    width = 64 if cols["fd"].any() or cols["dlc"].max(initial=0) > 8 else 8
    n = len(cols["time"])
    data = np.zeros((n, width), np.uint8)
    w = min(width, cols["data"].shape[1])
    data[:, :w] = cols["data"][:, :w]
    notes = []
    if cols["short"].any():
        notes.append(f"{int(cols['short'].sum())} frame(s) with DataLength above the stored bytes; dlc clipped")
    return Frames(cols["time"] + (start or 0.0), cols["channel"], cols["id"], cols["ext"], cols["dlc"], data,
                  cols["fd"], n_error, n_remote, start, src, notes)


def _open(mdf_class, src: str):
    """(MDF, None) or (None, message). asammdf's half-built MDF4 raises in __del__ when opening fails; that
    noise is swallowed here (it would otherwise reach sys.unraisablehook)."""
    import contextlib
    import gc
    import io
    import logging
    import sys

    hook = sys.unraisablehook
    sys.unraisablehook = lambda _unraisable: None
    log = logging.getLogger("asammdf")
    was_disabled = log.disabled
    log.disabled = True  # asammdf logs tracebacks of the problems it then raises; the message is enough
    try:
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # asammdf prints tracebacks of what it then raises
                return mdf_class(src), None
        except Exception as exc:  # noqa: BLE001 - asammdf raises many types on bad files
            problem = str(exc) or type(exc).__name__
        gc.collect()
        return None, problem
    finally:
        sys.unraisablehook = hook
        log.disabled = was_disabled


def unfinished_tail(path: Path) -> str | None:
    """For an unfinalized MF4 whose last DT block runs to the end of the file (length not yet written), walk
    the records of each data group and say where the last one is cut, if it is (None: ends on a record).

    Raw MDF 4 blocks (ASAM MDF 4.1 §4.4–4.12): HD → DG chain → CG chain (record id, data bytes, invalidation
    bytes, VLSD flag); records are `record id + fixed bytes`, or `record id + uint32 length + bytes` for VLSD.
    """
    import struct

    try:
        raw = path.read_bytes()
    except OSError:
        return None

    def block(at: int) -> tuple[bytes, int, list[int]] | None:
        if at <= 0 or at + 24 > len(raw):
            return None
        ident, length, nlinks = raw[at:at + 4], *struct.unpack_from("<QQ", raw, at + 8)
        if nlinks > 1000 or at + 24 + 8 * nlinks > len(raw):
            return None
        return ident, int(length), list(struct.unpack_from(f"<{nlinks}Q", raw, at + 24))

    hd = block(64)
    if hd is None or hd[0] != b"##HD" or not hd[2]:
        return None
    dg_at, seen = hd[2][0], 0
    while dg_at and seen < 1000:
        seen += 1
        dg = block(dg_at)
        if dg is None or dg[0] != b"##DG" or len(dg[2]) < 3:
            return None
        rec_id_size = raw[dg_at + 24 + 8 * len(dg[2])]
        data_at = dg[2][2]
        dt = block(data_at)
        if dt is not None and dt[0] == b"##DT" and dt[1] <= 24 and rec_id_size in (1, 2, 4, 8):
            sizes: dict[int, int] = {}  # record id → fixed size, or -1 for VLSD
            cg_at = dg[2][1]
            while cg_at:
                cg = block(cg_at)
                if cg is None or cg[0] != b"##CG":
                    return None
                d = cg_at + 24 + 8 * len(cg[2])
                rid, _cycles, flags = struct.unpack_from("<QQH", raw, d)
                nbytes, ninval = struct.unpack_from("<II", raw, d + 24)
                sizes[int(rid)] = -1 if flags & 1 else int(nbytes + ninval)
                cg_at = cg[2][0]
            fmt = {1: "<B", 2: "<H", 4: "<I", 8: "<Q"}[rec_id_size]
            pos, end, k = data_at + 24, len(raw), 0
            while pos < end:
                if pos + rec_id_size > end:
                    return f"truncated: record {k + 1} of data group {seen - 1} at file byte {pos} is cut"
                rid = struct.unpack_from(fmt, raw, pos)[0]
                size = sizes.get(int(rid))
                if size is None:
                    return (f"corrupt: unknown record id {rid} at file byte {pos} (record {k + 1} of data group "
                            f"{seen - 1})")
                body = pos + rec_id_size
                if size < 0:
                    if body + 4 > end:
                        return f"truncated: record {k + 1} of data group {seen - 1} at file byte {pos} is cut"
                    size = 4 + struct.unpack_from("<I", raw, body)[0]
                if body + size > end:
                    return (f"truncated or corrupt: record {k + 1} of data group {seen - 1} at file byte {pos} is "
                            f"cut ({end - body} of {size} bytes present)")
                pos, k = body + size, k + 1
        dg_at = dg[2][0]
    return None


def _short(gi: int, total: int, got: int) -> str:
    return f"truncated: CAN_DataFrame group {gi} declares {total} records, only {got} are readable (frame {got + 1})"


def iter_mf4(path: Path, *, tz: str | None, keep_going: bool, chunk_frames: int) -> Iterator[Frames]:
    """`_iter_mf4` with asammdf's logger silenced (it logs tracebacks of problems that tcal reports in one line)."""
    import logging

    log = logging.getLogger("asammdf")
    was_disabled = log.disabled
    log.disabled = True
    try:
        yield from _iter_mf4(path, tz=tz, keep_going=keep_going, chunk_frames=chunk_frames)
    finally:
        log.disabled = was_disabled


def _iter_mf4(path: Path, *, tz: str | None, keep_going: bool, chunk_frames: int) -> Iterator[Frames]:
    """Data frames of every CAN_DataFrame channel group; CAN_ErrorFrame / CAN_RemoteFrame groups are counted.

    BusChannel is 1-based in MDF bus logging and is shifted to 0-based. Times: the MDF header start time (a
    zone-aware instant, so `tz` is not needed) plus the group's time stamps. One data group (the usual case)
    is read `chunk_frames` records at a time; several groups are read whole and merged by time. A file cut
    short (fewer records than its channel group declares) is an error naming the first missing frame; with
    `keep_going` (single group) the records before it are yielded, then PartialDataError.
    """
    del tz
    try:
        from asammdf import MDF
        from asammdf.blocks.v4_constants import FLAG_CG_BUS_EVENT
    except ImportError as exc:  # pragma: no cover
        raise TcalError(f"MF4 needs the asammdf package: {exc}", path=path) from None
    src = str(path)
    with open(path, "rb") as fh:
        unfinished = fh.read(8) == b"UnFinMF "
    cut = unfinished_tail(path) if unfinished else None
    if cut is not None and not keep_going:
        raise TcalError(cut, path=path)
    mdf, problem = _open(MDF, src)
    if mdf is None:
        raise TcalError(f"cannot open MF4 file: {problem}", path=path)
    try:
        try:
            start = mdf.header.start_time.timestamp()
        except Exception:  # noqa: BLE001
            start = None
        groups: list[tuple[int, int]] = []
        n_error = n_remote = 0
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
                groups.append((gi, int(cg.cycles_nr)))

        def get(gi: int, offset: int = 0, count: int | None = None):
            import contextlib
            import io

            try:
                with contextlib.redirect_stdout(io.StringIO()):
                    return mdf.get("CAN_DataFrame", gi, record_offset=offset, record_count=count, raw=False)
            except Exception as exc:  # noqa: BLE001
                raise TcalError(f"cannot read CAN_DataFrame group {gi} at record {offset}: {exc}",
                                path=path) from None

        if not groups:
            out = Frames.empty(source=src)
            out.n_error, out.n_remote, out.start_time = n_error, n_remote, start
            yield out
            return
        if len(groups) == 1:
            gi, total = groups[0]
            for lo in range(0, total, chunk_frames):
                want = min(chunk_frames, total - lo)
                cols = _columns(get(gi, lo, want), path, gi)
                got = len(cols["time"])
                if got < want:  # asammdf returns what the (cut) data blocks hold without complaint
                    fault = _short(gi, total, lo + got)
                    if not keep_going:
                        raise TcalError(fault, path=path)
                    yield _frames(cols, start, src, n_error if lo == 0 else 0, n_remote if lo == 0 else 0)
                    raise PartialDataError(fault, path=path)
                out = _frames(cols, start, src, n_error if lo == 0 else 0, n_remote if lo == 0 else 0)
                if lo == 0 and unfinished:
                    out.notes.append(UNFINISHED_NOTE)
                yield out
            if cut is not None:
                raise PartialDataError(cut, path=path)
            return
        parts = [_columns(get(gi), path, gi) for gi, _n in groups]
        for (gi, total), p in zip(groups, parts, strict=True):
            if len(p["time"]) < total:
                raise TcalError(_short(gi, total, len(p["time"])), path=path)
    finally:
        mdf.close()
    width = max(p["data"].shape[1] for p in parts)
    for p in parts:
        p["data"] = np.pad(p["data"], ((0, 0), (0, width - p["data"].shape[1])))
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = np.argsort(cat["time"], kind="stable")
    cat = {k: v[order] for k, v in cat.items()}
    n = len(order)
    for lo in range(0, n, chunk_frames):
        sl = slice(lo, lo + chunk_frames)
        out = _frames({k: v[sl] for k, v in cat.items()}, start, src, n_error if lo == 0 else 0,
                      n_remote if lo == 0 else 0)
        if lo == 0 and unfinished:
            out.notes.append(UNFINISHED_NOTE)
        yield out
    if cut is not None:
        raise PartialDataError(cut, path=path)
