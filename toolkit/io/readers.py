"""CAN log readers: BLF, ASC, candump -L, TRC, python-can CSV and MF4 → `Frames` (numpy columns).

Public API: `read_log`, `iter_log_chunks`, `detect_format`, `sniff_format`, `SUPPORTED_FORMATS`.
See docs/io.md ("Readers") for the behaviour on each known trap of the formats.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from datetime import tzinfo
from functools import partial
from pathlib import Path

import numpy as np

from ..errors import PartialDataError, TcalError
from .frames import Frames

#: file suffix (lower case) → format name
SUPPORTED_FORMATS: dict[str, str] = {
    ".blf": "blf",
    ".asc": "asc",
    ".asc.gz": "asc",
    ".log": "candump",
    ".txt": "candump",
    ".trc": "trc",
    ".csv": "csv",
    ".mf4": "mf4",
}
FORMAT_NAMES = ("blf", "asc", "candump", "trc", "csv", "mf4")


def time_zone(tz: str | None) -> tzinfo:
    """tzinfo of an IANA zone name (UTC if None); an unknown name is a TcalError. The one check of a `--tz` or a
    tcal.toml `tz` (the readers use the same)."""
    from ._text import zone

    return zone(tz)


def detect_format(path: str | Path) -> str:
    """Format name for `path` from its suffix (case-insensitive); TcalError for an unknown suffix."""
    name = Path(path).name.lower()
    for suffix in sorted(SUPPORTED_FORMATS, key=len, reverse=True):
        if name.endswith(suffix):
            return SUPPORTED_FORMATS[suffix]
    raise TcalError(f"unknown CAN log suffix; supported: {', '.join(SUPPORTED_FORMATS)}", path=path)


_TEXT_FORMATS = ("asc", "candump", "trc", "csv")
_FORMAT_TEXT = {"blf": "a Vector BLF log", "mf4": "an ASAM MDF4 log", "asc": "a Vector ASC log",
                "candump": "a candump -L log", "trc": "a PCAN TRC log", "csv": "a python-can CSV log"}
_CANDUMP_LINE = re.compile(rb"^\(\d+(\.\d*)?\)\s+\S+\s+[0-9A-Fa-f]+#"
                           rb"|^\((\d+(\.\d*)?|\d{4}-\d\d-\d\d [\d:.]+)\)\s+\S+\s+[0-9A-Fa-f]{1,8}\s+\[\d{1,2}\]")
_TRC1_LINE = re.compile(rb"^\s*\d+\)\s+\d")
_ASC_HEAD = (b"date ", b"base hex", b"base dec", b"begin triggerblock", b"internal events logged")


def sniff_format(path: str | Path) -> tuple[str | None, str]:
    """What the first bytes of a file look like: (format name or None, description).

    Signatures: LOGG (BLF), MDF/UnFinMF (MF4), gzip, Parquet, ZIP; text logs by their first lines
    (candump `(t) iface ID#…`, TRC `;$FILEVERSION` or `N)` lines, ASC `date`/`base` header, python-can
    CSV header). (None, "text") when text matches none of them; (None, "empty") for a 0-byte file.
    """
    import gzip

    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(4096)
        if head[:2] == b"\x1f\x8b" and p.name.lower().endswith(".gz"):
            with gzip.open(p, "rb") as fh:
                head = fh.read(4096)
    except (OSError, EOFError) as exc:
        return None, f"unreadable ({exc})"
    if not head:
        return None, "empty"
    if head[:4] == b"LOGG" or (len(head) < 4 and b"LOGG".startswith(head)):  # (a BLF cut inside its signature)
        return "blf", _FORMAT_TEXT["blf"]
    if head[:8] in (b"MDF     ", b"UnFinMF "):
        return "mf4", _FORMAT_TEXT["mf4"]
    if head[:2] == b"\x1f\x8b":
        return None, "gzip-compressed data"
    if head[:4] == b"PAR1":
        return None, "a Parquet table"
    if head[:4] == b"PK\x03\x04":
        return None, "a ZIP archive"
    text_bytes = bytes(range(32, 127)) + b"\t\r\n\x0c"
    odd = sum(1 for b in head if b not in text_bytes and b < 128) + head.count(0)
    if odd > 0.02 * len(head):
        return None, "binary data"
    for line in head.splitlines()[:60]:
        s = line.strip()
        if not s:
            continue
        low = s.lower()
        if _CANDUMP_LINE.match(s):
            return "candump", _FORMAT_TEXT["candump"]
        if low.startswith(b";$fileversion") or _TRC1_LINE.match(line):
            return "trc", _FORMAT_TEXT["trc"]
        if low.startswith(_ASC_HEAD):
            return "asc", _FORMAT_TEXT["asc"]
        if low.startswith(b"timestamp,arbitration_id"):
            return "csv", _FORMAT_TEXT["csv"]
    return None, "text"


#: the header line python-can's CSVWriter writes (and its CSVReader expects, skipping it unread)
CAN_CSV_HEADER = "timestamp,arbitration_id,extended,remote,error,dlc,data"


def csv_header(path: str | Path) -> str | None:
    """The first non-blank line of a (text) CSV file, stripped; None when it is empty or unreadable."""
    try:
        with open(path, encoding="latin-1") as fh:
            for i, line in enumerate(fh):
                if line.strip():
                    return line.strip()
                if i > 1000:
                    break
    except OSError:
        return None
    return None


def is_can_csv_header(header: str) -> bool:
    """True when `header` is the python-can CAN-frame CSV header (case and spaces ignored)."""
    return header.replace(" ", "").lower() == CAN_CSV_HEADER


def check_can_csv(path: str | Path) -> None:
    """TcalError when a CSV's header is not the CAN-frame CSV header (a tyre-test or signal table, say)."""
    head = csv_header(path)
    if head is not None and not is_can_csv_header(head):
        shown = head if len(head) <= 80 else head[:77] + "..."
        raise TcalError(f"not a CAN-frame CSV (header {shown!r}; expected {CAN_CSV_HEADER!r}, as python-can "
                        "writes it)", path=path)


