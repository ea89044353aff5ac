"""Synthetic CAN log writer: canonical SI channels → DBC frames → BLF or ASC (used by `tcal synth`).

Each message carrying at least one given channel is sent every GenMsgCycleTime (0.1 s if the DBC has none),
message k of the DBC `k * STAGGER_S` after the cycle start (frames of one cycle follow each other as on a
bus). A message samples its channels by zero-order hold (the latest sample at or before its send time),
converts SI → the DBC unit through the mapping, clips to the signal's [min, max] and is encoded by cantools
(which does the quantisation). A multiplexed message is sent once per cycle for each multiplexer value
that carries a given channel, with that value's signals. Signals without a channel (or NaN) are sent as
J1939 "not available" (all ones) where that exists, else as the in-range value nearest 0. The output is a
pure function of the input: the BLF header time is `start_time`, the ASC header date is `start_time` in UTC.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import TcalError
from ..outputs import check_output
from .dbc import MessagePlan, SignalPlan
from .decode import resolve_inputs
from .mapping import CANONICAL, ChannelMap, primary

STAGGER_S = 0.0005  # s between consecutive messages of one cycle (about one 29-bit frame at 250 kbit/s)
DEFAULT_CYCLE_S = 0.1
LOG_SUFFIXES = (".blf", ".asc")


def _na_physical(sig: SignalPlan) -> float:
    """Physical value whose raw bits are all ones."""
    return float(((1 << sig.length) - 1) * sig.scale + sig.offset)


def _fill_value(sig: SignalPlan, j1939: bool) -> float:
    if j1939 and sig.na_threshold is not None:
        return _na_physical(sig)
    lo, hi = _limits(sig)
    return float(np.clip(0.0, lo, hi)) if lo <= hi else 0.0


def _limits(sig: SignalPlan) -> tuple[float, float]:
    """The signal's DBC [min, max] (unbounded where not given)."""
    return -np.inf if sig.minimum is None else sig.minimum, np.inf if sig.maximum is None else sig.maximum


def _check(signals: Any, path: Path, noise: dict[str, float] | None) -> np.ndarray:
    check_output(path, LOG_SUFFIXES, "log output")
    if "time" not in signals.columns:
        raise TcalError("signals table has no 'time' column", path=path)
    t = np.asarray(signals["time"], dtype=float)
    if t.size == 0:
        raise TcalError("signals table is empty", path=path)
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise TcalError("signals 'time' must be finite and non-decreasing", path=path)
    for name in noise or {}:
        if name not in CANONICAL:
            raise TcalError(f"noise given for unknown channel {name!r}", path=path)
    return t


def _pages(m: MessagePlan, by_signal: dict[tuple[str, str], ChannelMap], si: dict[str, np.ndarray]) -> list[int | None]:
    """The multiplexer values to send of message `m`: [None] for a plain message, else every value of its
    multiplexer that selects a signal carrying a given channel (the lowest known value if none does).

    Each page is sent once per cycle time, so every signal keeps the DBC's rate. Extended multiplexing
    (a multiplexer inside a branch) is refused.
    """
    muxes = [s for s in m.signals if s.is_multiplexer]
    if not muxes:
        return [None]
    if len(muxes) > 1 or muxes[0].mux_parent is not None:
        raise TcalError(f"message {m.name}: the log writer encodes one multiplexer level, not extended "
                        "multiplexing")
    carried: set[int] = set()
    for s in m.signals:
        c = by_signal.get((m.name, s.name))
        if s.mux_parent is not None and c is not None and c.channel in si:
            carried |= set(s.mux_ids or ())
    return sorted(carried) or sorted(muxes[0].mux_known or {0})[:1]


def _schedule(entries: list[tuple[int, int | None, int]], plan: list[MessagePlan],
              t: np.ndarray) -> list[np.ndarray]:
    """Send times of each (message index, page, pages of the message) entry: message k's page j
    (k + j / pages) · STAGGER_S after each cycle start."""
    out = []
    page_no: dict[int, int] = {}
    for k, _, n_pages in entries:
        j = page_no.get(k, 0)
        page_no[k] = j + 1
        cycle = plan[k].cycle_time_s or DEFAULT_CYCLE_S
        phase = (k + j / n_pages) * STAGGER_S
        n = int(np.floor((t[-1] - t[0] - phase) / cycle + 1e-9)) + 1
        out.append(t[0] + phase + cycle * np.arange(max(n, 0)))
    return out


def _encode_message(msg: Any, m: MessagePlan, cols: dict[str, np.ndarray | float]) -> list[bytes]:
    """Encode one message per row; rows with identical values reuse the encoded payload."""
    names = list(cols)
    plans = {s.name: s for s in m.signals}
    n = max((np.size(v) for v in cols.values()), default=1)
    arrays = [np.broadcast_to(np.asarray(cols[s], float), (n,)) for s in names]
    table = np.column_stack(arrays) if arrays else np.zeros((n, 0))
    cache: dict[bytes, bytes] = {}
    out = []
    for row in table:
        key = row.tobytes()
        data = cache.get(key)
        if data is None:
            values = {}
            for name, v in zip(names, row.tolist(), strict=True):
                s = plans[name]
                values[name] = v if s.is_float else (int(round(v)) if s.scale == 1 and s.offset == 0 else v)
            data = bytes(msg.encode(values, scaling=True, padding=False, strict=False))
            cache[key] = data
        out.append(data)
    return out


