"""The reference machine's files: a file the user names, else the one next to the log (as in `sample_logs/`),
else the built-in copy."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import TcalError

REFERENCE_FILES = {"dbc": "reference_machine.dbc", "mapping": "reference_map.toml",
                   "machine": "reference_machine.toml", "cal": "reference_force_cal.json"}


def builtin_file(kind: str) -> Path:
    """The built-in (package data) reference file of `kind` (a key of REFERENCE_FILES)."""
    from importlib.resources import files

    return Path(str(files("tcal.toolkit") / "data" / REFERENCE_FILES[kind]))


def reference_dbc() -> Path:
    """The built-in reference machine DBC."""
    return builtin_file("dbc")


def reference_map() -> Path:
    """The built-in reference machine mapping."""
    return builtin_file("mapping")


def reference_file(kind: str, log_path: str | os.PathLike[str] | None, given: str | os.PathLike[str] | None) -> Path:
    """The file to use: `given`, else the reference file next to the log, else the built-in copy."""
    if given is not None:
        p = Path(given)
        if not p.is_file():
            raise TcalError(f"{kind} file not found", path=p)
        return p
    if log_path is not None:
        near = Path(log_path).resolve().parent / REFERENCE_FILES[kind]
        if near.is_file():
            return near
    return builtin_file(kind)


def decode_files(log_path: str | os.PathLike[str] | None, dbc: str | os.PathLike[str] | None,
                 mapping: str | os.PathLike[str] | None) -> tuple[Path, Path | None]:
    """DBC and mapping to decode a log with (`reference_file` each); a DBC given alone keeps mapping None, so
    that its signals named like canonical channels map (or, for the reference DBC, its own mapping)."""
    dbc_p = reference_file("dbc", log_path, dbc)
    map_p = reference_file("mapping", log_path, mapping) if mapping is not None or dbc is None else None
    return dbc_p, map_p
