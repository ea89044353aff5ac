"""Log → canonical SI signals: read frames, reassemble J1939 transport, decode with the plan, map, tabulate.

Library entry point: `decode_log(...) -> DecodeResult` (`.signals`: pandas DataFrame with `time` in s from
the first frame plus canonical SI channels; `.stats`: the counts of contract §5).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import PartialDataError, TcalError
from ..outputs import check_outputs
from . import j1939 as _j1939
from .dbc import DecodePlan, MessagePlan, decode_rows, load_plan
from .frames import Frames
from .info import iso_utc
from .mapping import ChannelMap, all_signals_mapping, column_units, load_mapping, primary, unit_notes
from .reference import decode_files, reference_dbc, reference_map

OUTPUT_SUFFIXES = (".parquet", ".csv")
_MAX_EXAMPLES = 5


class DecodeResult:
    """Decoded log.

    signals: DataFrame, `time` (s from the first frame of the log) + one column per channel (SI units);
        without a rate each column holds values at its own sample times, NaN elsewhere. Built on first
        access (a wide table of a long log is large; `series` alone is cheap).
    stats: frames, decoded, unknown_id, errors, duration_s, channels (contract §5) and extras
        (transport_frames, tp_messages, unknown_examples, error_examples, notes, start_time, ...).
    series: channel → (time s, SI values) at the channel's own sample times (before any resampling).
    """

    def __init__(self, stats: dict[str, Any], series: dict[str, tuple[np.ndarray, np.ndarray]],
                 table: Callable[[], Any]) -> None:
        self.stats = stats
        self.series = series
        self._table = table
        self._signals: Any = None

    @property
    def signals(self) -> Any:
        if self._signals is None:
            self._signals = self._table()
        return self._signals

    def __repr__(self) -> str:
        return f"DecodeResult(frames={self.stats['frames']}, channels={self.stats['channels']})"


_CACHE_FORMAT = 1


def _cache_file(dbc_bytes: bytes, map_bytes: bytes | None) -> Path | None:
    """Where a compiled plan + mapping for these file contents is cached (None: caching disabled).

    `TCAL_CACHE_DIR` (empty string disables), else `$XDG_CACHE_HOME/tcal` or `~/.cache/tcal`.
    """
    import hashlib
    import os
    from importlib.metadata import version

    root = os.environ.get("TCAL_CACHE_DIR")
    if root == "":
        return None
    if root is None:
        root = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
                            "tcal")
    h = hashlib.sha256()
    for part in (str(_CACHE_FORMAT), version("cantools"), version("pint")):
        h.update(part.encode())
    here = Path(__file__).resolve()
    for src in (here.parent / "dbc.py", here.parent / "mapping.py", here.parent / "j1939.py",
                here.parent.parent / "units.py"):  # the code that compiles plans and unit factors
        h.update(src.read_bytes() if src.is_file() else b"")
    h.update(dbc_bytes)
    h.update(b"\0map\0" + (map_bytes if map_bytes is not None else b"<default>"))
    return Path(root) / "decode-plans" / f"{h.hexdigest()[:40]}.json"


def _load_cached(cache: Path | None, dbc_path: Path) -> tuple[DecodePlan, list[ChannelMap]] | None:
    import json

    if cache is None or not cache.is_file():
        return None
    try:
        d = json.loads(cache.read_text(encoding="utf-8"))
        if d.get("key") != cache.stem or d.get("digest") != _digest(d["plan"], d["mapping"]):
            return None  # altered, or not built from these inputs: rebuild (and overwrite) it
        plan = DecodePlan.from_dict(d["plan"], str(dbc_path))
        return plan, [ChannelMap(**c) for c in d["mapping"]]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def _digest(plan: Any, mapping: Any) -> str:
    """SHA-256 of a cached plan + mapping as canonical JSON: a cache entry must still be what was stored."""
    import hashlib
    import json

    text = json.dumps({"plan": plan, "mapping": mapping}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _store_cached(cache: Path | None, plan: DecodePlan, mapping: list[ChannelMap]) -> None:
    import dataclasses
    import json

    if cache is None:
        return
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        from ..atomic import write_text_atomic

        body = json.loads(json.dumps({"plan": plan.to_dict(), "mapping": [dataclasses.asdict(c) for c in mapping]}))
        body.update(key=cache.stem, digest=_digest(body["plan"], body["mapping"]))
        write_text_atomic(cache, json.dumps(body), immediate=True)  # a cache is not a command's output
    except (OSError, TcalError):
        pass  # a read-only home is no reason to fail a decode


def resolve_inputs(dbc: str | Path | None, mapping: str | Path | None,
                   all_signals: bool = False) -> tuple[DecodePlan, list[ChannelMap]]:
    """Compiled plan + channel mapping of a DBC and mapping file (None: see `decode_log`).

    Cached by file contents, so a repeat run needs neither cantools nor pint. `all_signals`: every DBC signal
    as a `Message.Signal` channel (no mapping file allowed then).
    """
    if all_signals and mapping is not None:
        raise TcalError("give either a mapping (--map) or --all-signals, not both", path=mapping)
    if dbc is None:
        dbc = reference_dbc()
        if mapping is None and not all_signals:
            mapping = reference_map()
    dbc = Path(dbc)
    cache = None
    if dbc.is_file() and dbc.suffix.lower() == ".dbc" and (
            mapping is None or (Path(mapping).is_file() and Path(mapping).suffix.lower() == ".toml")):
        dbc_bytes = dbc.read_bytes()
        if mapping is None and not all_signals and dbc_bytes == reference_dbc().read_bytes():
            mapping = reference_map()
        map_key = b"<all-signals>" if all_signals else None if mapping is None else Path(mapping).read_bytes()
        cache = _cache_file(dbc_bytes, map_key)
        hit = _load_cached(cache, dbc)
        if hit is not None:
            return hit
    plan = load_plan(dbc)
    channels = all_signals_mapping(plan) if all_signals else load_mapping(mapping, plan)
    if not channels:
        raise TcalError("the DBC has no signals" if all_signals else "no DBC signal is named like a canonical "
                        "channel; give a mapping file (--map)", path=dbc)
    _store_cached(cache, plan, channels)
    return plan, channels


def _lookup(keys: np.ndarray, values: np.ndarray, query: np.ndarray) -> np.ndarray:
    """values[i] where keys[i] == query (keys sorted), else -1."""
    if keys.size == 0:
        return np.full(query.shape, -1, np.int32)
    pos = np.minimum(np.searchsorted(keys, query), keys.size - 1)
    return np.where(keys[pos] == query, values[pos], -1).astype(np.int32)


def _table(pairs: dict[int, int]) -> tuple[np.ndarray, np.ndarray]:
    k = np.array(sorted(pairs), dtype=np.int64)
    return k, np.array([pairs[int(x)] for x in k], dtype=np.int32)


def match_messages(plan: DecodePlan, can_id: np.ndarray, is_ext: np.ndarray,
                   from_tp: np.ndarray | None = None) -> np.ndarray:
    """Index into `plan.messages` of the message each frame decodes as (-1: unknown).

    An exact identifier match wins; otherwise extended frames match J1939 messages by PGN, and messages
    reassembled from J1939 transport (`from_tp`) match any extended DBC message by PGN.
    """
    exact: dict[int, int] = {}
    by_pgn: dict[int, int] = {}
    any_pgn: dict[int, int] = {}
    for i, m in enumerate(plan.messages):
        exact.setdefault(m.frame_id | (int(m.is_extended) << 31), i)
        if m.pgn is not None:
            any_pgn.setdefault(m.pgn, i)
            if m.j1939:
                by_pgn.setdefault(m.pgn, i)
    key = can_id.astype(np.int64) | (is_ext.astype(np.int64) << 31)
    idx = _lookup(*_table(exact), key)
    if by_pgn or (from_tp is not None and any_pgn):
        rest = np.flatnonzero((idx < 0) & is_ext)
        if rest.size:
            pgn = _j1939.pgn_array(can_id[rest]).astype(np.int64)
            found = _lookup(*_table(by_pgn), pgn)
            if from_tp is not None:
                tp_rows = from_tp[rest]
                found[tp_rows] = _lookup(*_table(any_pgn), pgn[tp_rows])
            idx[rest] = found
    return idx


class MappingBusError(TcalError):
    """A mapped channel's `bus = N` has none of its message's frames while other buses have them (and no
    alternative of the channel is in the log): the mapping does not fit the log, like `--bus N` naming a bus
    the log lacks — an error, not a column of NaN that replay and validate then report as a missing channel."""


@dataclass
class _Rows:
    time: np.ndarray
    can_id: np.ndarray
    is_ext: np.ndarray
    length: np.ndarray
    data: np.ndarray
    frame_no: np.ndarray  # index in the log's frames (TP messages: their last TP.DT frame)
    bus: np.ndarray  # 0-based bus channel (TP messages: that of their last TP.DT frame)


def _pick_source(m: MessagePlan, sa: np.ndarray, cmap: ChannelMap, notes: list[str]) -> np.ndarray | None:
    """Row mask for the channel's source address (None: all rows)."""
    if not m.j1939:
        return None
    if cmap.source_address is not None:
        return sa == cmap.source_address
    if sa.size == 0 or np.all(sa == sa[0]):
        return None
    present, counts = np.unique(sa, return_counts=True)
    if present.size <= 1:
        return None
    if m.source_address is not None and m.source_address not in (0xFE, 0xFF) and m.source_address in present:
        chosen = m.source_address
    else:
        chosen = int(present[np.argmax(counts)])
    others = ", ".join(f"0x{int(p):02X}" for p in present if p != chosen)
    notes.append(f"{cmap.channel}: {m.name} sent by several source addresses; using 0x{chosen:02X} "
                 f"(also {others}); set source_address in the mapping to choose")
    return sa == chosen


