"""The one log loader: `load_log(path, dbc=None, mapping=None, rate=None, ...) -> LoadedLog`.

A CAN log is decoded with its DBC and mapping (default: the reference files next to the log, else the
built-in ones, `reference.decode_files`); a `.parquet` table or a signals `.csv` (header `time` + canonical
channels, as `tcal decode` writes) is read as it is.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import TcalError
from .mapping import CANONICAL
from .reference import decode_files


@dataclass
class LoadedLog:
    """`signals` (DataFrame: `time` s + canonical SI channels, contract §1), the decoder's `notes`, and the
    files used (`dbc`, `mapping`: None for a signals table); `start_time`: epoch s (UTC) of `time` = 0 when the
    log records it (a Parquet table written by `tcal decode`: its `start_time` metadata)."""

    signals: Any
    path: Path
    notes: list[str] = field(default_factory=list)
    dbc: Path | None = None
    mapping: Path | None = None
    start_time: float | None = None


def _parquet_start(p: Path) -> float | None:
    from datetime import datetime

    import pyarrow.parquet as pq

    meta = pq.read_schema(p).metadata or {}
    iso = meta.get(b"start_time")
    return datetime.fromisoformat(iso.decode()).timestamp() if iso else None


def is_signals_csv(path: str | os.PathLike[str]) -> bool:
    """A decoded signals table (header `time` + a canonical channel), not a CAN-frame CSV log."""
    try:
        with Path(path).open(encoding="utf-8", errors="replace") as fh:
            header = [h.strip() for h in fh.readline().split(",")]
    except OSError:
        return False
    return "time" in header and any(c in CANONICAL for c in header)


def load_log(path: str | os.PathLike[str], dbc: str | os.PathLike[str] | None = None,
             mapping: str | os.PathLike[str] | None = None, *, rate: float | None = None, **decode: Any) -> LoadedLog:
    """Signals of a log. `rate` (Hz) resamples a CAN log onto a uniform grid; `decode` (start, stop, tz, fmt,
    keep_going) goes to `decode_log`. A signals table is returned as it is (no `rate`)."""
    import pandas as pd

    p = Path(path)
    if not p.is_file():
        raise TcalError("log file not found", path=p)
    table = p.suffix.lower() == ".parquet" or (p.suffix.lower() == ".csv" and is_signals_csv(p))
    if table and rate is not None:
        raise TcalError("a decoded signals table cannot be resampled here; give the CAN log", path=p)
    if table:
        try:
            if p.suffix.lower() == ".parquet":
                return LoadedLog(pd.read_parquet(p), p, start_time=_parquet_start(p))
            return LoadedLog(pd.read_csv(p), p)
        except Exception as exc:  # pyarrow and pandas raise several types for a corrupt file
            raise TcalError(f"cannot read {p.suffix[1:]} table ({type(exc).__name__}: {exc})", path=p) from None
    from .decode import decode_log

    dbc_p, map_p = decode_files(p, dbc, mapping)
    result = decode_log(p, dbc_p, map_p, rate=rate, **decode)
    start = result.stats.get("time_offset_s") if result.stats.get("start_time") is not None else None
    return LoadedLog(result.signals, p, list(result.stats.get("notes", [])), dbc_p, map_p, start)