def check_content(path: Path, fmt: str) -> str:
    """TcalError when the content clearly is something else than `fmt` (saying what it looks like);
    returns the sniffed description."""
    got, desc = sniff_format(path)
    if desc == "empty":
        return desc
    lead = {"blf": "not a BLF file (no LOGG signature at byte 0): ",
            "mf4": "not an MF4 file (no MDF/UnFinMF identification at byte 0): "}.get(fmt, "")
    if got is not None and got != fmt:
        raise TcalError(f"{lead}content looks like {desc}, not {_FORMAT_TEXT[fmt]} (wrong suffix or --format? "
                        f"--format {got} reads it)", path=path)
    if got is None and (fmt not in _TEXT_FORMATS or desc != "text"):
        raise TcalError(f"{lead}content looks like {desc}, not {_FORMAT_TEXT[fmt]}", path=path)
    return desc


def _check_fmt(path: Path, fmt: str | None) -> str:
    if fmt is None:
        return detect_format(path)
    fmt = fmt.lower().lstrip(".")
    if fmt in FORMAT_NAMES:
        return fmt
    if "." + fmt in SUPPORTED_FORMATS:
        return SUPPORTED_FORMATS["." + fmt]
    raise TcalError(f"unknown CAN log format {fmt!r}; supported: {', '.join(FORMAT_NAMES)}", path=path)


def log_format(path: str | Path, fmt: str | None = None) -> str:
    """The format name tcal reads `path` as (`fmt` if given, else from the suffix); TcalError if unknown."""
    return _check_fmt(Path(path), fmt)


def iter_log_chunks(path: str | Path, fmt: str | None = None, *, tz: str | None = None, keep_going: bool = False,
                    chunk_frames: int = 1_000_000, allow_empty: bool = False) -> Iterator[Frames]:
    """Yield the data frames of a CAN log in chunks of at most `chunk_frames` rows.

    Error and remote frames are counted in `n_error` / `n_remote`, not stored (the sums over the chunks are
    exact; a count may land in the chunk next to the frame's own).
    A fault raises TcalError naming the byte offset or frame/line; with `keep_going` the frames read before
    the fault are yielded, and then PartialDataError is raised (its `partial` is None for iteration;
    `read_log` fills it with everything read before the fault). Bad arguments (unknown suffix or zone, missing
    file) and content that is clearly another format (`sniff_format`) raise at the call, before iteration.
    A log without any frame is a TcalError unless `allow_empty`
    (`tcal.toolkit.io.decode` also refuses a clock that steps back by more than a second.)
    """
    path = Path(path)
    fmt = _check_fmt(path, fmt)
    if not path.is_file():
        raise TcalError("no such file", path=path)
    if chunk_frames < 1:
        raise ValueError("chunk_frames must be >= 1")
    if check_content(path, fmt) == "empty":
        if not allow_empty:
            raise TcalError("empty file (0 bytes): no CAN frames (`tcal decode --allow-empty` writes an empty "
                            "table from it)", path=path)
        return iter([Frames.empty(source=str(path))])
    if fmt == "blf":
        from ._blf import iter_blf as it
    elif fmt == "asc":
        from ._text import iter_asc as it
    elif fmt == "candump":
        from ._text import iter_candump as it
    elif fmt == "mf4":
        from ._mf4 import iter_mf4 as it
    else:
        it = partial(_iter_python_can, fmt=fmt)
    chunks = it(path, tz=tz, keep_going=keep_going, chunk_frames=chunk_frames)
    if tz is not None:
        from ._text import zone

        zone(tz)  # fail early on an unknown zone name
        if fmt in _TZ_UNUSED:
            chunks = _with_note(chunks, f"--tz {tz} is not used: {_TZ_UNUSED[fmt]}")
    return _guarded(chunks, path, allow_empty)