def _pick_bus(m: MessagePlan, bus: np.ndarray, cmap: ChannelMap, notes: list[str]) -> np.ndarray | None:
    """Row mask for the bus the channel's frames come from (None: all rows): the mapping's `bus`, else, when the
    message is on several buses (two networks, a gateway's copy), the one with most of its frames, with a note —
    two ECUs' values interleaved in one column would be a sawtooth of wrong numbers."""
    if cmap.bus is not None:
        return bus == cmap.bus
    if bus.size == 0 or np.all(bus == bus[0]):
        return None
    present, counts = np.unique(bus, return_counts=True)
    chosen = int(present[np.argmax(counts)])
    others = ", ".join(f"{int(p)} ({int(c)})" for p, c in zip(present, counts, strict=True) if p != chosen)
    notes.append(f"{m.name} is on several buses: using bus {chosen} ({int(counts.max())} frames; also bus {others}); "
                 "--bus or bus = N in the mapping chooses")
    return bus == chosen


def _pick_destination(m: MessagePlan, da: np.ndarray, cmap: ChannelMap, notes: list[str]) -> np.ndarray | None:
    """Row mask for a J1939 PDU1 message's destination (None: all rows): the mapping's `destination_address`,
    else, when the frames go to several destinations (TSC1 to the engine and to a retarder are two commands),
    the DBC identifier's destination if the log has it, else the most frequent, with a note."""
    if not m.j1939 or (m.frame_id >> 16) & 0xFF >= _j1939.PF_PDU2:
        return None
    if cmap.destination_address is not None:
        return da == cmap.destination_address
    present, counts = np.unique(da, return_counts=True)
    if present.size <= 1:
        return None
    own = (m.frame_id >> 8) & 0xFF
    chosen = own if own in present else int(present[np.argmax(counts)])
    others = ", ".join(f"0x{int(p):02X}" for p in present if p != chosen)
    notes.append(f"{cmap.channel}: {m.name} sent to several destination addresses; using 0x{chosen:02X} "
                 f"(also {others}); set destination_address in the mapping to choose")
    return da == chosen


