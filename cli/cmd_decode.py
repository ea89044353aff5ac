"""`tcal decode`: CAN log + DBC (+ mapping) → wide table of canonical SI channels."""

from __future__ import annotations

from typing import Any

import click

from . import common
from .common import config_defaults, dbc_option, emit, info, json_option, log_machine_option, map_option, progress, warn


def _human_list(result: dict[str, Any]) -> str:
    lines = []
    for m in result["messages"]:
        rate = f", {1 / m['cycle_time_s']:g} Hz" if m["cycle_time_s"] else ""
        pgn = f", PGN {m['pgn']}" if m["j1939"] else ""
        lines.append(f"{m['message']} ({m['frame_id']}, {m['length']} bytes{pgn}{rate})")
        for s in m["signals"]:
            extra = " [choices]" if s["choices"] else ""
            extra += " [multiplexer]" if s["multiplexer"] else ""
            extra += f" [mux {s['mux_parent']}]" if s["mux_parent"] else ""
            lines.append(f"  {s['name']}: {s['length']} bit{'s' if s['length'] > 1 else ''}, "
                         f"x{s['scale']:g} {s['offset']:+g} {s['unit'] or '-'}{extra}")
    return "\n".join(lines)


def _human(result: dict[str, Any]) -> str:
    lines = [f"{result['rows']} rows, {len(result['channels'])} channels ({', '.join(result['channels'])})",
             f"frames {result['frames']}, decoded {result['decoded']}, unknown id {result['unknown_id']}, "
             f"errors {result['errors']}, duration {result['duration_s']:.3f} s"]
    if result.get("tp_messages"):
        lines.append(f"J1939 transport: {result['tp_messages']} messages from {result['transport_frames']} frames")
    if result["unknown_examples"]:
        lines.append("unknown ids (most frequent): " + ", ".join(result["unknown_examples"]))
    for e in result["error_examples"]:
        lines.append(f"decode error: {e}")
    return "\n".join(lines)  # the notes go to stderr (docs/cli.md)


@click.command("decode")
@click.argument("log", required=False, type=click.Path(dir_okay=False))
@dbc_option
@map_option
@click.option("-o", "--output", type=click.Path(dir_okay=False), help="Output table: OUT.parquet or OUT.csv.")
@common.window_options
@common.format_option
@common.keep_going_option
@click.option("--allow-empty", is_flag=True, help="Accept a log without frames (writes an empty table).")
@click.option("--bus", type=click.IntRange(min=0), default=None,
              help="Decode only this bus channel (0-based, as tcal info lists them); without it a message seen "
                   "on several buses is taken from its busiest, with a note.")
@click.option("--list", "list_only", is_flag=True, help="Only list the DBC's messages and signals.")
@click.option("--all-signals", is_flag=True,
              help="Every DBC signal as a Message.Signal column (SI where the unit is known); no mapping.")
@click.option("--absolute-time", is_flag=True, help="Add a UTC `timestamp` column (the log must record its start).")
@click.option("--speed-estimate", is_flag=True,
              help="Add vehicle_speed_est and its 1σ vehicle_speed_est_std: ground speed from accel_x, the wheel "
                   "speeds and the drive torque (no radar needed).")
@log_machine_option
@json_option
@config_defaults("log")
def decode(log: str | None, dbc: str | None, mapping: str | None, output: str | None, rate: float | None,
           start: float | None, stop: float | None, tz: str | None, fmt: str | None, keep_going: bool,
           allow_empty: bool, bus: int | None, list_only: bool, all_signals: bool, absolute_time: bool,
           speed_estimate: bool, machine: str | None, as_json: bool) -> None:
    """Decode a CAN log with a DBC into canonical SI channels.

    Writes a wide table: `time` (s from the first frame) and one column per mapped channel, each at its
    own sample times (NaN elsewhere) or resampled to --rate. J1939 DBCs match frames by PGN and
    reassemble transport-protocol messages. With --all-signals every DBC signal is a `Message.Signal`
    column instead. Parquet carries each column's unit (field metadata `unit`) and the absolute time of
    `time` = 0 (schema metadata `start_time`, UTC ISO 8601); CSV gets them in OUT.csv-metadata.json.
    A log none of whose frames the DBC knows is an error (exit 2).

    \b
    Example:
      tcal decode run.blf --dbc machine.dbc --map machine_map.toml -o run.parquet
      tcal decode run.blf -o run.csv --rate 100 --json
      tcal decode run.MF4 --dbc j1939.dbc --all-signals --absolute-time -o run.parquet
      tcal decode run.blf -o run.parquet --rate 100 --speed-estimate
      tcal decode two_networks.MF4 --dbc j1939.dbc --bus 1 -o bus1.parquet
      tcal decode --list --dbc machine.dbc
    """
    if list_only:
        from tcal.toolkit.io.dbc import describe_dbc

        emit({"messages": describe_dbc(dbc)}, as_json, _human_list)
        return
    if log is None:
        raise click.UsageError("missing LOG (or use --list)")
    if output is None:
        raise click.UsageError("missing -o OUT.parquet|OUT.csv")
    from tcal.toolkit.io.decode import decode_to_file, table_outputs
    from tcal.toolkit.outputs import check_outputs, commit_pending

    if all_signals and mapping is not None:  # a mapping from tcal.toml does not apply to --all-signals
        src = click.get_current_context().get_parameter_source("mapping")
        if src is not click.core.ParameterSource.COMMANDLINE:
            mapping = None

    written = check_outputs(table_outputs(output), inputs=[log, dbc, mapping, machine])  # the CSV's sidecar too
    opts = dict(rate=rate, start=start, stop=stop, tz=tz, fmt=fmt, keep_going=keep_going, allow_empty=allow_empty)
    if bus is not None:
        opts["bus"] = bus
    with progress("decoding", None, enabled=not as_json):
        if speed_estimate:
            from tcal.estimators.ground_speed import decode_with_speed_estimate

            if all_signals:
                raise click.UsageError("--speed-estimate adds to the canonical channels; leave out --all-signals")
            result = decode_with_speed_estimate(log, output, dbc, mapping, machine=machine,
                                                absolute_time=absolute_time, **opts)
        else:
            result = decode_to_file(log, output, dbc, mapping, **opts, all_signals=all_signals,
                                    absolute_time=absolute_time)
    commit_pending()  # every output is on disk (or none, and this is the one error) before anything is reported
    info("wrote " + " and ".join(str(p) for p in written if p.exists()))
    for n in result["notes"]:
        info(f"note: {n}")
    warn(result.get("warnings", []))
    emit(result, as_json, _human)
