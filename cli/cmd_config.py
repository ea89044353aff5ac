"""`tcal config LOG`: the settings a command would use for LOG and where each came from."""

from __future__ import annotations

from typing import Any

import click

from .common import emit, json_option


def _human(d: dict[str, Any]) -> str:
    lines = [f"config file  {d['config'] or '(no tcal.toml in the log folder or a parent)'}"]
    for key, s in d["settings"].items():
        src = s["source"] + (f" {s['where']}" if s["where"] else "")
        lines.append(f"{key:<11}  {s['value'] if s['value'] is not None else '-':<60}  [{src}]")
        if s.get("problem"):
            lines.append(f"{'':<11}  problem: {s['problem']}")
        for w in s.get("warnings") or []:
            lines.append(f"{'':<11}  warning: {w}")
    return "\n".join(lines)


@click.command("config")
@click.argument("log", required=False, type=click.Path())
@click.option("--dbc", type=click.Path(dir_okay=False), help="As a command would be given it (shows precedence).")
@click.option("--map", "map_path", type=click.Path(dir_okay=False), help="Signal mapping TOML.")
@click.option("--machine", type=click.Path(dir_okay=False), help="Machine TOML.")
@click.option("--cal", type=click.Path(dir_okay=False), help="Force calibration CAL.json.")
@click.option("--tire", type=click.Path(dir_okay=False), help="FIT.json or .tir.")
@click.option("--surface", default=None, help="With a FIT.json of several fits: the one to use.")
@click.option("--controller", type=click.Path(dir_okay=False), help="CONTROLLER.toml.")
@click.option("--tz", help="IANA time zone of the logger clock.")
@json_option
def config(log: str | None, dbc: str | None, map_path: str | None, machine: str | None, cal: str | None,
           tire: str | None, surface: str | None, controller: str | None, tz: str | None, as_json: bool) -> None:
    """Print the settings (dbc, map, machine, cal, tire, surface, controller, tz) a command would use for LOG, and
    where each came from: a flag, the nearest tcal.toml in LOG's folder or a parent ([defaults] table, paths
    relative to it), or the command's default (for dbc, map, machine, cal: the reference file next to the
    log, else the built-in reference machine). Without LOG the current folder is searched.

    Every file is also loaded as the commands load it (the map against the DBC): a missing or malformed one
    is listed with its problem (`problem` in --json) and the exit code is 2. A LOG that does not exist is an
    error.

    \b
    Example:
      tcal config sample_logs/push_high_mu.blf
      tcal config field/run1.blf --dbc other.dbc --json
    """
    from pathlib import Path

    from tcal.replay.settings_check import check_settings, setting_warnings
    from tcal.toolkit.config import find_config, resolve_settings
    from tcal.toolkit.errors import TcalError

    if log is not None and not Path(log).is_file():
        raise TcalError("log file not found" if not Path(log).exists() else "not a file (give a log file)", path=log)
    flags = {"dbc": dbc, "map": map_path, "machine": machine, "cal": cal, "tire": tire, "surface": surface,
             "controller": controller, "tz": tz}
    found = find_config(log if log is not None else ".")
    res = resolve_settings(log, flags, with_defaults=True)
    values = {k: s.value for k, s in res.items()}
    defaulted = {k for k, s in res.items() if s.source in ("built in", "next to the log")}
    problems = check_settings(values, defaulted=defaulted)
    warnings = setting_warnings(values, problems)
    settings = {k: s.to_dict() | {"problem": problems.get(k), "warnings": warnings.get(k, [])} for k, s in res.items()}
    emit({"log": log, "config": None if found is None else str(found), "settings": settings,
          "problems": sum(p is not None for p in problems.values())}, as_json, _human)
    bad = [k for k, p in problems.items() if p is not None]
    if bad:
        click.echo(f"tcal config: {len(bad)} setting(s) with a problem: {', '.join(bad)}", err=True)
        raise SystemExit(2)
