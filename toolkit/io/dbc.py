"""DBC → vectorised decode plan: every frame of a message decoded at once with numpy.

The DBC is parsed by cantools; `compile_plan` turns each message into a `MessagePlan` of plain numbers
(bit position, length, byte order, sign, float, scale, offset, multiplexer tree). `decode_rows` then
extracts all signals of N frames with a handful of numpy operations per signal and gives exactly the
physical values of `cantools.Database.decode_message(..., decode_choices=False, scaling=True)`:

- raw bits: little-endian (Intel) signals take bits [start, start+length) counting from the LSB of byte 0;
  big-endian (Motorola) signals start at their MSB, numbered in cantools' sawtooth order;
- sign: two's complement of `length` bits; float: IEEE single (32 bit) or double (64 bit);
- physical = raw * scale + offset (choices are kept as integers);
- multiplexing (incl. extended multiplexing, SG_MUL_VAL_): a signal is present in a frame only when its
  multiplexer is present and has one of the signal's multiplexer ids; a multiplexer value that selects no
  known branch makes the whole frame a decode error (cantools raises DecodeError there);
- a frame shorter than the message length is a decode error (cantools' `allow_truncated=False`); longer
  frames are decoded from their first bytes (`allow_excess=True`).

J1939 "not available"/"error" values are handled by `j1939.na_threshold` when `j1939_na=True`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import TcalError, existing_file
from . import j1939 as _j1939

_U64 = np.uint64


@dataclass(frozen=True)
class SignalPlan:
    """One signal as plain numbers.

    seq_start: bit index of the LSB (little-endian) or network bit index of the MSB (big-endian, counting
        bit 7 of byte 0 as 0).
    mux_parent / mux_ids: the multiplexer signal and the values of it that select this signal.
    mux_known: for a multiplexer, every value that selects a branch (others are decode errors).
    na_threshold: raw values >= this are J1939 "error"/"not available" (None: no such range).
    """

    name: str
    seq_start: int
    length: int
    little_endian: bool
    signed: bool
    is_float: bool
    scale: float
    offset: float
    unit: str
    minimum: float | None
    maximum: float | None
    has_choices: bool
    is_multiplexer: bool
    mux_parent: str | None
    mux_ids: frozenset[int] | None
    mux_known: frozenset[int] | None
    na_threshold: int | None

    @property
    def resolution(self) -> float:
        """One raw step in the DBC unit (0 for float signals)."""
        return 0.0 if self.is_float else abs(float(self.scale))


@dataclass(frozen=True)
class MessagePlan:
    """A DBC message: identifier, length, signals in decode order (multiplexers before their children)."""

    name: str
    frame_id: int
    is_extended: bool
    length: int
    signals: tuple[SignalPlan, ...]
    j1939: bool
    pgn: int | None
    source_address: int | None
    cycle_time_s: float | None

    def signal(self, name: str) -> SignalPlan:
        for s in self.signals:
            if s.name == name:
                return s
        raise KeyError(name)


@dataclass
class DecodePlan:
    """All messages of a DBC. `db` is the cantools Database (for encoding and listing; parsed on demand)."""

    messages: list[MessagePlan]
    path: str
    j1939: bool
    _db: Any = field(repr=False, default=None)

    @property
    def db(self) -> Any:
        if self._db is None:
            self._db = load_dbc(self.path)
        return self._db

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (for the plan cache); ints and floats keep their type."""
        def sig(s: SignalPlan) -> dict[str, Any]:
            d = {f: getattr(s, f) for f in SignalPlan.__dataclass_fields__}
            for k in ("mux_ids", "mux_known"):
                d[k] = None if d[k] is None else sorted(d[k])
            return d
        return {"path": self.path, "j1939": self.j1939, "messages": [
            {**{f: getattr(m, f) for f in MessagePlan.__dataclass_fields__ if f != "signals"},
             "signals": [sig(s) for s in m.signals]} for m in self.messages]}

    @classmethod
    def from_dict(cls, d: dict[str, Any], path: str) -> DecodePlan:
        msgs = []
        for m in d["messages"]:
            sigs = []
            for s in m["signals"]:
                s = dict(s)
                for k in ("mux_ids", "mux_known"):
                    s[k] = None if s[k] is None else frozenset(s[k])
                sigs.append(SignalPlan(**s))
            msgs.append(MessagePlan(**{**m, "signals": tuple(sigs)}))
        return cls(msgs, path, d["j1939"])

    def message(self, name: str) -> MessagePlan:
        for m in self.messages:
            if m.name == name:
                return m
        raise KeyError(name)

    def find_signal(self, dotted: str) -> tuple[MessagePlan, SignalPlan] | None:
        """`Message.Signal` → (message, signal), or None."""
        msg_name, _, sig_name = dotted.partition(".")
        found = ((m, s) for m in self.messages if m.name == msg_name for s in m.signals if s.name == sig_name)
        return next(found, None)