def _message_columns(m: MessagePlan, idx: np.ndarray, si: dict[str, np.ndarray],
                     by_signal: dict[tuple[str, str], ChannelMap], page: int | None = None
                     ) -> dict[str, np.ndarray | float]:
    """Physical value of each signal of `m` (of multiplexer value `page`) at rows `idx` of the table."""
    cols: dict[str, np.ndarray | float] = {}
    for s in m.signals:
        if s.is_multiplexer and page is not None:
            cols[s.name] = float(page)
            continue
        if s.mux_parent is not None and page not in (s.mux_ids or ()):
            continue  # another page's signal
        fill = _fill_value(s, m.j1939)
        cmap = by_signal.get((m.name, s.name))
        if cmap is None or cmap.channel not in si:
            cols[s.name] = fill
            continue
        phys = np.asarray(cmap.from_si(si[cmap.channel][idx]), float)
        phys = np.clip(phys, *_limits(s))
        cols[s.name] = np.where(np.isfinite(phys), phys, fill)
    return cols


def write_log(signals: Any, path: str | Path, *, dbc: str | Path | None = None,
              mapping: str | Path | None = None, seed: int = 0, noise: dict[str, float] | None = None,
              start_time: float = 0.0, omit_messages: tuple[str, ...] = ()) -> int:
    """Write `signals` (`time` s + canonical SI channels) as a BLF or ASC log through the DBC; returns frames.

    `noise`: channel → standard deviation (SI) of Gaussian noise added before encoding (generator seeded
    with `seed`). dbc/mapping None → the reference machine's files. `omit_messages`: DBC messages not sent (a
    machine without that sensor); a channel with alternatives in the mapping is written through its first
    alternative whose message is sent. Written atomically.
    """
    import can

    from ..atomic import atomic_path

    path = Path(path)
    t = _check(signals, path, noise)
    plan, channels = resolve_inputs(dbc, mapping)
    unknown = set(omit_messages) - {m.name for m in plan.messages}
    if unknown:
        raise TcalError(f"cannot omit message(s) {', '.join(sorted(unknown))}: not in the DBC", path=path)
    channels = list(primary([c for c in channels if c.message not in omit_messages]).values())
    rng = np.random.default_rng(seed)
    si: dict[str, np.ndarray] = {}
    for c in channels:
        if c.channel in signals.columns:
            v = np.asarray(signals[c.channel], dtype=float).copy()
            if noise and noise.get(c.channel):
                v = v + rng.normal(0.0, float(noise[c.channel]), v.size)
            si[c.channel] = v
    if not si:
        raise TcalError("signals table has none of the mapped channels "
                        f"({', '.join(c.channel for c in channels)})", path=path)
    by_signal = {(c.message, c.signal): c for c in channels}
    fed = {key for key, c in by_signal.items() if c.channel in si}
    used = [(k, m) for k, m in enumerate(plan.messages) if any((m.name, s.name) in fed for s in m.signals)]
    entries = []
    for k, m in used:
        pages = _pages(m, by_signal, si)
        entries += [(k, page, len(pages)) for page in pages]
    times, ids, keys, payloads = [], [], [], []
    for e, ((k, page, _), send) in enumerate(zip(entries, _schedule(entries, plan.messages, t), strict=True)):
        m = plan.messages[k]
        idx = np.clip(np.searchsorted(t, send + 1e-12, side="right") - 1, 0, t.size - 1)
        cols = _message_columns(m, idx, si, by_signal, page)
        payloads.extend(_encode_message(plan.db.get_message_by_name(m.name), m, cols))
        times.append(send)
        ids.append(np.full(send.size, k))
        keys.append(np.full(send.size, e))
    all_t = np.concatenate(times)
    all_k = np.concatenate(ids)
    order = np.lexsort((np.concatenate(keys), all_t))
    fmt = path.suffix.lower()
    with atomic_path(path) as tmp:
        writer = can.BLFWriter(str(tmp)) if fmt == ".blf" else _fixed_date_asc_writer(str(tmp), start_time)
        try:
            for j in order.tolist():
                m = plan.messages[int(all_k[j])]
                writer.on_message_received(can.Message(
                    timestamp=start_time + float(all_t[j]), arbitration_id=m.frame_id,
                    is_extended_id=m.is_extended, dlc=m.length, data=payloads[j], channel=0))
        finally:
            writer.stop()
    return int(order.size)


def _fixed_date_asc_writer(file: str, start_time: float) -> Any:
    """python-can's ASCWriter with the header date fixed to the log's start time (UTC), not 'now'."""
    from datetime import UTC, datetime

    import can

    class FixedDateASCWriter(can.ASCWriter):
        def _format_header_datetime(self, dt: Any) -> str:
            return super()._format_header_datetime(datetime.fromtimestamp(start_time, tz=UTC))

    return FixedDateASCWriter(file)
