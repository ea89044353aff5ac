"""Text CAN log readers (Vector ASC, candump -L) straight into numpy columns, with line numbers in every error.

TRC and python-can CSV go through python-can's readers (readers._iter_python_can); these two formats are
parsed here because python-can skips malformed lines of them silently and loses the ASC `date` header.
"""

from __future__ import annotations

import copy
import gzip
import re
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Self

import numpy as np

from ..errors import PartialDataError, TcalError
from .frames import Frames

_DLC2LEN = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
_MONTHS = {"jan": 1, "feb": 2, "mar": 3, "mär": 3, "mrz": 3, "apr": 4, "may": 5, "mai": 5, "jun": 6, "jul": 7,
           "aug": 8, "sep": 9, "oct": 10, "okt": 10, "nov": 11, "dec": 12, "dez": 12}


def zone(tz: str | None):
    """tzinfo for an IANA zone name (UTC if None); TcalError for an unknown name."""
    if tz is None:
        return UTC
    from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

    try:
        return ZoneInfo(tz)
    except (ZoneInfoNotFoundError, ValueError):
        raise TcalError(f"unknown time zone {tz!r} (expected an IANA name such as 'Europe/Berlin')") from None


# ----------------------------------------------------------------------------------------------------- ASC


def parse_asc_date(text: str, tz: str | None) -> float | None:
    """Epoch seconds of an ASC `date` string such as 'Sam Sep 30 15:06:13.191 2017' or
    'Tue May 27 04:09:35.000 pm 2014' (English or German names), read in zone `tz` (UTC if None)."""
    tok = text.split()
    if len(tok) < 4:
        return None
    tok = tok[1:]  # weekday
    month = _MONTHS.get(tok[0][:3].lower())
    try:
        day = int(tok[1])
        hms = tok[2]
        rest = tok[3:]
        ampm = None
        if rest and rest[0].lower() in ("am", "pm"):
            ampm = rest[0].lower()
            rest = rest[1:]
        year = int(rest[0])
        h, m, s = hms.split(":")
        hour, minute, sec = int(h), int(m), float(s)
    except (ValueError, IndexError):
        return None
    if month is None:
        return None
    if ampm == "pm" and hour < 12:
        hour += 12
    elif ampm == "am" and hour == 12:
        hour = 0
    try:
        dt = datetime(year, month, day, hour, minute, int(sec), tzinfo=zone(tz))
    except ValueError:
        return None
    return dt.timestamp() + (sec - int(sec))


_ASC_TIME = re.compile(r"^\d+\.\d+$")
_ASC_TIME_COMMA = re.compile(r"^\d+,\d+$")  # a time written in a decimal-comma locale (German exports)


class _AscState:
    """What the ASC header said, and the running time for `timestamps relative` files."""

    def __init__(self, tz: str | None) -> None:
        self.tz = tz
        self.base = 16
        self.start: float | None = None
        self.relative = False
        self.last_t = 0.0
        self.in_header = True
        self.notes: list[str] = []
        self.open_block = False  # inside `Begin Triggerblock` … `End TriggerBlock`
        self.comma_times = False  # a decimal-comma time stamp was seen (noted once)

    @property
    def fast(self) -> bool:
        """Whether the compiled scanner may take lines (hex, absolute times, header done)."""
        return not self.in_header and self.base == 16 and not self.relative


def _asc_line(line: str, lineno: int, st: _AscState, out: FrameColumns) -> None:
    """One ASC line in Python: header lines, CANFD, error and remote frames, events; raises _LineError."""
    tok = line.split()
    if not tok:
        return
    if st.in_header:
        low = tok[0].lower()
        if low == "date":
            st.start = parse_asc_date(line.strip()[4:], st.tz)
            if st.start is None:
                st.notes.append(f"line {lineno}: cannot parse the date header; times are relative")
            elif st.tz is None:
                st.notes.append("ASC date header read as UTC (set the logger clock's IANA zone with --tz)")
            return
        if low == "base" and len(tok) >= 2:
            st.base = 10 if tok[1].lower() == "dec" else 16
            if len(tok) >= 4 and tok[2].lower() == "timestamps" and tok[3].lower() == "relative":
                st.relative = True
                st.notes.append("ASC 'timestamps relative': times accumulated from per-event deltas")
            return
    if not _ASC_TIME.match(tok[0]) and _ASC_TIME_COMMA.match(tok[0]):
        # the same time in a decimal-comma locale: a line skipped as a comment would drop its frame silently
        if not st.comma_times:
            st.comma_times = True
            st.notes.append(f"line {lineno}: time stamp {tok[0]!r} has a decimal comma (the exporting tool's "
                            "locale): read as a decimal point, here and on every later such line")
        tok[0] = tok[0].replace(",", ".")
    if not _ASC_TIME.match(tok[0]):
        if len(tok) >= 2 and tok[1].lower() == "triggerblock":
            low = tok[0].lower()
            if low == "begin":
                st.open_block = True
            elif low == "end":
                st.open_block = False
        return  # comments, header lines
    st.in_header = False
    t = float(tok[0])
    if st.relative:
        t = st.last_t + t
    st.last_t = t
    if len(tok) < 2:
        raise _LineError(lineno, "line ends after the timestamp")
    kind = tok[1]
    if kind == "CANFD":
        _asc_fd(tok, t, st.base, out, lineno)
    elif kind.isdigit():
        _asc_classic(tok, t, st.base, out, lineno)
    # else: "CAN 1 Status:...", "Start of measurement", other buses and events


