"""Longitudinal wheel slip from wheel and vehicle speed (paper eq. 12), with a low-speed guard.

Eq. 12, κ = (r_d·ω − v_x) / v_x, is undefined at standstill and varies wildly at the low speeds
where a wheel loader pushes (paper §4). `wheel_slip` (= tcal.toolkit.vehicle.slip_algebraic)
therefore divides by max(|v_x|, v_min): for
v_x ≥ v_min it is exactly eq. 12; for |v_x| < v_min it is the slip velocity r_d·ω − v_x divided by
v_min, so it stays finite and continuous through standstill. (Dividing by |v_x| keeps the sign of
the slip velocity: in reverse, a spinning wheel gives κ < 0.) Eq. 13's relaxation is the simulator's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from tcal.toolkit.errors import TcalError
from tcal.toolkit.vehicle import WHEELS, slip_algebraic

if TYPE_CHECKING:
    import pandas as pd

def wheel_slip(wheel_speed: np.ndarray | float, vehicle_speed: np.ndarray | float, r_d: float,
               v_min: float = 0.1) -> np.ndarray:
    """κ = (r_d·ω − v_x) / max(|v_x|, v_min) (eq. 12 with a low-speed guard); vectorised, broadcasts.

    wheel_speed ω in rad/s, vehicle_speed v_x in m/s, dynamic radius r_d in m, v_min in m/s (> 0).
    κ > 0 when the wheel spins faster than the ground passes (driving slip).
    """
    if not r_d > 0:
        raise TcalError(f"dynamic radius r_d must be > 0, got {r_d}")
    if not v_min > 0:
        raise TcalError(f"v_min must be > 0, got {v_min}")
    return slip_algebraic(np.asarray(wheel_speed, dtype=float), np.asarray(vehicle_speed, dtype=float), r_d, v_min)


@dataclass
class SlipEstimate:
    """Per-wheel slip κ (dimensionless) on the log's time base (s)."""

    time: np.ndarray
    kappa: dict[str, np.ndarray]  # "fl", "fr", "rl", "rr" → κ (only wheels present in the log)
    vehicle_speed: np.ndarray  # m/s

    def mean(self) -> np.ndarray:
        """Mean κ over the wheels present."""
        return np.mean(np.vstack(list(self.kappa.values())), axis=0)


def estimate_slip(signals: pd.DataFrame, r_d: float, v_min: float = 0.1, *, source: str = "<signals>") -> SlipEstimate:
    """`wheel_slip` for every wheel_speed_* channel of a signals table (needs time, vehicle_speed)."""
    for c in ("time", "vehicle_speed"):
        if c not in signals.columns:
            raise TcalError(f"missing channel {c} needed for the slip estimate", path=source)
    present = [w for w in WHEELS if f"wheel_speed_{w}" in signals.columns]
    if not present:
        raise TcalError("no wheel_speed_fl/fr/rl/rr channel for the slip estimate", path=source)
    v = signals["vehicle_speed"].to_numpy(dtype=float)
    kappa = {w: wheel_slip(signals[f"wheel_speed_{w}"].to_numpy(dtype=float), v, r_d, v_min) for w in present}
    return SlipEstimate(time=signals["time"].to_numpy(dtype=float), kappa=kappa, vehicle_speed=v)
