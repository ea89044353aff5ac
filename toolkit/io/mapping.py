"""Signal mapping (contract §2): DBC signals → canonical SI channels (contract §1).

value_SI = to_SI(decoded_physical × scale + offset, unit), `unit` defaulting to the DBC signal's unit.
Each canonical channel has a fixed SI unit, so a unit of the wrong dimension is an error naming the channel.
A channel may list alternatives (a TOML array of specs): decoding uses the first whose message is in the
log, writing the first whose message is sent (machines of one fleet carry a sensor in different messages).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import TcalError, existing_file, read_toml
from ..units import is_angle, si_factor
from .dbc import DecodePlan

_P = "pascal"
#: canonical channel → SI unit (pint spelling), contract §1
CANONICAL: dict[str, str] = {
    "drive_torque": "newton * meter",
    "engine_speed": "radian / second",
    "wheel_speed_fl": "radian / second", "wheel_speed_fr": "radian / second",
    "wheel_speed_rl": "radian / second", "wheel_speed_rr": "radian / second",
    "vehicle_speed": "meter / second",
    "accel_x": "meter / second ** 2",
    "brake_pressure_fl": _P, "brake_pressure_fr": _P, "brake_pressure_rl": _P, "brake_pressure_rr": _P,
    "foot_brake_pressure": _P,
    "tc_valve_command_fl": _P, "tc_valve_command_fr": _P, "tc_valve_command_rl": _P, "tc_valve_command_rr": _P,
    "boom_head_pressure": _P, "boom_rod_pressure": _P, "bucket_head_pressure": _P, "bucket_rod_pressure": _P,
    "boom_angle": "radian", "bucket_angle": "radian",
    "push_force_ref": "newton",
    # engine state (issue 13): J1939 EEC2 SPN 91, EEC1 SPN 512 / 513, as fractions (100 % → 1.0)
    "accelerator_pedal": "dimensionless",
    "engine_torque_demand": "dimensionless",
    "engine_torque_actual": "dimensionless",
}
#: channels tcal derives (not mapped from a DBC): ground speed from the IMU and the wheels when there is no radar
#: (`tcal decode --speed-estimate`, estimators/ground_speed.py)
DERIVED: dict[str, str] = {"vehicle_speed_est": "meter / second", "vehicle_speed_est_std": "meter / second"}


@dataclass(frozen=True)
class ChannelMap:
    """How one canonical channel is obtained: si = (phys * scale + offset) * si_scale + si_offset."""

    channel: str
    message: str
    signal: str
    unit: str
    scale: float = 1.0
    offset: float = 0.0
    source_address: int | None = None
    si_scale: float = 1.0
    si_offset: float = 0.0
    is_enum: bool = False
    si_unit: str = ""  # unit of the channel's values ("" : the canonical channel's SI unit, CANONICAL)
    bus: int | None = None  # the bus channel (0-based, as `tcal info` lists them) to take the frames from
    destination_address: int | None = None  # J1939 PDU1 (PF < 240): the destination the frames are sent to

    def to_si(self, phys: Any) -> Any:
        return (phys * self.scale + self.offset) * self.si_scale + self.si_offset

    def from_si(self, si: Any) -> Any:
        """Inverse of `to_si`: SI value → the DBC signal's physical value."""
        return ((si - self.si_offset) / self.si_scale - self.offset) / self.scale