def _asc_row(buf, p, le, n, cols):
    """Compiled path for the common ASC line `<time> <ch> <id>[x] Rx|Tx d <dlc> <bytes...> [anything]` (hex
    base), p at its first non-blank: (status, n) as _scan's line step takes it (2: the Python parser's line)."""
    mant, nd, p, _ = _digits(buf, p, le, np.int64(0), 0)
    if nd == 0 or p >= le or buf[p] != 46:
        return 2, n
    mant, nd, p, k = _digits(buf, p + 1, le, mant, nd)
    p = _gap(buf, p, le)
    if k == 0 or nd > 18 or mant > 9007199254740992 or p < 0:
        return 2, n
    chn = 0
    cd = 0
    while p < le and 48 <= buf[p] <= 57 and cd < 6:
        chn = chn * 10 + (buf[p] - 48)
        cd += 1
        p += 1
    p = _gap(buf, p, le)
    if cd == 0 or p < 0:
        return 2, n
    cid, idn, p = _hex_int(buf, p, le)
    if idn == 0 or idn > 8:
        return 2, n
    ext = False
    if p < le and (buf[p] == 120 or buf[p] == 88):  # x / X
        ext = True
        p += 1
    p = _gap(buf, p, le)
    if p < 0:
        return 2, n
    if p + 2 > le or not ((buf[p] == 82 or buf[p] == 84) and buf[p + 1] == 120):  # "Rx" / "Tx"
        return 2, n
    p += 2
    p = _gap(buf, p, le)
    if p < 0:
        return 2, n
    if p + 1 >= le or buf[p] != 100 or not _is_ws(buf[p + 1]):  # "d"
        return 2, n
    p = _skip_ws(buf, p + 1, le)
    if p >= le or _hexval(buf[p]) < 0 or (p + 1 < le and not _is_ws(buf[p + 1])):
        return 2, n
    nb = _ASC_DLC2LEN[_hexval(buf[p])]
    if nb > 8:  # DLC code 9–15 on a classic line (CAN FD exported that way, or ISO's "8 bytes"): Python
        return 2, n
    p += 1
    data_out = cols[4]
    if n >= data_out.shape[0]:
        return 1, n
    for j in range(nb):
        p = _gap(buf, p, le)
        if p < 0 or p + 2 > le:
            return 2, n
        hi = _hexval(buf[p])
        lo = _hexval(buf[p + 1])
        if hi < 0 or lo < 0 or (p + 2 < le and not _is_ws(buf[p + 2])):
            return 2, n
        data_out[n, j] = hi * 16 + lo
        p += 2
    for j in range(nb, data_out.shape[1]):
        data_out[n, j] = 0
    cols[6][n] = chn - 1
    return 0, _put(cols, n, mant, k, cid, ext, nb, False)


_ASC_DLC2LEN = np.array(_DLC2LEN, np.int64)


class _Chunk:
    """Growable output columns of one chunk of a text log: the compiled scanner and the Python parser write the
    same arrays (COLUMNS of length `cap`, and `data`, cap × 8 or × 64 bytes); the first `n` rows are filled."""

    COLUMNS: dict[str, Any] = {}

    def __init__(self, cap: int, width: int = 8) -> None:
        self.cap, self.n = cap, 0
        for name, dtype in self.COLUMNS.items():
            setattr(self, name, np.empty(cap, dtype))
        self.data = np.zeros((cap, width), np.uint8)

    def __len__(self) -> int:
        return self.n

    def grown(self, limit: int) -> Self:
        """A copy with 4× the capacity (at most `limit`), the filled rows and the counters kept."""
        g = copy.copy(self)
        g.cap = min(limit, self.cap * 4)
        for name in (*self.COLUMNS, "data"):
            old = getattr(self, name)
            new = np.zeros((g.cap, *old.shape[1:]), old.dtype)
            new[: self.n] = old[: self.n]
            setattr(g, name, new)
        return g

    def widen(self) -> None:
        """Room for CAN FD payloads (64 bytes a row)."""
        data = np.zeros((self.cap, 64), np.uint8)
        data[:, : self.data.shape[1]] = self.data
        self.data = data


