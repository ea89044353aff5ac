"""`tcal batch`: run one command (replay, decode, estimate-force, validate) over many logs.

The runner lives here, in the top library room, because it calls the same library functions as the single-file
commands (`replay_log`, `decode_to_file`, `run_estimate_force`, `validate_log`) and so must sit above all of them.

Flow:
1. `collect_logs` turns INPUTS (files, folders searched recursively by the known log suffixes, globs) into
   `LogRef`s, each with a name relative to its input root; the name is what its outputs are called in OUT_DIR.
2. `plan_batch` resolves each log's options as its single-file command would (a flag, else the nearest tcal.toml of
   that log, else the command default: `resolve_log_options`) and decides per log whether it can be skipped: its
   manifest (`OUT_DIR/.tcal-batch/<name>.json`)
   records the command, an options key, the input's SHA-256 (and size/mtime, so an untouched file is not
   re-read), the outputs and the headline row; a log is skipped when all of these still hold and every output
   exists. Failed logs have no manifest and are retried on every run.
3. `execute` sends the pending logs, one task per log, to a local process pool or to a Dask cluster (the same
   `run_task` on both), gathers one row per log, and `write_table` writes `OUT_DIR/batch.parquet` (and for
   replay `OUT_DIR/pushes.parquet`, one row per push). Every output, manifest and table is written atomically.

A task never raises: a TcalError (bad log) or any other exception becomes a `failed` row with one error line.
"""

from __future__ import annotations

import glob
import hashlib
import json
import math
import multiprocessing.context
import os
import statistics
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from tcal.toolkit.atomic import json_safe, to_json
from tcal.toolkit.errors import TcalError

COMMANDS = ("replay", "decode", "estimate-force", "validate")
MANIFEST_DIR = ".tcal-batch"
MANIFEST_FORMAT = 1
TABLE = "batch.parquet"
PUSH_TABLE = "pushes.parquet"
BASE_COLUMNS = ("log", "name", "machine", "status", "error", "duration_s", "outputs")
#: after the headline columns, last (added in session 10: the earlier columns keep their positions)
TAIL_COLUMNS = ("warnings",)
#: headline columns per command (all present in every row of that command's table; NaN / "" when unknown)
HEADLINE: dict[str, tuple[str, ...]] = {
    "replay": ("n_pushes", "traction_gain", "traction_gain_ci95_low", "traction_gain_ci95_high", "kappa_peak",
               "mu_peak", "kappa_setpoint_final", "baseline_force_N", "predicted_force_N", "median_gain",
               "push_t_start_s", "push_t_end_s", "n_warnings"),
    "decode": ("frames", "decoded", "unknown_id", "errors", "log_duration_s", "rows", "n_channels", "n_warnings"),
    "estimate-force": ("n", "push_force_max_N", "rmse_N", "sigma_coverage", "n_warnings"),
    "validate": ("log_duration_s", "fit_pct_mean", "fit_pct_min", "worst_channel", "rmse_vehicle_speed",
                 "n_warnings"),
}
STRING_HEADLINE = {"worst_channel"}
#: headline columns an option adds (after HEADLINE): command → (option, columns)
OPTIONAL_HEADLINE: dict[str, tuple[str, tuple[str, ...]]] = {
    "decode": ("speed_estimate", ("speed_measured_fraction", "speed_longest_gap_s", "speed_std_max_m_s")),
}


def headline_columns(command: str, options: dict[str, Any] | None = None) -> tuple[str, ...]:
    """The command's headline columns with these options (None: every column a row may carry)."""
    option, extra = OPTIONAL_HEADLINE.get(command, ("", ()))
    return HEADLINE[command] + (extra if options is None or options.get(option) else ())


def table_columns(command: str, options: dict[str, Any] | None = None) -> list[str]:
    """batch.parquet's columns, in order: BASE_COLUMNS, the headline columns, TAIL_COLUMNS."""
    return [*BASE_COLUMNS, *headline_columns(command, options), *TAIL_COLUMNS]
PUSH_COLUMNS = ("log", "name", "index", "t_start_s", "t_end_s", "baseline_force_N", "predicted_force_N",
                "traction_gain", "traction_gain_ci95_low", "traction_gain_ci95_high", "kappa_peak", "mu_peak",
                "kappa_setpoint_final")
#: options that name a file: its content goes into the options key, so an edited calibration redoes the logs
FILE_OPTIONS = ("dbc", "mapping", "machine", "cal", "tire", "controller")
#: batch option (dest) → its tcal.toml [defaults] key (toolkit/config.py; cli/common.py CONFIG_DESTS)
CONFIG_KEYS = {"dbc": "dbc", "mapping": "map", "machine": "machine", "cal": "cal", "tire": "tire",
               "surface": "surface", "controller": "controller", "tz": "tz"}
#: the options each single-file command fills from the log's tcal.toml (its `config_defaults` options)
COMMAND_CONFIG: dict[str, tuple[str, ...]] = {
    "replay": ("dbc", "mapping", "machine", "cal", "tire", "surface", "controller"),
    "decode": ("dbc", "mapping", "machine", "tz"),
    "estimate-force": ("dbc", "mapping", "machine", "cal"),
    "validate": ("dbc", "mapping", "machine", "tire", "surface", "controller"),
}
MISSING_CAL = "missing --cal CAL.json (or `cal` in the log's tcal.toml)"
SURFACE_NO_TIRE = "--surface picks one fit of a --tire FIT.json, but no --tire was given"
GLOB_CHARS = "*?["


def log_suffixes() -> tuple[str, ...]:
    """The CAN log suffixes the readers know (lower case, `.asc.gz` included)."""
    from tcal.toolkit.io.readers import SUPPORTED_FORMATS

    return tuple(SUPPORTED_FORMATS)


# ------------------------------------------------------------------------------------------------ inputs


@dataclass(frozen=True)
class LogRef:
    """One input log: `path` as found (absolute), `name` its path relative to the input root (posix)."""

    path: str
    name: str


def _has_suffix(name: str, suffixes: Sequence[str]) -> bool:
    low = name.lower()
    return any(low.endswith(s) for s in suffixes)


def _inside(p: Path, root: Path) -> bool:
    try:
        p.relative_to(root)
        return True
    except ValueError:
        return False


def _walk(root: Path, suffixes: Sequence[str], exclude: Path | None,
          ignored: list[dict[str, str]] | None = None) -> Iterator[Path]:
    """Files under `root` with a known suffix, sorted, skipping hidden entries and the `exclude` subtree.

    Folder links are followed (data on another disk linked into a campaign folder), each real folder once (a link
    to a parent is no loop). Left out, and listed in `ignored` with the reason: what is not a regular file (a FIFO
    would block the batch, a dangling link is no log) and a file whose content is not a CAN log of its suffix's
    kind (`_foreign`: a tyre-test .csv, a notes.txt or a program's .log)."""
    seen: set[Path] = set()
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
        d = Path(dirpath)
        real = d.resolve()
        if real in seen:
            dirnames[:] = []
            continue
        seen.add(real)
        dirnames[:] = sorted((n for n in dirnames if not n.startswith(".")
                              and not (exclude is not None and _inside((d / n).resolve(), exclude))),
                             key=lambda n: ((d / n).is_symlink(), n))  # real folders first: their names win
        for n in sorted(filenames):
            if n.startswith(".") or not _has_suffix(n, suffixes):
                continue
            f = d / n
            why = _foreign(f)
            if why:
                if ignored is not None:
                    ignored.append({"path": str(f), "reason": why})
                continue
            yield f