def check_spec(channel: str, spec: Any, where: str) -> dict[str, Any]:
    """The checks of one mapping entry that need no DBC (its form, keys, "Message.Signal", the types and ranges
    of scale, offset, source_address and unit); returns the entry as a table."""
    if isinstance(spec, str):
        spec = {"signal": spec}
    if not isinstance(spec, dict) or "signal" not in spec:
        raise TcalError(f"channel {channel!r}: expected \"Message.Signal\" or a table with 'signal'", path=where)
    extra = set(spec) - {"signal", "unit", "scale", "offset", "source_address", "bus", "destination_address"}
    if extra:
        raise TcalError(f"channel {channel!r}: unknown key(s) {', '.join(sorted(extra))}", path=where)
    dotted = spec["signal"]
    if not isinstance(dotted, str) or "." not in dotted:
        raise TcalError(f"channel {channel!r}: signal must be \"Message.Signal\", got {dotted!r}", path=where)
    try:
        scale = float(spec.get("scale", 1.0))
        float(spec.get("offset", 0.0))
    except (TypeError, ValueError):
        raise TcalError(f"channel {channel!r}: scale/offset must be numbers", path=where) from None
    if scale == 0:
        raise TcalError(f"channel {channel!r}: scale must not be 0", path=where)
    for key in ("source_address", "destination_address"):
        sa = spec.get(key)
        if sa is not None and (isinstance(sa, bool) or not isinstance(sa, int) or not 0 <= sa <= 255):
            raise TcalError(f"channel {channel!r}: {key} must be an integer 0..255", path=where)
    if "unit" in spec and not isinstance(spec["unit"], str):
        raise TcalError(f"channel {channel!r}: unit must be a string", path=where)
    bus = spec.get("bus")
    if bus is not None and (isinstance(bus, bool) or not isinstance(bus, int) or not 0 <= bus <= 32767):
        raise TcalError(f"channel {channel!r}: bus must be an integer >= 0 (the 0-based bus channel tcal info "
                        "lists)", path=where)
    return spec


def read_mapping(path: str | Path) -> tuple[Path, list[tuple[str, dict[str, Any]]]]:
    """A mapping TOML's (channel, entry) pairs after every check that needs no DBC: sections, canonical channel
    names, and each entry's `check_spec`. `load_mapping` resolves them against a DBC; `tcal batch` runs this
    alone for a --map whose DBC is each log's own."""
    path = existing_file(path, ".toml", kind="mapping file")
    doc = read_toml(path)
    for key, value in doc.items():  # as machine and controller files: an unknown name is a typo, not ignored
        if key != "channels":
            what = f"section [{key}]" if isinstance(value, dict) else f"key {key!r}"
            raise TcalError(f"unknown {what} (known: [channels])", path=path)
    table = doc.get("channels")
    if not isinstance(table, dict) or not table:
        raise TcalError("mapping has no [channels] table", path=path)
    out = []
    for channel, spec in table.items():
        if channel not in CANONICAL:
            raise TcalError(f"unknown channel {channel!r} (canonical channels: {', '.join(CANONICAL)})", path=path)
        alternatives = spec if isinstance(spec, list) else [spec]
        if not alternatives:
            raise TcalError(f"channel {channel!r}: empty list of signals", path=path)
        out.extend((channel, check_spec(channel, alt, str(path))) for alt in alternatives)
    return path, out