#: appended to the text before cantools parses it: a statement without effect (cantools ignores `BS_:`), so
#: that a last statement cut short meets it and fails. textparser accepts an input whose last statement
#: fails only at the end of the text, which lets a DBC cut mid-statement load as if it were whole.
_SENTINEL = "\nBS_:\n"
_NS_SYMBOL = re.compile(r"[A-Za-z_][A-Za-z0-9_]*$")


_BO_LINE = re.compile(r"^[ \t]*BO_[ \t]+(\d+)[ \t]+(\w+)", re.M)


def _line_of(text: str, offset: int) -> int:
    return text.count("\n", 0, offset) + 1


def check_ns_block(text: str) -> str | None:
    """What is wrong in the `NS_ :` block of a DBC text (None if nothing): it lists symbol names, one or more a
    line, up to the first statement with a colon (`BS_:`); cantools skips whatever it holds, garbage too."""
    m = re.search(r"^[ \t]*NS_[ \t]*:", text, re.M)
    if m is None:
        return None
    lineno = _line_of(text, m.start())
    for line in text[m.end():].split("\n")[1:]:
        lineno += 1
        body = line.split("//", 1)[0]
        if ":" in body:
            return None  # the next statement (BS_: or BU_:)
        bad = [tok for tok in body.split() if not _NS_SYMBOL.match(tok)]
        if bad:
            return (f"line {lineno}: {bad[0]!r} in the NS_ block is not a symbol name "
                    f"({line.strip()[:60]!r}; a garbled DBC?)")
    return None


def dbc_text(raw: bytes) -> str:
    """A DBC's bytes as text. cantools reads cp1252 (CANdb++'s encoding), which turns a UTF-8 file's "°" into
    "Â°" — a unit no one can convert, and a mojibake label on --all-signals columns. Text that is valid UTF-8
    with non-ASCII characters (cp1252 text with "°", "µ" or umlauts practically never is) is read as UTF-8, a
    byte-order mark dropped; everything else as cp1252, undecodable bytes replaced, as cantools does."""
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    if not raw.isascii():
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            pass
    return raw.decode("cp1252", errors="replace")


def load_dbc(path: str | Path) -> Any:
    """Parse a DBC with cantools (strict) after checks cantools does not make: a last statement cut short (a
    truncated file) and anything but symbol names in the NS_ block. Any problem → TcalError naming the file
    (and the line where known)."""
    from cantools.database.can import Database

    path = existing_file(path, ".dbc")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise TcalError(f"cannot read: {exc.strerror or exc}", path=path) from None
    text = dbc_text(raw)
    if not text.strip():
        raise TcalError("empty DBC (no statements)", path=path)
    problem = check_ns_block(text)
    if problem is not None:
        raise TcalError(problem, path=path)
    db = Database(strict=True)
    import logging

    log = logging.getLogger("cantools")
    level = log.level
    log.setLevel(logging.ERROR)  # its "Overwriting message …" warning: a duplicate id is our one-line error below
    try:
        db.add_dbc_string(text + _SENTINEL)
    except Exception as exc:  # textparser's ParseError, cantools' ValueError, KeyError...
        offset = getattr(exc, "offset", None)
        if isinstance(offset, int) and offset >= len(text.rstrip()):
            body = text.rstrip()
            start = body.rfind("\n") + 1
            raise TcalError(f"line {_line_of(text, start)}: the last statement {body[start:].strip()[:60]!r} is "
                            "incomplete: the DBC is truncated", path=path) from None
        msg = " ".join(str(exc).split())
        raise TcalError(f"cannot parse DBC: {msg[:300]}", path=path) from None
    finally:
        log.setLevel(level)
    problem = duplicate_ids(db, text)
    if problem is not None:
        raise TcalError(problem, path=path)
    return db


