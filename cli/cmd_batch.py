"""`tcal batch COMMAND INPUTS… -o OUT_DIR`: parse, call tcal.replay.batch, print. No work is done here."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import click

from .common import emit, file_option, info, json_option, log_options

_EXAMPLE = """
    \b
    Example:
      tcal synth --fleet 20 fleet/
      tcal batch replay fleet/ -o out/ --workers 2
      tcal batch decode 'fleet/**/*.blf' -o decoded/ --json
      tcal batch replay fleet/ -o out/ --dask tcp://scheduler:8786
"""

_BATCH_HELP = f"""Run one command over many logs: files, folders (recursive) or globs.

    One result per log in OUT_DIR (named after the log's path relative to its input), and the table
    OUT_DIR/batch.parquet: log, machine, status (ok / failed / skipped), error, duration_s and the
    command's headline numbers. A log that fails is recorded with its error and the batch goes on.
    A log whose outputs exist and whose content and options are unchanged is skipped (--force redoes
    it). Exit 0 when every log succeeded, 1 when any failed, 2 when the inputs are wrong.
{_EXAMPLE}"""


def _batch_options(f: Callable[..., Any]) -> Callable[..., Any]:
    opts = [
        click.argument("inputs", nargs=-1, required=True),
        click.option("-o", "--output", "out_dir", required=True, type=click.Path(file_okay=False),
                     help="Folder for the per-log outputs, batch.parquet and the resume manifests."),
        click.option("--workers", type=int, default=None, help="Local worker processes (default: the cores)."),
        click.option("--dask", "dask_address", default=None, metavar="ADDRESS",
                     help="Run on a Dask distributed scheduler (tcp://host:8786) instead of the local pool."),
        click.option("--force", is_flag=True, help="Redo every log, even those that are up to date."),
        click.option("--suffix", "suffixes", multiple=True, metavar=".SUFFIX",
                     help="Log suffixes a folder search takes (repeatable; default: every known CAN log suffix)."),
        log_options,
        json_option,
    ]
    for opt in reversed(opts):
        f = opt(f)
    return f


def _error_line(log: str, error: str) -> str:
    """The error, prefixed by the log unless it already names it."""
    return error if log in error else f"{log}: {error}"


@contextmanager
def _progress(total: int, enabled: bool) -> Iterator[Callable[[dict[str, Any]], None]]:
    """rich progress on stderr: done / failed / remaining and an ETA; silent off a TTY or with --json."""
    counts = {"ok": 0, "failed": 0, "skipped": 0}
    if not enabled or not sys.stderr.isatty():
        def quiet(row: dict[str, Any]) -> None:
            counts[row["status"]] += 1
        yield quiet
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("batch"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("done {task.fields[done]}  failed {task.fields[failed]}  "
                             "remaining {task.fields[remaining]}"),
                  TimeRemainingColumn(), console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("batch", total=total, done=0, failed=0, remaining=total)

        def advance(row: dict[str, Any]) -> None:
            counts[row["status"]] += 1
            n = sum(counts.values())
            bar.update(task, advance=1, done=counts["ok"] + counts["skipped"], failed=counts["failed"],
                       remaining=total - n)
            if row["status"] == "failed":
                bar.console.print(f"failed: {_error_line(row['log'], row['error'])}")
        yield advance


def _human(d: dict[str, Any]) -> str:
    lines = [f"{d['command']}: {d['logs']} logs: {d['ok']} ok, {d['skipped']} skipped (up to date), "
             f"{d['failed']} failed; {d['wall_s']:.1f} s on {d['workers']} worker(s) ({d['executor']})",
             f"table: {d['table']}"]
    if d.get("push_table"):
        lines.append(f"pushes: {d['push_table']}")
    lines += [f"failed: {_error_line(f['log'], f['error'])}" for f in d["failures"]]
    return "\n".join(lines)


def _run(command: str, inputs: tuple[str, ...], out_dir: str, workers: int | None, dask_address: str | None,
         force: bool, suffixes: tuple[str, ...], as_json: bool, options: dict[str, Any]) -> int:
    from tcal.replay.batch import run_batch_command

    if workers is not None and dask_address is not None:
        raise click.UsageError("--workers is for the local pool; a Dask cluster has its own workers")
    state: dict[str, Any] = {}

    def on_plan(plan: Any) -> None:
        total = len(plan.tasks) + len(plan.skipped)
        info(f"{total} logs: {len(plan.skipped)} up to date, {len(plan.tasks)} to run")
        state["bar"] = _progress(total, not as_json)
        state["advance"] = state["bar"].__enter__()

    def on_row(row: dict[str, Any]) -> None:
        state["advance"](row)

    try:
        result = run_batch_command(command, inputs, out_dir, options, workers=workers, dask=dask_address,
                                   force=force, suffixes=suffixes or None, on_plan=on_plan, on_row=on_row)
    finally:
        if "bar" in state:
            state["bar"].__exit__(None, None, None)
    d = result.to_dict()
    emit(d, as_json, _human)
    return 1 if d["failed"] else 0


@click.group("batch", help=_BATCH_HELP, context_settings={"help_option_names": ["-h", "--help"]})
def batch() -> None:
    pass


@batch.command("replay", help="Replay every log (tcal replay): OUT_DIR/<log>.json per log, pushes.parquet.\n"
               + _EXAMPLE)
@_batch_options
@file_option("--cal", "cal", "Force calibration CAL.json (default: the reference file next to each log, else the "
             "built-in one).")
@file_option("--tire", "tire", "FIT.json or .tir to use instead of identifying the surface from each log.")
@click.option("--setpoint0", type=float, default=0.4, show_default=True, help="Initial slip setpoint κ0.")
@click.option("--es", "es_mode", type=click.Choice(["augmented", "standard"]), default="augmented",
              show_default=True, help="Extremum-seeking variant.")
@click.option("--rerun", is_flag=True, help="Also write a rerun recording OUT_DIR/<log>.rrd per log.")
def batch_replay(inputs: tuple[str, ...], out_dir: str, workers: int | None, dask_address: str | None, force: bool,
                 suffixes: tuple[str, ...], dbc: str | None, mapping: str | None, machine: str | None,
                 as_json: bool, cal: str | None, tire: str | None, setpoint0: float, es_mode: str,
                 rerun: bool) -> int:
    opts = {"dbc": dbc, "mapping": mapping, "machine": machine, "cal": cal, "tire": tire, "setpoint0": setpoint0,
            "es": es_mode, "rerun": rerun}
    return _run("replay", inputs, out_dir, workers, dask_address, force, suffixes, as_json, opts)


@batch.command("decode", help="Decode every log (tcal decode): OUT_DIR/<log>.parquet per log.\n" + _EXAMPLE)
@_batch_options
@click.option("--rate", type=float, default=None, help="Resample every channel to this rate (Hz).")
@click.option("--start", type=float, default=None, help="Start of the window (s from the first frame).")
@click.option("--stop", type=float, default=None, help="End of the window (s from the first frame).")
@click.option("--tz", default=None, help="IANA time zone of the logger clock (ASC/BLF local times).")
@click.option("--keep-going", is_flag=True, help="On a damaged log, keep what was decoded before the fault.")
@click.option("--csv", "as_csv", is_flag=True, help="Write OUT_DIR/<log>.csv instead of .parquet.")
def batch_decode(inputs: tuple[str, ...], out_dir: str, workers: int | None, dask_address: str | None, force: bool,
                 suffixes: tuple[str, ...], dbc: str | None, mapping: str | None, machine: str | None,
                 as_json: bool, rate: float | None, start: float | None, stop: float | None, tz: str | None,
                 keep_going: bool, as_csv: bool) -> int:
    opts = {"dbc": dbc, "mapping": mapping, "machine": machine, "rate": rate, "start": start, "stop": stop, "tz": tz,
            "keep_going": keep_going, "table_format": "csv" if as_csv else None}
    return _run("decode", inputs, out_dir, workers, dask_address, force, suffixes, as_json, opts)


@batch.command("estimate-force", help="Estimate the pushing force of every log (tcal estimate-force): "
               "OUT_DIR/<log>.force.csv per log.\n" + _EXAMPLE)
@_batch_options
@click.option("--cal", required=True, type=click.Path(dir_okay=False), help="CAL.json from calibrate-force.")
@click.option("--smooth", is_flag=True, help="Rauch–Tung–Striebel smoothing instead of the causal filter.")
def batch_estimate_force(inputs: tuple[str, ...], out_dir: str, workers: int | None, dask_address: str | None,
                         force: bool, suffixes: tuple[str, ...], dbc: str | None, mapping: str | None,
                         machine: str | None, as_json: bool, cal: str, smooth: bool) -> int:
    opts = {"dbc": dbc, "mapping": mapping, "machine": machine, "cal": cal, "smooth": smooth}
    return _run("estimate-force", inputs, out_dir, workers, dask_address, force, suffixes, as_json, opts)


@batch.command("validate", help="Validate the model on every log (tcal validate): OUT_DIR/<log>.json per log.\n"
               + _EXAMPLE)
@_batch_options
@file_option("--tire", "tire", "Tyre .tir or FIT.json; default: the high-μ reference surface.")
@click.option("--interp", type=click.Choice(["linear", "zoh"]), default="linear", show_default=True,
              help="How the logged inputs are put onto the simulator grid.")
@click.option("--plot", is_flag=True, help="Also write OUT_DIR/<log>.png (measured vs simulated).")
def batch_validate(inputs: tuple[str, ...], out_dir: str, workers: int | None, dask_address: str | None,
                   force: bool, suffixes: tuple[str, ...], dbc: str | None, mapping: str | None,
                   machine: str | None, as_json: bool, tire: str | None, interp: str, plot: bool) -> int:
    opts = {"dbc": dbc, "mapping": mapping, "machine": machine, "tire": tire, "interp": interp, "plot": plot}
    return _run("validate", inputs, out_dir, workers, dask_address, force, suffixes, as_json, opts)