def _foreign(path: Path) -> str:
    """Why a file a folder search found is not a CAN log ("" when it may be one): not a regular file, a .csv whose
    header is not the CAN-frame CSV header, or a .txt/.log (candump suffixes) that is plain text without a
    candump line in its first lines. An empty or binary file stays a log (it fails and says why: a logger that
    wrote nothing, a damaged capture); a file named as an input is always taken as given."""
    if not path.is_file():
        return "broken link" if path.is_symlink() and not path.exists() else "not a regular file"
    low = path.name.lower()
    if low.endswith(".csv"):
        from tcal.toolkit.io.readers import csv_header, is_can_csv_header

        head = csv_header(path)
        return "not a CAN-frame CSV (its header is not the python-can one)" if (
            head is not None and not is_can_csv_header(head)) else ""
    if low.endswith((".txt", ".log")):
        from tcal.toolkit.io.readers import sniff_format

        fmt, what = sniff_format(path)
        return "plain text, not a candump log" if fmt is None and what == "text" else ""
    return ""


def _glob_root(pattern: str) -> Path:
    """The folder part of a glob before its first wildcard (names of the matches are relative to it)."""
    parts = Path(pattern).parts
    fixed: list[str] = []
    for part in parts:
        if any(c in part for c in GLOB_CHARS):
            break
        fixed.append(part)
    return Path(*fixed) if fixed else Path(".")


def is_url(text: str) -> bool:
    """An fsspec URL (`s3://…`, `memory://…`, `file://…`) rather than a local path."""
    head, sep, _ = text.partition("://")
    return bool(sep) and head.replace("+", "").replace("-", "").isalnum() and not Path(text).exists()


def _url_fs(url: str) -> tuple[Any, str]:
    try:
        import fsspec
    except ImportError:
        raise TcalError("URL inputs need fsspec: pip install 'tcal[dask]'", path=url) from None
    try:
        return fsspec.core.url_to_fs(url)
    except (ImportError, ValueError) as exc:  # unknown protocol or its package missing (s3fs, gcsfs, …)
        raise TcalError(f"cannot open this URL ({exc})", path=url) from None


def _collect_url(url: str, sfx: Sequence[str]) -> list[LogRef]:
    """Logs behind an fsspec URL: a file, a folder (recursive, by suffix) or a glob."""
    import posixpath

    fs, root = _url_fs(url)
    if fs.isfile(root):
        return [LogRef(fs.unstrip_protocol(root), posixpath.basename(root))]
    if fs.isdir(root):
        files = sorted(f for f in fs.find(root) if _has_suffix(f, sfx)
                       and not any(part.startswith(".") for part in posixpath.relpath(f, root).split("/")))
        if not files:
            raise TcalError(f"no log files ({', '.join(sfx)}) under this URL", path=url)
        return [LogRef(fs.unstrip_protocol(f), posixpath.relpath(f, root)) for f in files]
    if any(c in root for c in GLOB_CHARS):
        base = _glob_root(root).as_posix()
        files = sorted(f for f in fs.glob(root) if fs.isfile(f))
        if not files:
            raise TcalError("pattern matches no file", path=url)
        return [LogRef(fs.unstrip_protocol(f), posixpath.relpath(f, base)) for f in files]
    raise TcalError("no such file or folder", path=url)


def collect_logs(inputs: Sequence[str | os.PathLike[str]], *, out_dir: str | os.PathLike[str] | None = None,
                 suffixes: Sequence[str] | None = None, ignored: list[dict[str, str]] | None = None
                 ) -> list[LogRef]:
    """Expand INPUTS into logs. Files are taken as given; folders are searched recursively for `suffixes`
    (default: every suffix the readers know); globs (`*`, `?`, `[`; `**` recursive) keep their matching
    files. fsspec URLs (`memory://`, `file://`, `s3://` with s3fs, …) work the same way. A folder search
    skips hidden entries and the OUT_DIR subtree. TcalError (exit 2) when an input matches nothing, when two
    logs would share an output name, or when an input folder lies inside OUT_DIR."""
    sfx = tuple(s.lower() if s.startswith(".") else "." + s.lower() for s in (suffixes or log_suffixes()))
    out = Path(out_dir).resolve() if out_dir is not None else None
    found: list[LogRef] = []
    if not inputs:
        raise TcalError("no INPUTS given")
    for raw in inputs:
        text = os.fspath(raw)
        if is_url(text):
            found.extend(_collect_url(text, sfx))
            continue
        p = Path(text)
        if p.is_file():
            found.append(LogRef(str(p.resolve()), p.name))
            continue
        if p.is_dir():
            root = p.resolve()
            if out is not None and _inside(root, out):
                raise TcalError("input folder lies inside OUT_DIR; choose an OUT_DIR outside the inputs", path=p)
            left: list[dict[str, str]] = []
            hits = [LogRef(str(f.resolve()), f.relative_to(p).as_posix()) for f in _walk(p, sfx, out, left)]
            if not hits:
                why = f" (left out: {left[0]['path']}: {left[0]['reason']}" + (
                    f", and {len(left) - 1} more)" if len(left) > 1 else ")") if left else ""
                raise TcalError(f"no log files ({', '.join(sfx)}) in this folder{why}", path=p)
            if ignored is not None:
                ignored.extend(left)
            found.extend(hits)
            continue
        if any(c in text for c in GLOB_CHARS):
            root = _glob_root(text)
            hits = [Path(m) for m in sorted(glob.glob(text, recursive=True)) if Path(m).is_file()]
            hits = [h for h in hits if out is None or not _inside(h.resolve(), out)]
            if not hits:
                raise TcalError("pattern matches no file", path=text)
            found.extend(LogRef(str(h.resolve()), h.relative_to(root).as_posix()) for h in hits)
            continue
        raise TcalError("no such file or folder", path=text)
    unique: dict[str, LogRef] = {}
    names: dict[str, LogRef] = {}
    for ref in found:
        if ref.path in unique:
            continue  # the same file reached through two inputs
        if ref.name in names:
            raise TcalError(f"two logs would share the output name {ref.name!r}: {names[ref.name].path} and "
                            f"{ref.path}; pass their common folder instead", path=ref.path)
        unique[ref.path] = ref
        names[ref.name] = ref
    return list(unique.values())


# ----------------------------------------------------------------------------------------------- options