#: formats whose times do not depend on the logger's zone (MF4: `_mf4._start_time` notes it per file)
_TZ_UNUSED = {"csv": "a python-can CSV log's times are used as written"}  # candump: `_text.iter_candump`


def _with_note(chunks: Iterator[Frames], note: str) -> Iterator[Frames]:
    """The chunks, the first one carrying `note`."""
    first = True
    for chunk in chunks:
        if first:
            chunk.notes.append(note)
            first = False
        yield chunk


def _guarded(chunks: Iterator[Frames], path: Path, allow_empty: bool) -> Iterator[Frames]:
    """Pass chunks through; a log that ends without any frame (data, error or remote) is a TcalError."""
    seen = 0
    for chunk in chunks:
        seen += len(chunk) + chunk.n_error + chunk.n_remote
        yield chunk
    if seen == 0 and not allow_empty:
        raise TcalError("no CAN frames in the log (`tcal decode --allow-empty` writes an empty table from it)",
                        path=path)


def _unterminated_last_line(path: Path) -> str | None:
    """A text file's last line if it holds something (not a `;` comment) and has no end-of-line, else None."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, 2)
            size = fh.tell()
            fh.seek(max(0, size - 4096))
            tail = fh.read()
    except OSError:
        return None
    if not tail or tail[-1:] in (b"\n", b"\r"):
        return None
    last = tail.rsplit(b"\n", 1)[-1].strip()
    return last.decode("latin-1") if last and not last.startswith(b";") else None


def read_log(path: str | Path, fmt: str | None = None, *, tz: str | None = None, keep_going: bool = False,
             chunk_frames: int = 1_000_000, allow_empty: bool = False) -> Frames:
    """Read a whole CAN log into one `Frames` (see `iter_log_chunks` for the options).

    With `keep_going=True` a fault part-way raises PartialDataError whose `partial` is a `Frames` holding
    every frame read before the fault (and a note naming it).
    """
    chunks = iter_log_chunks(path, fmt, tz=tz, keep_going=keep_going, chunk_frames=chunk_frames,
                             allow_empty=allow_empty)
    hint = None
    if _check_fmt(Path(path), fmt) == "blf":
        from ._blf import frame_count_hint

        hint = frame_count_hint(Path(path))
    acc = _Accumulator(hint if hint is not None and hint > chunk_frames else None)
    try:
        for chunk in chunks:
            acc.add(chunk)
    except PartialDataError as exc:
        got = acc.result() if acc.n or acc.parts else Frames.empty(source=str(path))
        got.notes = merge_notes(got.notes) + [str(exc)]
        raise PartialDataError(str(exc), partial=got) from None
    if not acc.n and not acc.parts:
        return Frames.empty(source=str(path))
    out = acc.result()
    out.notes = merge_notes(out.notes)
    return out


def merge_notes(notes: list[str]) -> list[str]:
    """Per-chunk notes "N thing(s) ..." with the same text after the count summed into one; order kept."""
    import re

    out: list[str] = []
    counts: dict[str, int] = {}
    for note in notes:
        m = re.match(r"(\d+) (.*)$", note)
        if m is None:
            if note not in out:
                out.append(note)
            continue
        key = m.group(2)
        if key not in counts:
            out.append(key)
        counts[key] = counts.get(key, 0) + int(m.group(1))
    return [f"{counts[n]} {n}" if n in counts else n for n in out]


_COLS = ("time", "channel", "arbitration_id", "is_extended", "dlc", "data", "is_fd")


class _Accumulator:
    """Joins chunks. With a frame-count hint (BLF header) the chunks are copied into arrays of that size as
    they arrive, so the peak is the result plus one chunk instead of twice the log."""

    def __init__(self, hint: int | None) -> None:
        self.hint = hint
        self.buf: Frames | None = None
        self.n = 0
        self.parts: list[Frames] = []

    def add(self, chunk: Frames) -> None:
        k = len(chunk)
        if self.hint is None or self.parts or self.n + k > self.hint:
            self.parts.append(chunk)
            return
        if self.buf is None:
            h = self.hint
            self.buf = Frames.allocate(h, chunk.data.shape[1], start_time=chunk.start_time, source=chunk.source)
        b = self.buf
        if chunk.data.shape[1] > b.data.shape[1]:
            wide = np.zeros((self.hint, chunk.data.shape[1]), np.uint8)
            wide[: self.n, : b.data.shape[1]] = b.data[: self.n]
            b.data = wide
        for name in _COLS:
            col = getattr(b, name)
            if name == "data":
                col[self.n:self.n + k, : chunk.data.shape[1]] = chunk.data
            else:
                col[self.n:self.n + k] = getattr(chunk, name)
        self.n += k
        b.n_error += chunk.n_error
        b.n_remote += chunk.n_remote
        b.notes.extend(chunk.notes)

    def result(self) -> Frames:
        parts = self.parts
        if self.buf is not None:
            b = self.buf
            self.buf = None
            cut = self.n < 0.9 * self.hint  # do not keep a much larger buffer alive behind views
            for name in _COLS:
                col = getattr(b, name)[: self.n]
                setattr(b, name, col.copy() if cut else col)
            parts = [b, *parts]
        if not parts:
            return Frames.empty()
        return parts[0] if len(parts) == 1 else _concat_consuming(parts)


def _concat_consuming(parts: list[Frames]) -> Frames:
    """Join chunks (payloads padded to the widest), freeing each once copied (peak ≈ result + one chunk, not
    twice the log)."""
    out = Frames.allocate(sum(len(p) for p in parts), max(p.data.shape[1] for p in parts),
                          n_error=sum(p.n_error for p in parts), n_remote=sum(p.n_remote for p in parts),
                          start_time=parts[0].start_time, source=parts[0].source,
                          notes=[note for p in parts for note in p.notes])
    row = 0
    while parts:
        p = parts.pop(0)
        k = len(p)
        for name in ("time", "channel", "arbitration_id", "is_extended", "dlc", "is_fd"):
            getattr(out, name)[row:row + k] = getattr(p, name)
        out.data[row:row + k, : p.data.shape[1]] = p.data
        row += k
        del p
    return out


# ------------------------------------------------------------------------- TRC and CSV through python-can


def _utc_shift(start_read_as_utc: float | None, tz: str | None) -> float:
    """Seconds to add to times python-can computed from a local wall-clock start read as UTC."""
    if start_read_as_utc is None or tz is None:
        return 0.0
    from datetime import UTC, datetime

    from ._text import zone

    naive = datetime.fromtimestamp(start_read_as_utc, UTC).replace(tzinfo=None)
    return naive.replace(tzinfo=zone(tz)).timestamp() - start_read_as_utc


_TRC_EVENT_TYPES = {"ST", "EC", "ER", "EV", "Warng", "Error", "Err"}


def _trc_line_no(path: Path, text: str) -> str:
    """'line N: ' of the first line of `path` equal to `text` (stripped), or '' if not found."""
    want = text.strip()
    try:
        with open(path, encoding="latin-1") as fh:
            for i, line in enumerate(fh, 1):
                if line.strip() == want:
                    return f"line {i}: "
    except OSError:
        pass
    return ""


def _iter_python_can(path: Path, *, fmt: str, tz: str | None, keep_going: bool,
                     chunk_frames: int) -> Iterator[Frames]:
    """TRC (PCAN-View, 1-based channels on disk → 0-based) and python-can CSV, through python-can readers.

    python-can logs (and skips) TRC lines it cannot parse; those warnings are turned into errors here.
    """
    import logging

    import can
    from can.util import dlc2len

    from ._text import FrameColumns

    src = str(path)
    warnings: list[str] = []
    last_line = [""]
    skipped = [0]

    class _Catch(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            text = record.getMessage()
            if text.startswith("TRCReader: Unsupported type"):
                kind = text.split("'")[1] if text.count("'") >= 2 else ""
                if kind in _TRC_EVENT_TYPES:  # status, error counter, events: not frames
                    skipped[0] += 1
                else:
                    warnings.append(f"{_trc_line_no(path, last_line[0])}not a TRC message line "
                                    f"(type {kind!r}): {last_line[0].strip()[:60]!r}")
            elif record.levelno >= logging.WARNING and not text.endswith("''"):  # blank lines are harmless
                warnings.append(text)

    log = logging.getLogger("can.io.trc")
    handler = _Catch()
    old_level = log.level
    log.setLevel(logging.INFO)  # python-can reports skipped lines at INFO; not DEBUG: a record per line, 8x slower
    log.addHandler(handler)
    rows = FrameColumns(min(chunk_frames, 65536))
    k = 0  # messages seen (data, error, remote)
    shift: float | None = None
    start: float | None = None
    notes: list[str] = []
    fault: str | None = None
    last_kind = ""  # kind of the last message read: data, error, remote

    def where(i: int, line: str | None = None) -> str:
        """The place of message i (0-based count of those python-can returned): CSV by line, TRC by the message
        number the file gives on `line` (the count differs once status or event lines were skipped)."""
        if fmt == "csv":
            return f"line {i + 2}"
        number = (line or "").split()[0].rstrip(")") if (line or "").split() else ""
        return f"message {number}" if number.isdigit() else f"message {i + 1}"

    if fmt == "csv":
        check_can_csv(path)
    reader = None
    try:
        reader = can.TRCReader(src) if fmt == "trc" else can.CSVReader(src)
        if fmt == "trc":  # remember the line being parsed, to name it in the error of a line python-can skips
            parse = reader._parse_line

            def _tracked(line: str) -> can.Message | None:
                last_line[0] = line
                return parse(line)

            reader._parse_line = _tracked  # type: ignore[method-assign]
        for msg in reader:
            if warnings:
                break
            if shift is None:
                st = getattr(reader, "_start_time", None) if fmt == "trc" else None
                st = st or None  # TRC 1.0 has no start time (python-can keeps 0)
                shift = _utc_shift(st, tz)
                if st is not None:
                    start = st + shift
                    if tz is None:
                        notes.append("TRC start time read as UTC (set the logger clock's IANA zone with --tz)")
            k += 1
            if msg.is_error_frame:
                rows.n_error += 1
                last_kind = "error"
                continue
            if msg.is_remote_frame:
                rows.n_remote += 1
                last_kind = "remote"
                continue
            last_kind = "data"
            d = bytes(msg.data)
            need = (dlc2len(msg.dlc) if msg.is_fd else min(msg.dlc, 8)) if fmt == "trc" else msg.dlc
            if len(d) < need:
                fault = (f"{where(k - 1, last_line[0])}: DLC {msg.dlc} needs {need} data bytes, {len(d)} present "
                         "(truncated?)")
                break
            ch = int(msg.channel) - 1 if fmt == "trc" and msg.channel is not None else 0
            rows.add(msg.timestamp + shift, ch, msg.arbitration_id, bool(msg.is_extended_id), bool(msg.is_fd), d)
            if len(rows) >= rows.cap and rows.cap < chunk_frames:
                rows = rows.grown(chunk_frames)
            elif len(rows) >= chunk_frames:
                yield rows.frames(src, None, notes)
                notes = []
                rows = FrameColumns(chunk_frames, rows.data.shape[1])
                last_kind = ""  # already yielded
        if fault is None and warnings:
            fault = f"after {where(k - 1) if k else 'the header'}: {warnings[0]}"
    except Exception as exc:  # python-can raises many types on bad input
        fault = f"{where(k)}: cannot parse ({type(exc).__name__}: {exc})"
    finally:
        log.removeHandler(handler)
        log.setLevel(old_level)
        if reader is not None:
            reader.stop()
    if skipped[0]:
        notes.append(f"{skipped[0]} TRC status/event line(s) skipped (not frames)")
    last = _unterminated_last_line(path) if fault is None and k and last_kind else None
    if last is not None:
        cut_byte = len(rows) and rows.dlc[len(rows) - 1] and len(last.split()[-1]) == 1
        if fmt == "trc" and last_kind == "data" and cut_byte:
            # a TRC line ending in a lone digit: a cut inside a byte ("0" of "0A") would read as a wrong value
            rows.n -= 1  # drop that frame
            notes.append(f"the last line ({where(k - 1, last)}) has no end-of-line and ends in a lone digit: its frame "
                         "was not read, as the file was probably cut there")
        else:
            notes.append(f"the last line ({where(k - 1, last)}) has no end-of-line: if the file was cut there, its "
                         "frame may be incomplete")
    if fault is not None and not keep_going:
        raise TcalError(fault, path=path)
    out = rows.frames(src, None, notes)
    out.start_time = start
    yield out
    if fault is not None:
        raise PartialDataError(fault, path=path)
