"""Machine parameters (contract §3) as dataclasses, loaded from / written to the machine TOML.

Every key has the built-in reference-machine default: a compact wheel loader of about 3.6 t.
Unknown sections or keys, wrong types and non-physical values are TcalErrors naming the key.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any

from .errors import TcalError, existing_file, read_toml
from .implement_params import ImplementParams

G = 9.81  # m/s², standard gravity used throughout the model


def _pos(**kw: Any) -> Any:
    """A dataclass field that must be > 0."""
    return field(metadata={"check": "positive"}, **kw)


def _nonneg(**kw: Any) -> Any:
    """A dataclass field that must be >= 0."""
    return field(metadata={"check": "nonnegative"}, **kw)


@dataclass(frozen=True)
class ChassisParams:
    """Chassis (eqs. 1, 3–4). Lengths in m, mass in kg."""

    mass: float = _pos(default=3600.0)
    cg_to_front: float = _nonneg(default=0.95)  # l1
    cg_to_rear: float = _nonneg(default=0.79)  # l2
    cg_height: float = _nonneg(default=0.9)  # h_CG
    rolling_resistance: float = _nonneg(default=0.02)  # coefficient of the weight
    boom_pivot_x: float = -1.1  # m, boom pivot A ahead of the front axle (negative: behind it); F_v's lever
    rated_load: float = _nonneg(default=1200.0)  # kg, rated bucket (operating) load

    @property
    def wheelbase(self) -> float:
        """l = l1 + l2 (m)."""
        return self.cg_to_front + self.cg_to_rear


@dataclass(frozen=True)
class WheelParams:
    """Wheel and tyre (eqs. 2, 12–13)."""

    dynamic_radius: float = _pos(default=0.394)  # r_d, m
    inertia: float = _pos(default=8.0)  # I_w, kg·m², each wheel
    relaxation_length: float = _pos(default=0.25)  # B in eq. 13, m


@dataclass(frozen=True)
class DrivelineParams:
    """Open differentials and locked transfer case (eqs. 6–9)."""

    diff_ratio: float = _pos(default=15.0)  # R_diff, driveshaft to wheel
    shaft_stiffness: float = _pos(default=1.0e4)  # k_DS, N·m/rad
    shaft_damping: float = _nonneg(default=100.0)  # c_DS, N·m·s/rad


@dataclass(frozen=True)
class DriveParams:
    """Torque into the transfer case for scenarios: a torque-converter-like curve (not in the paper).

    T_E(ω_DS) = stall_torque · (1 − ω_DS / free_speed), clipped to [0, stall_torque]:
    full torque at stall, falling with driveshaft speed, so a spinning wheel set stays bounded.
    """

    stall_torque: float = _pos(default=900.0)  # N·m at the transfer case
    free_speed: float = _pos(default=40.0)  # rad/s of the driveshaft where the torque reaches 0


@dataclass(frozen=True)
class BrakeParams:
    """Brake hydraulics (section 3.4)."""

    torque_per_pressure: float = _pos(default=2.5e-4)  # N·m/Pa at each wheel
    time_constant: float = _pos(default=0.04)  # s, valve + line lag
    max_pressure: float = _pos(default=1.2e7)  # Pa


@dataclass(frozen=True)
class PileParams:
    """Pile contact (eq. 5)."""

    stiffness: float = _nonneg(default=1.0e5)  # k_p, N/m
    damping: float = _nonneg(default=1.0e4)  # c_p, N·s/m
    force_height: float = _nonneg(default=0.5)  # h_p, m


@dataclass(frozen=True)
class UncertaintyParams:
    """How well the machine file's values are known: 1σ as a fraction of each value (replay's intervals).

    `tcal replay` propagates these into κ* and the traction gain (docs/replay.md, "Uncertainty model"). The
    defaults are what a machine file typically gets wrong: the rolling radius moves with tyre pressure, wear
    and load (±1.5 %), the relaxation length is rarely measured (±20 %), the operating mass changes with fuel,
    ballast and tools (±3 %), wheel inertia and brake gain come from data sheets (±15 %), the drive-torque
    signal is a transmission-controller model (±3 %). 0 treats a value as exact.
    """

    dynamic_radius: float = _nonneg(default=0.015)
    relaxation_length: float = _nonneg(default=0.20)
    mass: float = _nonneg(default=0.03)
    wheel_inertia: float = _nonneg(default=0.15)
    brake_gain: float = _nonneg(default=0.15)
    drive_torque_scale: float = _nonneg(default=0.03)


@dataclass(frozen=True)
class MachineParams:
    """The whole machine: one dataclass per TOML section."""

    chassis: ChassisParams = field(default_factory=ChassisParams)
    wheel: WheelParams = field(default_factory=WheelParams)
    driveline: DrivelineParams = field(default_factory=DrivelineParams)
    drive: DriveParams = field(default_factory=DriveParams)
    brake: BrakeParams = field(default_factory=BrakeParams)
    pile: PileParams = field(default_factory=PileParams)
    implement: ImplementParams = field(default_factory=ImplementParams)
    uncertainty: UncertaintyParams = field(default_factory=UncertaintyParams)
    name: str = "reference"

    def with_values(self, values: dict[str, float]) -> MachineParams:
        """Copy with dotted keys replaced, e.g. ``{"chassis.mass": 4000.0}``; bare names are searched."""
        out = self
        for key, val in values.items():
            section, name = resolve_key(key)
            sec = getattr(out, section)
            out = replace(out, **{section: replace(sec, **{name: float(val)})})
        validate(out)
        return out

    def get(self, key: str) -> float:
        """Value of a dotted or bare key."""
        section, name = resolve_key(key)
        return float(getattr(getattr(self, section), name))


def _sections() -> dict[str, type]:
    return {f.name: f.default_factory for f in fields(MachineParams) if is_dataclass(f.default_factory)}  # type: ignore[misc]


def resolve_key(key: str) -> tuple[str, str]:
    """Map ``"mass"`` or ``"chassis.mass"`` to ``("chassis", "mass")``; unknown keys are TcalErrors."""
    secs = _sections()
    if "." in key:
        section, name = key.split(".", 1)
        if section in secs and name in {f.name for f in fields(secs[section])}:
            return section, name
        raise TcalError(f"unknown machine parameter {key!r}")
    hits = [(s, key) for s, cls in secs.items() if key in {f.name for f in fields(cls)}
            and s != "uncertainty"]  # "mass" is the chassis mass; its uncertainty is "uncertainty.mass"
    if len(hits) == 1:
        return hits[0]
    if not hits:
        raise TcalError(f"unknown machine parameter {key!r}")
    raise TcalError(f"ambiguous machine parameter {key!r}: use one of {[f'{s}.{k}' for s, k in hits]}")


def _check_value(section: str, f: Any, value: Any) -> float:
    where = f"[{section}] {f.name}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TcalError(f"{where} must be a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise TcalError(f"{where} must be finite, got {value}")
    check = f.metadata.get("check")
    if check == "positive" and value <= 0:
        raise TcalError(f"{where} must be > 0, got {value}")
    if check == "nonnegative" and value < 0:
        raise TcalError(f"{where} must be >= 0, got {value}")
    return value


#: ranges a machine file must respect (wheel loaders of a few hundred kg to a few hundred t, with margin)
PHYSICAL_RANGES: dict[tuple[str, str], tuple[float, float, str]] = {
    ("chassis", "mass"): (100.0, 1e6, "kg"),
    ("chassis", "cg_height"): (0.0, 20.0, "m"),
    ("chassis", "rolling_resistance"): (0.0, 0.5, ""),
    ("wheel", "dynamic_radius"): (0.05, 5.0, "m"),
    ("wheel", "inertia"): (0.0, 1e5, "kg m²"),
    ("driveline", "diff_ratio"): (0.1, 1000.0, ""),
    ("brake", "max_pressure"): (0.0, 1e9, "Pa"),
}


def validate(m: MachineParams) -> None:
    """Cross-field checks (each message names the keys)."""
    for section, cls in _sections().items():
        sec = getattr(m, section)
        for f in fields(cls):
            _check_value(section, f, getattr(sec, f.name))
    if m.chassis.wheelbase <= 0:
        raise TcalError("[chassis] cg_to_front + cg_to_rear (wheelbase l1 + l2) must be > 0")
    if not m.chassis.rated_load > 0:  # 0 would switch the payload checks off (synth --payload, plausibility)
        raise TcalError(f"[chassis] rated_load = {m.chassis.rated_load:g} kg is no rated load (a loader rated to carry "
                        "nothing): state the machine's rated operating load in kg, or leave the key out for half its "
                        "static tipping load at the push posture (ISO 14397-1)")
    for (section, key), (lo, hi, unit) in PHYSICAL_RANGES.items():
        v = float(getattr(getattr(m, section), key))
        if not lo <= v <= hi:
            raise TcalError(f"[{section}] {key} = {v:g} {unit} is outside the physical range {lo:g} … {hi:g} {unit}")
    if hasattr(m.implement, "validate"):
        m.implement.validate()


#: dimensionless ratios a wheel loader's machine file keeps (generous: about three times beyond the spread of the
#: scaled 2–20 t family of `es_tune.scaled_machine` on either side); outside, `plausibility` warns
PLAUSIBLE: dict[str, tuple[float, float]] = {
    "traction": (0.25, 4.0),  # stall tractive force R T_stall / r_d over the weight m g (family 0.8–1.15)
    "brake": (0.3, 15.0),  # a wheel's brake capacity k_b p_max over its stall drive torque R T_stall / 4 (0.9–1.6)
    "speed": (0.2, 10.0),  # m/s, unloaded speed free_speed · r_d / R (family 0.9–1.6)
    "pile": (0.01, 5.0),  # m, pile indentation m g / k_p under a force of the machine's weight (0.27–0.6)
    "pile_damping": (0.0, 10.0),  # damping ratio c_p / (2 √(k_p m)) of the chassis on the pile (0.24–0.3)
    "inertia": (0.005, 1.0),  # I_w over the wheel's share of the chassis m r_d² / 4 (0.04–0.09)
    "relaxation": (0.05, 10.0),  # relaxation length B over r_d (0.45–0.9)
    "brake_lag": (0.0, 0.5),  # s, brake valve + line time constant (0.03–0.07)
    "cg": (0.1, 0.9),  # l1 / (l1 + l2): the CG between the axles, away from either (0.55)
    "cg_height": (0.0, 1.5),  # h_CG / (l1 + l2) (0.52)
    "payload": (0.0, 1.0),  # rated load over the machine's mass (0.33)
    # the implement against the chassis (a machine file without [implement] takes the 3.6 t reference's):
    "lift_pressure": (1.2e6, 1.0e7),  # Pa, lift-cylinder pressure whose force equals m g (reference and family 3.5 MPa)
    "implement_mass": (0.05, 0.5),  # (boom + bucket mass) over the machine's mass (0.17)
    "edge": (0.2, 2.5),  # the cutting edge ahead of the front axle at the push posture over the wheelbase (0.8)
    "tipping": (0.0, 1.0),  # rated load over the static tipping load at the push posture, m l1 / d (0.49)
}


def plausibility(m: MachineParams) -> list[str]:
    """Warnings for a machine whose values are each valid but together unlike a wheel loader (a wrong unit, a
    typo): each names the keys, the ratio they give and the range of `PLAUSIBLE`. An empty list for the reference
    machine and the 2–20 t family. The numbers are still computed; the commands pass these warnings on."""
    c, w, d, dr, b, p = m.chassis, m.wheel, m.driveline, m.drive, m.brake, m.pile
    weight = c.mass * G
    wheel_stall = d.diff_ratio * dr.stall_torque / 4.0
    ratios = {
        "traction": (4.0 * wheel_stall / w.dynamic_radius / weight,
                     "[drive] stall_torque × [driveline] diff_ratio / [wheel] dynamic_radius over the weight m g",
                     "the drive could not spin the wheels on a firm surface / would spin them on any",
                     ""),
        "brake": (b.torque_per_pressure * b.max_pressure / wheel_stall,
                  "[brake] torque_per_pressure × max_pressure over a wheel's stall drive torque",
                  "the brakes cannot hold a wheel against the drive (traction control has little to act with) / "
                  "the PID's gains in Pa would be far too strong for such brakes (retune: tcal tune-es)", ""),
        "speed": (dr.free_speed * w.dynamic_radius / d.diff_ratio,
                  "unloaded speed [drive] free_speed × [wheel] dynamic_radius / [driveline] diff_ratio",
                  "a push would never reach the pile at speed / the converter curve is far too long", " m/s"),
        "inertia": (w.inertia / (c.mass * w.dynamic_radius ** 2 / 4.0),
                    "[wheel] inertia over the wheel's share of the chassis m r_d²/4", "", ""),
        "relaxation": (w.relaxation_length / w.dynamic_radius, "[wheel] relaxation_length over dynamic_radius",
                       "", ""),
        "brake_lag": (b.time_constant, "[brake] time_constant", "", " s"),
        "cg": (c.cg_to_front / c.wheelbase, "[chassis] cg_to_front over the wheelbase cg_to_front + cg_to_rear",
               "", ""),
        "cg_height": (c.cg_height / c.wheelbase, "[chassis] cg_height over the wheelbase", "", ""),
        "payload": (c.rated_load / c.mass, "[chassis] rated_load over mass", "", ""),
    }
    ratios.update(_implement_ratios(m))
    if p.stiffness > 0.0:
        ratios["pile"] = (weight / p.stiffness, "pile indentation under a force of the machine's weight, "
                          "m g / [pile] stiffness", "", " m")
        ratios["pile_damping"] = (p.damping / (2.0 * math.sqrt(p.stiffness * c.mass)),
                                  "the pile contact's damping ratio [pile] damping / (2 √(stiffness × mass))", "", "")
    out = []
    for key, (value, what, why, unit) in ratios.items():
        lo, hi = PLAUSIBLE[key]
        if lo <= value <= hi:
            continue
        low_why, _, high_why = why.partition(" / ")
        reason = (low_why if value < lo else high_why) or "check the values and their units"
        scale = 1e-6 if unit == " MPa" else 1.0
        out.append(f"machine file: {what} is {value * scale:.3g}{unit}, outside the {lo * scale:g} … "
                   f"{hi * scale:g}{unit} of a wheel loader: {reason}")
    return out


#: the push posture's boom angle (rad): where the tipping load is taken (tcal.toolkit.synth.implement's)
_PUSH_BOOM_ANGLE = -0.576


def tipping_load(m: MachineParams) -> float:
    """Static tipping load (kg) at the push posture: the bucket mass that lifts the rear axle, from the front
    axle's moment balance m l1 = F_v d / g, d the cutting edge's distance ahead of the front axle
    (`implement.edge_ahead_of_axle`, docs/model.md item 10); inf if the edge is not ahead of the axle."""
    d = edge_ahead(m)
    return m.chassis.mass * m.chassis.cg_to_front / d if d > 0.0 else math.inf


def edge_ahead(m: MachineParams) -> float:
    """The cutting edge's distance (m) ahead of the front axle at the push posture (`implement.edge_ahead_of_axle`
    with [chassis] boom_pivot_x); ≤ 0 is no wheel loader (its bucket works ahead of the front axle)."""
    from .implement import edge_ahead_of_axle

    return float(edge_ahead_of_axle(m.implement, _PUSH_BOOM_ANGLE, -_PUSH_BOOM_ANGLE, m.chassis.boom_pivot_x))


def _implement_ratios(m: MachineParams) -> dict[str, tuple[float, str, str, str]]:
    """`plausibility`'s ratios of the [implement] against the chassis (value, what, low / high reason, unit).

    A 19 t chassis with the 3.6 t reference implement (what a machine file without [implement] gets) reads its
    pushing force through cylinders four times too small: every force, μ* and gain replay reports is wrong, and
    the reference force calibration matches its implement. The lift-cylinder pressure that carries the weight
    m g, m g / (lift_count π lift_bore² / 4), is 3.5 MPa on the reference and on every family machine (their
    bores ∝ s^1.5); the tipping load is the front-axle moment balance m l1 / d, d the cutting edge ahead of the
    front axle at the push posture (`tipping_load`; ISO 14397-1 rates a loader at half its tipping load)."""
    c, imp = m.chassis, m.implement
    other = "the [implement] is not this machine's (a machine file without [implement] takes the 3.6 t reference's)"
    out: dict[str, tuple[float, str, str, str]] = {}
    area = imp.lift_count * math.pi / 4.0 * imp.lift_bore ** 2
    if area > 0.0:
        out["lift_pressure"] = (c.mass * G / area, "the lift-cylinder pressure whose force equals the machine's "
                                "weight, m g / ([implement] lift_count × π lift_bore² / 4)", f"{other} / {other}",
                                " MPa")
    out["implement_mass"] = ((imp.boom_mass + imp.bucket_mass) / c.mass,
                             "[implement] boom_mass + bucket_mass over [chassis] mass", f"{other} / {other}", "")
    out["edge"] = (edge_ahead(m) / c.wheelbase, "the cutting edge's distance ahead of the front axle at the push "
                   "posture over the wheelbase ([chassis] boom_pivot_x plus the [implement] reach)",
                   "a loader's bucket works ahead of its front axle: check boom_pivot_x's sign (negative: the pivot "
                   "is behind the axle) and the [implement] lengths / the bucket reaches implausibly far ahead", "")
    tipping = tipping_load(m)
    if 0.0 < tipping < math.inf and c.rated_load > 0.0:
        out["tipping"] = (c.rated_load / tipping,
                          "[chassis] rated_load over the static tipping load at the push posture, mass × cg_to_front "
                          "/ the cutting edge's distance ahead of the front axle",
                          " / the rated load would tip the machine onto its bucket", "")
    return out


def _rated_load_if_unstated(m: MachineParams, chassis: Any) -> MachineParams:
    """A machine file whose [chassis] does not state `rated_load` gets half its own static tipping load at the push
    posture (ISO 14397-1's rated operating load; `tipping_load`), not the 3.6 t reference's 1200 kg: a 19 t file
    would otherwise read as overloaded at 3 t. Unchanged when the tipping load is undefined (the edge not ahead of
    the front axle: plausibility warns of that)."""
    if not isinstance(chassis, dict) or "rated_load" in chassis:
        return m  # stated, or no [chassis] at all: the reference's chassis, rated load included
    tip = tipping_load(m)
    if not (0.0 < tip < math.inf):
        return m
    return replace(m, chassis=replace(m.chassis, rated_load=0.5 * tip))


def machine_from_dict(data: dict[str, Any], *, source: str = "<machine>") -> MachineParams:
    """Build MachineParams from parsed TOML; unknown sections/keys and bad values are TcalErrors."""
    secs = _sections()
    kwargs: dict[str, Any] = {}
    try:
        name = data.get("name", "reference")
        if not isinstance(name, str):
            raise TcalError("'name' must be a string")
        for section, body in data.items():
            if section == "name":
                continue
            if section not in secs:
                owners = [s for s, cls in secs.items() if section in {f.name for f in fields(cls)}]
                if not isinstance(body, dict) and owners:  # a key written above its table
                    raise TcalError(f"top-level key {section!r}: it belongs in a table ("
                                    f"{' or '.join(f'[{s}] {section}' for s in owners)}), e.g. [{owners[0]}] then "
                                    f"{section} = …")
                raise TcalError(f"unknown {'section' if isinstance(body, dict) else 'top-level key'} "
                                f"{f'[{section}]' if isinstance(body, dict) else repr(section)} (known sections: "
                                f"{', '.join(secs)}; top-level: name)")
            if not isinstance(body, dict):
                raise TcalError(f"[{section}] must be a table")
            known = {f.name: f for f in fields(secs[section])}
            vals = {}
            for key, value in body.items():
                if key not in known:
                    raise TcalError(f"unknown key [{section}] {key} (known: {', '.join(known)})")
                vals[key] = _check_value(section, known[key], value)
            kwargs[section] = secs[section](**vals)
        m = MachineParams(**kwargs, name=name)
        validate(m)
        m = _rated_load_if_unstated(m, data.get("chassis"))
    except TcalError as exc:
        raise TcalError(str(exc), path=source) from None
    return m


def load_machine(path: str | os.PathLike[str] | None) -> MachineParams:
    """Load a machine TOML file; ``None`` gives the built-in reference machine. A file with no parameters
    (empty, or only comments) is a TcalError."""
    if path is None:
        return MachineParams()
    p = existing_file(path, missing="machine file not found")
    data = read_toml(p)
    if not data:  # 0 bytes, or only blanks and comments: never stand in for the reference machine silently
        raise TcalError("empty machine file (no parameters; leave out --machine for the reference machine)", path=p)
    return machine_from_dict(data, source=str(p))


def machine_to_toml(m: MachineParams) -> str:
    """Serialise every key (round-trips through `machine_from_dict`)."""
    lines = [f'name = "{m.name}"', ""]
    for section in _sections():
        sec = getattr(m, section)
        lines.append(f"[{section}]")
        for f in fields(sec):
            lines.append(f"{f.name} = {float(getattr(sec, f.name))!r}")
        lines.append("")
    return "\n".join(lines)