class FrameColumns(_Chunk):
    """Output columns of one chunk of frames (ASC lines, python-can's TRC/CSV messages), with the counts of the
    frames that are not data."""

    COLUMNS = {"t": np.float64, "ch": np.int16, "id": np.uint32, "ext": bool, "dlc": np.uint8, "fd": bool}

    def __init__(self, cap: int, width: int = 8) -> None:
        super().__init__(cap, width)
        self._views: tuple[memoryview, ...] | None = None
        self._view_of: tuple[np.ndarray, np.ndarray] | None = None
        self.n_error = 0
        self.n_remote = 0
        self.n_fd_classic = 0  # classic lines with DLC code 9–15 and the full CAN FD payload
        self.n_dlc8 = 0  # classic lines with DLC code 9–15 and 8 data bytes

    def add(self, t: float, ch: int, can_id: int, ext: bool, fd: bool, payload: bytes) -> None:
        """Append one frame parsed in Python (through memoryviews of the columns: 3× faster than numpy's
        per-element assignment, which dominated reading TRC through python-can)."""
        n = len(payload)
        if (fd or n > 8) and self.data.shape[1] < 64:
            self.widen()
        if self._views is None or self._view_of[0] is not self.t or self._view_of[1] is not self.data:
            # (re)bound after __init__, grown() and widen(), which replace the arrays
            self._view_of = (self.t, self.data)
            self._views = (memoryview(self.t), memoryview(self.ch), memoryview(self.id), memoryview(self.ext),
                           memoryview(self.fd), memoryview(self.dlc), memoryview(self.data.reshape(-1)))
        vt, vch, vid, vext, vfd, vdlc, flat = self._views
        i = self.n
        vt[i], vch[i], vid[i], vext[i], vfd[i], vdlc[i] = t, ch, can_id, bool(ext), bool(fd), n
        w = self.data.shape[1]
        o = i * w
        flat[o:o + w] = bytes(w)
        flat[o:o + n] = payload
        self.n += 1

    def frames(self, src: str, start: float | None, notes: list[str]) -> Frames:
        k = self.n
        width = 64 if k and (self.fd[:k].any() or int(self.dlc[:k].max()) > 8) else 8
        t = self.t[:k] + start if start is not None else self.t[:k].copy()
        notes = list(notes)
        if self.n_fd_classic:
            notes.append(f"{self.n_fd_classic} classic ASC frame line(s) with a DLC above 8 carry a CAN FD payload: "
                         "read in full (DLC code → length) as CAN FD")
        if self.n_dlc8:
            notes.append(f"{self.n_dlc8} classic ASC frame line(s) with a DLC above 8 and 8 data bytes: read as "
                         "8 bytes (ISO 11898-1)")
        return Frames(t, self.ch[:k].copy(), self.id[:k].copy(), self.ext[:k].copy(), self.dlc[:k].copy(),
                      np.ascontiguousarray(self.data[:k, :width]), self.fd[:k].copy(), self.n_error, self.n_remote,
                      start, src, notes)


def iter_asc(path: Path, *, tz: str | None, keep_going: bool, chunk_frames: int) -> Iterator[Frames]:
    """Vector ASC (also .asc.gz): classic and CANFD lines; error and remote frames counted.

    Times: seconds from the measurement start as written; when the header has a `date` line they are made
    absolute by adding that date (read in zone `tz`, UTC if None). `timestamps relative` headers (each time a
    delta from the previous event) are accumulated. Plain classic data lines go through a compiled scanner,
    every other line through the Python parser (which names the line of any fault).
    """
    compile_scanners()
    src = str(path)
    st = _AscState(tz)
    out = FrameColumns(min(chunk_frames, 65536))
    fault: str | None = None
    lineno = 0
    sent = 0  # notes already yielded with an earlier chunk (a note found later goes with the next chunk)
    blocks = _TextBlocks(path)
    try:
        for data, buf in blocks:
            pos, end = 0, len(data)
            while True:
                if st.fast:
                    status, pos, out.n, lines = _scan(buf, pos, end, out.n, (out.t, out.id, out.ext, out.dlc,
                                                                             out.data, out.fd, out.ch))
                    lineno += lines
                else:
                    status = 2 if pos < end and data.find(b"\n", pos) >= 0 else 0
                if status == 0 and blocks.eof and pos < end:
                    status = 2  # the unterminated last line
                if status == 1 or (status == 2 and out.n >= out.cap):
                    if out.cap < chunk_frames:
                        out = out.grown(chunk_frames)
                    else:
                        yield out.frames(src, st.start, st.notes[sent:])
                        sent = len(st.notes)
                        out = FrameColumns(chunk_frames, out.data.shape[1])
                    continue
                if status != 2:
                    break
                nl = data.find(b"\n", pos)
                stop = end if nl < 0 else nl + 1
                lineno += 1
                text = data[pos:stop].decode("latin-1")
                n_before = out.n
                try:
                    _asc_line(text, lineno, st, out)
                except (IndexError, ValueError, OverflowError):
                    raise _LineError(lineno, f"cannot parse {text.strip()[:60]!r}") from None
                if nl < 0 and out.n > n_before:
                    if out.dlc[out.n - 1] > 0 and len(text.split()[-1]) == 1:
                        # ends in a lone digit: a cut inside a byte ("A" of "AB") would read as a wrong value
                        out.n = n_before
                        st.notes.append(f"line {lineno} (the last) has no end-of-line and ends in a lone digit: "
                                        "its frame was not read, as the file was probably cut there")
                    else:
                        st.notes.append(f"line {lineno} (the last) has no end-of-line: if the file was cut "
                                        "there, its frame may be incomplete")
                pos = stop
            blocks.rest = data[pos:]
        if st.open_block:
            # CANoe/CANalyzer close every trigger block; a log cut at a line end would otherwise read as complete
            # (a log with no `Begin Triggerblock` at all, as some exports are, is not checked)
            raise _TruncatedError(f"no 'End TriggerBlock' after line {lineno}: the log is truncated")
    except (_LineError, _TruncatedError, EOFError, OSError, gzip.BadGzipFile) as exc:
        fault = _fault(exc, lineno, path, keep_going)
    yield out.frames(src, st.start, st.notes[sent:])
    if fault is not None:
        raise PartialDataError(fault, path=path)