def duplicate_ids(db: Any, text: str) -> str | None:
    """Two messages with one identifier (and the same 11/29-bit kind): cantools decodes such frames as the last
    of them, other tools as the first, so no choice is safe — what is wrong, with the lines, or None."""
    seen: dict[tuple[int, bool], str] = {}
    for msg in db.messages:
        key = (int(msg.frame_id), bool(msg.is_extended_frame))
        if key in seen:
            lines = {m.group(2): _line_of(text, m.start()) for m in _BO_LINE.finditer(text)}
            first, second = seen[key], msg.name
            where = " and ".join(f"{n} (line {lines[n]})" if n in lines else n for n in (first, second))
            return (f"messages {where} have the same {'29' if key[1] else '11'}-bit identifier 0x{key[0]:X}: "
                    "a frame cannot be decoded as both (cantools takes the last, other tools the first); remove or "
                    "renumber one")
        seen[key] = msg.name
    return None


def _is_j1939_db(db: Any) -> bool:
    attrs = getattr(db.dbc, "attributes", None) or {}
    proto = attrs.get("ProtocolType")
    return proto is not None and str(proto.value).strip().upper() == "J1939"


def _cycle_time(msg: Any) -> float | None:
    ct = msg.cycle_time
    if ct is None and msg.dbc is not None:
        attr = msg.dbc.attributes.get("GenMsgCycleTime")
        ct = attr.value if attr is not None else None
    return float(ct) / 1000.0 if ct else None


