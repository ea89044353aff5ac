"""`tcal config`'s check: does each file a command would use for a log exist and load? (replay is the room that may
import every loader: toolkit's DBC/map/machine/controller, estimators' force calibration, fit's tyre files.)"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from tcal.toolkit.errors import TcalError


def _machine(path: str, _s: Mapping[str, Any]) -> None:
    from tcal.toolkit.params import load_machine

    load_machine(path)


def _dbc(path: str, _s: Mapping[str, Any]) -> None:
    from tcal.toolkit.io.dbc import load_plan

    load_plan(path)


def _map(path: str | None, s: Mapping[str, Any]) -> None:
    from tcal.toolkit.io.dbc import load_plan
    from tcal.toolkit.io.mapping import load_mapping

    dbc = s.get("dbc")
    if dbc is None:
        return
    try:
        plan = load_plan(dbc)
    except TcalError:
        return  # the DBC's own problem is reported on its row; the map cannot be checked without it
    if path is None:
        from tcal.toolkit.io.reference import reference_dbc, reference_map

        if Path(dbc).read_bytes() == reference_dbc().read_bytes():
            path = str(reference_map())  # the reference DBC alone decodes with its own map (as `decode_log`)
    if not load_mapping(path, plan):  # path None: the DBC's signals named like canonical channels
        raise TcalError(f"no signal of the DBC {dbc} is named like a canonical channel: give a map (--map)")


def _cal(path: str, s: Mapping[str, Any], named: bool = True) -> None:
    """The calibration loads and, when the same settings' machine file loads, is that machine's (as replay and
    estimate-force refuse a calibration of another machine; `named` False: the user named none, and the message
    says the machine has no calibration yet, as replay's)."""
    from tcal.estimators.force_cal import load_calibration, load_calibration_for
    from tcal.toolkit.params import load_machine

    machine = s.get("machine")
    try:
        m = None if machine is None else load_machine(machine)
    except TcalError:
        m = None  # the machine file's own problem is reported on its row
    if m is None:
        load_calibration(path)
    else:
        load_calibration_for(path, m.name, m.implement, named=named)  # loads it too: read once


def _tire(path: str, s: Mapping[str, Any]) -> None:
    from tcal.fit.tire_io import load_tire

    try:
        load_tire(path, surface=s.get("surface"))
    except TcalError as exc:
        if "several surfaces" in str(exc):  # replay and validate would refuse it the same way
            raise TcalError(f"{exc} — or set `surface` in the tcal.toml that names it") from None
        raise


def _controller(path: str, _s: Mapping[str, Any]) -> None:
    from tcal.toolkit.controller_file import load_controller

    load_controller(path)


def _tz(name: str, _s: Mapping[str, Any]) -> None:
    from tcal.toolkit.io.readers import time_zone

    time_zone(name)


def _surface(name: str, s: Mapping[str, Any]) -> None:
    if s.get("tire") is None:
        raise TcalError(f"surface {name!r} picks one fit of a tire FIT.json, but no tire is set")


CHECKS: dict[str, Callable[[str, Mapping[str, Any]], None]] = {
    "dbc": _dbc, "map": _map, "machine": _machine, "cal": _cal, "tire": _tire, "surface": _surface,
    "controller": _controller, "tz": _tz}


def check_settings(values: Mapping[str, str | None], defaulted: set[str] | frozenset[str] = frozenset()
                   ) -> dict[str, str | None]:
    """Per setting (dbc, map, machine, cal, tire, controller, tz): None if its value is unset or loads, else the
    one-line problem (a missing file, a directory, or the loader's own error). The map is checked against the
    DBC of the same settings (without a map: the DBC's signals named like canonical channels). `defaulted`: the
    keys whose value is a default the user did not name (built in or next to the log)."""
    out: dict[str, str | None] = {}
    for key, value in values.items():
        check = CHECKS.get(key)
        if key == "map" and value is None and values.get("dbc") is not None:
            try:  # a DBC without a map: what decoding would map by name
                _map(None, values)
                out[key] = None
            except TcalError as exc:
                out[key] = str(exc)
            continue
        if value is None or check is None:
            out[key] = None
            continue
        if key not in ("tz", "surface"):
            p = Path(value)
            if not p.exists():
                out[key] = f"{value}: file not found"
                continue
            if not p.is_file():
                out[key] = f"{value}: not a file"
                continue
        try:
            if key == "cal":
                _cal(value, values, named=key not in defaulted)
            else:
                check(value, values)
            out[key] = None
        except TcalError as exc:
            out[key] = str(exc)
    return out


def setting_warnings(values: Mapping[str, str | None], problems: Mapping[str, str | None]) -> dict[str, list[str]]:
    """Per setting that loads: what the commands would warn about it (a machine file unlike a wheel loader,
    `params.plausibility`)."""
    from tcal.toolkit.params import load_machine, plausibility

    machine = values.get("machine")
    if machine is None or problems.get("machine") is not None:
        return {}
    return {"machine": plausibility(load_machine(machine))}