class _TextBlocks:
    """A text log (gunzipped for .gz) in blocks of `size` bytes, each as bytes and as a uint8 array; each block
    begins with what the reader left unparsed of the one before (it sets `rest` before taking the next); `eof`
    is set with the last block."""

    def __init__(self, path: Path, size: int = 8 << 20) -> None:
        self.fh = (gzip.open if path.name.lower().endswith(".gz") else open)(path, "rb")
        self.size, self.rest, self.eof = size, b"", False

    def __iter__(self) -> Iterator[tuple[bytes, np.ndarray]]:
        with self.fh:
            while not self.eof:
                more = self.fh.read(self.size)
                self.eof = not more
                data = self.rest + more
                yield data, np.frombuffer(data, np.uint8)


def _fault(exc: Exception, lineno: int, path: Path, keep_going: bool) -> str:
    """What stopped a text reader (a line it cannot parse, or a read error after line `lineno`): a TcalError,
    or with `keep_going` the message of the PartialDataError raised after the frames read before it."""
    if isinstance(exc, _LineError):
        fault = f"line {exc.lineno}: {exc.msg}"
    elif isinstance(exc, _TruncatedError):
        fault = str(exc)
    else:
        fault = f"after line {lineno}: cannot read: {exc}"
    if not keep_going:
        raise TcalError(fault, path=path) from None
    return fault


class _TruncatedError(Exception):
    """The log ends before its format's closing line."""


class _LineError(Exception):
    def __init__(self, lineno: int, msg: str) -> None:
        super().__init__(msg)
        self.lineno = lineno
        self.msg = msg


def _hex_bytes(tok: list[str], base: int, lineno: int) -> bytes:
    try:
        if base == 16:
            return bytes.fromhex("".join(x.rjust(2, "0") for x in tok))
        return bytes(int(x, 10) for x in tok)
    except ValueError:
        raise _LineError(lineno, f"bad data byte in {' '.join(tok)!r}") from None


def _asc_id(text: str, base: int, lineno: int) -> tuple[int, bool]:
    ext = text[-1:] in ("x", "X")
    try:
        v = int(text[:-1] if ext else text, base)
    except ValueError:
        raise _LineError(lineno, f"bad CAN identifier {text!r}") from None
    return v & 0x1FFFFFFF, ext


def _asc_error_frame(tok: list[str], at: int, rows: FrameColumns, lineno: int, short: str) -> bool:
    """True (and counted) if the line is an ErrorFrame at token `at`; a line that ends before it is `short`."""
    if len(tok) <= at:
        raise _LineError(lineno, short)
    if tok[at].lower() != "errorframe":
        return False
    rows.n_error += 1
    return True


def _asc_channel(text: str, lineno: int) -> int:
    """ASC's 1-based channel number → 0-based."""
    try:
        return int(text) - 1
    except ValueError:
        raise _LineError(lineno, f"bad channel {text!r}") from None


def _asc_classic(tok: list[str], t: float, base: int, rows: FrameColumns, lineno: int) -> None:
    # <time> <ch> <id> <Rx|Tx> d <dlc> <bytes...> [Length = ...]   |   <time> <ch> ErrorFrame ...
    if _asc_error_frame(tok, 2, rows, lineno, "frame line ends after the channel"):
        return
    if len(tok) < 4 or tok[3] not in ("Rx", "Tx"):
        return  # Statistic:, J1939TP and other events
    ch = _asc_channel(tok[1], lineno)
    if len(tok) < 5:
        raise _LineError(lineno, "frame line ends after the direction")
    if tok[4][:1].lower() == "r":
        rows.n_remote += 1
        return
    can_id, ext = _asc_id(tok[2], base, lineno)
    if len(tok) < 6:
        raise _LineError(lineno, "frame line has no DLC")
    try:
        dlc = int(tok[5], base)
    except ValueError:
        raise _LineError(lineno, f"bad DLC {tok[5]!r}") from None
    if 0 <= dlc < 16:
        n = _DLC2LEN[dlc]
    elif dlc in _DLC2LEN:  # a CAN FD length written in place of the DLC code ("d 40" = 64 bytes)
        n = dlc
    else:
        raise _LineError(lineno, f"bad DLC {tok[5]!r} (neither a DLC code 0–15 nor a CAN FD length)")
    width = 2 if base == 16 else 3
    data_tok = tok[6:6 + n]
    got = next((i for i, x in enumerate(data_tok) if not 0 < len(x) <= width), len(data_tok))
    fd = False
    if n > 8 and got >= n:  # CAN FD payload on a classic line (CSS Electronics' exporter): DLC code → length
        fd = True
        rows.n_fd_classic += 1
    elif n > 8 and got == 8:  # classic CAN: DLC 9–15 means 8 data bytes (ISO 11898-1)
        n, data_tok = 8, data_tok[:8]
        rows.n_dlc8 += 1
    elif got < n:
        raise _LineError(lineno, f"DLC {tok[5]} needs {n} data bytes, the line has {got} (truncated?)")
    rows.add(t, ch, can_id, ext, fd, _hex_bytes(data_tok, base, lineno))


