"""Shared CLI plumbing: output (text vs --json), progress bars, option groups. No physics here."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import click

from tcal.toolkit.atomic import json_safe as _clean
from tcal.toolkit.atomic import to_json

json_option = click.option("--json", "as_json", is_flag=True, help="Print one JSON object on stdout.")


class FiniteFloat(click.FloatRange):
    """click.FloatRange that also refuses NaN and ±inf: one usage error line (exit 2) naming the option.

    click's FloatRange lets NaN through every bound (NaN compares false) and inf through a missing bound; a
    quantity the command computes with is never meaningfully NaN or infinite, so every float option uses this.
    `FiniteFloat()` is any finite number; the keywords are FloatRange's (min, max, min_open, max_open).
    """

    name = "float"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = click.FLOAT.convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return super().convert(number, param, ctx)

    def _describe_range(self) -> str:
        # the `[x>0]` of --help; with no bound, nothing (click would print "x<=None")
        return "" if self.min is None and self.max is None else super()._describe_range()


_NEAR = "default: the reference file next to LOG, else the built-in reference machine"


def file_option(flag: str, dest: str, help: str, **kw: Any) -> Callable[[Any], Any]:
    """A `--flag FILE` option stored as `dest` (a file, not a folder; None when not given)."""
    return click.option(flag, dest, type=click.Path(dir_okay=False), default=None, help=help, **kw)


dbc_option = file_option("--dbc", "dbc", f"DBC of the log ({_NEAR}).")
map_option = file_option("--map", "mapping", f"Signal mapping TOML, contract §2 ({_NEAR}; with --dbc alone: the "
                         "DBC's signals named like canonical channels).")
machine_option = file_option("--machine", "machine", "Machine TOML (contract §3); default: the reference machine.")
log_machine_option = file_option("--machine", "machine", f"Machine TOML, contract §3 ({_NEAR}).")


def compose(*decorators: Callable[[Any], Any]) -> Callable[[Any], Any]:
    """Apply click decorators as if stacked in this order (the first one outermost, first in --help)."""

    def apply(f: Any) -> Any:
        for d in reversed(decorators):
            f = d(f)
        return f

    return apply


#: --dbc, --map, --machine: the options of every command that reads a log (contract §5)
log_options = compose(dbc_option, map_option, log_machine_option)
tz_option = click.option("--tz", help="IANA time zone of the logger clock (ASC/BLF local times).")
format_option = click.option("--format", "fmt", help="Log format if the suffix does not tell (blf, asc, candump, "
                             "trc, csv, mf4).")
keep_going_option = click.option("--keep-going", is_flag=True,
                                 help="On a damaged log, keep what was decoded before the fault.")
#: --rate, --start, --stop, --tz of the decoders (plain floats: toolkit.io.decode.check_window refuses NaN, inf,
#: a rate <= 0 and start >= stop with its own messages, for decode and, before any log runs, for batch decode)
window_options = compose(
    click.option("--rate", type=float, help="Resample every channel to this rate (Hz)."),
    click.option("--start", type=float, help="Start of the window (s from the first frame)."),
    click.option("--stop", type=float, help="End of the window (s from the first frame)."),
    tz_option,
)
cal_option = file_option("--cal", "cal", "Force calibration CAL.json from tcal calibrate-force (default: the "
                         "reference file next to the log, else the built-in one).")
feedback_cal_option = file_option("--cal", "cal", "Force calibration CAL.json (tcal calibrate-force) of the machine: "
                                  "the estimated and pressure feedback's noise, lag and bias of the pressure-based "
                                  "force from it (default: the controller file's, else the documented defaults).")
replay_tire_option = file_option("--tire", "tire", "FIT.json or .tir to use instead of identifying the surface "
                                 "from the log.")
validate_tire_option = file_option("--tire", "tire", "Tyre .tir or FIT.json; default: the high-μ reference surface.")
es_option = click.option("--es", "es_mode", type=click.Choice(["augmented", "standard"]), default="augmented",
                         show_default=True, help="Extremum-seeking variant.")
interp_option = click.option("--interp", type=click.Choice(["linear", "zoh"]), default="linear", show_default=True,
                             help="How the logged inputs are put onto the 1 ms simulator grid.")

controller_option = file_option("--controller", "controller", "Controller TOML ([controller] with pid/es/feedback "
                                "tables, as `tcal tune-es` writes it); default: the built-in PID and ES.")


def feedback_option(default: str | None, what: str) -> Callable[[Any], Any]:
    """--feedback: the signal the ES maximises (ideal ΣF_x, or an estimate of it with its sensors' errors)."""
    return click.option(
        "--feedback", type=click.Choice(["ideal", "estimated", "pressure", "torque"]), default=default,
        help=f"What the ES sees as J: the simulator's ΣF_x (ideal); what a machine can measure (estimated): the "
             f"pushing force from the cylinder pressures (lag, slow bias, noise) fused with the wheels' torque "
             f"balance from drive torque, brake pressures and wheel speeds (their errors); either alone "
             f"(pressure, torque). {what}")


#: option dest → tcal.toml [defaults] key
CONFIG_DESTS = {"dbc": "dbc", "mapping": "map", "machine": "machine", "cal": "cal", "tire": "tire",
                "surface": "surface", "controller": "controller", "tz": "tz"}


def config_defaults(log_param: str = "log") -> Callable[[Any], Any]:
    """Fill the options a command was not given from the nearest tcal.toml of its LOG (toolkit/config.py).

    Apply directly on the command function (below the click decorators). A flag always wins; keys the
    command has no option for are ignored.
    """
    import functools

    def deco(f: Any) -> Any:
        @functools.wraps(f)
        def run(**kw: Any) -> Any:
            dests = {d: k for d, k in CONFIG_DESTS.items() if d in kw}
            if dests:
                from tcal.toolkit.config import config_values

                log = kw.get(log_param)
                log = log[0] if isinstance(log, list | tuple) and log else (log or None)
                vals = config_values(log, **{k: kw[d] for d, k in dests.items()})
                kw.update({d: vals[k] for d, k in dests.items()})
            return f(**kw)

        return run

    return deco


def human_value(v: Any) -> str:
    """A value as a person reads it: floats to 6 significant digits, objects as `k v, …`, lists joined."""
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, dict):
        return ", ".join(f"{k} {human_value(x)}" for k, x in v.items())
    if isinstance(v, list | tuple):
        return ", ".join(human_value(x) for x in v)
    return "-" if v is None else str(v)


