"""The one log loader: `load_log(path, dbc=None, mapping=None, rate=None, ...) -> LoadedLog`.

A CAN log is decoded with its DBC and mapping (default: the reference files next to the log, else the
built-in ones, `reference.decode_files`); a `.parquet` table or a signals `.csv` (header `time` + canonical
channels, as `tcal decode` writes) is read as it is, but for the units it declares: a column whose `unit` (Parquet
field metadata, or `units` in the CSV's `OUT.csv-metadata.json` sidecar, as tcal writes them) is not the
channel's SI unit is converted to it (pint), and one whose unit does not fit the channel is refused.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import TcalError
from .mapping import CANONICAL, DERIVED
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


def _parquet_units(p: Path) -> dict[str, str]:
    import pyarrow.parquet as pq

    out = {}
    for f in pq.read_schema(p):
        unit = (f.metadata or {}).get(b"unit")
        if unit is not None:
            out[f.name] = unit.decode("utf-8", errors="replace")
    return out


def _csv_sidecar(p: Path) -> tuple[dict[str, str], float | None]:
    """(column units, epoch s of `time` = 0) from a CSV table's `OUT.csv-metadata.json` (none: ({}, None))."""
    from datetime import datetime

    from ..errors import read_json
    from .decode import sidecar_path

    side = sidecar_path(p)
    if not side.is_file():
        return {}, None
    d = read_json(side)
    units = d.get("units", {}) if isinstance(d, dict) else None
    if not isinstance(units, dict) or not all(isinstance(u, str | None) for u in units.values()):
        raise TcalError("expected an object with `units` (column → unit string), as tcal decode writes it",
                        path=side)
    start = d.get("start_time")
    try:
        epoch = datetime.fromisoformat(start).timestamp() if isinstance(start, str) else None
    except ValueError:
        raise TcalError(f"start_time {start!r} is not an ISO 8601 time", path=side) from None
    return {str(k): v for k, v in units.items() if v is not None}, epoch


_WHAT = {"pascal": "a pressure", "radian / second": "an angular speed", "meter / second": "a speed",
         "meter / second ** 2": "an acceleration", "newton * meter": "a torque", "newton": "a force",
         "radian": "an angle", "second": "a time", "dimensionless": "a plain number or fraction"}


def to_si_columns(table: Any, units: dict[str, str], source: Path) -> tuple[Any, list[str]]:
    """`table` with every canonical column (and `time`) whose declared unit is not its SI unit converted to SI
    (a note per converted column); a unit that does not fit the channel is a TcalError naming the column.

    Columns without a declared unit (or with an empty one), and others than `time` and the canonical and
    derived channels (`Message.Signal` columns, `timestamp`), are kept as they are.
    """
    from ..units import is_angle, si_factor, unit_symbol

    groups: dict[tuple[str, str, str], list[str]] = {}
    targets = {"time": "second", **CANONICAL, **DERIVED}
    converted = {}
    for col, unit in units.items():
        target = targets.get(col)
        if target is None or col not in table.columns or not unit.strip() or unit == unit_symbol(target):
            continue
        where = "the CSV's metadata sidecar" if source.suffix.lower() == ".csv" else "the Parquet field metadata"
        try:
            k, c, _ = si_factor(unit, target)
            if "radian" in target and not is_angle(unit):
                raise TcalError("not an angle")
        except TcalError:
            raise TcalError(f"column {col!r} has unit {unit!r} ({where}), which is not {_WHAT.get(target, target)}: "
                            f"cannot convert it to {unit_symbol(target) or 'a fraction'}; fix the unit or the column",
                            path=source) from None
        if k == 1.0 and c == 0.0:
            continue
        converted[col] = table[col].to_numpy(dtype=float) * k + c
        groups.setdefault((unit, unit_symbol(target) or "1", where), []).append(col)
    notes = [f"{'columns' if len(cols) > 1 else 'column'} {', '.join(cols)} converted from {unit} to {si} (the unit "
             f"in {where})" for (unit, si, where), cols in groups.items()]
    if converted:
        table = table.assign(**converted)
    return table, notes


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
                df, units, start = pd.read_parquet(p), _parquet_units(p), _parquet_start(p)
            else:
                df = pd.read_csv(p)
        except Exception as exc:  # pyarrow and pandas raise several types for a corrupt file
            raise TcalError(f"cannot read {p.suffix[1:]} table ({type(exc).__name__}: {exc})", path=p) from None
        if p.suffix.lower() == ".csv":
            units, start = _csv_sidecar(p)
        df, notes = to_si_columns(df, units, p)
        return LoadedLog(df, p, notes, start_time=start)
    from .decode import decode_log

    dbc_p, map_p = decode_files(p, dbc, mapping)
    result = decode_log(p, dbc_p, map_p, rate=rate, **decode)
    start = result.stats.get("time_offset_s") if result.stats.get("start_time") is not None else None
    return LoadedLog(result.signals, p, list(result.stats.get("notes", [])), dbc_p, map_p, start)