def _asc_fd(tok: list[str], t: float, base: int, rows: FrameColumns, lineno: int) -> None:
    # <time> CANFD <ch> <Rx|Tx> <id> [name] <brs> <esi> <dlc> <data_length> <bytes...> <duration> ...
    if _asc_error_frame(tok, 4, rows, lineno, "CANFD line too short"):
        return
    ch = _asc_channel(tok[2], lineno)
    can_id, ext = _asc_id(tok[4], base, lineno)
    i = 5 if len(tok) > 5 and tok[5].isdigit() else 6
    if len(tok) < i + 4:
        raise _LineError(lineno, "CANFD line ends before the data length")
    try:
        int(tok[i + 2], 16)
        dlen = int(tok[i + 3])
    except ValueError:
        raise _LineError(lineno, f"bad DLC/data length {tok[i + 2]!r} {tok[i + 3]!r}") from None
    data_tok = tok[i + 4:i + 4 + dlen]
    if dlen == 0:
        # remote frame if the <flags> field (after duration and length) has bit 4 (RTR); python-can calls
        # every CANFD line without data remote, which we follow when the flags field is missing
        try:
            remote = bool(int(tok[i + 6], 16) & 0x10)
        except (IndexError, ValueError):
            remote = True
        if remote:
            rows.n_remote += 1
            return
    if len(data_tok) < dlen or dlen > 64 or any(len(x) > (2 if base == 16 else 3) for x in data_tok):
        raise _LineError(lineno, f"data length {dlen} but fewer data bytes on the line (truncated?)")
    rows.add(t, ch, can_id, ext, True, _hex_bytes(data_tok, base, lineno))


# ------------------------------------------------------------------------------------------------- candump

_CANDUMP = re.compile(r"^\((\d+(?:\.\d*)?)\)\s+(\S+)\s+([0-9A-Fa-f]+)#(#?)([0-9A-Fa-f.]*|R\d*)\s*([RT])?\s*$")
#: candump's display format with a time stamp: `-ta` `(1612543138.000000)  can0  18FEF100   [8]  FF 12 …`, or
#: `-tA` `(2021-02-05 16:38:58.000000)  can0  …` (the capturing machine's local time); `-a` adds `'…'` ASCII
_CANDUMP_SPACED = re.compile(
    r"^\s*\((\d+(?:\.\d*)?|\d{4}-\d\d-\d\d \d\d:\d\d:\d\d(?:\.\d*)?)\)\s+(\S+)\s+([0-9A-Fa-f]{1,8})\s+"
    r"\[(\d{1,2})\]\s*((?:[0-9A-Fa-f]{2}(?:\s+|$))*|remote request)\s*(?:'.*')?\s*$")


class ChannelNames:
    """Interface names ("can0", "vcan1") → 0-based channel numbers: the trailing digits when free, else the
    next unused number. `mapping` keeps what was assigned (reported in a note)."""

    def __init__(self) -> None:
        self.mapping: dict[str, int] = {}

    def __call__(self, name: str) -> int:
        ch = self.mapping.get(name)
        if ch is None:
            m = re.search(r"(\d+)$", name)
            used = set(self.mapping.values())
            ch = int(m.group(1)) if m and int(m.group(1)) not in used and int(m.group(1)) < 32767 else None
            if ch is None:
                ch = 0
                while ch in used:
                    ch += 1
            self.mapping[name] = ch
        return ch

    def note(self) -> str:
        return "channels from interface names: " + ", ".join(f"{k}→{v}" for k, v in self.mapping.items())


_FNV_OFFSET = 0xCBF29CE484222325
_FNV_PRIME = 0x100000001B3


def _fnv(b: bytes) -> int:
    """64-bit FNV-1a of an interface name (the same hash as the compiled scanner)."""
    h = _FNV_OFFSET
    for c in b:
        h = ((h ^ c) * _FNV_PRIME) & 0xFFFFFFFFFFFFFFFF
    return h


def _hexval(c):
    if 48 <= c <= 57:
        return c - 48
    if 65 <= c <= 70:
        return c - 55
    if 97 <= c <= 102:
        return c - 87
    return -1


def _is_ws(c):
    return c == 32 or c == 9


def _skip_ws(buf, p, le):
    """The position of the first non-blank at or after p (le if none)."""
    while p < le and _is_ws(buf[p]):
        p += 1
    return p


def _gap(buf, p, le):
    """The position after the blanks at p, or -1 if there is no blank at p (a field must end in one)."""
    q = _skip_ws(buf, p, le)
    return q if q > p else -1


def _line(buf, pos, end):
    """(e, le, p) of the line at pos: its newline (end if none yet), its end without a CR, its first non-blank."""
    e = pos
    while e < end and buf[e] != 10:
        e += 1
    le = e
    if le > pos and buf[le - 1] == 13:
        le -= 1
    return e, le, _skip_ws(buf, pos, le)


