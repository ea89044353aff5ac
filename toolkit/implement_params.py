"""Implement (boom / bucket linkage) geometry: the `[implement]` section of the machine TOML.

Placeholder until the linkage model lands; every field must be a float with a default.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ImplementParams:
    """Planar linkage of the loader's implement (m, rad, m²)."""

    boom_length: float = 2.2  # m, boom pivot to bucket pin