def file_digest(path: str | os.PathLike[str], chunk: int = 1 << 20) -> str:
    """SHA-256 (hex) of a file's content, read in 1 MiB chunks."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            while block := fh.read(chunk):
                h.update(block)
    except OSError as exc:
        raise TcalError(f"cannot read ({exc.strerror})", path=path) from None
    return h.hexdigest()


def options_key(command: str, options: dict[str, Any], digests: dict[str, str] | None = None) -> str:
    """Hash of the command and its options; a file option contributes its content, not only its path.
    `digests` (path → SHA-256) caches the file digests across the logs of one plan."""
    if command not in COMMANDS:
        raise TcalError(f"unknown batch command {command!r} (known: {', '.join(COMMANDS)})")
    norm: dict[str, Any] = {}
    for k, v in sorted(options.items()):
        if v is None or v is False:
            continue  # an option left at "not given" must not differ from an absent one
        if k in FILE_OPTIONS:
            p = Path(v)
            if not p.is_file():
                raise TcalError(f"{k} file not found", path=p)
            rp = str(p.resolve())
            if digests is None:
                sha = file_digest(p)
            else:
                sha = digests.get(rp) or digests.setdefault(rp, file_digest(p))
            norm[k] = {"path": rp, "sha256": sha}
        else:
            norm[k] = v
    text = json.dumps({"command": command, "options": json_safe(norm)}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def resolve_log_options(command: str, log_path: str, options: dict[str, Any]) -> dict[str, Any]:
    """The options one log runs with, as its single-file command resolves them: a given option (flag) wins, then
    the nearest tcal.toml of THAT log (toolkit/config.py; none under TCAL_NO_CONFIG=1), then the command's own
    default (left None here: the reference file next to the log, else built in). TcalError for a tcal.toml that
    is malformed or names a missing file, as the single command. A URL log has no folder to look in."""
    out = dict(options)
    if is_url(log_path):
        return out
    from tcal.toolkit.config import config_values

    dests = COMMAND_CONFIG[command]
    vals = config_values(log_path, **{CONFIG_KEYS[d]: options.get(d) for d in dests})
    for d in dests:
        if vals[CONFIG_KEYS[d]] is not None:
            out[d] = vals[CONFIG_KEYS[d]]
    return out


def _resolve_all(command: str, logs: Sequence[LogRef], options: dict[str, Any]
                 ) -> list[tuple[dict[str, Any], str]]:
    """Per log: (its resolved options, "" or the one-line error that fails it). Logs of one folder share one
    lookup (the nearest tcal.toml depends only on the folder)."""
    cache: dict[str, tuple[dict[str, Any], str]] = {}
    out = []
    for ref in logs:
        folder = "" if is_url(ref.path) else str(Path(ref.path).parent)
        if folder not in cache or not folder:
            try:
                opts, err = resolve_log_options(command, ref.path, options), ""
            except TcalError as exc:
                opts, err = dict(options), _first_line(exc)
            if not err and command == "estimate-force" and not opts.get("cal"):
                err = MISSING_CAL
            cache[folder] = (opts, err)
        out.append(cache[folder])
    return out


def _near_reference_key(log_path: str, options: dict[str, Any], cache: dict[str, str]) -> str:
    """Every command picks up reference_machine.dbc/… next to the log when the option is not given
    (toolkit.io.reference): their content joins the log's key, so editing one redoes that folder's logs."""
    if is_url(log_path):
        return ""
    from tcal.toolkit.io.reference import REFERENCE_FILES

    parts = []
    for kind, name in REFERENCE_FILES.items():
        if options.get(kind) is not None:
            continue
        near = Path(log_path).parent / name
        if near.is_file():
            key = str(near)
            if key not in cache:
                cache[key] = file_digest(near)
            parts.append(f"{kind}={cache[key]}")
    return hashlib.sha256(";".join(parts).encode()).hexdigest()[:16] if parts else ""


def check_mapping_structure(path: str | os.PathLike[str]) -> None:
    """A --map given without --dbc is resolved against each log's own DBC, but a map that is wrong whatever the
    DBC is bad input once: the checks of `toolkit.io.mapping.read_mapping` (no DBC needed), with its messages."""
    from tcal.toolkit.io.mapping import read_mapping

    read_mapping(path)


def check_options(command: str, options: dict[str, Any]) -> None:
    """Check a batch's options and load the inputs every log shares (--machine, --cal, --dbc, --map, --tire) once,
    in the parent, before OUT_DIR exists or any log runs: a bad value or file is one TcalError (exit 2) instead
    of a folder full of failed rows. What depends on the log (the reference files next to it) stays per log."""
    from tcal.toolkit.params import load_machine

    if command not in COMMANDS:
        raise TcalError(f"unknown batch command {command!r} (known: {', '.join(COMMANDS)})")
    o = options
    for k in FILE_OPTIONS:
        if o.get(k) is not None and not Path(o[k]).is_file():
            raise TcalError(f"{k} file not found", path=o[k])
    if command == "decode":
        from tcal.toolkit.io.decode import check_window

        check_window(o.get("rate"), o.get("start"), o.get("stop"))
        bus = o.get("bus")
        if bus is not None and (isinstance(bus, bool) or not isinstance(bus, int) or bus < 0):
            raise TcalError(f"--bus must be a bus channel number >= 0, got {bus!r}")
    if command == "validate" and o.get("torque_lag") is not None:
        lag = o["torque_lag"]
        if isinstance(lag, bool) or not isinstance(lag, int | float) or not (math.isfinite(lag) and abs(lag) <= 10):
            raise TcalError(f"--torque-lag {lag!r} s: give a lag within ±10 s")
    if o.get("tz") is not None:
        from tcal.toolkit.io.readers import time_zone

        try:
            time_zone(o["tz"])
        except TcalError as exc:
            raise TcalError(f"--tz: {exc}") from None
    if command == "replay":
        k0 = o.get("setpoint0")
        if k0 is not None and not (math.isfinite(k0) and 0.0 < k0 < 1.5):
            raise TcalError(f"--setpoint0 must be in (0, 1.5), got {k0}")
        if o.get("es") not in (None, "augmented", "standard"):
            raise TcalError(f"--es must be augmented or standard, got {o['es']!r}")
    machine = load_machine(o["machine"]) if o.get("machine") is not None else None
    if o.get("cal") is not None and command in ("replay", "estimate-force"):
        from tcal.estimators.force_cal import load_calibration, load_calibration_for

        if machine is not None:
            load_calibration_for(o["cal"], machine.name, machine.implement)
        else:  # which machine it must match is the log's (the reference file next to it)
            load_calibration(o["cal"])
    if o.get("dbc") is not None:  # the DBC and mapping every log decodes with (what decode_log resolves)
        from tcal.toolkit.io.decode import resolve_inputs

        resolve_inputs(o["dbc"], o.get("mapping"))
    elif o.get("mapping") is not None:  # its signals are checked against each log's DBC; its structure now
        check_mapping_structure(o["mapping"])
    # --surface without --tire: a log's tcal.toml may name the tire (plan_batch refuses it when none does)
    if o.get("tire") is not None:
        if command == "replay":
            from .pipeline import surface_from_tire

            surface_from_tire(o["tire"], o.get("surface"))
        else:
            from tcal.fit.tire_io import load_tire

            load_tire(o["tire"], surface=o.get("surface"))


# ------------------------------------------------------------------------------------------------- tasks


@dataclass(frozen=True)
class LogTask:
    """What a worker needs for one log (plain, picklable data)."""

    command: str
    path: str
    name: str
    out_dir: str
    options: dict[str, Any]  # resolved for this log (flag > its tcal.toml > the command default)
    key: str  # options key (+ the reference files next to the log, for replay)
    error: str = ""  # set when the log cannot run with its settings (a bad tcal.toml, no cal): it fails with this


def output_paths(command: str, out_dir: str | os.PathLike[str], name: str, options: dict[str, Any]) -> dict[str, Path]:
    """The outputs of one log: OUT_DIR/<name>.<ext> (the log's full name is kept, so run.blf and run.asc
    do not collide)."""
    base = Path(out_dir) / name
    stem = str(base)
    if command == "decode":
        fmt = options.get("table_format") or "parquet"
        outs = {"table": Path(f"{stem}.{fmt}")}
        if fmt == "csv":  # a CSV's units and start time live in its sidecar (toolkit.io.writer)
            outs["metadata"] = Path(f"{stem}.csv-metadata.json")
        return outs
    if command == "estimate-force":
        return {"force": Path(f"{stem}.force.csv"), "metadata": Path(f"{stem}.force.csv-metadata.json")}
    outs = {"report": Path(f"{stem}.json")}
    if command == "replay" and options.get("rerun"):
        outs["rerun"] = Path(f"{stem}.rrd")
    if command == "validate" and options.get("plot"):
        outs["plot"] = Path(f"{stem}.png")
    return outs


def manifest_path(out_dir: str | os.PathLike[str], name: str) -> Path:
    return Path(out_dir) / MANIFEST_DIR / f"{name}.json"


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    if isinstance(exc, TcalError):
        return msg
    return f"internal error: {type(exc).__name__}: {msg}" if msg else f"internal error: {type(exc).__name__}"


def _num(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def replay_pushes(d: dict[str, Any]) -> list[dict[str, Any]]:
    """The per-push entries of a replay report: its `pushes` list when it has one (contract §5 addition),
    else the single push that the top-level keys describe."""
    pushes = d.get("pushes")
    if isinstance(pushes, list) and pushes:
        return list(pushes)
    push = d.get("push") or {}
    return [{"index": 0, "t_start_s": push.get("t_start_s"), "t_end_s": push.get("t_end_s"),
             "baseline_force_N": d.get("baseline_force_N"), "predicted_force_N": d.get("predicted_force_N"),
             "traction_gain": d.get("traction_gain"), "traction_gain_ci95": d.get("traction_gain_ci95"),
             "kappa_setpoint_final": d.get("kappa_setpoint_final"), "surface": d.get("surface") or {}}]


def _ci(x: Any) -> tuple[float, float]:
    if isinstance(x, list | tuple) and len(x) == 2:
        return _num(x[0]), _num(x[1])
    return float("nan"), float("nan")


def _push_numbers(p: dict[str, Any]) -> dict[str, float]:
    """Forces, gain and its interval, κ*, μ* and the final setpoint of one push entry (or of a whole report)."""
    lo, hi = _ci(p.get("traction_gain_ci95"))
    s = p.get("surface") or {}
    keys = ("baseline_force_N", "predicted_force_N", "traction_gain", "kappa_setpoint_final")
    return {**{k: _num(p.get(k)) for k in keys}, "traction_gain_ci95_low": lo, "traction_gain_ci95_high": hi,
            "kappa_peak": _num(s.get("kappa_peak")), "mu_peak": _num(s.get("mu_peak"))}


def push_rows(d: dict[str, Any]) -> list[dict[str, Any]]:
    """One flat row per push (gain, interval, κ*, final setpoint, forces) for pushes.parquet."""
    return [{"index": int(p["index"]) if p.get("index") is not None else i, "t_start_s": _num(p.get("t_start_s")),
             "t_end_s": _num(p.get("t_end_s")), **_push_numbers(p)} for i, p in enumerate(replay_pushes(d))]


def headline(command: str, d: dict[str, Any]) -> dict[str, Any]:
    """The command's headline numbers from its result dict (the JSON the single-file command prints)."""
    n_warnings = float(len(d.get("warnings") or []))
    if command == "replay":
        pushes = push_rows(d)
        summary = d.get("summary") or {}
        median = summary.get("median_gain")
        if median is None:
            gains = [p["traction_gain"] for p in pushes if math.isfinite(p["traction_gain"])]
            median = statistics.median(gains) if gains else None
        push = d.get("push") or {}
        return {"n_pushes": float(summary.get("n_pushes", len(pushes))), **_push_numbers(d),
                "median_gain": _num(median), "push_t_start_s": _num(push.get("t_start_s")),
                "push_t_end_s": _num(push.get("t_end_s")), "n_warnings": n_warnings}
    if command == "decode":
        se = d.get("speed_estimate") or {}  # --speed-estimate only (NaN without it)
        return {**{k: _num(d.get(k)) for k in ("frames", "decoded", "unknown_id", "errors", "rows")},
                "log_duration_s": _num(d.get("duration_s")), "n_channels": float(len(d.get("channels") or [])),
                "n_warnings": n_warnings, "speed_measured_fraction": _num(se.get("measured_fraction")),
                "speed_longest_gap_s": _num(se.get("longest_gap_s")),
                "speed_std_max_m_s": _num(se.get("speed_std_max_m_s"))}
    if command == "estimate-force":
        return {**{k: _num(d.get(k)) for k in ("n", "push_force_max_N", "rmse_N", "sigma_coverage")},
                "n_warnings": n_warnings}
    o = d.get("overall") or {}
    vs = (d.get("channels") or {}).get("vehicle_speed") or {}
    return {"log_duration_s": _num(d.get("duration_s")), "fit_pct_mean": _num(o.get("fit_pct_mean")),
            "fit_pct_min": _num(o.get("fit_pct_min")), "worst_channel": o.get("worst_channel") or "",
            "rmse_vehicle_speed": _num(vs.get("rmse")), "n_warnings": n_warnings}