def _digits(buf, p, le, mant, nd):
    """Decimal digits at p appended to mant (the first 18 significant kept): (mant, nd, p, digits read)."""
    c = 0
    while p < le and 48 <= buf[p] <= 57:
        if nd < 18:
            mant = mant * 10 + (buf[p] - 48)
        nd += 1
        c += 1
        p += 1
    return mant, nd, p, c


def _hex_int(buf, p, le):
    """Hex digits at p as an integer: (value, digits read, p)."""
    v = np.int64(0)
    c = 0
    while p < le and _hexval(buf[p]) >= 0:
        v = v * 16 + _hexval(buf[p])
        c += 1
        p += 1
    return v, c, p


def _put(cols, n, mant, k, cid, ext, nb, fd):
    """Row n of the columns both scanners store: time mant / 10**k (an exact integer mantissa < 2**53 over 10**k
    is the correctly rounded value, as float() gives), identifier, extended flag, length, FD flag; returns n + 1."""
    cols[0][n] = np.float64(mant) / (10.0 ** k)
    cols[1][n] = cid & 0x1FFFFFFF
    cols[2][n] = ext
    cols[3][n] = nb
    cols[5][n] = fd
    return n + 1


def _scan(buf, pos, end, n, cols):
    """Parse the strict lines of buf[pos:end] into rows n... of `cols` (t, id, ext, dlc, data, fd, then the
    format's own: ASC `ch` → `_asc_row` parses each line; candump `h`, `hpos`, `cnt` → `_candump_row`).

    Returns (status, pos, n, lines): 0 → every complete line consumed (pos at an unterminated rest), 1 → output
    full, 2 → the line at pos needs the Python parser, 3 → a CAN FD frame needs 64-wide rows. `lines` counts the
    lines consumed.
    """
    lines = 0
    while pos < end:
        e, le, p = _line(buf, pos, end)
        if e >= end:
            break
        # a tuple's length is a compile-time constant: numba keeps one branch in each specialisation
        if len(cols) == 7:
            status, n = _asc_row(buf, p, le, n, cols)
        else:
            status, n = _candump_row(buf, p, le, n, cols)
        if status != 0:
            return status, pos, n, lines
        pos = e + 1
        lines += 1
    return 0, pos, n, lines


def _candump_row(buf, p, le, n, cols):
    """A strict candump -L line, p at its first non-blank: (status, n) as _scan's line step takes it."""
    if p == le:
        return 0, n
    if buf[p] != 40:  # "("
        return 2, n
    p += 1
    mant, nd, p, _ = _digits(buf, p, le, np.int64(0), 0)
    if nd == 0:
        return 2, n
    k = 0
    if p < le and buf[p] == 46:  # "."
        mant, nd, p, k = _digits(buf, p + 1, le, mant, nd)
    if nd > 18 or mant > 9007199254740992 or p >= le or buf[p] != 41:  # ")"
        return 2, n
    p = _gap(buf, p + 1, le)
    if p < 0:
        return 2, n
    h = np.uint64(_FNV_OFFSET)
    s0 = p
    while p < le and not _is_ws(buf[p]):
        h = (h ^ np.uint64(buf[p])) * np.uint64(_FNV_PRIME)
        p += 1
    p = _gap(buf, p, le)
    if p < 0:
        return 2, n
    cid, idn, p = _hex_int(buf, p, le)
    if idn == 0 or idn > 8 or p >= le or buf[p] != 35:  # "#"
        return 2, n
    p += 1
    isfd = False
    remote = False
    if p < le and buf[p] == 35:
        isfd = True
        p += 1
        if p >= le or _hexval(buf[p]) < 0:
            return 2, n
        p += 1
    elif p < le and buf[p] == 82:  # "R"
        remote = True
        p += 1
        while p < le and 48 <= buf[p] <= 57:
            p += 1
    ds = p
    if not remote:
        while p < le and _hexval(buf[p]) >= 0:
            p += 1
    nh = p - ds
    if nh % 2 == 1 or nh > (128 if isfd else 16):
        return 2, n
    q = p
    p = _skip_ws(buf, p, le)
    if p < le and p > q and (buf[p] == 82 or buf[p] == 84):  # direction R / T
        p = _skip_ws(buf, p + 1, le)
    if p != le:
        return 2, n
    data_out, cnt = cols[4], cols[8]
    if idn > 3 and (cid & 0x20000000) != 0:
        cnt[0] += 1
        return 0, n
    if remote:
        cnt[1] += 1
        return 0, n
    if n >= data_out.shape[0]:
        return 1, n
    if isfd and data_out.shape[1] < 64:
        return 3, n
    nb = nh // 2
    for j in range(nb):
        data_out[n, j] = _hexval(buf[ds + 2 * j]) * 16 + _hexval(buf[ds + 2 * j + 1])
    cols[6][n] = h
    cols[7][n] = s0
    return 0, _put(cols, n, mant, k, cid, idn > 3, nb, isfd)


#: candump timestamps at or above this (1973-03-03) are epoch seconds, below it relative to the start
EPOCH_MIN_S = 1.0e8