def human_table(result: dict[str, Any]) -> str:
    """`key  value` lines, keys aligned (the default human form of a result)."""
    d = _clean(result)
    width = max((len(str(k)) for k in d), default=0)
    return "\n".join(f"{k:<{width}}  {human_value(v)}" for k, v in d.items())


def emit(result: dict[str, Any], as_json: bool, human: Callable[[dict[str, Any]], str] | None = None) -> None:
    """Print the result: JSON on stdout with --json, else human text on stdout."""
    if as_json:
        click.echo(to_json(result))
    else:
        click.echo(human(result) if human else human_table(result))


def info(msg: str) -> None:
    """Human-oriented message on stderr (never pollutes --json stdout)."""
    click.echo(msg, err=True)


def warn(messages: list[str]) -> None:
    """Each warning as one `warning: …` line on stderr (the --json result carries them as `warnings`)."""
    for m in messages:
        info(f"warning: {m}")


def json_mode() -> bool:
    """True when the running command (or a group above it) was given --json (its `as_json` parameter)."""
    ctx = click.get_current_context(silent=True)
    while ctx is not None:
        if ctx.params.get("as_json"):
            return True
        ctx = ctx.parent
    return False


def live_terminal(enabled: bool = True) -> bool:
    """Whether to draw a rich bar or spinner: stderr is a terminal and the command is not under --json."""
    return enabled and sys.stderr.isatty() and not json_mode()


@contextmanager
def progress(description: str, total: float | None, enabled: bool = True) -> Iterator[Callable[[float], None]]:
    """A rich progress bar on stderr; yields `advance(amount)`. Silent when stderr is not a TTY, and under
    --json whatever the caller passes as `enabled` (docs/cli.md: never a bar under --json)."""
    if not live_terminal(enabled):
        yield lambda _amount: None
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), TimeRemainingColumn(),
                  console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(description, total=total)
        yield lambda amount: bar.advance(task, amount)


@contextmanager
def spinner(text: str) -> Iterator[None]:
    """A rich spinner on stderr while a long step without progress runs (one plain line when not a TTY or
    under --json)."""
    if not live_terminal():
        click.echo(f"tcal: {text} …", err=True)
        yield
        return
    from rich.console import Console

    with Console(stderr=True).status(f"{text} …"):
        yield