def _machine_name(log_path: str, options: dict[str, Any]) -> str:
    """The machine the commands use for this log: --machine, else the reference file next to it, else built in."""
    from tcal.toolkit.io.reference import reference_file
    from tcal.toolkit.params import load_machine

    return load_machine(reference_file("machine", log_path, options.get("machine"))).name


def _run_command(task: LogTask, outs: dict[str, Path]) -> dict[str, Any]:
    """Call the library function the single-file command calls; write its outputs atomically."""
    from tcal.toolkit.atomic import write_text_atomic

    o = task.options
    if task.command == "decode":
        window = dict(rate=o.get("rate"), start=o.get("start"), stop=o.get("stop"), tz=o.get("tz"),
                      fmt=o.get("format"), keep_going=bool(o.get("keep_going")))
        if o.get("bus") is not None:  # as `tcal decode --bus`: only that bus channel
            window["bus"] = o["bus"]
        if o.get("speed_estimate"):  # as `tcal decode --speed-estimate`: the same function, machine and warnings
            from tcal.estimators.ground_speed import decode_with_speed_estimate

            return decode_with_speed_estimate(task.path, outs["table"], o.get("dbc"), o.get("mapping"),
                                              machine=o.get("machine"), **window)
        from tcal.toolkit.io.decode import decode_to_file

        return decode_to_file(task.path, outs["table"], o.get("dbc"), o.get("mapping"), **window)
    if task.command == "estimate-force":
        from tcal.estimators.force import run_estimate_force

        if not o.get("cal"):
            raise TcalError(MISSING_CAL)
        return run_estimate_force(task.path, o["cal"], outs["force"], smooth=bool(o.get("smooth")),
                                  dbc=o.get("dbc"), mapping=o.get("mapping"), machine=o.get("machine"))
    if task.command == "validate":
        from tcal.fit.validate import validate_log
        from tcal.toolkit.controller_file import load_controller

        load_controller(o.get("controller"))  # checked as `tcal validate` checks it (a bad file fails the log)
        res = validate_log(task.path, machine=o.get("machine"), tire=o.get("tire"), dbc=o.get("dbc"),
                           mapping=o.get("mapping"), plot_path=outs.get("plot"), interp=o.get("interp") or "linear",
                           surface=o.get("surface"), torque_lag=float(o.get("torque_lag") or 0.0))
        d = res.to_dict()
        if o.get("controller") is not None:  # as `tcal validate` reports it
            d["controller"] = o["controller"]
            d.setdefault("notes", []).append("validate drives the model open loop with the logged brake pressures: "
                                             "the controller file was checked but its PID/ES do not act")
        write_text_atomic(outs["report"], to_json(d) + "\n")
        return d
    from tcal.toolkit.controller_file import load_controller

    from .pipeline import replay_log

    ctl = load_controller(o.get("controller"))  # the log's tcal.toml `controller`, as `tcal replay` uses it
    k0 = o.get("setpoint0")
    k0 = float(k0) if k0 is not None else (ctl.setpoint0 if ctl.setpoint0 is not None else 0.4)
    report = replay_log(task.path, dbc=o.get("dbc"), mapping=o.get("mapping"), machine=o.get("machine"),
                        cal=o.get("cal"), tire=o.get("tire"), setpoint0=k0, es_mode=o.get("es") or "augmented",
                        surface=o.get("surface"),
                        controller=ctl if o.get("controller") is not None else None)  # None: the defaults
    d = report.to_dict()
    if "rerun" in outs:
        from .recording import write_recording

        write_recording(outs["rerun"], report.recording)
        d["rerun"] = str(outs["rerun"])
    write_text_atomic(outs["report"], to_json(d) + "\n")
    return d


INPUT_OPTIONS = ("dbc", "mapping", "machine", "cal", "tire", "controller")  # options that name input files


def _guarded(task: LogTask, outs: dict[str, Path]) -> dict[str, Any]:
    """`_run_command` under the output guard (toolkit/outputs.py), as a single-file command runs: no output on an
    input file, and the log's outputs all written or none (a failure leaves none of them half-done or new)."""
    from tcal.toolkit.outputs import all_or_nothing, check_outputs

    inputs = [task.path, *(task.options.get(k) for k in INPUT_OPTIONS)]
    check_outputs([(p, (), f"{task.command} {what}") for what, p in outs.items()], inputs)
    with all_or_nothing():
        return _run_command(task, outs)


def _limit_threads() -> None:
    """One worker = one core: numba's parallel loops run on one thread inside a batch worker."""
    try:
        import numba

        numba.set_num_threads(1)
    except (ImportError, ValueError):  # pragma: no cover - numba is a dependency
        pass