class _CandumpOut(_Chunk):
    """Output columns of one chunk of candump rows (interface names as hashes until the chunk is emitted)."""

    COLUMNS = {"t": np.float64, "h": np.uint64, "hpos": np.int64, "id": np.uint32, "ext": bool, "dlc": np.uint8,
               "fd": bool}

    def __init__(self, cap: int, width: int = 8) -> None:
        super().__init__(cap, width)
        self.cnt = np.zeros(2, np.int64)  # error and remote frames (the compiled scanner counts into it)

    def add(self, t: float, name: bytes, can_id: int, ext: bool, fd: bool, payload: bytes) -> int:
        """Append one row parsed in Python; returns its interface hash."""
        i = self.n
        if fd and self.data.shape[1] < 64:
            self.widen()
        h = _fnv(name)
        self.t[i], self.h[i], self.hpos[i], self.id[i], self.ext[i] = t, h, -1, can_id, ext
        self.dlc[i], self.fd[i] = len(payload), fd
        self.data[i, : len(payload)] = np.frombuffer(payload, np.uint8)
        self.n += 1
        return h

    def frames(self, src: str, hash_names: dict[int, str], names: ChannelNames) -> Frames:
        k = self.n
        h = self.h[:k]
        uniq, first, inv = np.unique(h, return_index=True, return_inverse=True)
        for j in np.argsort(first):  # assign channel numbers in order of first appearance
            names(hash_names[int(uniq[j])])
        chan = np.array([names(hash_names[int(u)]) for u in uniq], np.int16)[inv] if k else np.zeros(0, np.int16)
        width = 64 if k and (self.fd[:k].any() or int(self.dlc[:k].max()) > 8) else 8
        return Frames(self.t[:k].copy(), chan, self.id[:k].copy(), self.ext[:k].copy(), self.dlc[:k].copy(),
                      np.ascontiguousarray(self.data[:k, :width]), self.fd[:k].copy(), int(self.cnt[0]),
                      int(self.cnt[1]), None, src, [])


def _spaced_time(ts: str, lineno: int, tz: str | None, local: list[int]) -> float:
    """Seconds of a candump -ta (epoch) or -tA (local date and time, read in `tz`) stamp; relative stamps (-td
    deltas and -tz times from the first frame print alike) are refused."""
    if "-" in ts:
        local.append(lineno)
        return datetime.fromisoformat(ts).replace(tzinfo=zone(tz)).timestamp()
    t = float(ts)
    if t < EPOCH_MIN_S:
        raise _LineError(lineno, f"relative time stamp ({ts}): candump -td (deltas) and -tz (from the first frame) "
                                 "print alike, so tcal cannot tell them apart; capture with candump -L (or -ta/-tA)")
    return t


def _candump_line(line: str, lineno: int, out: _CandumpOut, hash_names: dict[int, str], tz: str | None = None,
                  local: list[int] | None = None) -> None:
    """One line the compiled scanner did not take: parse it with the regex, or raise _LineError."""
    m = _CANDUMP.match(line)
    if m is None:
        if not line.strip():
            return
        sp = _CANDUMP_SPACED.match(line)
        if sp is None:
            raise _LineError(lineno, "not a candump -L line (expected '(time) iface ID#DATA', or the -ta/-tA display "
                                     f"format '(time)  iface  ID   [n]  XX XX …'): {line.strip()[:60]!r}")
        _candump_spaced(sp.groups(), lineno, out, hash_names, tz, [] if local is None else local)
        return
    ts, iface, sid, fdmark, payload, _dir = m.groups()
    can_id = int(sid, 16)
    if len(sid) > 3:
        if can_id & 0x20000000:
            out.cnt[0] += 1
            return
        ext = True
        can_id &= 0x1FFFFFFF
    else:
        ext = False
    if payload[:1] == "R":
        out.cnt[1] += 1
        return
    payload = payload.replace(".", "")
    if fdmark:
        if not payload:
            raise _LineError(lineno, "CAN FD frame without the flags digit")
        payload = payload[1:]
    if len(payload) % 2 or len(payload) > (128 if fdmark else 16):
        raise _LineError(lineno, f"bad data field {payload!r} (odd length or too long)")
    name = iface.encode("latin-1")
    hash_names.setdefault(out.add(float(ts), name, can_id, ext, bool(fdmark), bytes.fromhex(payload)), iface)


def _candump_spaced(groups: tuple[str, ...], lineno: int, out: _CandumpOut, hash_names: dict[int, str],
                    tz: str | None, local: list[int]) -> None:
    """One candump -ta / -tA display line (classic CAN: `[n]` is the DLC and n bytes follow)."""
    ts, iface, sid, dlc, payload = groups
    t = _spaced_time(ts, lineno, tz, local)
    can_id = int(sid, 16)
    ext = len(sid) > 3
    if ext and can_id & 0x20000000:
        out.cnt[0] += 1
        return
    can_id &= 0x1FFFFFFF
    if payload.strip() == "remote request":
        out.cnt[1] += 1
        return
    data = bytes.fromhex(payload.replace(" ", "").replace("\t", ""))
    if len(data) != int(dlc) or len(data) > 8:
        raise _LineError(lineno, f"[{dlc}] but {len(data)} data bytes")
    hash_names.setdefault(out.add(t, iface.encode("latin-1"), can_id, ext, False, data), iface)