def _resolve(plan: DecodePlan, channel: str, spec: Any, where: str) -> ChannelMap:
    spec = check_spec(channel, spec, where)
    dotted = spec["signal"]
    found = plan.find_signal(dotted)
    if found is None:
        raise TcalError(f"channel {channel!r}: signal {dotted!r} is not in the DBC {plan.path}", path=where)
    msg, sig = found
    unit = spec.get("unit", sig.unit)
    scale = float(spec.get("scale", 1.0))  # numbers, scale ≠ 0, source_address 0..255: `check_spec`
    offset = float(spec.get("offset", 0.0))
    sa = spec.get("source_address")
    if sa is not None:
        if not msg.j1939 and not msg.is_extended:
            raise TcalError(f"channel {channel!r}: source_address given but {msg.name} has an 11-bit identifier "
                            "in the DBC (source addresses belong to J1939's 29-bit identifiers)", path=where)
        if not msg.j1939:  # the map is right for a J1939 DBC: it is the DBC that lacks the J1939 attributes
            raise TcalError(f"does not mark {msg.name} as J1939 (neither the database attribute ProtocolType "
                            f"\"J1939\" nor VFrameFormat J1939PG on the message; a truncated DBC?), but "
                            f"{where} gives channel {channel!r} a source_address", path=plan.path or "the DBC")
    da = spec.get("destination_address")
    if da is not None and not (msg.j1939 and (msg.frame_id >> 16) & 0xFF < 240):
        raise TcalError(f"channel {channel!r}: destination_address given but {msg.name} is not a J1939 PDU1 message "
                        "(PF < 240; only those carry a destination address)", path=where)
    if not isinstance(unit, str):
        raise TcalError(f"channel {channel!r}: unit must be a string", path=where)
    try:
        k, c, _ = si_factor(G_FORCE if is_g_force(channel, unit) else unit, CANONICAL[channel])
    except TcalError as exc:
        raise TcalError(f"channel {channel!r} ({dotted}): {exc}; {unit_hint(channel, dotted)}", path=where) from None
    span = _span(sig)
    if (CANONICAL[channel] == "dimensionless" and "unit" not in spec and unit.strip() in ("", "-")
            and span is not None and span > 2.0):
        raise TcalError(f"channel {channel!r} ({dotted}): the DBC gives no unit but a range up to {span:g}, so a "
                        f"percentage read as a fraction would be {span:g}× too large; {channel} is a fraction "
                        f"(100 % → 1): set the unit in the mapping, {channel} = {{ signal = \"{dotted}\", "
                        "unit = \"%\" } (or unit = \"\" if the values really are fractions)", path=where)
    if "radian" in CANONICAL[channel] and not is_angle(unit):
        raise TcalError(f"channel {channel!r} ({dotted}): unit {unit!r} is not an angle or angular speed; "
                        f"{unit_hint(channel, dotted)}", path=where)
    return ChannelMap(channel, msg.name, sig.name, unit, scale, offset, sa, k, c,
                      sig.has_choices or sig.is_multiplexer, bus=spec.get("bus"), destination_address=da)


def _span(sig: Any) -> float | None:
    """Largest |physical value| of a signal: its DBC [min|max] when given, else what its raw bits can hold."""
    lo, hi = sig.minimum, sig.maximum
    if lo is not None and hi is not None and (lo != 0 or hi != 0):
        return max(abs(float(lo)), abs(float(hi)))
    if sig.is_float:
        return None
    bits = int(sig.length)
    raw = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if sig.signed else (0, 2 ** bits - 1)
    return max(abs(r * float(sig.scale) + float(sig.offset)) for r in raw)


#: pint's name of standard gravity (9.80665 m/s²): what "g" means on an acceleration channel
G_FORCE = "g0"
#: units a canonical channel of each SI unit can be given in (the hint of a unit that does not fit)
_EXAMPLES = {"pascal": ("bar", "kPa", "MPa", "Pa", "psi"), "radian / second": ("rpm", "rad/s", "deg/s"),
             "meter / second": ("km/h", "m/s"), "meter / second ** 2": ("m/s^2", "g0"),
             "newton * meter": ("Nm", "kNm"), "newton": ("N", "kN"), "radian": ("deg", "rad"),
             "dimensionless": ("%", "")}


def is_g_force(channel: str, unit: str) -> bool:
    """Unit "g" (or "G") on an acceleration channel: g-force (standard gravity), not gram — the DBCs' usage."""
    return CANONICAL.get(channel) == "meter / second ** 2" and unit.strip() in ("g", "G")


def unit_hint(channel: str, dotted: str) -> str:
    """What to write instead of a unit that does not fit `channel`: its units and the mapping line."""
    examples = _EXAMPLES.get(CANONICAL[channel], ())
    say = ", ".join(f"'{u}'" for u in examples)
    first = examples[0] if examples else ""
    return (f"{channel} needs a unit such as {say}: set it in the mapping, "
            f"{channel} = {{ signal = \"{dotted}\", unit = \"{first}\" }}")