def empty_row(command: str, ref: LogRef | LogTask) -> dict[str, Any]:
    row: dict[str, Any] = {"log": ref.path, "name": ref.name, "machine": "", "status": "failed", "error": "",
                           "duration_s": 0.0, "outputs": "", "warnings": ""}
    for c in headline_columns(command):
        row[c] = "" if c in STRING_HEADLINE else float("nan")
    return row


def run_task(task: LogTask) -> dict[str, Any]:
    """Process one log (in a worker); never raises. Returns its row, plus `pushes` for replay.

    On success the outputs are in place (atomic) and then the manifest is written (atomic), so a log with a
    manifest always has complete outputs.
    """
    from tcal.toolkit.atomic import write_text_atomic

    _limit_threads()
    t0 = time.perf_counter()
    row = empty_row(task.command, task)
    row["pushes"] = []
    local = None
    try:
        if task.error:
            raise TcalError(task.error)
        if is_url(task.path):
            local = _fetch(task.path)
            stamp = url_stamp(task.path)
            work = replace(task, path=str(local / Path(task.name).name))
        else:
            try:
                st = os.stat(task.path)
            except FileNotFoundError:
                import socket

                raise TcalError(f"no such file on {socket.gethostname()}, the host that ran this log (deleted since "
                                "the batch started? on a cluster every worker must see the inputs at the same path)",
                                path=task.path) from None
            stamp = {"size": st.st_size, "mtime_ns": st.st_mtime_ns}
            work = task
        digest = file_digest(work.path)
        outs = output_paths(task.command, task.out_dir, task.name, task.options)
        for p in outs.values():
            p.parent.mkdir(parents=True, exist_ok=True)
        row["machine"] = _machine_name(work.path, task.options)
        result = _guarded(work, outs)
        row.update(headline(task.command, result))
        row["warnings"] = "\n".join(str(w) for w in result.get("warnings") or [])  # one line each, as printed
        if task.command == "replay":
            row["pushes"] = push_rows(result)
        row["status"] = "ok"
        row["outputs"] = ";".join(os.path.relpath(p, task.out_dir) for p in outs.values())
        row["duration_s"] = time.perf_counter() - t0
        manifest = {"format": MANIFEST_FORMAT, "command": task.command, "key": task.key, "sha256": digest,
                    **stamp, "tcal": _cached_fingerprint(), "outputs": [str(p) for p in outs.values()],
                    "row": {k: v for k, v in row.items()}}
        mp = manifest_path(task.out_dir, task.name)
        mp.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(mp, to_json(manifest) + "\n")
    except Exception as exc:  # noqa: BLE001 - a batch records every failure and goes on
        row["status"] = "failed"
        row["error"] = _first_line(exc)
        if local is not None:  # name the URL, not the temporary copy
            row["error"] = row["error"].replace(str(local / Path(task.name).name), task.path)
        row["duration_s"] = time.perf_counter() - t0
        row["pushes"] = []
    finally:
        if local is not None:
            import shutil

            shutil.rmtree(local, ignore_errors=True)
    return row


def url_stamp(url: str) -> dict[str, Any]:
    """Size and fsspec's checksum (a change token from the file's info: mtime, ETag, …) of a URL input."""
    fs, path = _url_fs(url)
    info = fs.info(path)
    return {"size": int(info.get("size") or 0), "token": str(fs.checksum(path))}


def _fetch(url: str) -> Path:
    """Copy a URL input into a fresh temporary folder under its own file name (suffix kept for the readers)."""
    import posixpath
    import shutil
    import tempfile

    fs, path = _url_fs(url)
    folder = Path(tempfile.mkdtemp(prefix="tcal-batch-"))
    try:
        with fs.open(path, "rb") as src, open(folder / posixpath.basename(path), "wb") as dst:
            shutil.copyfileobj(src, dst, 1 << 20)
    except OSError as exc:
        shutil.rmtree(folder, ignore_errors=True)
        raise TcalError(f"cannot read ({exc})", path=url) from None
    return folder


# -------------------------------------------------------------------------------------------------- plan


@dataclass
class BatchPlan:
    """What `execute` runs: the pending tasks, and the rows of the logs skipped as up to date."""

    command: str
    out_dir: str
    options: dict[str, Any]
    tasks: list[LogTask] = field(default_factory=list)
    skipped: list[dict[str, Any]] = field(default_factory=list)
    order: list[str] = field(default_factory=list)  # log names in input order (the table's row order)
    ignored: list[dict[str, str]] = field(default_factory=list)  # files a folder search left out (path, reason)
    other_tcal: list[str] = field(default_factory=list)  # skipped logs whose outputs another tcal made


def _load_manifest(path: Path) -> dict[str, Any] | None:
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and d.get("format") == MANIFEST_FORMAT else None


def up_to_date(manifest: dict[str, Any] | None, command: str, key: str, path: str) -> bool:
    """True when the manifest says this log was done with this command and options, the input's content is
    unchanged (size + mtime as git does, else the SHA-256 is recomputed) and every output still exists."""
    if manifest is None or manifest.get("command") != command or manifest.get("key") != key:
        return False
    if not all(Path(p).is_file() for p in manifest.get("outputs", [])):
        return False
    if is_url(path):
        try:
            return url_stamp(path) == {"size": manifest.get("size"), "token": manifest.get("token")}
        except (OSError, TcalError):
            return False
    try:
        st = os.stat(path)
    except OSError:
        return False
    if st.st_size == manifest.get("size") and st.st_mtime_ns == manifest.get("mtime_ns"):
        return True
    return st.st_size == manifest.get("size") and file_digest(path) == manifest.get("sha256")


def plan_batch(command: str, logs: Sequence[LogRef], out_dir: str | os.PathLike[str], options: dict[str, Any], *,
               force: bool = False) -> BatchPlan:
    """Split the logs into pending tasks and skipped rows (see the module docstring)."""
    if command not in COMMANDS:
        raise TcalError(f"unknown batch command {command!r} (known: {', '.join(COMMANDS)})")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise TcalError("OUT_DIR exists and is not a folder", path=out)
    options_key(command, options)  # before OUT_DIR exists: a missing option file creates nothing
    resolved = _resolve_all(command, logs, options)
    if command == "estimate-force" and logs and all(err == MISSING_CAL for _, err in resolved):
        raise TcalError(MISSING_CAL)  # no log has a calibration: bad input, not a folder of failed rows
    if options.get("surface") is not None and all(not opts.get("tire") for opts, _ in resolved):
        raise TcalError(SURFACE_NO_TIRE)  # (a log without a tire among others fails with replay/validate's line)
    out.mkdir(parents=True, exist_ok=True)
    plan = BatchPlan(command=command, out_dir=str(out.resolve()), options=dict(options))
    near_cache: dict[str, str] = {}
    digests: dict[str, str] = {}
    for ref, (opts, err) in zip(logs, resolved, strict=True):
        plan.order.append(ref.name)
        if not err:
            try:
                key = options_key(command, opts, digests) + _near_reference_key(ref.path, opts, near_cache)
            except TcalError as exc:
                err = _first_line(exc)
        if err:
            plan.tasks.append(LogTask(command, ref.path, ref.name, plan.out_dir, opts, "", err))
            continue
        m = None if force else _load_manifest(manifest_path(plan.out_dir, ref.name))
        if m is not None and up_to_date(m, command, key, ref.path):
            row = empty_row(command, ref)
            row.update({k: v for k, v in (m.get("row") or {}).items() if k in row or k == "pushes"})
            row.update({"log": ref.path, "name": ref.name, "status": "skipped", "error": "", "duration_s": 0.0})
            row["pushes"] = row.get("pushes") or []
            for c in headline_columns(command):  # JSON turned NaN into null
                if row[c] is None:
                    row[c] = "" if c in STRING_HEADLINE else float("nan")
            plan.skipped.append(row)
            if m.get("tcal") != _cached_fingerprint():
                plan.other_tcal.append(ref.name)
        else:
            plan.tasks.append(LogTask(command, ref.path, ref.name, plan.out_dir, opts, key))
    return plan


