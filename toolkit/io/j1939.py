"""SAE J1939 on top of the decode plan: PGN matching, source addresses, not-available values, transport protocol.

- 29-bit identifier = priority (3 bits) | EDP | DP | PF (8) | PS (8) | SA (8). For PDU1 (PF < 240) PS is the
  destination address and is not part of the PGN; for PDU2 (PF >= 240) PS is the group extension.
- J1939-71 ranges: for a parameter of n >= 8 bits, raw values from 0xFE << (n-8) up are "error" (0xFE..) or
  "not available" (0xFF..); for 2..7-bit discrete parameters the two highest values (e.g. 10b/11b) are.
  `na_threshold(n)` gives that first invalid raw value (None for 1-bit parameters).
- Transport protocol (J1939-21): TP.CM (PGN 0xEC00) opens a session — RTS (16) to one destination or BAM (32)
  broadcast — with the total size, packet count and the PGN carried; TP.DT (PGN 0xEB00) packets carry a
  sequence number and 7 bytes each. A session is keyed by (bus, sender SA, destination); a packet on a
  bus without its session joins the one session of its sender and destination on another bus, so a log that
  names one bus two ways still reassembles. It completes when packets 1..n have all arrived;
  a new RTS/BAM from the same sender to the same destination, an abort (255) or the end of the log ends an
  incomplete session, which is counted. The reassembled message gets the CM frame's priority, the carried
  PGN (PDU1: PS = destination) and the sender's SA, and the time of its last TP.DT packet.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

PF_PDU2 = 240


def pgn_array(can_id: np.ndarray) -> np.ndarray:
    """PGN (uint32) of each 29-bit identifier (destination address removed for PDU1)."""
    cid = np.asarray(can_id).astype(np.uint32)
    pf = (cid >> 16) & 0xFF
    dp = (cid >> 24) & 0x3
    ps = (cid >> 8) & 0xFF
    return (dp << 16) | (pf << 8) | np.where(pf >= PF_PDU2, ps, 0).astype(np.uint32)


def pgn_of(can_id: int) -> int:
    """`pgn_array` of one identifier."""
    return int(pgn_array(np.uint32(can_id)))


def make_id(priority: int, pgn: int, sa: int, da: int = 0xFF) -> int:
    """29-bit identifier from priority, PGN, source and (for PDU1) destination address."""
    pf = (pgn >> 8) & 0xFF
    ps = pgn & 0xFF if pf >= PF_PDU2 else da
    return ((priority & 7) << 26) | (((pgn >> 16) & 3) << 24) | (pf << 16) | (ps << 8) | (sa & 0xFF)


def na_threshold(length: int) -> int | None:
    """First raw value that J1939-71 reserves for "error"/"not available" for a parameter of `length` bits."""
    if length >= 8:
        return 0xFE << (length - 8)
    if length >= 2:
        return (1 << length) - 2
    return None


@dataclass
class TpResult:
    """Reassembled transport-protocol messages plus bookkeeping.

    time (m,), arbitration_id (m,) uint32, length (m,) int32, data (m, width) uint8;
    consumed: bool mask over the input frames that were TP.CM / TP.DT transport frames;
    incomplete: sessions that never completed; examples: a few descriptions of those.
    """

    time: np.ndarray
    arbitration_id: np.ndarray
    length: np.ndarray
    data: np.ndarray
    consumed: np.ndarray
    incomplete: int = 0
    examples: list[str] = field(default_factory=list)


@dataclass
class _Session:
    pgn: int
    size: int
    packets: int
    priority: int
    sa: int
    da: int
    start_index: int
    chunks: dict[int, bytes] = field(default_factory=dict)


def reassemble(time: np.ndarray, can_id: np.ndarray, is_extended: np.ndarray, dlc: np.ndarray,
               data: np.ndarray, *, max_examples: int = 5, bus: np.ndarray | None = None) -> TpResult:
    """Find TP.CM/TP.DT frames and reassemble their multi-packet messages (BAM and RTS/CTS).

    With `bus` (each frame's bus channel) sessions are kept per bus, so two networks' simultaneous transfers
    from one source address do not mix; a TP.DT or abort on a bus without a session of its sender and
    destination joins the one such session on another bus (a log that names one bus two ways)."""
    cid = can_id.astype(np.uint32)
    pf = (cid >> 16) & 0xFF
    consumed = is_extended & ((pf == 0xEC) | (pf == 0xEB))
    idx = np.flatnonzero(consumed)
    out_t: list[float] = []
    out_id: list[int] = []
    out_data: list[bytes] = []
    sessions: dict[tuple[int, int, int], _Session] = {}
    incomplete = 0
    examples: list[str] = []

    def find(b: int, sa: int, da: int) -> tuple[int, int, int] | None:
        """The session key of (sa, da) on bus b, else the only one of (sa, da) on another bus, else None."""
        if (b, sa, da) in sessions:
            return (b, sa, da)
        other = [k for k in sessions if k[1] == sa and k[2] == da]
        return other[0] if len(other) == 1 else None

    def drop(key: tuple[int, int, int], why: str) -> None:
        nonlocal incomplete
        s = sessions.pop(key)
        incomplete += 1
        if len(examples) < max_examples:
            examples.append(f"frame {s.start_index}: TP session PGN 0x{s.pgn:04X} from SA 0x{s.sa:02X} "
                            f"{why} ({len(s.chunks)}/{s.packets} packets)")

    # Python lists once (numpy scalar indexing per frame costs more than the session logic itself)
    cids = cid[idx].tolist()
    buses = bus[idx].tolist() if bus is not None else [0] * idx.size
    lens = np.minimum(dlc[idx], data.shape[1]).tolist()
    rows = data[idx].tobytes()
    width_in = data.shape[1]
    for k, i in enumerate(idx.tolist()):
        c = cids[k]
        b = buses[k]
        sa = c & 0xFF
        da = (c >> 8) & 0xFF
        row = rows[k * width_in: k * width_in + lens[k]]
        if ((c >> 16) & 0xFF) == 0xEC:
            if len(row) < 8:
                continue
            ctrl = row[0]
            if ctrl in (16, 32):  # RTS or BAM opens a session from sa to da
                key = (b, sa, 0xFF if ctrl == 32 else da)
                if key in sessions:
                    drop(key, "superseded by a new announcement")
                size = row[1] | (row[2] << 8)
                packets = row[3]
                pgn = row[5] | (row[6] << 8) | (row[7] << 16)
                if packets >= 1 and size >= 1:
                    sessions[key] = _Session(pgn, size, packets, (c >> 26) & 7, sa, key[2], i)
            elif ctrl == 255:  # abort, sent by either side
                for key in {find(b, sa, da), find(b, da, sa)} - {None}:
                    drop(key, "aborted")
            continue  # CTS (17) and EndOfMsgAck (19) carry no data
        key = find(b, sa, da)
        s = sessions.get(key) if key is not None else None
        if s is None or len(row) < 2:
            continue
        seq = row[0]
        if 1 <= seq <= s.packets:
            s.chunks[seq] = row[1:8]
        if len(s.chunks) == s.packets:
            payload = b"".join(s.chunks[k] for k in range(1, s.packets + 1))[: s.size]
            if len(payload) == s.size:
                out_t.append(i)
                out_id.append(make_id(s.priority, s.pgn, s.sa, s.da))
                out_data.append(payload)
                del sessions[key]
            else:
                drop(key, "shorter than announced")
    for key in list(sessions):
        drop(key, "incomplete at end of log")
    width = max((len(d) for d in out_data), default=8)
    arr = np.zeros((len(out_data), width), np.uint8)
    for k, d in enumerate(out_data):
        arr[k, : len(d)] = np.frombuffer(d, np.uint8)
    return TpResult(np.asarray(time, float)[np.asarray(out_t, np.int64)], np.asarray(out_id, np.uint32),
                    np.asarray([len(d) for d in out_data], np.int32), arr, consumed, incomplete, examples)