def _pick_rows(m: MessagePlan, sa: np.ndarray, bus: np.ndarray, cmap: ChannelMap,
               notes: list[str], da: np.ndarray | None = None) -> np.ndarray | None:
    """Indices of the rows of message `m` the channel uses (None: all): a named source address first, then one
    bus (`_pick_bus`), then one sender among what is left (`_pick_source`), then one destination of a PDU1
    message (`_pick_destination`)."""
    rows = np.arange(sa.size)
    if cmap.source_address is not None and m.j1939:
        rows = rows[sa == cmap.source_address]
    mask = _pick_bus(m, bus[rows], cmap, notes)
    if mask is not None:
        rows = rows[mask]
    if cmap.source_address is None:
        mask = _pick_source(m, sa[rows], cmap, notes)
        if mask is not None:
            rows = rows[mask]
    if da is not None:
        mask = _pick_destination(m, da[rows], cmap, notes)
        if mask is not None:
            rows = rows[mask]
    return None if rows.size == sa.size else rows


def decode_frames(frames: Frames, plan: DecodePlan, mapping: list[ChannelMap], *, rate: float | None = None,
                  start: float | None = None, stop: float | None = None, bus: int | None = None) -> DecodeResult:
    """Decode `frames` with `plan` and `mapping` (see `decode_log`)."""
    check_window(rate, start, stop)
    n_total = len(frames)
    notes = list(frames.notes)
    backwards = order_note(frames.time)
    if backwards:
        notes.append(backwards)
    notes.extend(unit_notes(mapping))
    if n_total == 0:
        notes.append("the log has no data frames")
    t0 = float(np.min(frames.time)) if n_total else 0.0
    rel = frames.time - t0
    edge_of: np.ndarray | None = None  # per kept frame: a neighbour just outside the window (for --rate)
    on_bus = None
    if bus is not None:
        on_bus = frames.channel == bus
        if n_total and not on_bus.any():
            have = ", ".join(str(int(b)) for b in np.unique(frames.channel))
            raise TcalError(f"--bus {bus}: no frame on that bus (the log's buses: {have}; see tcal info)",
                            path=frames.source or None)
    if start is not None or stop is not None or on_bus is not None:
        keep = np.ones(n_total, bool) if on_bus is None else on_bus.copy()
        if start is not None:
            keep &= rel >= start
        if stop is not None:
            keep &= rel <= stop
        if n_total and not keep.any():
            span = float(rel[on_bus].max() if on_bus is not None else rel.max())
            raise TcalError(f"the window --start {start if start is not None else 0:g} … --stop "
                            f"{stop if stop is not None else span:g} s holds no frame (the log spans 0 … {span:.6g} s "
                            "from its first frame)", path=frames.source or None)
        inside = keep
        if rate is not None:  # the samples just outside the window interpolate the grid's first and last rows
            edges = _edge_frames(frames, rel, plan, start, stop)
            keep = keep | (edges if on_bus is None else edges & on_bus)
        frames = frames.select(keep)
        frame_no = np.flatnonzero(keep)
        rel = rel[keep]
        if rate is not None and (start is not None or stop is not None):
            edge_of = ~inside[keep]
    else:
        frame_no = np.arange(n_total)
    n = len(frames) - (int(edge_of.sum()) if edge_of is not None else 0)  # frames in the window
    dlc = frames.dlc.astype(np.int32)
    uses_tp = plan.j1939 or any(m.is_extended and m.length > 8 for m in plan.messages)
    tp = None
    if uses_tp and n:
        tp = _j1939.reassemble(rel, frames.arbitration_id, frames.is_extended, dlc, frames.data, bus=frames.channel)
    if tp is not None and tp.time.size:
        tp_frame = np.searchsorted(rel, tp.time) if np.all(np.diff(rel) >= 0) else np.zeros(tp.time.size, int)
        plain = ~tp.consumed
        width = max(frames.data.shape[1], tp.data.shape[1])
        rows = _Rows(
            np.concatenate([rel[plain], tp.time]),
            np.concatenate([frames.arbitration_id[plain], tp.arbitration_id]),
            np.concatenate([frames.is_extended[plain], np.ones(tp.time.size, bool)]),
            np.concatenate([dlc[plain], tp.length]),
            np.concatenate([np.pad(frames.data[plain], ((0, 0), (0, width - frames.data.shape[1]))),
                            np.pad(tp.data, ((0, 0), (0, width - tp.data.shape[1])))]),
            np.concatenate([frame_no[plain], frame_no[np.minimum(tp_frame, max(n - 1, 0))]]),
            np.concatenate([frames.channel[plain], frames.channel[np.minimum(tp_frame, max(n - 1, 0))]]),
        )
        from_tp = np.concatenate([np.zeros(int(plain.sum()), bool), np.ones(tp.time.size, bool)])
    else:
        plain = ~tp.consumed if tp is not None else np.ones(n, bool)
        if plain.all():
            rows = _Rows(rel, frames.arbitration_id, frames.is_extended, dlc, frames.data, frame_no, frames.channel)
        else:
            rows = _Rows(rel[plain], frames.arbitration_id[plain], frames.is_extended[plain], dlc[plain],
                         frames.data[plain], frame_no[plain], frames.channel[plain])
        from_tp = None
    n_transport = int(tp.consumed.sum()) if tp is not None else 0

    msg_idx = match_messages(plan, rows.can_id, rows.is_ext, from_tp)
    edge_row = (np.isin(rows.frame_no, frame_no[edge_of]) if edge_of is not None and edge_of.any()
                else np.zeros(rows.time.size, bool))  # rows of the neighbours outside the window: not counted
    unknown = (msg_idx < 0) & ~edge_row
    unknown_examples: list[str] = []
    if unknown.any():
        ids, counts = np.unique(rows.can_id[unknown], return_counts=True)
        top = np.argsort(-counts, kind="stable")[:_MAX_EXAMPLES]
        unknown_examples = [f"0x{int(ids[k]):X} x{int(counts[k])}" for k in top]

    wanted: dict[str, set[str]] = {}
    for c in mapping:
        wanted.setdefault(c.message, set()).add(c.signal)
    order = np.argsort(msg_idx.astype(np.int16) if len(plan.messages) < 32000 else msg_idx, kind="stable")  # radix
    bounds = np.searchsorted(msg_idx[order], np.arange(len(plan.messages) + 1))
    decoded = 0
    errors = tp.incomplete if tp is not None else 0
    error_examples: list[str] = list(tp.examples) if tp is not None else []
    per_msg: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray],
                             dict[str, np.ndarray]]] = {}
    fast_packet: dict[str, int] = {}
    short: dict[str, tuple[int, int, list[int]]] = {}  # message → (frames too short, frames, lengths seen)
    partial: dict[str, tuple[int, int, list[int]]] = {}  # the same for messages > 8 bytes, decoded in part
    for i, m in enumerate(plan.messages):
        sel = order[bounds[i]:bounds[i + 1]]
        if sel.size == 0:
            continue
        if m.is_extended and m.length > 8:
            # NMEA 2000 (PGN 0x1F000-0x1FFFF, ISO 11783's extended data page) sends a message longer than 8 bytes
            # as fast-packet fragments, each one 8-byte frame with a sequence counter in byte 0: decoding a
            # fragment as the whole message gives garbage, and tcal does not reassemble fast packets
            fast = (rows.length[sel] <= 8) & (((rows.can_id[sel] >> 8) & 0x3FFFF) >= 0x1F000)
            if fast.any():
                fast_packet[m.name] = int(fast.sum())
                sel = sel[~fast]
                if sel.size == 0:
                    continue
        # a message longer than classic CAN's 8 bytes (CAN FD, J1939 multi-packet) may arrive shorter — a J1939
        # message is variable length, a logger may store fewer bytes than the frame had (TSMaster's BLF): the
        # signals wholly in the bytes present are decoded (cantools' allow_truncated), the others are NaN
        trunc = m.length > 8
        res = decode_rows(m, rows.data[sel], rows.length[sel], signals=wanted.get(m.name, set()),
                          allow_truncated=trunc)
        counted = ~edge_row[sel]
        if trunc:
            part = counted & (rows.length[sel] < m.length)
            if from_tp is not None:
                part &= ~from_tp[sel]  # reassembled J1939 messages are variable length by design
            if part.any():
                partial[m.name] = (int(part.sum()), int(counted.sum()),
                                   sorted({int(x) for x in np.unique(rows.length[sel][part])}))
        n_ok = int((res.ok & counted).sum())
        decoded += n_ok
        if n_ok < int(counted.sum()):
            errors += int(counted.sum()) - n_ok
            cut = (res.error_kind == 1) & counted
            if cut.any():
                short[m.name] = (int(cut.sum()), int(counted.sum()),
                                 sorted({int(x) for x in np.unique(rows.length[sel][cut])}))
            for k in np.flatnonzero(~res.ok & counted)[: max(0, _MAX_EXAMPLES - len(error_examples))]:
                r = sel[k]
                why = (f"{int(rows.length[r])} data bytes, DBC says {m.length}" if res.error_kind[k] == 1
                       else "multiplexer value selects no signal")
                error_examples.append(f"frame {int(rows.frame_no[r])} (t={rows.time[r]:.6f} s, "
                                      f"0x{int(rows.can_id[r]):X} {m.name}): {why}")
        if m.name in wanted:
            keep = res.ok
            kept_id = rows.can_id[sel[keep]].astype(np.int64)
            per_msg[m.name] = (sel[keep], kept_id & 0xFF, rows.bus[sel[keep]], (kept_id >> 8) & 0xFF,
                               {k: v[keep] for k, v in res.values.items()},
                               {k: v[keep] for k, v in res.raw_na.items()})

    series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    absent: dict[str, list[str]] = {}
    off_bus: dict[str, str] = {}  # channel → why its mapped `bus` gave nothing while its message is on other buses
    off_key: dict[tuple[str, int | None, int | None, int | None], str] = {}  # such a pick → the message's buses
    picked: dict[tuple[str, int | None, int | None, int | None], tuple[np.ndarray, np.ndarray | None]] = {}
    for c in mapping:
        if c.channel in series and series[c.channel][0].size:
            continue  # an earlier alternative of this channel is in the log
        if c.message not in per_msg:
            series[c.channel] = (np.zeros(0), np.zeros(0))
            absent.setdefault(c.message, []).append(c.channel)
            continue
        sel, sa, on, da, values, raw_na = per_msg[c.message]
        key = (c.message, c.source_address, c.bus, c.destination_address)
        if key not in picked:  # rows (and their time order) shared by every channel of this message/source/bus
            rows_k = _pick_rows(plan.message(c.message), sa, on, c, notes, da)
            t = rows.time[sel] if rows_k is None else rows.time[sel[rows_k]]
            if t.size > 1 and np.any(np.diff(t) < 0):
                o = np.argsort(t, kind="stable")
                rows_k, t = (o if rows_k is None else rows_k[o]), t[o]
            if t.size == 0 and (c.source_address is not None or c.bus is not None
                                or c.destination_address is not None):
                where = ", ".join(w for w in (c.source_address is not None and
                                              f"source address 0x{c.source_address:02X}",
                                              c.destination_address is not None and
                                              f"destination address 0x{c.destination_address:02X}",
                                              c.bus is not None and f"bus {c.bus}") if w)
                on_sa = on if c.source_address is None else on[sa == c.source_address]
                if c.bus is not None and on_sa.size and not np.any(on_sa == c.bus):
                    off_key[key] = ", ".join(str(int(b)) for b in np.unique(on_sa))
                notes.append(f"{c.channel}: no {c.message} frames with {where}")
            elif rate is None and t.size > 1 and np.any(t[1:] == t[:-1]):
                notes.append(f"{int(np.sum(t[1:] == t[:-1]))} {c.message} frame(s) share a time stamp with another "
                             "of the same message: the table keeps the last at each time (use --rate to see both)")
            picked[key] = (t, rows_k)
        t, rows_k = picked[key]
        if key in off_key:
            off_bus[c.channel] = (f"channel {c.channel}: bus {c.bus}: no {c.message} frame on it (the log's "
                                  f"{c.message} frames are on bus {off_key[key]}"
                                  + (f"; --bus {bus} decodes only that bus" if bus is not None else "")
                                  + "); fix `bus` in the mapping, or list an alternative")
        v = values[c.signal] if rows_k is None else values[c.signal][rows_k]
        t, v = _own_samples(t, v, raw_na.get(c.signal), rows_k)
        series[c.channel] = (t, c.to_si(v))

    off_bus = {k: v for k, v in off_bus.items() if not series[k][0].size}  # no alternative filled the channel
    if off_bus:
        raise MappingBusError("; ".join(off_bus.values()))
    for name, (k, of, lengths) in short.items():
        notes.append(f"{name}: {k} of {of} frame(s) have {'/'.join(map(str, lengths))} data bytes, the DBC says "
                     f"{plan.message(name).length}: not decoded (their values are missing; a DBC for another "
                     "variant of the ECU?)")
    for name, (k, of, lengths) in partial.items():
        notes.append(f"{name}: {k} of {of} frame(s) have {'/'.join(map(str, lengths))} data bytes, the DBC says "
                     f"{plan.message(name).length}: only the signals within them are decoded, the others are NaN "
                     "(a logger that stored fewer bytes than the frame had?)")
    if fast_packet:
        notes.append("NMEA 2000 fast-packet messages are not reassembled: " + ", ".join(
            f"{k} ({v} frame(s))" for k, v in fast_packet.items()) + " were not decoded (8-byte fragments of a "
            "longer message; their columns are NaN)")
    absent = {k: kept for k, v in absent.items()
              if k not in fast_packet and (kept := [c for c in v if not series[c][0].size])}
    if absent:
        notes.append("no frames in the log for " + "; ".join(f"{k} ({', '.join(v)})" for k, v in absent.items())
                     + " — these columns are NaN")
    rel_in = rel if edge_of is None else rel[~edge_of]
    duration = float(rel_in.max() - rel_in.min()) if n else 0.0
    grid_series = series
    if edge_of is not None:  # `series` holds the window's own samples; the grid also uses the neighbours
        series = {k: _within(t, v, start, stop) for k, (t, v) in series.items()}
    if rate is not None:
        rows_out = _grid_span(grid_series, rate, start, stop)[2]
        if rows_out < 2:
            span = float(rel_in.max() - rel_in.min()) if n else 0.0
            notes.append(f"--rate {rate:g} Hz gives {rows_out} row(s) over the {span:.6g} s of the "
                         f"{'window' if start is not None or stop is not None else 'log'} (one every "
                         f"{1 / rate:g} s): raise --rate to see the signals")
    stats: dict[str, Any] = {
        "frames": n, "decoded": decoded, "unknown_id": int(unknown.sum()), "errors": int(errors),
        "duration_s": duration, "channels": list(primary(mapping)),
        "transport_frames": n_transport, "tp_messages": int(tp.time.size) if tp is not None else 0,
        "frames_in_log": n_total, "error_frames": frames.n_error, "remote_frames": frames.n_remote,
        "unknown_examples": unknown_examples, "error_examples": error_examples[:_MAX_EXAMPLES],
        "notes": notes, "start_time": None if frames.start_time is None else float(frames.start_time),
        "time_offset_s": t0,
        "matched_frames": int(n - unknown.sum()),
        "start_time_utc": None if frames.start_time is None or not n_total else iso_utc(t0),
        "units": column_units(mapping),
    }
    return DecodeResult(stats, series, lambda: _tabulate(grid_series if rate is not None else series, mapping, rate,
                                                         start, stop))