# ------------------------------------------------------------------------------------------------ execute


def check_workers(workers: int) -> int:
    """`workers` if it is a usable pool size (an int ≥ 1), else TcalError."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise TcalError(f"--workers must be an integer >= 1, got {workers!r}")
    return workers


#: the largest per-log --timeout, s (11.6 days; the pool's waits overflow the platform's time_t past ~9e9 s)
MAX_TIMEOUT_S = 1e6


def check_timeout(timeout: float | None, dask: Any = None) -> None:
    """A per-log timeout is a finite number of seconds in (0, MAX_TIMEOUT_S], for the local pool (a Dask task
    cannot be stopped)."""
    if timeout is None:
        return
    if isinstance(timeout, bool) or not isinstance(timeout, int | float) or not (math.isfinite(timeout)
                                                                               and 0 < timeout <= MAX_TIMEOUT_S):
        raise TcalError(f"--timeout must be a number of seconds > 0 and <= {MAX_TIMEOUT_S:g}, got {timeout!r}")
    if dask is not None:
        raise TcalError("--timeout is for the local pool (a running Dask task cannot be stopped; use the cluster's "
                        "own limits)")


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def _worker_init() -> None:
    """A local worker: one thread per library; SIGINT ignored (the parent stops its workers itself, with SIGTERM)
    and SIGTERM a `Terminated` exception, so a stopped worker removes its temporary files on the way out."""
    import signal

    from tcal.toolkit.outputs import Terminated

    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def _terminated(_signum: int, _frame: object) -> None:
        raise Terminated()

    signal.signal(signal.SIGTERM, _terminated)


class _QuietSpawnProcess(multiprocessing.context.SpawnProcess):
    """A spawned worker that exits quietly (status 143) when its task queue closes under it: the parent closes
    the queues while it stops the batch (SIGTERM, Ctrl-C, a timeout), and a worker reading the closed pipe before
    its SIGTERM handler runs would otherwise print multiprocessing's EOFError traceback on the batch's stderr."""

    def run(self) -> None:
        try:
            super().run()
        except (EOFError, BrokenPipeError, ConnectionResetError):  # the parent is stopping the pool
            raise SystemExit(143) from None


class _QuietSpawnContext(multiprocessing.context.SpawnContext):
    Process = _QuietSpawnProcess


#: the row error of a log whose local worker process died under it (SIGKILL, the OOM killer, a native crash)
WORKER_DIED = ("worker failed: its process died while this log ran (killed, e.g. out of memory, or crashed; the "
               "other logs running then fail with it); the next run retries it")


class _WorkerDied(Exception):
    """The outcome of a task whose worker process died (the pool is restarted for the others)."""


class _TimedOut(Exception):
    """The outcome of a task that ran longer than the batch's `timeout` (its worker was stopped)."""

    def __init__(self, seconds: float) -> None:
        super().__init__(seconds)
        self.seconds = seconds


class _LocalPool:
    """concurrent.futures process pool (spawned workers, one numba thread each); 1 worker runs in-process
    (unless a `timeout` is set: stopping a log needs a process of its own).

    At most `workers` tasks are in flight, so when a worker process dies (killed for memory, a crash in native
    code) the logs that fail with it are exactly the ones running then: they get `WORKER_DIED`, a fresh pool
    runs the rest. A log running longer than `timeout` s (from its dispatch, so its worker's start-up counts)
    fails with `_TimedOut`: the pool's processes are stopped, the other logs running then are run again first on
    a fresh pool. `fn` is the task function (run_task; a test passes its own)."""

    def __init__(self, workers: int, fn: Callable[[Any], Any] | None = None, timeout: float | None = None) -> None:
        self.workers = workers
        self.fn = fn or run_task
        self.timeout = timeout
        self.pool = self._new_pool() if workers > 1 or timeout is not None else None

    def _new_pool(self):
        from concurrent.futures import ProcessPoolExecutor

        return ProcessPoolExecutor(max_workers=self.workers, mp_context=_QuietSpawnContext(),
                                   initializer=_worker_init)

    def run(self, tasks: Iterable[LogTask]) -> Iterator[tuple[LogTask, Any]]:
        from collections import deque
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        pending = deque(tasks)
        if self.pool is None:
            while pending:
                t = pending.popleft()
                yield t, self.fn(t)
            return
        running: dict[Any, tuple[LogTask, float]] = {}
        self.running = running  # what an interrupt stops (close(cancel=True) removes their temporary files)
        while pending or running:
            while pending and len(running) < self.workers:
                t = pending.popleft()
                running[self.pool.submit(self.fn, t)] = (t, time.monotonic())
            left = None
            if self.timeout is not None:
                left = max(0.0, min(s for _, s in running.values()) + self.timeout - time.monotonic())
            done, _ = wait(running, timeout=left, return_when=FIRST_COMPLETED)
            broken = False
            for f in done:
                t, _ = running.pop(f)
                if isinstance(f.exception(), BrokenProcessPool):
                    broken = True
                    yield t, _WorkerDied()
                else:
                    yield t, f
            if broken:  # the dead pool fails every task it still holds: they were running with the dead one
                for f, (t, _) in list(running.items()):
                    wait([f])
                    yield t, (f if not isinstance(f.exception(), BrokenProcessPool) else _WorkerDied())
                running.clear()
                self.pool.shutdown(wait=True)
                self.pool = self._new_pool()
                continue
            now = time.monotonic()
            late = [f for f, (_, s) in running.items() if self.timeout is not None and now - s >= self.timeout]
            if late:
                for f in late:
                    t, _ = running.pop(f)
                    yield t, (f if f.done() else _TimedOut(float(self.timeout)))
                self._stop()
                again = []
                for f, (t, _) in running.items():  # innocent: finished meanwhile, or run again first
                    if f.done() and f.exception() is None:
                        yield t, f
                    else:
                        again.append(t)
                pending.extendleft(reversed(again))
                running.clear()
                self.pool = self._new_pool()

    def _stop(self) -> None:
        """Stop the pool's processes with SIGTERM (they remove their temporary files) and wait for them."""
        procs = list(getattr(self.pool, "_processes", {}).values())
        for p in procs:
            try:
                p.terminate()
            except (OSError, ValueError):  # already gone
                pass
        self.pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            p.join(timeout=10)
            if p.is_alive():
                p.kill()
                p.join(timeout=5)

    def close(self, cancel: bool = False) -> None:
        """Shut the pool down; `cancel` (an interrupt): stop the running workers (`_stop`), so no worker outlives
        the batch."""
        if self.pool is None:
            return
        if cancel:
            self._stop()
            for t, _ in list(getattr(self, "running", {}).values()):
                _remove_temporaries(t)  # a worker stopped between creating a temporary file and guarding it
        else:
            self.pool.shutdown(wait=True)


#: the tcal folders whose files decide a task's result (code and shipped data: reference machine, DBC, maps)
FINGERPRINT_PACKAGES = ("toolkit", "estimators", "fit", "replay")
FINGERPRINT_SUFFIXES = (".py", ".toml", ".dbc", ".json")


def code_fingerprint() -> dict[str, str]:
    """This process's tcal: its version and a SHA-256 over the code and data files that compute a row (run on each
    Dask worker and compared with the client's: a worker with another tcal would compute with its own code)."""
    import importlib
    import importlib.metadata

    h = hashlib.sha256()
    for pkg in FINGERPRINT_PACKAGES:
        for root in importlib.import_module(f"tcal.{pkg}").__path__:
            base = Path(root)
            for f in sorted(base.rglob("*")):
                if f.suffix in FINGERPRINT_SUFFIXES and "__pycache__" not in f.parts and f.is_file():
                    h.update(f"{pkg}/{f.relative_to(base).as_posix()}\0".encode())
                    h.update(f.read_bytes())
    try:
        version = importlib.metadata.version("tcal")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - run from a source tree
        version = "unknown"
    return {"version": version, "code": h.hexdigest()}


