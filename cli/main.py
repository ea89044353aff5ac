"""The `tcal` console script: a click group whose commands are imported only when run.

This is the only place that maps TcalError to exit code 2 (one line on stderr, no traceback).
"""

from __future__ import annotations

import contextlib
import importlib
import os
import sys
from typing import Any

import click

# name -> (module under tcal.cli, attribute, one-line help). Kept here so `tcal --help` imports nothing heavy.
COMMANDS: dict[str, tuple[str, str, str]] = {
    "simulate": ("cmd_simulate", "simulate", "Run a built-in scenario: no TC, fixed setpoint and ES."),
    "decode": ("cmd_decode", "decode", "Decode a CAN log with a DBC into canonical SI channels."),
    "info": ("cmd_info", "info", "List a CAN log's identifiers, rates, DBC matches and channels."),
    "synth": ("cmd_synth", "synth", "Write a simulated machine log (BLF/ASC) through the reference DBC."),
    "fit-tire": ("cmd_fit", "fit_tire", "Fit Magic Formula coefficients with intervals and κ*."),
    "tire-info": ("cmd_fit", "tire_info", "Print B, C, D, E, κ*, μ* of a .tir or FIT.json at a load."),
    "validate": ("cmd_validate", "validate", "Drive the model with logged torque; compare speeds."),
    "calibrate-force": ("cmd_force", "calibrate_force", "Calibrate the pushing-force map on a load-cell run."),
    "estimate-force": ("cmd_force", "estimate_force", "Estimate pushing force from cylinder pressures."),
    "replay": ("cmd_replay", "replay", "Replay a field log through PID + augmented ES; predict the gain."),
    "view": ("cmd_view", "view", "Open .rrd recordings in the rerun viewer."),
    "batch": ("cmd_batch", "batch", "Run replay/decode/estimate-force/validate over folders of logs."),
    "config": ("cmd_config", "config", "Show the settings for a log and where each came from (tcal.toml)."),
    "tune-es": ("cmd_tune", "tune_es", "Tune the ES and PID for a machine by batched simulation."),
}


class LazyGroup(click.Group):
    """A group that imports a command's module only when that command is invoked."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [name for name in COMMANDS if self._available(name)]

    @staticmethod
    def _available(name: str) -> bool:
        mod = COMMANDS[name][0]
        return importlib.util.find_spec(f"tcal.cli.{mod}") is not None

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS or not self._available(cmd_name):
            return None
        mod, attr, _ = COMMANDS[cmd_name]
        return getattr(importlib.import_module(f"tcal.cli.{mod}"), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, COMMANDS[name][2]) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("tcal")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "0+unknown"


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(_version(), prog_name="tcal")
def cli() -> None:
    """tcal: field calibration and log analysis for wheel-loader traction control.

    \b
    Example:
      tcal replay sample_logs/push_high_mu.blf
      tcal simulate --scenario paper-high-mu --json
    """


def printable(text: str) -> str:
    """`text` with control characters (a binary file's bytes quoted in an error) escaped as \\xNN, and line breaks
    as spaces, cut after 600 characters: an error stays one readable line and cannot drive the terminal."""
    out = []
    for ch in text:
        if ch in "\n\r\t":
            out.append(" ")
        elif ord(ch) < 0x20 or 0x7F <= ord(ch) < 0xA0:
            out.append(f"\\x{ord(ch):02x}")
        else:
            out.append(ch)
    text = "".join(out)
    return text if len(text) <= 600 else text[:600] + " …"  # a binary file's quoted bytes: the start suffices


def _fail(line: str, message: str, code: int, as_json: bool) -> None:
    """One line on stderr; with --json also `{"error": message, "exit_code": code}` on stdout; then exit."""
    line, message = printable(line), printable(message)
    click.echo(line, err=True)
    if as_json:
        import json

        click.echo(json.dumps({"error": message, "exit_code": code}, ensure_ascii=False))
    sys.exit(code)


def main(argv: list[str] | None = None) -> Any:
    """Entry point: run the group, turning bad input into one line on stderr and exit 2."""
    from tcal.toolkit.errors import TcalError
    from tcal.toolkit.outputs import Terminated, all_or_nothing

    args = sys.argv[1:] if argv is None else list(argv)
    # rerun's Rust side logs its own errors (coloured, several lines) on stderr; tcal reports them in its one line
    os.environ.setdefault("RUST_LOG", "off")
    as_json = "--json" in args[: args.index("--")] if "--" in args else "--json" in args
    from tcal.toolkit._kernel_build import set_compile_notice

    from .common import spinner

    set_compile_notice(spinner)  # "compiling the simulator kernel (first run only)" when the JIT compiles
    try:
        # a command's outputs are written when it succeeds, or not at all; `batch` keeps its per-log resume
        # manifests and tables as each log finishes (its own atomic writes), so it is not one transaction
        guard = contextlib.nullcontext() if args[:1] == ["batch"] else all_or_nothing()
        with guard:
            rv = cli.main(args=args, prog_name="tcal", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except Terminated:
        _fail("tcal: terminated (nothing written)", "terminated (nothing written)", 143, as_json)
    except click.Abort as exc:
        if isinstance(exc.__context__, KeyboardInterrupt) or isinstance(exc.__cause__, KeyboardInterrupt):
            _fail("tcal: interrupted (nothing written)", "interrupted (nothing written)", 130, as_json)
        _fail("tcal: aborted", "aborted", 1, as_json)
    except click.UsageError as exc:
        cmd = exc.ctx.command_path if exc.ctx else "tcal"
        _fail(f"{cmd}: {exc.format_message()}", f"{cmd}: {exc.format_message()}", 2, as_json)
    except click.ClickException as exc:
        _fail(f"tcal: {exc.format_message()}", exc.format_message(), exc.exit_code if exc.exit_code else 1, as_json)
    except TcalError as exc:
        _fail(f"tcal: error: {exc}", str(exc), 2, as_json)
    except OSError as exc:  # a file the command opened itself (permission, missing, disk full)
        where = f"{exc.filename}: " if exc.filename else ""
        _fail(f"tcal: error: {where}{exc.strerror or exc}", f"{where}{exc.strerror or exc}", 2, as_json)
    except KeyboardInterrupt:
        click.echo("tcal: interrupted", err=True)
        sys.exit(130)
    if isinstance(rv, int) and rv:
        sys.exit(rv)
    return 0


if __name__ == "__main__":  # pragma: no cover
    main()
