"""Implement (boom / bucket linkage) geometry: the `[implement]` section of the machine TOML.

Planar model in the machine's side view: x forward, z up, origin at the boom pivot A (which sits
`pivot_height` above the ground). Angles (contract channels):

* ``boom_angle`` θ_b: angle of the line boom pivot A → bucket pin B above the horizontal (rad).
* ``bucket_angle`` θ_k: bucket rotation relative to the boom, as a rotary sensor at the bucket pin
  reads it (rad). The bucket's absolute orientation is φ = θ_b + θ_k; at φ = 0 the bucket's body
  frame is aligned with the machine frame (floor level).

Points fixed in the boom are given as (along, offset) in the boom frame (along A→B, offset
perpendicular, positive up at θ_b = 0); points fixed in the bucket as (x, z) from the pin in the
bucket frame. The lift cylinder runs from a frame point C to a boom point D, the tilt cylinder from a
boom point E to a bucket point F (a direct-acting tilt cylinder; a Z-bar bell crank is not modelled).
Defaults: the reference machine, a compact ~3.6 t loader (boom 2.2 m; lift Ø80/45 mm ×2,
tilt Ø90/50 mm ×1); at the push posture θ_b ≈ −0.576 rad, φ = 0 the cutting edge is 0.5 m above the
ground (= pile.force_height).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from .errors import TcalError


@dataclass(frozen=True)
class ImplementParams:
    """Planar linkage of the loader's implement (m, kg; see module docstring for frames)."""

    pivot_height: float = 1.9  # m, boom pivot A above ground
    boom_length: float = 2.2  # m, boom pivot A to bucket pin B
    lift_frame_x: float = -0.10  # m, lift cylinder frame end C, from A (machine frame)
    lift_frame_z: float = -0.90  # m
    lift_boom_along: float = 0.90  # m, lift cylinder boom end D (boom frame)
    lift_boom_offset: float = -0.15  # m
    tilt_boom_along: float = 1.20  # m, tilt cylinder boom end E (boom frame)
    tilt_boom_offset: float = -0.35  # m
    tilt_bucket_x: float = 0.0  # m, tilt cylinder bucket end F, from B (bucket frame)
    tilt_bucket_z: float = -0.30  # m
    edge_x: float = 0.65  # m, cutting edge P (where the pile force acts), from B (bucket frame)
    edge_z: float = -0.20  # m
    lift_bore: float = 0.080  # m, lift cylinder bore diameter
    lift_rod: float = 0.045  # m, lift cylinder rod diameter
    lift_count: float = 2.0  # lift cylinders acting in parallel
    tilt_bore: float = 0.090  # m
    tilt_rod: float = 0.050  # m
    tilt_count: float = 1.0  # tilt cylinders acting in parallel
    boom_mass: float = 350.0  # kg
    boom_cg_along: float = 1.0  # m, boom CG (boom frame)
    boom_cg_offset: float = 0.0  # m
    bucket_mass: float = 250.0  # kg, empty bucket
    bucket_cg_x: float = 0.30  # m, bucket CG from B (bucket frame)
    bucket_cg_z: float = 0.05  # m

    def validate(self) -> None:
        """Raise TcalError naming ``[implement] key`` for a non-physical value."""
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise TcalError(f"[implement] {f.name} must be a finite number, got {v!r}")
        for key in ("pivot_height", "boom_length", "lift_bore", "lift_rod", "tilt_bore", "tilt_rod"):
            if getattr(self, key) <= 0:
                raise TcalError(f"[implement] {key} must be > 0, got {getattr(self, key)}")
        for key in ("lift_count", "tilt_count"):
            v = getattr(self, key)
            if v < 1 or v != int(v):
                raise TcalError(f"[implement] {key} must be a whole number >= 1, got {v}")
        for key in ("boom_mass", "bucket_mass"):
            if getattr(self, key) < 0:
                raise TcalError(f"[implement] {key} must be >= 0, got {getattr(self, key)}")
        if self.lift_rod >= self.lift_bore:
            raise TcalError(f"[implement] lift_rod ({self.lift_rod}) must be smaller than lift_bore ({self.lift_bore})")
        if self.tilt_rod >= self.tilt_bore:
            raise TcalError(f"[implement] tilt_rod ({self.tilt_rod}) must be smaller than tilt_bore ({self.tilt_bore})")
        if math.hypot(self.edge_x, self.edge_z) < 0.05:
            raise TcalError("[implement] edge_x/edge_z: cutting edge must be >= 0.05 m from the bucket pin")
        if math.hypot(self.tilt_bucket_x, self.tilt_bucket_z) < 0.02:
            raise TcalError("[implement] tilt_bucket_x/tilt_bucket_z: tilt cylinder end must not sit on the pin")
        if math.hypot(self.lift_boom_along, self.lift_boom_offset) < 0.02:
            raise TcalError("[implement] lift_boom_along/lift_boom_offset: lift cylinder end must not sit on the pivot")


#: ImplementParams fields that are lengths (m): scaled ∝ s by `scaled_implement`
_LENGTHS = ("pivot_height", "boom_length", "lift_frame_x", "lift_frame_z", "lift_boom_along", "lift_boom_offset",
            "tilt_boom_along", "tilt_boom_offset", "tilt_bucket_x", "tilt_bucket_z", "edge_x", "edge_z",
            "boom_cg_along", "boom_cg_offset", "bucket_cg_x", "bucket_cg_z")
_BORES = ("lift_bore", "lift_rod", "tilt_bore", "tilt_rod")  # scaled ∝ s^1.5
_MASSES = ("boom_mass", "bucket_mass")  # scaled ∝ s³


def scaled_implement(base: ImplementParams, s: float) -> ImplementParams:
    """`base`'s implement on a machine of length scale `s` = (m / m_base)^⅓ (the ES family's geometric similarity).

    Linkage lengths and CG positions ∝ s (so every angle, the push posture and the edge height relative to the
    machine stay the base's); boom and bucket masses ∝ s³ (∝ the machine's mass); cylinder bores and rods
    ∝ s^1.5, so the piston areas grow ∝ s³ like the forces they carry (a pile force ∝ m g through lever ratios
    that similarity keeps, the implement's own weight ∝ s³): the working pressure for a given force per weight
    stays the base's. Pure geometric similarity (bores ∝ s) would raise the pressures ∝ s instead; loaders from
    2 to 20 t run their hydraulics at similar system pressures (≈ 20–25 MPa), and only with the same pressures
    do the pressure transducers' noise and range stay the same share of the force. Cylinder counts are kept.
    `s` = 1 returns `base` unchanged (every value × 1.0).
    """
    from dataclasses import replace

    if not (math.isfinite(s) and s > 0):
        raise TcalError(f"implement scale must be a finite number > 0, got {s!r}")
    values = {k: getattr(base, k) * s for k in _LENGTHS}
    values |= {k: getattr(base, k) * s ** 1.5 for k in _BORES}
    values |= {k: getattr(base, k) * s ** 3 for k in _MASSES}
    return replace(base, **values)