_FINGERPRINT: list[dict[str, str]] = []


def _cached_fingerprint() -> dict[str, str]:
    """`code_fingerprint` once per process (a manifest records the tcal that made the outputs)."""
    if not _FINGERPRINT:
        _FINGERPRINT.append(code_fingerprint())
    return _FINGERPRINT[0]


def _client_fingerprint() -> dict[str, str]:
    return code_fingerprint()


def missing_paths(paths: Sequence[str]) -> list[str]:
    """The paths this process cannot see (run on each Dask worker)."""
    return [p for p in paths if not os.path.exists(p)]


def check_dask_visibility(client: Any, paths: Sequence[str]) -> None:
    """TcalError unless every connected worker sees `paths` (a log, OUT_DIR or the folder it goes in): tasks carry
    paths, not data, so a worker without the shared filesystem would fail every log."""
    if not paths:
        return
    try:
        seen = client.run(missing_paths, list(paths))
    except Exception as exc:  # noqa: BLE001 - a worker that cannot run this tcal's function
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise TcalError(f"the Dask workers cannot run this tcal ({type(exc).__name__}: {msg}); install the same tcal "
                        "on every worker and restart them") from None
    missing = {w: m for w, m in seen.items() if m}
    if missing:
        w, m = sorted(missing.items())[0]
        raise TcalError(f"Dask worker {w} does not see {m[0]} ({len(missing)} of {len(client.nthreads())} workers "
                        "miss paths): the inputs, the option files and OUT_DIR must be on a filesystem every worker "
                        "mounts at the same path (docs/batch.md)")


def check_dask_workers(client: Any, where: str) -> None:
    """TcalError (exit 2, before OUT_DIR exists) unless every connected worker runs this tcal: same version and the
    same code and data files (`code_fingerprint`). A worker that cannot run it at all (no tcal, no numpy…) is
    named with its error. Workers that join later are not checked."""
    local = _client_fingerprint()
    try:
        remote = client.run(code_fingerprint)
    except Exception as exc:  # noqa: BLE001 - whatever the worker raised (ModuleNotFoundError, …)
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise TcalError(f"the Dask workers at {where} cannot run tcal ({type(exc).__name__}: {msg}); install this "
                        "tcal with its dask extra on every worker") from None
    bad = sorted((w, f) for w, f in remote.items() if f != local)
    if bad:
        w, f = bad[0]
        raise TcalError(f"Dask worker {w} runs another tcal (version {f.get('version')}, code "
                        f"{str(f.get('code'))[:12]}) than this client (version {local['version']}, code "
                        f"{local['code'][:12]}); {len(bad)} of {len(remote)} workers differ: install the same tcal "
                        "on every worker (docs/batch.md)")


class _DaskPool:
    """A Dask distributed cluster at `address` (or a given Client): `client.map(run_task, tasks)`."""

    def __init__(self, address: Any) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise TcalError("--dask needs the optional extra: pip install 'tcal[dask]'") from None
        self.name = f"dask {address if isinstance(address, str) else 'client'}"
        if isinstance(address, Client):
            self.client, self.own = address, False
        else:
            try:
                self.client, self.own = Client(address, timeout="10s"), True
            except (OSError, TimeoutError, ValueError) as exc:
                raise TcalError(f"cannot connect to the Dask scheduler at {address} ({exc})") from None
        try:
            check_dask_workers(self.client, address if isinstance(address, str) else "the given client")
        except TcalError:
            if self.own:
                self.client.close()
            raise
        self.workers = max(1, sum(self.client.nthreads().values()))
        self.futures: list[Any] = []
        # a scheduler that goes away mid-batch fails the rows (`scheduler-connection-lost`); distributed's client
        # would also log its reconnect attempts as tracebacks on stderr
        import logging

        self._log = logging.getLogger("distributed.client")
        self._log_level = self._log.level
        self._log.setLevel(logging.CRITICAL)

    def run(self, tasks: Iterable[LogTask]) -> Iterator[tuple[LogTask, Any]]:
        from distributed import as_completed

        tasks = list(tasks)
        if not tasks:
            return
        futs = self.client.map(run_task, tasks, pure=False, key=[f"tcal-batch-{i}-{t.name}" for i, t in
                                                                  enumerate(tasks)])
        self.futures.extend(futs)
        index = {f.key: t for f, t in zip(futs, tasks, strict=True)}
        for f in as_completed(futs):
            yield index[f.key], f

    def close(self, cancel: bool = False) -> None:
        if cancel and self.futures:  # an interrupt: the cluster drops what this batch still had queued
            try:
                self.client.cancel(self.futures)
            except Exception:  # noqa: BLE001 - the scheduler may be gone already
                pass
        if self.own:
            self.client.close()
        self._log.setLevel(self._log_level)


def _remove_temporaries(task: LogTask) -> None:
    """Remove the temporary files (`toolkit.atomic.atomic_path`: `.NAME.*` next to each target) of a log whose
    worker was killed while writing its outputs or manifest."""
    targets = [*output_paths(task.command, task.out_dir, task.name, task.options).values(),
               manifest_path(task.out_dir, task.name)]
    for target in targets:
        if target.parent.is_dir():
            for tmp in target.parent.glob(f".{glob.escape(target.name)}.*"):
                tmp.unlink(missing_ok=True)


def _gather(task: LogTask, outcome: Any) -> dict[str, Any]:
    """A row from a finished task; a worker that died (local: `_WorkerDied`; Dask: KilledWorker, a lost
    scheduler) or was stopped on its own (a SIGTERM to one worker) is a failed row too."""
    if isinstance(outcome, dict):
        return outcome
    row = empty_row(task.command, task)
    row["pushes"] = []
    if isinstance(outcome, _WorkerDied | _TimedOut):
        _remove_temporaries(task)  # a killed worker cannot remove the files it was writing
    if isinstance(outcome, _WorkerDied):
        row["error"] = WORKER_DIED
        return row
    if isinstance(outcome, _TimedOut):
        row["error"] = (f"took longer than --timeout {outcome.seconds:g} s: its worker was stopped (the next run "
                        "retries it)")
        return row
    try:
        return outcome.result()
    except BaseException as exc:  # noqa: BLE001 - raised in the worker (an interrupt here stops before result())
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        if isinstance(exc, SystemExit):
            msg = f"the worker was stopped (exit status {exc.code})"
        if "scheduler-connection-lost" in msg or type(exc).__name__ == "CommClosedError":
            row["error"] = ("worker failed: the connection to the Dask scheduler was lost before this log finished; "
                            "the next run retries it")
            return row
        row["error"] = f"worker failed: {type(exc).__name__}: {msg}"
        return row


@dataclass
class BatchResult:
    """All rows (input order), where the tables were written, and the run's counts."""

    command: str
    out_dir: str
    rows: list[dict[str, Any]]
    table: str
    push_table: str | None
    wall_s: float
    workers: int
    executor: str
    ignored: list[dict[str, str]] = field(default_factory=list)

    @property
    def counts(self) -> dict[str, int]:
        c = {"ok": 0, "failed": 0, "skipped": 0}
        for r in self.rows:
            c[r["status"]] += 1
        return c

    def to_dict(self) -> dict[str, Any]:
        """The --json summary."""
        c = self.counts
        return {"command": self.command, "out_dir": self.out_dir, "table": self.table,
                "push_table": self.push_table, "logs": len(self.rows), **c, "wall_s": self.wall_s,
                "workers": self.workers, "executor": self.executor,
                "failures": [{"log": r["log"], "error": r["error"]} for r in self.rows if r["status"] == "failed"],
                "warnings": [{"log": r["log"], "warning": w} for r in self.rows
                             for w in (r.get("warnings") or "").splitlines()],
                "ignored": list(self.ignored)}


