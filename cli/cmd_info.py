"""`tcal info LOG`: what a CAN log contains (format, start, duration, identifiers, DBC matches, channels)."""

from __future__ import annotations

from typing import Any

import click

from .common import config_defaults, dbc_option, emit, format_option, json_option, map_option, tz_option
from .common import info as common_info


def _rate(r: float | None) -> str:
    return "-" if r is None else f"{r:.3g} Hz"


def _human(d: dict[str, Any]) -> str:
    lines = [f"log         {d['log']} ({d['format']})",
             f"start       {d['start_time'] or '(not recorded: times are relative)'}",
             f"duration    {d['duration_s']:.3f} s",
             f"frames      {d['frames']} data, {d['error_frames']} error, {d['remote_frames']} remote; "
             f"{d['matched_frames']} match {d['dbc']}",
             f"buses       {', '.join(str(b) for b in d['buses']) or '-'} (0-based)",
             "",
             f"{'id':<11} {'count':>8} {'rate':>10} {'dlc':>4} {'pgn':>7} {'sa':>4}  message"]
    for r in d["ids"]:
        pgn = "-" if r["pgn"] is None else f"{r['pgn']:d}"
        sa = "-" if r["source_address"] is None else f"0x{r['source_address']:02X}"
        dlc = str(r["dlc"]) + ("*" if "dlcs" in r else "")
        buses = f"  (buses {', '.join(f'{b}: {k}' for b, k in r['bus_counts'].items())})" if "bus_counts" in r else ""
        lines.append(f"{r['id']:<11} {r['count']:>8d} {_rate(r['rate_hz']):>10} {dlc:>4} {pgn:>7} {sa:>4}  "
                     f"{r['message'] or '-'}{buses}")
    if any("dlcs" in r for r in d["ids"]):
        lines.append("* several data lengths in the log (see --json `dlcs`)")
    for t in d["transport"]:
        lines.append(f"J1939 transport: PGN {t['pgn']} from 0x{t['source_address']:02X} x{t['count']}  "
                     f"{t['message'] or '-'}")
    lines.append("")
    lines.append(f"channels    {', '.join(d['channels']) or '(none)'}")
    if d["unmatched_channels"]:
        lines.append(f"not in log  {', '.join(d['unmatched_channels'])}")
    return "\n".join(lines)  # the notes go to stderr (docs/cli.md)


@click.command("info")
@click.argument("log", type=click.Path(dir_okay=False))
@dbc_option
@map_option
@tz_option
@format_option
@json_option
@config_defaults("log")
def info(log: str, dbc: str | None, mapping: str | None, tz: str | None, fmt: str | None, as_json: bool) -> None:
    """List what a CAN log contains: format, start time, duration, frames and, per identifier, count, mean
    rate, DLC, J1939 PGN and source address and the DBC message it matches; then the canonical channels a
    mapping would give.

    \b
    Example:
      tcal info sample_logs/push_high_mu.blf
      tcal info run.MF4 --dbc j1939.dbc --json
    """
    from tcal.toolkit.io.info import log_info
    from tcal.toolkit.io.reference import decode_files

    dbc_p, map_p = decode_files(log, dbc, mapping)
    result = log_info(log, dbc_p, map_p, tz=tz, fmt=fmt)
    for n in result["notes"]:
        common_info(f"note: {n}")
    emit(result, as_json, _human)
