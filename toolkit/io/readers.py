"""CAN log readers: BLF, ASC, candump -L, TRC, python-can CSV and MF4 → `Frames` (numpy columns).

Public API: `read_log`, `iter_log_chunks`, `detect_format`, `SUPPORTED_FORMATS`.
See docs/io.md ("Readers") for the behaviour on each known trap of the formats.
"""

from __future__ import annotations

from collections.abc import Iterator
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


def detect_format(path: str | Path) -> str:
    """Format name for `path` from its suffix (case-insensitive); TcalError for an unknown suffix."""
    name = Path(path).name.lower()
    for suffix in sorted(SUPPORTED_FORMATS, key=len, reverse=True):
        if name.endswith(suffix):
            return SUPPORTED_FORMATS[suffix]
    raise TcalError(f"unknown CAN log suffix; supported: {', '.join(SUPPORTED_FORMATS)}", path=path)


def _check_fmt(path: Path, fmt: str | None) -> str:
    if fmt is None:
        return detect_format(path)
    fmt = fmt.lower().lstrip(".")
    if fmt in FORMAT_NAMES:
        return fmt
    if "." + fmt in SUPPORTED_FORMATS:
        return SUPPORTED_FORMATS["." + fmt]
    raise TcalError(f"unknown CAN log format {fmt!r}; supported: {', '.join(FORMAT_NAMES)}", path=path)


def iter_log_chunks(path: str | Path, fmt: str | None = None, *, tz: str | None = None, keep_going: bool = False,
                    chunk_frames: int = 1_000_000) -> Iterator[Frames]:
    """Yield the data frames of a CAN log in chunks of at most `chunk_frames` rows.

    Error and remote frames are counted (`n_error`, `n_remote` of the chunk they fall in), not stored.
    A fault raises TcalError naming the byte offset or frame/line; with `keep_going` the frames read before
    the fault are yielded, and then PartialDataError is raised (its `partial` is None for iteration;
    `read_log` fills it with everything read before the fault).
    """
    path = Path(path)
    fmt = _check_fmt(path, fmt)
    if not path.is_file():
        raise TcalError("no such file", path=path)
    if chunk_frames < 1:
        raise ValueError("chunk_frames must be >= 1")
    if fmt == "blf":
        from ._blf import iter_blf

        yield from iter_blf(path, tz=tz, keep_going=keep_going, chunk_frames=chunk_frames)
        return
    yield from _iter_python_can(path, fmt, tz=tz, chunk_frames=chunk_frames)


def read_log(path: str | Path, fmt: str | None = None, *, tz: str | None = None, keep_going: bool = False,
             chunk_frames: int = 1_000_000) -> Frames:
    """Read a whole CAN log into one `Frames` (see `iter_log_chunks` for the options).

    With `keep_going=True` a fault part-way raises PartialDataError whose `partial` is a `Frames` holding
    every frame read before the fault (and a note naming it).
    """
    parts: list[Frames] = []
    try:
        for chunk in iter_log_chunks(path, fmt, tz=tz, keep_going=keep_going, chunk_frames=chunk_frames):
            parts.append(chunk)
    except PartialDataError as exc:
        partial = Frames.concat(parts) if parts else Frames.empty(source=str(path))
        partial.notes.append(str(exc))
        raise PartialDataError(str(exc), partial=partial) from None
    if not parts:
        return Frames.empty(source=str(path))
    out = Frames.concat(parts)
    return out


# --------------------------------------------------------------------------- python-can fallback


class _Builder:
    """Accumulates python-can Messages into preallocated numpy columns."""

    def __init__(self, n: int, width: int = 8) -> None:
        self.n = 0
        self.time = np.empty(n)
        self.channel = np.empty(n, np.int16)
        self.arb = np.empty(n, np.uint32)
        self.ext = np.empty(n, bool)
        self.dlc = np.empty(n, np.uint8)
        self.data = np.zeros((n, width), np.uint8)
        self.fd = np.empty(n, bool)
        self.n_error = 0
        self.n_remote = 0

    def full(self) -> bool:
        return self.n >= self.time.shape[0]

    def frames(self, source: str, start_time: float | None) -> Frames:
        k = self.n
        return Frames(self.time[:k].copy(), self.channel[:k].copy(), self.arb[:k].copy(), self.ext[:k].copy(),
                      self.dlc[:k].copy(), self.data[:k].copy(), self.fd[:k].copy(), self.n_error, self.n_remote,
                      start_time, source)


def _iter_python_can(path: Path, fmt: str, *, tz: str | None, chunk_frames: int) -> Iterator[Frames]:
    import can

    readers = {"blf": can.BLFReader, "asc": can.ASCReader, "candump": can.CanutilsLogReader,
               "trc": can.TRCReader, "csv": can.CSVReader, "mf4": can.MF4Reader}
    if fmt == "asc" and path.name.lower().endswith(".gz"):
        import gzip

        fh = gzip.open(path, "rt")
        reader = can.ASCReader(fh)
    else:
        reader = readers[fmt](str(path))
    width = 8
    b = _Builder(chunk_frames, width)
    names: dict[str, int] = {}
    try:
        for msg in reader:
            if msg.is_error_frame:
                b.n_error += 1
                continue
            if msg.is_remote_frame:
                b.n_remote += 1
                continue
            if len(msg.data) > b.data.shape[1]:
                b.data = np.pad(b.data, ((0, 0), (0, 64 - b.data.shape[1])))
            i = b.n
            b.time[i] = msg.timestamp
            ch = msg.channel
            if isinstance(ch, str):
                ch = names.setdefault(ch, len(names))
            elif ch is None:
                ch = 0
            if fmt == "trc":
                ch = ch - 1
            b.channel[i] = ch
            b.arb[i] = msg.arbitration_id
            b.ext[i] = msg.is_extended_id
            d = bytes(msg.data)
            b.dlc[i] = len(d)
            b.data[i, : len(d)] = np.frombuffer(d, np.uint8)
            b.fd[i] = msg.is_fd
            b.n += 1
            if b.full():
                yield b.frames(str(path), None)
                b = _Builder(chunk_frames, b.data.shape[1])
    except TcalError:
        raise
    except Exception as exc:  # python-can raises many types on bad input
        raise TcalError(f"cannot read {fmt} log after {b.n} frames: {exc}", path=path) from None
    finally:
        reader.stop()
    if b.n or b.n_error or b.n_remote:
        yield b.frames(str(path), None)