def unit_notes(mapping: list[ChannelMap]) -> list[str]:
    """Notes on how units were read: "g" on an acceleration channel as standard gravity; with --all-signals,
    columns kept in a "g" (gram to pint, g-force in most vehicle DBCs)."""
    notes = [f"{c.channel} ({c.message}.{c.signal}): unit {c.unit.strip()!r} read as standard gravity, "
             "9.80665 m/s² (g0), not gram" for c in mapping if is_g_force(c.channel, c.unit)]
    kept = [c.channel for c in mapping if c.channel not in CANONICAL and c.si_unit.strip() in _AMBIGUOUS]
    if kept:
        notes.append(f"kept in unit 'g' as the DBC writes it (gram, or g-force?): {', '.join(kept[:8])}"
                     + (f" and {len(kept) - 8} more" if len(kept) > 8 else "")
                     + "; map a g-force signal to accel_x (unit \"g\" or \"g0\") for m/s²")
    from ..units import AMBIGUOUS

    odd = [c for c in mapping if c.channel not in CANONICAL and c.unit.strip() in AMBIGUOUS]
    if odd:
        notes.append("kept unscaled in an ambiguous DBC unit: " + "; ".join(
            f"{c.channel} ({c.unit.strip()!r}: {AMBIGUOUS[c.unit.strip()]})" for c in odd[:8])
            + (f" and {len(odd) - 8} more" if len(odd) > 8 else ""))
    return notes


def load_mapping(path: str | Path | None, plan: DecodePlan) -> list[ChannelMap]:
    """Read a mapping TOML (or, with None, map DBC signals whose name is a canonical channel)."""
    if path is None:
        return default_mapping(plan)
    path, entries = read_mapping(path)
    return [_resolve(plan, channel, spec, str(path)) for channel, spec in entries]


def primary(mapping: list[ChannelMap]) -> dict[str, ChannelMap]:
    """channel → its first mapping entry (alternatives after it are fallbacks)."""
    out: dict[str, ChannelMap] = {}
    for c in mapping:
        out.setdefault(c.channel, c)
    return out


def default_mapping(plan: DecodePlan) -> list[ChannelMap]:
    """Without a mapping file: every DBC signal named exactly like a canonical channel (first one wins)."""
    out: dict[str, ChannelMap] = {}
    for m in plan.messages:
        for s in m.signals:
            if s.name in CANONICAL and s.name not in out:
                out[s.name] = _resolve(plan, s.name, f"{m.name}.{s.name}", plan.path or "<dbc>")
    return list(out.values())


#: DBC units kept as written by --all-signals: "g" is gram to pint but usually g-force in a vehicle DBC
_AMBIGUOUS = frozenset({"g", "G"})


def all_signals_mapping(plan: DecodePlan) -> list[ChannelMap]:
    """Every DBC signal as a `Message.Signal` channel (`tcal decode --all-signals`), in SI where the DBC unit
    is known to tcal and has a dimension (rpm → rad/s, km/h → m/s, bar → Pa, degC → K...); a dimensionless
    (%, blank), unknown or ambiguous ("g") unit is kept as written, values unscaled; so are multiplexers and
    signals with choices."""
    from ..units import FREQUENCIES, si_factor, unit_symbol

    out = []
    for m in plan.messages:
        for s in m.signals:
            k, c, si = 1.0, 0.0, s.unit
            if s.unit.strip() and not s.is_multiplexer and not s.has_choices:
                try:
                    k2, c2, target = si_factor(s.unit)
                except TcalError:
                    target = "dimensionless"
                angle_ok = "radian" not in target or is_angle(s.unit)  # pint: % and 1/s pass as angles
                if (target != "dimensionless" and angle_ok and s.unit.strip() not in _AMBIGUOUS
                        and s.unit.strip() not in FREQUENCIES):
                    k, c, si = k2, c2, unit_symbol(target)
            out.append(ChannelMap(f"{m.name}.{s.name}", m.name, s.name, s.unit, 1.0, 0.0, None, k, c,
                                  s.has_choices or s.is_multiplexer, si))
    return out


def column_units(mapping: list[ChannelMap]) -> dict[str, str]:
    """Unit of every column a decode writes (`time` in s; canonical channels in their SI unit)."""
    from ..units import unit_symbol

    out = {"time": "s"}
    for c in mapping:
        out[c.channel] = c.si_unit or unit_symbol(CANONICAL.get(c.channel, "dimensionless"))
    return out