def _signal_plan(sig: Any, msg: Any, j1939: bool) -> SignalPlan:
    if sig.byte_order == "little_endian":
        seq, le = int(sig.start), True
    else:
        seq, le = 8 * (sig.start // 8) + (7 - sig.start % 8), False
    is_float = bool(sig.conversion.is_float)
    choices = sig.conversion.choices
    known = None
    if sig.is_multiplexer:
        ids: set[int] = set()
        for s in msg.signals:
            if s.multiplexer_signal == sig.name and s.multiplexer_ids is not None:
                ids.update(int(i) for i in s.multiplexer_ids)
        if choices:
            ids.update(int(k) for k in choices)
        known = frozenset(ids)
    na = None
    if j1939 and not sig.is_signed and not is_float and not sig.is_multiplexer:
        na = _j1939.na_threshold(sig.length)
    return SignalPlan(
        name=sig.name, seq_start=seq, length=int(sig.length), little_endian=le, signed=bool(sig.is_signed),
        is_float=is_float, scale=sig.scale, offset=sig.offset, unit=sig.unit or "",
        minimum=sig.minimum, maximum=sig.maximum, has_choices=bool(choices), is_multiplexer=bool(sig.is_multiplexer),
        mux_parent=sig.multiplexer_signal,
        mux_ids=None if sig.multiplexer_ids is None else frozenset(int(i) for i in sig.multiplexer_ids),
        mux_known=known, na_threshold=na,
    )


def _ordered(signals: list[Any]) -> list[Any]:
    """Multiplexers before the signals they select (stable otherwise)."""
    done: set[str] = set()
    out: list[Any] = []
    pending = list(signals)
    while pending:
        rest = []
        for s in pending:
            if s.multiplexer_signal is None or s.multiplexer_signal in done:
                out.append(s)
                done.add(s.name)
            else:
                rest.append(s)
        if len(rest) == len(pending):  # parent missing: cantools would never select them
            out.extend(rest)
            break
        pending = rest
    return out


def compile_plan(db: Any, path: str = "") -> DecodePlan:
    """Compile a cantools Database into a `DecodePlan`."""
    db_j1939 = _is_j1939_db(db)
    messages = []
    for msg in db.messages:
        if msg.is_container:
            continue
        j = bool(msg.is_extended_frame and (db_j1939 or msg.protocol == "j1939"))
        pgn = sa = None
        if msg.is_extended_frame:
            pgn = _j1939.pgn_of(msg.frame_id)
            sa = msg.frame_id & 0xFF
        sigs = tuple(_signal_plan(s, msg, j) for s in _ordered(list(msg.signals)))
        messages.append(MessagePlan(
            name=msg.name, frame_id=int(msg.frame_id), is_extended=bool(msg.is_extended_frame),
            length=int(msg.length), signals=sigs, j1939=j, pgn=pgn, source_address=sa,
            cycle_time_s=_cycle_time(msg),
        ))
    return DecodePlan(messages, path, db_j1939 or any(m.j1939 for m in messages), _db=db)


def load_plan(path: str | Path) -> DecodePlan:
    """Parse and compile a DBC file."""
    return compile_plan(load_dbc(path), str(path))


# --------------------------------------------------------------------------- bit extraction


def _words(data: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First 8 bytes of each row as little-endian and big-endian uint64."""
    d = np.ascontiguousarray(data[:, :8])
    if d.shape[1] < 8:
        d = np.ascontiguousarray(np.pad(d, ((0, 0), (0, 8 - d.shape[1]))))
    le = d.view("<u8").reshape(-1)
    return le, le.byteswap()


def extract_raw(data: np.ndarray, sig: SignalPlan, words: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Raw unsigned bits of `sig` from payload rows `data` (uint8, (n, width)) as uint64 (n,)."""
    n_bits, ss = sig.length, sig.seq_start
    mask = _U64(0xFFFFFFFFFFFFFFFF) if n_bits == 64 else _U64((1 << n_bits) - 1)
    if ss + n_bits <= 64 and words is not None:
        return ((words[0] >> _U64(ss)) if sig.little_endian else (words[1] >> _U64(64 - ss - n_bits))) & mask
    b0, o = divmod(ss, 8)
    nbytes = (o + n_bits + 7) // 8
    out = np.zeros(data.shape[0], np.uint64)
    for k in range(nbytes):
        col = data[:, b0 + k].astype(np.uint64)
        if sig.little_endian:
            pos = 8 * k - o
        else:  # big-endian: earlier bytes are more significant; bits of other signals fall outside the mask
            pos = 8 * (nbytes - 1 - k) - (8 * nbytes - o - n_bits)
        out |= (col << _U64(pos)) if pos >= 0 else (col >> _U64(-pos))
    return out & mask


def raw_to_number(raw: np.ndarray, sig: SignalPlan) -> np.ndarray:
    """Raw bits → the number cantools unpacks (float64): sign-extended integer or IEEE float."""
    if sig.is_float:
        if sig.length == 32:
            with np.errstate(invalid="ignore"):
                return raw.astype(np.uint32).view(np.float32).astype(np.float64)
        if sig.length == 64:
            return raw.view(np.float64).copy()
        raise TcalError(f"float signal {sig.name} has length {sig.length} (must be 32 or 64)")
    if sig.signed:
        sh = _U64(64 - sig.length)
        return ((raw << sh).view(np.int64) >> np.int64(64 - sig.length)).astype(np.float64)
    return raw.astype(np.float64)


def scale_raw(raw: np.ndarray, sig: SignalPlan) -> np.ndarray:
    """Physical value raw * scale + offset, rounded once as cantools does.

    cantools keeps an integer scale as a Python int, so raw * scale is exact before the float conversion;
    where that product passes 2**53 float arithmetic would round twice, so those rows use Python ints.
    """
    num = raw_to_number(raw, sig)
    with np.errstate(over="ignore", invalid="ignore"):
        out = num * sig.scale + sig.offset
    exact_int = not sig.is_float and isinstance(sig.scale, int) and (sig.scale, sig.offset) != (1, 0)
    if not exact_int or sig.length + abs(sig.scale).bit_length() + 1 < 53:  # every product is exact
        return out
    big = np.flatnonzero(np.abs(num) * abs(sig.scale) + abs(sig.offset) >= 2.0**53)
    if big.size:
        ints = (raw[big] << np.uint64(64 - sig.length)).view(np.int64) >> np.int64(64 - sig.length) \
            if sig.signed else raw[big]
        out[big] = [float(int(r) * sig.scale + sig.offset) for r in ints.tolist()]
    return out


@dataclass
class MessageDecode:
    """Decoded frames of one message: `ok` (n,) frames that decoded; `values` name → float64 (n,), NaN where
    the signal is absent (multiplexing, failed frame, J1939 not-available); `raw_na` name → bool mask of
    frames where the value was J1939 "error"/"not available"; `error_kind` (n,) 0 ok, 1 short, 2 bad mux."""

    ok: np.ndarray
    values: dict[str, np.ndarray]
    error_kind: np.ndarray
    raw_na: dict[str, np.ndarray]


def decode_rows(msg: MessagePlan, data: np.ndarray, length: np.ndarray, *, signals: set[str] | None = None,
                j1939_na: bool = True, allow_truncated: bool = False) -> MessageDecode:
    """Decode payload rows `data` (uint8 (n, width)) with valid byte counts `length` (n,) as `msg`.

    `signals` limits which values are returned (multiplexers are always evaluated); J1939 not-available
    values become NaN when `j1939_na`. With `allow_truncated` (cantools' option of the same name) a short
    frame is no error: the signals lying wholly in its bytes are decoded, the others are NaN.
    """
    n = data.shape[0]
    width = data.shape[1]
    if width < msg.length:
        data = np.pad(data, ((0, 0), (0, msg.length - width)))
    words = _words(data) if msg.length <= 8 else None
    length = np.asarray(length)
    short = length < msg.length
    error_kind = np.where(short & (not allow_truncated), 1, 0).astype(np.int8)
    avail_bits = length.astype(np.int64) * 8 if allow_truncated and short.any() else None
    present: dict[str, np.ndarray] = {}
    mux_value: dict[str, np.ndarray] = {}
    values: dict[str, np.ndarray] = {}
    raw_na: dict[str, np.ndarray] = {}
    all_rows = np.ones(n, bool)
    for sig in msg.signals:
        if sig.mux_parent is None:
            here = all_rows
        elif sig.mux_parent in mux_value:
            ids = np.fromiter(sig.mux_ids or (), dtype=np.int64)
            here = present[sig.mux_parent] & np.isin(mux_value[sig.mux_parent], ids)
        else:
            here = np.zeros(n, bool)
        if avail_bits is not None:
            here = here & (avail_bits >= sig.seq_start + sig.length)
        want = signals is None or sig.name in signals
        if not (want or sig.is_multiplexer):
            present[sig.name] = here
            continue
        raw = extract_raw(data, sig, words)
        phys = scale_raw(raw, sig)
        if sig.is_multiplexer:
            with np.errstate(invalid="ignore"):
                mv = np.trunc(phys)
                finite = np.isfinite(mv)
                mvi = np.where(finite, mv, -1).astype(np.int64)
            known = np.fromiter(sig.mux_known or (), dtype=np.int64)
            bad = here & ~(finite & np.isin(mvi, known))
            error_kind[bad & (error_kind == 0)] = 2
            mux_value[sig.name] = mvi
        present[sig.name] = here
        if want:
            if sig.na_threshold is not None and j1939_na:
                na = raw >= _U64(sig.na_threshold)
                raw_na[sig.name] = na & here
                phys = np.where(na, np.nan, phys)
            values[sig.name] = phys
    ok = error_kind == 0
    for name, v in values.items():
        v[~(present[name] & ok)] = np.nan
    return MessageDecode(ok, values, error_kind, raw_na)


def describe(plan: DecodePlan) -> list[dict[str, Any]]:
    """Messages and signals of a plan as plain dicts (for `tcal decode --list`)."""
    return [{"message": m.name, "frame_id": f"0x{m.frame_id:X}", "extended": m.is_extended, "length": m.length,
             "j1939": m.j1939, "pgn": None if m.pgn is None else f"0x{m.pgn:04X}", "cycle_time_s": m.cycle_time_s,
             "signals": [{"name": s.name, "unit": s.unit, "length": s.length, "scale": s.scale, "offset": s.offset,
                          "signed": s.signed, "float": s.is_float, "choices": s.has_choices,
                          "multiplexer": s.is_multiplexer, "mux_parent": s.mux_parent} for s in m.signals]}
            for m in plan.messages]


def describe_dbc(path: str | Path | None = None) -> list[dict[str, Any]]:
    """`describe` of a DBC file (None: the reference machine DBC)."""
    if path is None:
        from .reference import reference_dbc

        path = reference_dbc()
    return describe(load_plan(path))