@contextmanager
def _sigterm_raises() -> Iterator[None]:
    """In the main thread: SIGTERM raises `Terminated` (exit 143) once, so `execute` stops its workers and writes
    the table of the logs finished so far; a second SIGTERM while it does so is ignored."""
    import signal
    import threading

    from tcal.toolkit.outputs import Terminated

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    hit = []

    def handler(_signum: int, _frame: object) -> None:
        if not hit:
            hit.append(True)
            raise Terminated()

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def execute(plan: BatchPlan, *, workers: int | None = None, dask: Any = None,
            on_row: Callable[[dict[str, Any]], None] | None = None, timeout: float | None = None) -> BatchResult:
    """Run the plan's tasks on a local pool (`workers`, default the cores) or on Dask (`dask`: a scheduler
    address, a distributed.Client or a connected `_DaskPool`), then write the tables. `on_row(row)` is called as
    each log finishes (skipped logs first). An interrupt still writes the table of what finished."""
    t0 = time.perf_counter()
    pool: _LocalPool | _DaskPool
    if dask is not None:
        pool = dask if isinstance(dask, _DaskPool) else _DaskPool(dask)
        executor = pool.name
    else:
        n = default_workers() if workers is None else check_workers(workers)
        pool, executor = _LocalPool(min(n, max(1, len(plan.tasks))), timeout=timeout), "local"
    rows: dict[str, dict[str, Any]] = {}
    for r in plan.skipped:
        rows[r["name"]] = r
        if on_row:
            on_row(r)
    cancel = False
    with _sigterm_raises():  # SIGTERM (a job's time limit, systemd, kill) stops the batch as Ctrl-C does
        try:
            for task, outcome in _pilot_first(pool, plan.tasks):
                row = _gather(task, outcome)
                rows[task.name] = row
                if on_row:
                    on_row(row)
        except BaseException:
            cancel = True
            raise
        finally:
            pool.close(cancel=cancel)  # on an interrupt: the workers are stopped and waited for
            ordered = [rows[n] for n in plan.order if n in rows]
            table, push_table = write_tables(plan.command, plan.out_dir, ordered, plan.options)
    return BatchResult(plan.command, plan.out_dir, ordered, table, push_table, time.perf_counter() - t0,
                       pool.workers, executor, list(plan.ignored))


KERNEL_MODULES = {"replay": ("tcal.toolkit._kernel",), "validate": ("tcal.toolkit._kernel",)}


def numba_cache_cold(command: str) -> bool:
    """True unless every cached numba function of the command's kernel modules has an on-disk cache index.

    Looks at numba's cache files without compiling anything; any surprise (module moved, numba internals
    changed) counts as cold, which only costs the pilot task below."""
    import importlib

    try:
        from numba.core.registry import CPUDispatcher
    except ImportError:  # pragma: no cover
        return True
    for name in KERNEL_MODULES.get(command, ()):
        try:
            mod = importlib.import_module(name)
        except ImportError:
            return True
        for obj in vars(mod).values():
            cache = getattr(obj, "_cache", None) if isinstance(obj, CPUDispatcher) else None
            if cache is None or not getattr(cache, "_enabled", False):
                continue
            try:
                if not Path(cache._cache_file._index_path).is_file():
                    return True
            except AttributeError:
                return True
    return False


def _pilot_first(pool: _LocalPool | _DaskPool, tasks: list[LogTask]) -> Iterator[tuple[LogTask, Any]]:
    """Run one task alone first when the numba cache may be cold, then the rest: that task compiles the kernels
    into the on-disk cache (cache=True) and the workers started after it load them from disk instead of each
    compiling (1–2 min of CPU per process). Local: only when `numba_cache_cold`; Dask: always (the workers'
    disks are not visible from here; at cluster scale one task alone is negligible)."""
    if len(tasks) <= 1 or pool.workers <= 1:
        yield from pool.run(tasks)
        return
    if isinstance(pool, _LocalPool) and not numba_cache_cold(tasks[0].command):
        yield from pool.run(tasks)
        return
    yield from pool.run(tasks[:1])
    yield from pool.run(tasks[1:])


def table_frame(command: str, rows: Sequence[dict[str, Any]], options: dict[str, Any] | None = None):
    """The batch table (pandas), fixed columns: `table_columns(command, options)`."""
    import pandas as pd

    cols = table_columns(command, options or {})
    df = pd.DataFrame([{c: r.get(c) for c in cols} for r in rows], columns=cols)
    for c in cols:
        if c in BASE_COLUMNS and c != "duration_s" or c in TAIL_COLUMNS or c in STRING_HEADLINE:
            df[c] = df[c].fillna("").astype(str)
        else:
            df[c] = pd.to_numeric(df[c], errors="coerce").astype(float)
    return df


def push_frame(rows: Sequence[dict[str, Any]]):
    """pushes.parquet: one row per push of every replayed log (ok or skipped)."""
    import pandas as pd

    out = [{"log": r["log"], "name": r["name"], **p} for r in rows for p in (r.get("pushes") or [])]
    df = pd.DataFrame(out, columns=list(PUSH_COLUMNS))
    df["index"] = df["index"].astype("int64")
    for c in PUSH_COLUMNS[3:]:
        df[c] = pd.to_numeric(df[c], errors="coerce").astype(float)
    return df


def write_tables(command: str, out_dir: str | os.PathLike[str], rows: Sequence[dict[str, Any]],
                 options: dict[str, Any] | None = None) -> tuple[str, str | None]:
    """Write OUT_DIR/batch.parquet (and pushes.parquet for replay) atomically; return their paths."""
    from tcal.toolkit.atomic import atomic_path

    target = Path(out_dir) / TABLE
    df = table_frame(command, rows, options)
    with atomic_path(target) as tmp:
        df.to_parquet(tmp, index=False)
    push_target = None
    if command == "replay":
        push_target = Path(out_dir) / PUSH_TABLE
        pf = push_frame(rows)
        with atomic_path(push_target) as tmp:
            pf.to_parquet(tmp, index=False)
    return str(target), (str(push_target) if push_target else None)


def run_batch_command(command: str, inputs: Sequence[str | os.PathLike[str]], out_dir: str | os.PathLike[str],
                      options: dict[str, Any] | None = None, *, workers: int | None = None, dask: Any = None,
                      force: bool = False, suffixes: Sequence[str] | None = None,
                      on_plan: Callable[[BatchPlan], None] | None = None,
                      on_row: Callable[[dict[str, Any]], None] | None = None,
                      timeout: float | None = None) -> BatchResult:
    """`tcal batch COMMAND INPUTS… -o OUT_DIR`: check, collect, plan, execute, write the tables.

    Everything that can be wrong whatever the log (the options, the shared input files, --workers, the Dask
    extra and scheduler, INPUTS matching nothing) is checked before OUT_DIR is created or `on_plan` is called:
    a TcalError then leaves nothing behind."""
    options = options or {}
    check_options(command, options)
    if workers is not None:
        check_workers(workers)
    check_timeout(timeout, dask)
    ignored: list[dict[str, str]] = []
    logs = collect_logs(inputs, out_dir=out_dir, suffixes=suffixes, ignored=ignored)
    pool = _DaskPool(dask) if dask is not None and not isinstance(dask, _DaskPool) else dask
    try:
        if pool is not None:  # a log and where OUT_DIR goes must be visible on every worker (before OUT_DIR exists)
            local = [r.path for r in logs if not is_url(r.path)][:1]
            anchor = Path(out_dir).resolve()
            while not anchor.exists() and anchor != anchor.parent:
                anchor = anchor.parent
            check_dask_visibility(pool.client, [*local, str(anchor)])
        plan = plan_batch(command, logs, out_dir, options, force=force)
        plan.ignored = ignored
        if on_plan:
            on_plan(plan)
    except BaseException:
        if pool is not None:
            pool.close()
        raise
    return execute(plan, workers=workers, dask=pool, on_row=on_row, timeout=timeout)
