"""Error types shared by every room of tcal, and the checked file readers every loader uses.

`TcalError` means *bad input*: the CLI prints its message as one line on stderr and exits 2.
Anything else escaping a command is an internal error (exit 1).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any


class TcalError(Exception):
    """Bad input or usage. The message must name the file, line/frame and what is wrong."""

    def __init__(self, message: str, *, path: object | None = None, where: str | None = None) -> None:
        parts = []
        if path is not None:
            parts.append(str(path))
        if where:
            parts.append(where)
        prefix = ": ".join(parts)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class PartialDataError(TcalError):
    """A reader or decoder failed part-way; `partial` holds what was good before the fault."""

    def __init__(self, message: str, *, partial: object = None, **kw: object) -> None:
        super().__init__(message, **kw)  # type: ignore[arg-type]
        self.partial = partial


def existing_file(path: str | os.PathLike[str], suffix: str | None = None, *, kind: str = "file",
                  missing: str = "no such file") -> Path:
    """`path` as a Path if it is a file (ending in `suffix`, any case); else a TcalError naming it."""
    p = Path(path)
    if not p.is_file():
        raise TcalError(missing, path=p)
    if suffix is not None and p.suffix.lower() != suffix:
        raise TcalError(f"expected a {suffix} {kind}, got suffix {p.suffix!r}", path=p)
    return p


def _read_text(p: Path) -> str:
    try:
        return p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise TcalError("not a UTF-8 text file", path=p) from None
    except OSError as exc:
        raise TcalError(f"cannot read: {exc.strerror or exc}", path=p) from None


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Parse a TOML file; unreadable or non-UTF-8 text or a syntax error is a TcalError naming the file."""
    import tomllib

    p = Path(path)
    try:
        return tomllib.loads(_read_text(p))
    except tomllib.TOMLDecodeError as exc:
        raise TcalError(f"cannot parse: TOML syntax error: {exc}", path=p) from None


def read_json(path: str | os.PathLike[str]) -> Any:
    """Parse a JSON file; unreadable or non-UTF-8 text or a syntax error is a TcalError naming the file and line."""
    import json

    p = Path(path)
    try:
        return json.loads(_read_text(p))
    except json.JSONDecodeError as exc:
        raise TcalError(f"not valid JSON: {exc.msg}", path=p, where=f"line {exc.lineno}") from None
