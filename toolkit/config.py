"""Project configuration: a `tcal.toml` in the log's folder or any parent sets per-project defaults.

```toml
[defaults]
dbc = "machine.dbc"          # paths are relative to the folder of this tcal.toml
map = "machine_map.toml"
machine = "machine.toml"
cal = "force_cal.json"
tire = "fit.json"
surface = "gravel"           # with a FIT.json of several fits: the one `tire` means
controller = "controller.toml"
tz = "Europe/Stockholm"      # IANA zone of the logger clock
```

Discovery follows the ruff / pyproject convention: starting at the log's folder, the nearest `tcal.toml`
going up wins (files further up are not merged). Precedence for each key: a command-line flag, then that
`tcal.toml`, then the command's own default (for dbc, map, machine and cal: the reference file next to the
log, else the built-in reference machine). `surface` qualifies the same file's `tire`: it applies only while `tire`
comes from this tcal.toml too (a `--tire` flag brings its own `--surface` or none). `TCAL_NO_CONFIG=1` disables
the lookup.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import TcalError, read_toml

CONFIG_NAME = "tcal.toml"
#: [defaults] keys (contract §5) → whether the value is a file path (resolved against the config's folder)
KEYS: dict[str, bool] = {"dbc": True, "map": True, "machine": True, "cal": True, "tire": True,
                         "surface": False, "controller": True, "tz": False}
#: keys that qualify another key of the same tcal.toml: taken from it only while that key is not a flag
QUALIFIES = {"surface": "tire"}
#: keys whose command default is a reference file (next to the log, else built in)
REFERENCE_KINDS = ("dbc", "map", "machine", "cal")


@dataclass(frozen=True)
class Setting:
    """One resolved setting: its value (None: unset) and where it came from."""

    key: str
    value: str | None
    source: str  # "flag", "tcal.toml", "next to the log", "built in", "unset"
    where: str | None = None  # the tcal.toml path for source "tcal.toml"

    def to_dict(self) -> dict[str, Any]:
        return {"value": self.value, "source": self.source, "where": self.where}


def find_config(start: str | os.PathLike[str]) -> Path | None:
    """The nearest `tcal.toml` in `start` (a folder, or a file's folder) or any parent; None if there is none."""
    if os.environ.get("TCAL_NO_CONFIG", "") not in ("", "0"):
        return None
    p = Path(start).resolve()
    folder = p if p.is_dir() else p.parent
    for d in (folder, *folder.parents):
        cand = d / CONFIG_NAME
        if cand.is_file():
            return cand
    return None


def load_config(path: str | os.PathLike[str]) -> dict[str, str]:
    """The `[defaults]` of a tcal.toml, path values made absolute against its folder.

    TcalError (naming the file) for a parse error, an unknown key, or a value that is not a string;
    a file path that does not exist is an error too (the run would fail later with a less clear message).
    """
    path = Path(path)
    doc = read_toml(path)
    extra = set(doc) - {"defaults"}
    if extra:
        raise TcalError(f"unknown table(s) {', '.join(sorted(extra))}; tcal.toml has only [defaults]", path=path)
    table = doc.get("defaults", {})
    if not isinstance(table, dict):
        raise TcalError("[defaults] must be a table", path=path)
    out: dict[str, str] = {}
    for key, value in table.items():
        if key not in KEYS:
            raise TcalError(f"[defaults] unknown key {key!r} (known: {', '.join(KEYS)})", path=path)
        if not isinstance(value, str) or not value.strip():
            raise TcalError(f"[defaults] {key} must be a non-empty string, got {value!r}", path=path)
        if KEYS[key]:
            p = Path(value).expanduser()
            p = p if p.is_absolute() else (path.parent / p)
            if not p.is_file():
                raise TcalError(f"[defaults] {key} = {value!r}: no such file ({p})", path=path)
            value = str(p)
        elif key == "tz":
            from .io.readers import time_zone

            try:
                time_zone(value)
            except TcalError:
                raise TcalError(f"[defaults] tz = {value!r}: unknown time zone (expected an IANA name such as "
                                "'Europe/Berlin')", path=path) from None
        out[key] = value
    for key, base in QUALIFIES.items():
        if key in out and base not in out:
            raise TcalError(f"[defaults] {key} = {out[key]!r} picks one fit of the `{base}` FIT.json, but no {base} "
                            "is set", path=path)
    return out


def _reference_default(kind: str, log_path: str | os.PathLike[str] | None) -> Setting:
    from .io.reference import builtin_file, reference_file

    ref = "mapping" if kind == "map" else kind
    path = reference_file(ref, log_path, None)
    return Setting(kind, str(path), "built in" if path == builtin_file(ref) else "next to the log")


def resolve_settings(log_path: str | os.PathLike[str] | None, flags: dict[str, Any] | None = None, *,
                     keys: tuple[str, ...] | None = None, with_defaults: bool = False) -> dict[str, Setting]:
    """Each key's value and source: flag (not None) > nearest tcal.toml > (with_defaults) the command default.

    Without `with_defaults` an unset key has value None and source "unset", so each command keeps its own
    default; `tcal config` passes `with_defaults=True` to show the reference files a replay would use.
    """
    flags = flags or {}
    cfg_path = find_config(log_path if log_path is not None else Path.cwd())
    cfg = load_config(cfg_path) if cfg_path is not None else {}
    out: dict[str, Setting] = {}
    for key in keys or tuple(KEYS):
        if flags.get(key) is not None:
            out[key] = Setting(key, str(flags[key]), "flag")
        elif key in cfg and flags.get(QUALIFIES.get(key, "")) is None:
            out[key] = Setting(key, cfg[key], "tcal.toml", str(cfg_path))
        elif with_defaults and key == "map" and out.get("dbc") is not None and out["dbc"].source in ("flag",
                                                                                                  "tcal.toml"):
            # a DBC given without a map: decoding maps its signals named like canonical channels
            # (`io.reference.decode_files`), not the reference map
            out[key] = Setting(key, None, "the DBC's signals by canonical name")
        elif with_defaults and key in REFERENCE_KINDS:
            out[key] = _reference_default(key, log_path)
        else:
            out[key] = Setting(key, None, "unset")
    return out


def config_values(log_path: str | os.PathLike[str] | None, **flags: Any) -> dict[str, Any]:
    """`flags` with every None that a tcal.toml sets filled in (keys not in [defaults] pass through)."""
    res = resolve_settings(log_path, {k: v for k, v in flags.items() if k in KEYS},
                           keys=tuple(k for k in flags if k in KEYS))
    return {k: (res[k].value if k in res else v) for k, v in flags.items()}