def iter_candump(path: Path, *, tz: str | None, keep_going: bool, chunk_frames: int) -> Iterator[Frames]:
    """candump -L lines `(epoch) iface ID#DATA [R|T]` (also `ID#R`, `ID##<flags><data>` for CAN FD).

    Times are the epoch seconds written (already UTC; `tz` is not needed). 3-digit identifiers are 11-bit,
    8-digit ones 29-bit; an identifier with the error flag 0x20000000 is an error frame (counted).
    Well-formed lines are parsed by a compiled byte scanner; any other line goes through a regex parser,
    which either reads it (e.g. data bytes separated by dots) or raises an error naming the line.
    """
    compile_scanners()
    src = str(path)
    local: list[int] = []  # lines with a -tA local date
    names = ChannelNames()
    hash_names: dict[int, str] = {}
    unterminated = 0
    fault: str | None = None
    lineno = 0
    start: list[float] = []

    def stamped(fr: Frames) -> Frames:
        """candump -L writes epoch seconds: the first frame's time is the log's absolute start (a log written
        with relative times, below EPOCH_MIN_S, keeps start_time None)."""
        if not start and len(fr.time) and fr.time[0] >= EPOCH_MIN_S:
            start.append(float(fr.time[0]))
        fr.start_time = start[0] if start else None
        return fr

    out = _CandumpOut(min(chunk_frames, 65536))
    blocks = _TextBlocks(path)
    try:
        for data, buf in blocks:
            pos, end = 0, len(data)
            while True:
                n0 = out.n
                with np.errstate(over="ignore"):  # FNV hashing wraps on purpose (plain-Python fallback)
                    status, pos, out.n, lines = _scan(buf, pos, end, out.n, (out.t, out.id, out.ext, out.dlc,
                                                                             out.data, out.fd, out.h, out.hpos,
                                                                             out.cnt))
                lineno += lines
                if out.n > n0:  # names of interfaces first seen in this block
                    hs, idx = np.unique(out.h[n0:out.n], return_index=True)
                    for hv, i in zip(hs.tolist(), idx.tolist(), strict=True):
                        if hv not in hash_names:
                            s0 = int(out.hpos[n0 + i])
                            s1 = s0
                            while s1 < end and data[s1] not in b" \t\r\n":
                                s1 += 1
                            hash_names[hv] = data[s0:s1].decode("latin-1")
                if status == 3:
                    out.widen()
                elif status == 1:
                    if out.cap < chunk_frames:
                        out = out.grown(chunk_frames)
                        continue
                    yield stamped(out.frames(src, hash_names, names))
                    out = _CandumpOut(chunk_frames, out.data.shape[1])
                elif status == 2 or (status == 0 and blocks.eof and pos < end):
                    nl = data.find(b"\n", pos)
                    stop = end if nl < 0 else nl + 1
                    if nl < 0 and data[pos:stop].strip():
                        unterminated = lineno + 1
                    if out.n >= out.cap:
                        if out.cap < chunk_frames:
                            out = out.grown(chunk_frames)
                        else:
                            yield stamped(out.frames(src, hash_names, names))
                            out = _CandumpOut(chunk_frames, out.data.shape[1])
                    lineno += 1
                    _candump_line(data[pos:stop].decode("latin-1"), lineno, out, hash_names, tz, local)
                    pos = stop
                else:
                    break
            blocks.rest = data[pos:]
    except (_LineError, EOFError, OSError, gzip.BadGzipFile) as exc:
        fault = _fault(exc, lineno, path, keep_going)
    last = stamped(out.frames(src, hash_names, names))
    if local and tz is None:
        last.notes.append(f"candump -tA dates (line {local[0]} on) are the capturing machine's local time: read as "
                          "UTC (set its IANA zone with --tz)")
    elif tz is not None and not local:
        last.notes.append(f"--tz {tz} is not used: a candump log's times are epoch seconds, already UTC (or "
                          "relative)")
    if names.mapping and any(not k.endswith(str(v)) for k, v in names.mapping.items()):
        last.notes.append(names.note())
    if unterminated:
        last.notes.append(f"line {unterminated} (the last) has no end-of-line: if the file was cut there, "
                          "its frame may have lost data bytes")
    yield last
    if fault is not None:
        raise PartialDataError(fault, path=path)


_COMPILED = False


# inlined into the scanner
JIT_HELPERS = ("_hexval", "_is_ws", "_skip_ws", "_gap", "_line", "_digits", "_hex_int", "_put", "_asc_row",
               "_candump_row")
JIT_SCANNERS = ("_scan",)


def compile_scanners() -> bool:
    """Replace the scanners by numba-compiled versions (once; numba is imported only when a text log is read,
    which keeps `import tcal...readers` and BLF reading free of numba's start-up). False if numba is absent:
    the same functions then run as plain Python."""
    global _COMPILED
    if _COMPILED:
        return True
    try:
        import numba
    except ImportError:  # pragma: no cover
        return False
    g = globals()
    for name in JIT_HELPERS:
        g[name] = numba.njit(cache=True, inline="always")(g[name])
    for name in JIT_SCANNERS:
        # _nrt=False: the scanner allocates nothing, and without numba's reference counting taking a column out of
        # the `cols` tuple on every line is free (with it, the atomic increments cost the scanners ~20 %)
        g[name] = numba.njit(cache=True, nogil=True, _nrt=False)(g[name])
    _COMPILED = True
    return True