def _within(t: np.ndarray, v: np.ndarray, start: float | None, stop: float | None) -> tuple[np.ndarray, np.ndarray]:
    keep = np.ones(t.size, bool)
    if start is not None:
        keep &= t >= start
    if stop is not None:
        keep &= t <= stop
    return (t, v) if keep.all() else (t[keep], v[keep])


_TP_PGNS = (0xEB00, 0xEC00)  # J1939 TP.DT / TP.CM: a transport message is not cut into at the window edges


def _edge_frames(frames: Frames, rel: np.ndarray, plan: DecodePlan, start: float | None,
                 stop: float | None) -> np.ndarray:
    """Mask of the frames just outside the window [start, stop] that the resampled grid interpolates from: per
    identifier (and bus channel) the last frame before `start` and the first after `stop` — for a multiplexed
    message all of them (each page needs its own neighbour, and which frame carries it is only known once
    decoded). Unknown identifiers and J1939 transport frames get none."""
    key = (frames.arbitration_id.astype(np.int64) | (frames.is_extended.astype(np.int64) << 31)
           | (frames.channel.astype(np.int64) << 32))
    out = np.zeros(rel.size, bool)
    for side, last in ((rel < start if start is not None else None, True),
                       (rel > stop if stop is not None else None, False)):
        if side is None or not side.any():
            continue
        cand = np.flatnonzero(side)
        cand = cand[np.lexsort((rel[cand], key[cand]))]
        k = key[cand]
        uk, first, inv, size = np.unique(k, return_index=True, return_inverse=True, return_counts=True)
        ids = (uk & 0x7FFFFFFF).astype(np.uint32)
        ext = ((uk >> 31) & 1).astype(bool)
        idx = match_messages(plan, ids, ext)
        want = np.zeros(uk.size, np.int64)
        for j, m in enumerate(idx.tolist()):
            if m < 0 or (ext[j] and (_j1939.pgn_array(ids[j:j + 1])[0] & 0x3FF00) in _TP_PGNS):
                continue
            # a multiplexed message: every frame, as which page comes last (and decodes) before the edge is open
            want[j] = size[j] if any(sg.is_multiplexer for sg in plan.messages[m].signals) else 1
        pos = np.arange(cand.size) - first[inv]  # rank within the identifier, in time order
        rank = (size[inv] - 1 - pos) if last else pos
        out[cand[rank < want[inv]]] = True
    return out


