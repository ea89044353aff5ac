"""`tcal batch COMMAND INPUTS… -o OUT_DIR`: parse, call tcal.replay.batch, print. No work is done here."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import click

from . import common
from .common import FiniteFloat, compose, emit, info, json_option, log_options

#: as tcal.replay.batch.MAX_TIMEOUT_S (not imported: --help must not load the batch machinery)
MAX_TIMEOUT_S = 1e6


def _example(*lines: str) -> str:
    """The `Example:` block of a help text (click keeps the lines of a paragraph led by \\b as they are)."""
    return "\n    \b\n    Example:\n" + "".join(f"      {line}\n" for line in lines)


_EXAMPLE = _example("tcal synth --fleet 20 fleet/",
                    "tcal batch replay fleet/ -o out/ --workers 2",
                    "tcal batch replay fleet/ -o out/ --timeout 600",
                    "tcal batch decode 'fleet/**/*.blf' -o decoded/ --json",
                    "tcal batch replay fleet/ -o out/ --dask tcp://scheduler:8786")

_BATCH_HELP = f"""Run one command over many logs: files, folders (recursive) or globs.

    One result per log in OUT_DIR (named after the log's path relative to its input), and the table
    OUT_DIR/batch.parquet: log, machine, status (ok / failed / skipped), error, duration_s and the
    command's headline numbers. A log that fails is recorded with its error and the batch goes on.
    A log whose outputs exist and whose content and options are unchanged is skipped (--force redoes
    it). Exit 0 when every log succeeded, 1 when any failed, 2 when the inputs are wrong.
{_EXAMPLE}"""


_batch_options = compose(
    click.argument("inputs", nargs=-1, required=True),
    click.option("-o", "--output", "out_dir", required=True, type=click.Path(file_okay=False),
                 help="Folder for the per-log outputs, batch.parquet and the resume manifests."),
    click.option("--workers", type=click.IntRange(min=1), default=None,
                 help="Local worker processes (default: the cores)."),
    click.option("--dask", "dask_address", default=None, metavar="ADDRESS",
                 help="Run on a Dask distributed scheduler (tcp://host:8786) instead of the local pool."),
    click.option("--force", is_flag=True, help="Redo every log, even those that are up to date."),
    click.option("--timeout", type=FiniteFloat(min=0, min_open=True, max=MAX_TIMEOUT_S), default=None,
                 metavar="SECONDS",
                 help="Fail a log that runs longer than this (local pool; counted from its dispatch, so a "
                      "worker's start-up counts: choose it well above a log's usual time)."),
    click.option("--suffix", "suffixes", multiple=True, metavar=".SUFFIX",
                 help="Log suffixes a folder search takes (repeatable; default: every known CAN log suffix)."),
    log_options,
    json_option,
)


#: warning lines the human summary prints (a fleet's table has them all)
MAX_WARNING_LINES = 20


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
    warned = d.get("warnings", [])
    lines += [f"warning: {_error_line(w['log'], w['warning'])}" for w in warned[:MAX_WARNING_LINES]]
    if len(warned) > MAX_WARNING_LINES:
        lines.append(f"… and {len(warned) - MAX_WARNING_LINES} more warnings (the `warnings` column of the table; "
                     "--json lists them all)")
    lines += [f"failed: {_error_line(f['log'], f['error'])}" for f in d["failures"]]
    return "\n".join(lines)


def _run(command: str, inputs: tuple[str, ...], out_dir: str, workers: int | None, dask_address: str | None,
         force: bool, suffixes: tuple[str, ...], as_json: bool, timeout: float | None = None,
         **options: Any) -> int:
    """Run the batch; `options` are the command's own options (its --dbc, --map, --machine among them)."""
    from tcal.replay.batch import run_batch_command

    if workers is not None and dask_address is not None:
        raise click.UsageError("--workers is for the local pool; a Dask cluster has its own workers")
    if timeout is not None and dask_address is not None:
        raise click.UsageError("--timeout is for the local pool (a running Dask task cannot be stopped)")
    from tcal.replay.batch import default_workers

    cores = default_workers()
    if workers is not None and workers > cores:
        info(f"note: --workers {workers} is more than the {cores} cores this process may use: the extra workers "
             "make no log faster and each costs its start-up and memory (≈ 0.4–1 GB for hour-long logs)")
    state: dict[str, Any] = {}

    def on_plan(plan: Any) -> None:
        total = len(plan.tasks) + len(plan.skipped)
        state["total"] = total
        info(f"{total} logs: {len(plan.skipped)} up to date, {len(plan.tasks)} to run")
        if plan.other_tcal:
            info(f"note: {len(plan.other_tcal)} of the up-to-date logs (e.g. {plan.other_tcal[0]}) were made by "
                 "another tcal (version or code): they are skipped as before; --force redoes them with this one")
        for i, f in enumerate(plan.ignored):
            if i == MAX_WARNING_LINES:
                info(f"left out {len(plan.ignored) - i} more files (--json lists them)")
                break
            info(f"left out {f['path']}: {f['reason']}")
        state["bar"] = _progress(total, not as_json)
        state["advance"] = state["bar"].__enter__()

    def on_row(row: dict[str, Any]) -> None:
        state["finished"] = state.get("finished", 0) + 1
        state["advance"](row)

    from tcal.toolkit.outputs import Terminated

    try:
        result = run_batch_command(command, inputs, out_dir, options, workers=workers, dask=dask_address,
                                   force=force, suffixes=suffixes or None, on_plan=on_plan, on_row=on_row,
                                   timeout=timeout)
    except (KeyboardInterrupt, Terminated) as exc:
        if "total" not in state:
            raise  # before any log ran: nothing of the batch was written
        _interrupted(state, out_dir, as_json, 143 if isinstance(exc, Terminated) else 130)
    finally:
        if "bar" in state:
            state["bar"].__exit__(None, None, None)
    d = result.to_dict()
    emit(d, as_json, _human)
    return 1 if d["failed"] else 0


def _interrupted(state: dict[str, Any], out_dir: str, as_json: bool, code: int) -> None:
    """Ctrl-C / SIGTERM mid-batch: the finished logs' outputs and the table are written (execute saw to it);
    say so, and how to go on, instead of the single commands' "nothing written"."""
    import json

    done, total = state.get("finished", 0), state["total"]
    what = "terminated" if code == 143 else "interrupted"
    msg = (f"{what}: {done} of {total} logs finished (their outputs and {out_dir}/batch.parquet are written, no "
           "log is half-written); run the same command again to do the rest")
    if "bar" in state:
        state.pop("bar").__exit__(None, None, None)
    info(f"tcal batch: {msg}")
    if as_json:
        click.echo(json.dumps({"error": msg, "exit_code": code}, ensure_ascii=False))
    sys.exit(code)


@click.group("batch", help=_BATCH_HELP, context_settings={"help_option_names": ["-h", "--help"]})
def batch() -> None:
    pass


@batch.command("replay", help="Replay every log (tcal replay): OUT_DIR/<log>.json per log, pushes.parquet.\n"
               + _example("tcal synth --fleet 20 fleet/ && tcal batch replay fleet/ -o out/ --workers 2",
                          "tcal batch replay 'logs/**/*.blf' -o out/ --cal cal.json --setpoint0 0.3 --json",
                          "tcal batch replay fleet/ -o out/ --timeout 600",
                          "tcal batch replay fleet/ -o out/ --rerun --dask tcp://scheduler:8786"))
@_batch_options
@common.cal_option
@common.replay_tire_option
@click.option("--surface", default=None, help="With a --tire FIT.json of several surfaces: the one to use.")
@click.option("--setpoint0", type=FiniteFloat(min=0, max=1.5, min_open=True, max_open=True), default=None,
              help="Initial slip setpoint κ0 (default: the controller file's setpoint0 from the log's tcal.toml, "
              "else 0.4).")
@common.es_option
@click.option("--rerun", is_flag=True, help="Also write a rerun recording OUT_DIR/<log>.rrd per log.")
def batch_replay(es_mode: str, **kw: Any) -> int:
    return _run("replay", es=es_mode, **kw)


@batch.command("decode", help="Decode every log (tcal decode): OUT_DIR/<log>.parquet per log.\n"
               + _example("tcal batch decode fleet/ -o decoded/ --rate 100",
                          "tcal batch decode fleet/ -o decoded/ --timeout 300 --workers 2",
                          "tcal batch decode 'fleet/**/*.blf' -o decoded/ --csv --start 1 --stop 6 --json",
                          "tcal batch decode runs/ -o decoded/ --dbc machine.dbc --map machine_map.toml",
                          "tcal batch decode fleet/ -o decoded/ --rate 100 --speed-estimate",
                          "tcal batch decode two_networks/ -o decoded/ --dbc j1939.dbc --bus 1"))
@_batch_options
@common.window_options
@common.keep_going_option
@click.option("--csv", "table_format", flag_value="csv", default=None,
              help="Write OUT_DIR/<log>.csv instead of .parquet.")
@click.option("--bus", type=click.IntRange(min=0), default=None,
              help="Decode only this bus channel of each log (0-based, as tcal info lists them), as tcal decode "
                   "--bus: a log without it fails with the buses it has.")
@click.option("--speed-estimate", is_flag=True,
              help="Add vehicle_speed_est and its 1σ vehicle_speed_est_std per log, as tcal decode --speed-estimate "
                   "(ground speed from accel_x, the wheels and the drive torque, with the log's machine).")
def batch_decode(**kw: Any) -> int:
    return _run("decode", **kw)


@batch.command("estimate-force", help="Estimate the pushing force of every log (tcal estimate-force): "
               "OUT_DIR/<log>.force.csv per log.\n"
               + _example("tcal batch estimate-force fleet/ -o force/ --cal sample_logs/reference_force_cal.json",
                          "tcal batch estimate-force runs/ -o force/ --cal cal.json --machine my_loader.toml "
                          "--smooth --json"))
@_batch_options
@click.option("--cal", type=click.Path(dir_okay=False), default=None,
              help="CAL.json from calibrate-force (required here or as `cal` in each log's tcal.toml).")
@click.option("--smooth", is_flag=True, help="Rauch–Tung–Striebel smoothing instead of the causal filter.")
def batch_estimate_force(**kw: Any) -> int:
    return _run("estimate-force", **kw)


@batch.command("validate", help="Validate the model on every log (tcal validate): OUT_DIR/<log>.json per log.\n"
               + _example("tcal synth drive-cycle -o drives/drive_cycle.blf && tcal batch validate drives/ -o val/",
                          "tcal batch validate drives/ -o val/ --tire fit.json --interp zoh --plot --json",
                          "tcal batch validate drives/ -o val/ --torque-lag 0.12"))
@_batch_options
@common.validate_tire_option
@click.option("--surface", default=None, help="With a --tire FIT.json of several surfaces: the one to use.")
@common.interp_option
@click.option("--torque-lag", "torque_lag", type=FiniteFloat(), default=None, metavar="SECONDS",
              help="The drive torque was logged this late (s), as tcal validate --torque-lag: shift it back in every "
                   "log before the run (default 0; within ±10 s).")
@click.option("--plot", is_flag=True, help="Also write OUT_DIR/<log>.png (measured vs simulated).")
def batch_validate(**kw: Any) -> int:
    return _run("validate", **kw)
