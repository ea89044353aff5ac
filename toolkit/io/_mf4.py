"""ASAM MDF4 CAN bus logging (CANedge and others) → `Frames`, through asammdf, column-wise."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..errors import TcalError
from .frames import Frames


def iter_mf4(path: Path, *, tz: str | None, keep_going: bool, chunk_frames: int) -> Iterator[Frames]:
    """Data frames of every CAN_DataFrame channel group, time-sorted; CAN_ErrorFrame / CAN_RemoteFrame
    groups are counted. BusChannel is 1-based in MDF bus logging and is shifted to 0-based.

    Times: the MDF header start time (an absolute, zone-aware instant, so `tz` is not needed) plus the
    group's time stamps. The whole file is read at once (asammdf); chunks are cut afterwards.
    """
    del tz, keep_going
    try:
        from asammdf import MDF
        from asammdf.blocks.v4_constants import FLAG_CG_BUS_EVENT
    except ImportError as exc:  # pragma: no cover
        raise TcalError(f"MF4 needs the asammdf package: {exc}", path=path) from None
    try:
        mdf = MDF(str(path))
    except Exception as exc:  # asammdf raises many types on bad files
        raise TcalError(f"cannot open MF4 file: {exc}", path=path) from None
    try:
        try:
            start = mdf.header.start_time.timestamp()
        except Exception:  # noqa: BLE001
            start = None
        parts: list[dict[str, np.ndarray]] = []
        n_error = n_remote = 0
        for gi, group in enumerate(mdf.groups):
            cg = group.channel_group
            if not cg.flags & FLAG_CG_BUS_EVENT or cg.cycles_nr == 0:
                continue
            names = [c.name for c in group.channels]
            if "CAN_ErrorFrame" in names:
                n_error += int(cg.cycles_nr)
                continue
            if "CAN_RemoteFrame" in names:
                n_remote += int(cg.cycles_nr)
                continue
            if "CAN_DataFrame" not in names:
                continue
            try:
                sig = mdf.get("CAN_DataFrame", gi, raw=False)
            except Exception as exc:  # noqa: BLE001
                raise TcalError(f"cannot read CAN_DataFrame group {gi}: {exc}", path=path) from None
            rec = sig.samples
            fields = rec.dtype.names

            nrec = len(rec)

            def col(name: str, default, _rec=rec, _fields=fields, _n=nrec) -> np.ndarray:
                key = f"CAN_DataFrame.{name}"
                return np.asarray(_rec[key]) if key in _fields else np.full(_n, default)

            raw_id = col("ID", 0).astype(np.uint32)
            dlen = col("DataLength", 0).astype(np.int64)
            data = np.asarray(rec["CAN_DataFrame.DataBytes"], np.uint8)
            if data.ndim == 1:
                data = data.reshape(len(rec), -1)
            stored = data.shape[1]
            short = dlen > stored
            parts.append({
                "time": np.asarray(sig.timestamps, np.float64),
                "channel": (col("BusChannel", 1).astype(np.int16) - 1),
                "id": raw_id & 0x1FFFFFFF,
                "ext": col("IDE", 0).astype(bool) | ((raw_id & 0x80000000) != 0),
                "dlc": np.minimum(dlen, stored).astype(np.uint8),
                "data": data,
                "fd": col("EDL", 0).astype(bool),
                "short": short,
            })
    finally:
        mdf.close()
    if not parts:
        yield Frames(np.zeros(0), np.zeros(0, np.int16), np.zeros(0, np.uint32), np.zeros(0, bool),
                     np.zeros(0, np.uint8), np.zeros((0, 8), np.uint8), np.zeros(0, bool), n_error, n_remote,
                     start, str(path))
        return
    n = sum(len(p["time"]) for p in parts)
    width = 64 if any(p["fd"].any() or p["dlc"].max(initial=0) > 8 for p in parts) else 8
    cat = {k: np.concatenate([p[k] for p in parts]) for k in ("time", "channel", "id", "ext", "dlc", "fd", "short")}
    data = np.zeros((n, width), np.uint8)
    row = 0
    for p in parts:
        w = min(width, p["data"].shape[1])
        data[row:row + len(p["time"]), :w] = p["data"][:, :w]
        row += len(p["time"])
    order = np.argsort(cat["time"], kind="stable")
    t = cat["time"][order] + (start or 0.0)
    notes = []
    if cat["short"].any():
        notes.append(f"{int(cat['short'].sum())} frame(s) with DataLength above the stored bytes; dlc clipped")
    mask = np.arange(width) < cat["dlc"][order][:, None]
    data = data[order] * mask
    for lo in range(0, n, chunk_frames):
        sl = slice(lo, lo + chunk_frames)
        yield Frames(t[sl], cat["channel"][order][sl], cat["id"][order][sl], cat["ext"][order][sl],
                     cat["dlc"][order][sl], np.ascontiguousarray(data[sl]).astype(np.uint8), cat["fd"][order][sl],
                     n_error if lo == 0 else 0, n_remote if lo == 0 else 0, start, str(path),
                     notes if lo == 0 else [])
