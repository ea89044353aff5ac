"""What a CAN log contains (`tcal info`): format, start time, duration, frames and, per identifier, count,
mean rate, DLC, J1939 PGN/SA and the DBC message it matches; the channels a mapping would give.

Library entry point: `log_info(path, dbc=None, map_path=None) -> dict` (the keys of `tcal info --json`,
contract §5). Like `cantools dump` for a DBC or asammdf's `info` for an MF4, but for any log tcal reads.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import TcalError
from . import j1939 as _j1939
from .frames import Frames


def iso_utc(epoch_s: float | None) -> str | None:
    """Epoch seconds → UTC ISO 8601 with microseconds and a `Z`-free `+00:00` offset (None stays None)."""
    if epoch_s is None:
        return None
    return datetime.fromtimestamp(float(epoch_s), UTC).isoformat(timespec="microseconds")


def id_table(frames: Frames) -> list[dict[str, Any]]:
    """One row per (identifier, 11/29-bit): count, mean rate, DLC; PGN and source address for 29-bit ids.

    rate_hz = (count - 1) / (last - first timestamp of that id); None for a single frame or zero span.
    dlc is the most frequent data length; `dlcs` lists every length seen when there are several; `buses` the
    0-based bus channels it is on (with `bus_counts` when several: two networks or a gateway's copy, which
    decode does not mix).
    Rows are ordered by identifier (11-bit first).
    """
    if len(frames) == 0:
        return []
    key = frames.arbitration_id.astype(np.int64) | (frames.is_extended.astype(np.int64) << 32)
    order = np.lexsort((frames.time, key))
    k_sorted = key[order]
    uniq, first, counts = np.unique(k_sorted, return_index=True, return_counts=True)
    t_sorted = frames.time[order]
    dlc_sorted = frames.dlc[order]
    bus_sorted = frames.channel[order]
    rows = []
    for u, f, c in zip(uniq.tolist(), first.tolist(), counts.tolist(), strict=True):
        span = float(t_sorted[f + c - 1] - t_sorted[f])
        dl, dn = np.unique(dlc_sorted[f:f + c], return_counts=True)
        ext = bool(u >> 32)
        can_id = int(u & 0x1FFFFFFF)
        row: dict[str, Any] = {
            "id": f"0x{can_id:08X}" if ext else f"0x{can_id:03X}", "extended": ext, "count": int(c),
            "rate_hz": (c - 1) / span if c > 1 and span > 0 else None,
            "dlc": int(dl[np.argmax(dn)]),
            "pgn": _j1939.pgn_of(can_id) if ext else None,
            "source_address": (can_id & 0xFF) if ext else None,
            "message": None,
        }
        if dl.size > 1:
            row["dlcs"] = [int(x) for x in dl]
        bu, bn = np.unique(bus_sorted[f:f + c], return_counts=True)
        row["buses"] = [int(x) for x in bu]
        if bu.size > 1:
            row["bus_counts"] = {str(int(x)): int(k) for x, k in zip(bu, bn, strict=True)}
        rows.append(row)
    return rows


def _match_messages(rows: list[dict[str, Any]], plan: Any) -> None:
    """Fill each row's `message` with the DBC message decode would use for that identifier (exact id, else
    J1939 PGN), in place."""
    from .decode import match_messages

    if not rows:
        return
    ids = np.array([int(r["id"], 16) for r in rows], np.uint32)
    ext = np.array([r["extended"] for r in rows], bool)
    idx = match_messages(plan, ids, ext)
    for r, i in zip(rows, idx.tolist(), strict=True):
        r["message"] = plan.messages[i].name if i >= 0 else None
        if i >= 0 and min(r.get("dlcs", [r["dlc"]])) < plan.messages[i].length <= 8:  # longer: decoded in part
            r["dbc_length"] = plan.messages[i].length  # decode refuses the shorter frames


def _transport(frames: Frames) -> list[dict[str, Any]]:
    """J1939 transport-protocol messages reassembled from the log: PGN, source address, count."""
    if len(frames) == 0 or not frames.is_extended.any():
        return []
    tp = _j1939.reassemble(frames.time - frames.time.min(), frames.arbitration_id, frames.is_extended,
                           frames.dlc.astype(np.int32), frames.data, bus=frames.channel)
    if tp.time.size == 0:
        return []
    ids, counts = np.unique(tp.arbitration_id, return_counts=True)
    return [{"pgn": _j1939.pgn_of(int(i)), "source_address": int(i) & 0xFF, "count": int(c),
             "id": f"0x{int(i):08X}"} for i, c in zip(ids.tolist(), counts.tolist(), strict=True)]


def log_info(path: str | Path, dbc: str | Path | None = None, map_path: str | Path | None = None, *,
             tz: str | None = None, fmt: str | None = None) -> dict[str, Any]:
    """Summary of the log at `path` (see the module docstring).

    With `dbc` (or none: the reference machine's DBC) each identifier names the message decode would match
    and `channels` lists the canonical channels the mapping (`map_path`, or the DBC's canonical names) would
    fill from this log; `unmatched_channels` those whose message the log lacks.
    """
    from .decode import order_note, reference_dbc, resolve_inputs
    from .readers import log_format, read_log

    path = Path(path)
    frames = read_log(path, fmt, tz=tz)
    n = len(frames)
    t0 = float(frames.time.min()) if n else None
    rows = id_table(frames)
    from .dbc import load_plan

    dbc_path = Path(dbc) if dbc is not None else reference_dbc()
    plan = load_plan(dbc_path)
    _match_messages(rows, plan)
    tp = _transport(frames)
    for t in tp:
        t["message"] = _tp_message(plan, t["id"])
    present = {r["message"] for r in rows if r["message"]} | {t["message"] for t in tp if t["message"]}
    channels: list[str] = []
    missing: list[str] = []
    mapping_note = None
    try:
        _, mapping = resolve_inputs(dbc_path if dbc is not None else None, map_path)
    except TcalError as exc:
        if map_path is not None:
            raise
        mapping, mapping_note = [], str(exc)
    on_bus = {(r["message"], b) for r in rows if r["message"] for b in r["buses"]}
    tp_names = {t["message"] for t in tp if t["message"]}
    for c in mapping:  # a mapping's `bus` needs the message on that bus
        found = c.message in present and (c.bus is None or (c.message, c.bus) in on_bus or c.message in tp_names)
        (channels if found else missing).append(c.channel)
    # a channel with several sources (a fallback message) is in the log if any of them is, and listed once
    channels = list(dict.fromkeys(channels))
    missing = [c for c in dict.fromkeys(missing) if c not in channels]
    out: dict[str, Any] = {
        "log": str(path), "format": log_format(path, fmt),
        "start_time": iso_utc(t0) if frames.start_time is not None and t0 is not None else None,
        "duration_s": float(frames.time.max() - t0) if n else 0.0,
        "frames": n, "error_frames": int(frames.n_error), "remote_frames": int(frames.n_remote),
        "dbc": str(dbc_path), "ids": rows, "transport": tp,
        "matched_frames": int(sum(r["count"] for r in rows if r["message"])),
        "channels": channels, "unmatched_channels": missing, "notes": list(frames.notes),
    }
    out["buses"] = sorted({int(b) for b in np.unique(frames.channel)}) if n else []
    short = [f"{r['id']} {r['message']} ({'/'.join(map(str, r.get('dlcs', [r['dlc']])))} vs {r['dbc_length']})"
             for r in rows if "dbc_length" in r]
    if short:
        out["notes"].append(f"{len(short)} identifier(s) have frames shorter than their DBC message, which decode "
                            f"does not decode: {', '.join(short[:5])}{' …' if len(short) > 5 else ''}")
    shared = [r["id"] for r in rows if len(r["buses"]) > 1]
    if shared:
        out["notes"].append(f"{len(shared)} identifier(s) on several buses ({', '.join(shared[:5])}"
                            f"{' …' if len(shared) > 5 else ''}): decode takes each message from its busiest bus "
                            "unless --bus or bus = N in the mapping chooses")
    backwards = order_note(frames.time)
    if backwards:
        out["notes"].append(backwards)
    if mapping_note:
        out["notes"].append(f"no canonical channels: {mapping_note}")
    return out


def _tp_message(plan: Any, hex_id: str) -> str | None:
    """DBC message a reassembled transport message with this 29-bit id matches (by PGN), or None."""
    from .decode import match_messages

    i = int(match_messages(plan, np.array([int(hex_id, 16)], np.uint32), np.ones(1, bool), np.ones(1, bool))[0])
    return plan.messages[i].name if i >= 0 else None