def _grid_span(series: dict[str, tuple[np.ndarray, np.ndarray]], rate: float, start: float | None,
               stop: float | None) -> tuple[float, float, int]:
    """(first time, last bound, rows) of the --rate grid: every 1/rate s from `start` (else the first sample,
    rounded up to the grid) to `stop` (else the last sample)."""
    ends = [s[0][-1] for s in series.values() if s[0].size]
    begins = [s[0][0] for s in series.values() if s[0].size]
    lo = start if start is not None else (min(begins) if begins else 0.0)
    lo = float(np.ceil(lo * rate - 1e-9) / rate)
    hi = float(stop if stop is not None else (max(ends) if ends else lo))
    return lo, hi, int(np.floor((hi - lo) * rate + 1e-9)) + 1 if hi >= lo else 0


_GRID_TOL_S = 1e-9  # a grid point this close to a channel's first/last sample is inside it


def _own_samples(t: np.ndarray, v: np.ndarray, na: np.ndarray | None,
                 rows_k: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The frames that carry the signal: drop the rows where it is absent (another multiplexer value, a
    truncated frame), keep J1939 "not available" rows as NaN samples (the sender said it has no value).

    A multiplexed signal is then resampled from its own samples only; before, the frames of the other
    multiplexer values left NaN samples in its series and linear interpolation spread them over the grid.
    """
    absent = np.isnan(v)
    if na is not None:
        absent &= ~(na if rows_k is None else na[rows_k])
    if not absent.any():
        return t, v
    keep = ~absent
    return t[keep], v[keep]


def _resample(t: np.ndarray, v: np.ndarray, grid: np.ndarray, previous: bool) -> np.ndarray:
    """Linear interpolation (NaN propagates from either neighbour) or previous value; NaN outside [t0, t1]."""
    out = np.full(grid.size, np.nan)
    if t.size == 0:
        return out
    inside = (grid >= t[0] - _GRID_TOL_S) & (grid <= t[-1] + _GRID_TOL_S)  # a grid time equal up to rounding
    g = grid[inside]
    k = np.clip(np.searchsorted(t, g, side="right") - 1, 0, t.size - 1)
    if previous or t.size == 1:
        out[inside] = v[k]
        return out
    k = np.minimum(k, t.size - 2)
    dt = t[k + 1] - t[k]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.clip(np.where(dt > 0, (g - t[k]) / np.where(dt > 0, dt, 1.0), 0.0), 0.0, 1.0)
    with np.errstate(invalid="ignore"):
        val = np.where(frac == 0, v[k], v[k] + (v[k + 1] - v[k]) * frac)
    exact = g == t[k + 1]
    val[exact] = v[k + 1][exact]
    out[inside] = val
    return out


def _tabulate(series: dict[str, tuple[np.ndarray, np.ndarray]], mapping: list[ChannelMap], rate: float | None,
              start: float | None, stop: float | None) -> Any:
    import pandas as pd

    names = list(primary(mapping))
    if rate is not None:
        lo, hi, rows = _grid_span(series, rate, start, stop)
        if rows * (len(mapping) + 1) > MAX_TABLE_CELLS:
            raise TcalError(f"--rate {rate:g} Hz over {hi - lo:.6g} s gives {rows:.3g} rows × {len(mapping) + 1} "
                            f"columns (> {MAX_TABLE_CELLS:.0e} values, {8 * rows * (len(mapping) + 1) / 2**30:.1f} "
                            "GiB): lower --rate or cut the log with --start/--stop")
        grid = lo + np.arange(rows) / rate
        cols = {"time": grid}
        for c in primary(mapping).values():
            t, v = series[c.channel]
            cols[c.channel] = _resample(t, v, grid, c.is_enum)
        return pd.DataFrame(cols)
    distinct = {id(t): t for t, _ in series.values() if t.size}  # channels of one message share times
    grid = np.unique(np.concatenate(list(distinct.values()))) if distinct else np.zeros(0)
    where = {k: np.searchsorted(grid, t) for k, t in distinct.items()}
    cols = {"time": grid}
    for name in names:
        t, v = series[name]
        col = np.full(grid.size, np.nan)
        if t.size:
            col[where[id(t)]] = v
        cols[name] = col
    return pd.DataFrame(cols, copy=False)


def _read(log_path: str | Path, fmt: str | None, tz: str | None, keep_going: bool,
          allow_empty: bool = False) -> Frames:
    from .readers import read_log

    try:
        return read_log(log_path, fmt, tz=tz, keep_going=keep_going, allow_empty=allow_empty)
    except PartialDataError as exc:
        if not keep_going:
            raise
        part = exc.partial if isinstance(exc.partial, Frames) else Frames.empty(source=str(log_path))
        if not len(part) and not allow_empty:
            raise TcalError(f"no frame readable before the fault: {exc}") from None
        if str(exc) not in part.notes:
            part.notes.append(str(exc))
        return part


def order_note(time: np.ndarray) -> str | None:
    """A note when time stamps go backwards (merged logs, a clock step, a logger's buffered channels): how many
    frames are earlier than a frame before them and the first of them (1-based frame number of the log; each
    channel's samples are sorted by time for the table). None when the times never decrease."""
    if time.size < 2:
        return None
    run = np.maximum.accumulate(time)
    back = np.flatnonzero(time[1:] < run[:-1])
    if not back.size:
        return None
    i = int(back[0]) + 1
    t0 = float(time.min())
    return (f"{back.size} frame(s) have a time stamp earlier than a frame before them (first: data frame {i + 1}, "
            f"t {time[i] - t0:.6f} s after one at {run[i - 1] - t0:.6f} s from the first frame): sorted by time; "
            "merged logs or a clock step?")


MAX_JUMP_BACK_S = 1.0  # a clock stepping back further than this is a fault, not channels interleaving


def cut_at_clock_jump(frames: Frames, keep_going: bool) -> Frames:
    """TcalError naming the frame where the log's clock steps back by more than MAX_JUMP_BACK_S (later frames
    would land on the times of earlier ones and overwrite them in the table); with `keep_going` the frames
    before the jump, with a note."""
    t = frames.time
    if t.size < 2:
        return frames
    run = np.maximum.accumulate(t)
    back = np.flatnonzero(t[1:] < run[:-1] - MAX_JUMP_BACK_S)
    if not back.size:
        return frames
    i = int(back[0]) + 1
    fault = (f"frame {i + 1}: the clock jumps back {run[i - 1] - t[i]:.3f} s (t {run[i - 1] - t[0]:.6f} → "
             f"{t[i] - t[0]:.6f} s from the first frame): later frames would overwrite earlier ones")
    if not keep_going:
        raise TcalError(fault, path=frames.source or None)
    out = frames.select(np.arange(t.size) < i)
    out.notes.append(f"{fault}; kept the {i} frames before the jump (--keep-going)")
    return out


MAX_TABLE_CELLS = 200_000_000  # 1.6 GB of float64: a resampled table larger than this is refused up front


def check_window(rate: float | None, start: float | None, stop: float | None) -> None:
    """TcalError unless --rate is finite and > 0 and --start/--stop are finite, >= 0, with start < stop."""
    import math

    for name, v in (("--rate", rate), ("--start", start), ("--stop", stop)):
        if v is not None and not math.isfinite(v):
            raise TcalError(f"{name} must be a finite number, got {v}")
    if rate is not None and not rate > 0:
        raise TcalError(f"--rate must be > 0 Hz, got {rate:g}")
    for name, v in (("--start", start), ("--stop", stop)):
        if v is not None and v < 0:
            raise TcalError(f"{name} must be >= 0 s (seconds from the first frame), got {v:g}")
    if start is not None and stop is not None and not start < stop:
        raise TcalError(f"--start ({start:g} s) must be before --stop ({stop:g} s)")


def add_timestamp(signals: Any, start_time_utc: str | None, path: str | Path | None = None) -> Any:
    """`signals` with a `timestamp` column (UTC, pandas datetime64[ns, UTC]) = start + `time`, after `time`."""
    import pandas as pd

    if start_time_utc is None:
        raise TcalError("the log records no absolute start time (times are relative); --absolute-time needs one",
                        path=path)
    ts = pd.Timestamp(start_time_utc) + pd.to_timedelta(signals["time"].to_numpy(), unit="s")
    out = signals.copy(deep=False)
    out.insert(1, "timestamp", ts)
    return out


def sidecar_path(path: str | Path) -> Path:
    """The metadata sidecar of a CSV table: `OUT.csv-metadata.json` (the W3C CSV-on-the-Web locating convention)."""
    path = Path(path)
    return path.with_name(path.name + "-metadata.json")


def table_outputs(path: str | Path | None, what: str = "output table",
                  suffixes: tuple[str, ...] = OUTPUT_SUFFIXES) -> list[tuple[Any, tuple[str, ...], str]]:
    """The files a table output writes, for `check_outputs`: the table and, for a CSV, its metadata sidecar."""
    if path is None:
        return []
    out: list[tuple[Any, tuple[str, ...], str]] = [(path, suffixes, what)]
    if str(path).lower().endswith(".csv"):
        out.append((sidecar_path(path), (".json",), f"metadata sidecar of the {what}"))
    return out


def write_signals(signals: Any, path: str | Path, *, units: dict[str, str] | None = None,
                  start_time_utc: str | None = None, source: str | None = None,
                  inputs: tuple[str | Path | None, ...] = ()) -> None:
    """Write a signals table atomically as Parquet or CSV (by suffix); both files of a CSV, or neither.

    Parquet: each field's metadata has `unit` (from `units`); the schema metadata has `start_time` (UTC,
    ISO 8601, the absolute time of `time` = 0, when the log records one) and `source` (the log).
    CSV cannot carry metadata in the table, so the same goes to a sidecar `OUT.csv-metadata.json` (the W3C
    CSV-on-the-Web locating convention): `start_time`, `source`, `units` (column → unit). Both outputs are
    checked (`table_outputs`, against `inputs`) before anything is written.
    """
    import json

    from ..atomic import atomic_path, write_text_atomic

    path = check_outputs(table_outputs(path), inputs=inputs)[0]
    meta = {k: v for k, v in (("start_time", start_time_utc), ("source", source)) if v is not None}
    with atomic_path(path) as tmp:
        if path.suffix.lower() == ".parquet":
            import pyarrow as pa
            import pyarrow.parquet as pq

            table = pa.Table.from_pandas(signals, preserve_index=False)
            fields = []
            for f in table.schema:
                unit = (units or {}).get(f.name)
                if f.name == "timestamp":
                    unit = "UTC"
                fields.append(f.with_metadata({"unit": unit}) if unit is not None else f)
            schema = pa.schema(fields, metadata={**(table.schema.metadata or {}),
                                                 **{k.encode(): v.encode() for k, v in meta.items()}})
            pq.write_table(table.cast(schema), tmp)
        else:
            signals.to_csv(tmp, index=False, float_format="%.10g", date_format="%Y-%m-%dT%H:%M:%S.%fZ")
    if path.suffix.lower() == ".csv" and (units or meta):
        cols = {c: ("UTC" if c == "timestamp" else (units or {}).get(c)) for c in signals.columns}
        write_text_atomic(sidecar_path(path),
                          json.dumps({"url": path.name, **meta, "units": cols}, indent=2, ensure_ascii=False)
                          + "\n")


def decode_log(log_path: str | Path, dbc: str | Path | None = None, mapping: str | Path | None = None, *,
               rate: float | None = None, start: float | None = None, stop: float | None = None,
               tz: str | None = None, fmt: str | None = None, keep_going: bool = False,
               all_signals: bool = False, allow_empty: bool = False, bus: int | None = None) -> DecodeResult:
    """Read a CAN log and decode it into canonical SI channels (or, with `all_signals`, every DBC signal as a
    `Message.Signal` column, SI where its unit is known: see `mapping.all_signals_mapping`).

    dbc None → the reference machine DBC (and, with mapping None, its mapping); a DBC without a
    mapping maps the signals named like canonical channels (the reference DBC gets its own mapping).
    `rate` resamples every channel onto a common grid (linear; previous value for enums/choices);
    `start`/`stop` (s from the first frame) cut the log; `tz`, `fmt`, `keep_going` go to the reader — with
    `keep_going` the frames read before a fault are decoded and the fault is listed in `stats["notes"]`.
    A log without frames is an error unless `allow_empty`. `bus` (0-based, as `tcal info` lists them) decodes
    only that bus's frames; without it a message seen on several buses is taken from its busiest (a note).
    """
    check_window(rate, start, stop)
    if bus is not None and (isinstance(bus, bool) or not isinstance(bus, int) or bus < 0):
        raise TcalError(f"--bus must be an integer >= 0 (the 0-based bus channel tcal info lists), got {bus!r}")
    plan, channels = resolve_inputs(dbc, mapping, all_signals)
    frames = cut_at_clock_jump(_read(log_path, fmt, tz, keep_going, allow_empty), keep_going)
    try:
        return decode_frames(frames, plan, channels, rate=rate, start=start, stop=stop, bus=bus)
    except MappingBusError as exc:
        raise TcalError(f"{exc} (log {Path(log_path).name})", path=mapping or "the mapping") from None


def check_matches(stats: dict[str, Any], log_path: str | Path, dbc: str | Path | None) -> None:
    """TcalError when a log with frames has none that the DBC knows (a decode would write nothing)."""
    if stats["frames"] and not stats["matched_frames"]:
        ids = ", ".join(e.split()[0] for e in stats["unknown_examples"])
        raise TcalError(f"no frame matches a message of the DBC {dbc or reference_dbc()} "
                        f"({stats['frames']} frames, ids {ids}...; see tcal info)", path=log_path)


def decode_to_file(log_path: str | Path, out_path: str | Path, dbc: str | Path | None = None,
                   mapping: str | Path | None = None, *, absolute_time: bool = False,
                   all_signals: bool = False, **options: Any) -> dict[str, Any]:
    """`decode_log` then write `.signals` atomically to `out_path` (.parquet or .csv); returns `.stats`.

    dbc/mapping None → the reference files next to the log, else the built-in ones (`reference.decode_files`).
    A log none of whose frames the DBC knows is a TcalError (no empty file). `absolute_time` adds a UTC
    `timestamp` column (TcalError if the log records no absolute start).
    """
    check_outputs(table_outputs(out_path), inputs=[log_path, dbc, mapping])
    dbc_p, map_p = decode_files(log_path, dbc, mapping)
    if all_signals:
        map_p = mapping  # no reference mapping with --all-signals
    result = decode_log(log_path, dbc_p, map_p, all_signals=all_signals, **options)
    check_matches(result.stats, log_path, dbc_p)
    table = result.signals
    if absolute_time:
        table = add_timestamp(table, result.stats["start_time_utc"], log_path)
    write_signals(table, out_path, units=result.stats["units"], start_time_utc=result.stats["start_time_utc"],
                  source=str(log_path), inputs=(log_path, dbc_p, map_p))
    return dict(result.stats, output=str(out_path), rows=int(len(table)))
