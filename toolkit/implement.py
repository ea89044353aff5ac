"""The loader implement's model: linkage kinematics, cylinder areas/forces/lengths and the inverse statics.

Geometry and frames: see `tcal.toolkit.implement_params`. The forward statics (pressures → pile force, used by
the force estimator) are in tcal.estimators.linkage; the inverse statics here (loads → cylinder forces →
pressures) serve the synthetic logs (tcal.toolkit.synth).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .implement_params import ImplementParams
from .params import G

ArrayLike = np.ndarray | float


def _rot(x: ArrayLike, z: ArrayLike, angle: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(angle), np.sin(angle)
    return x * c - z * s, x * s + z * c


def cross_z(ax: ArrayLike, az: ArrayLike, bx: ArrayLike, bz: ArrayLike) -> np.ndarray:
    """z-component of the planar cross product a × b (positive = counter-clockwise, x fwd / z up)."""
    return np.asarray(ax * bz - az * bx)


@dataclass(frozen=True)
class Posture:
    """Linkage points (m, machine frame, origin at the boom pivot A) for arrays of angles."""

    B: tuple[np.ndarray, np.ndarray]  # bucket pin
    C: tuple[np.ndarray, np.ndarray]  # lift cylinder, frame end
    D: tuple[np.ndarray, np.ndarray]  # lift cylinder, boom end
    E: tuple[np.ndarray, np.ndarray]  # tilt cylinder, boom end
    F: tuple[np.ndarray, np.ndarray]  # tilt cylinder, bucket end
    P: tuple[np.ndarray, np.ndarray]  # cutting edge (pile force point)
    Gb: tuple[np.ndarray, np.ndarray]  # boom CG
    Gk: tuple[np.ndarray, np.ndarray]  # bucket CG


def posture(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike) -> Posture:
    """Forward kinematics of the linkage for boom angle θ_b and bucket-to-boom angle θ_k (rad)."""
    tb = np.asarray(boom_angle, dtype=float)
    phi = tb + np.asarray(bucket_angle, dtype=float)
    bx, bz = _rot(p.boom_length, 0.0, tb)

    def on_boom(a: float, o: float) -> tuple[np.ndarray, np.ndarray]:
        return _rot(a, o, tb)

    def on_bucket(x: float, z: float) -> tuple[np.ndarray, np.ndarray]:
        rx, rz = _rot(x, z, phi)
        return bx + rx, bz + rz

    zero = np.zeros_like(tb)
    return Posture(
        B=(bx, bz), C=(zero + p.lift_frame_x, zero + p.lift_frame_z),
        D=on_boom(p.lift_boom_along, p.lift_boom_offset), E=on_boom(p.tilt_boom_along, p.tilt_boom_offset),
        F=on_bucket(p.tilt_bucket_x, p.tilt_bucket_z), P=on_bucket(p.edge_x, p.edge_z),
        Gb=on_boom(p.boom_cg_along, p.boom_cg_offset), Gk=on_bucket(p.bucket_cg_x, p.bucket_cg_z),
    )


def edge_height(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike) -> np.ndarray:
    """Height of the cutting edge above the ground (m): compare with pile.force_height."""
    return p.pivot_height + posture(p, boom_angle, bucket_angle).P[1]


def edge_ahead_of_axle(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike,
                       pivot_x: float) -> np.ndarray:
    """Horizontal distance (m) of the cutting edge ahead of the front axle: the lever of F_v in the axle loads
    (`tcal.toolkit.vehicle.implement_axle_loads`); `pivot_x` is the boom pivot's position ahead of the axle."""
    return pivot_x + posture(p, boom_angle, bucket_angle).P[0]


def cylinder_areas(bore: float, rod: float, count: float = 1.0) -> tuple[float, float]:
    """Head-side and rod-side (annulus) areas (m²) of `count` equal cylinders in parallel."""
    a_head = np.pi / 4.0 * bore**2
    return count * a_head, count * (a_head - np.pi / 4.0 * rod**2)


def cylinder_force(p_head: ArrayLike, p_rod: ArrayLike, bore: float, rod: float, count: float = 1.0) -> np.ndarray:
    """Net extending force F = p_head·A_head − p_rod·A_rod (N) of `count` cylinders."""
    ah, ar = cylinder_areas(bore, rod, count)
    return np.asarray(p_head, dtype=float) * ah - np.asarray(p_rod, dtype=float) * ar


def cylinder_forces(p: ImplementParams, boom_head: ArrayLike, boom_rod: ArrayLike, bucket_head: ArrayLike,
                    bucket_rod: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(F_lift, F_tilt) in N from the four pressures (Pa); boom ≡ lift cylinders, bucket ≡ tilt cylinders."""
    return (cylinder_force(boom_head, boom_rod, p.lift_bore, p.lift_rod, p.lift_count),
            cylinder_force(bucket_head, bucket_rod, p.tilt_bore, p.tilt_rod, p.tilt_count))


def cylinder_lengths(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Pin-to-pin lengths (m) of the lift (C–D) and tilt (E–F) cylinders."""
    q = posture(p, boom_angle, bucket_angle)
    return (np.hypot(q.D[0] - q.C[0], q.D[1] - q.C[1]), np.hypot(q.F[0] - q.E[0], q.F[1] - q.E[1]))


def moment_arms(q: Posture) -> tuple[np.ndarray, np.ndarray]:
    """Moment arms (m, r × unit line of action) of the lift cylinder about A and the tilt cylinder about B."""
    lux, luz = q.D[0] - q.C[0], q.D[1] - q.C[1]
    ln = np.hypot(lux, luz)
    tux, tuz = q.F[0] - q.E[0], q.F[1] - q.E[1]
    tn = np.hypot(tux, tuz)
    return (cross_z(q.D[0], q.D[1], lux / ln, luz / ln),
            cross_z(q.F[0] - q.B[0], q.F[1] - q.B[1], tux / tn, tuz / tn))


def forces_for_loads(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike, push_force: ArrayLike,
                     vertical_load: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Inverse statics: (F_p, F_v) + angles → (F_lift, F_tilt) in N that hold the implement still."""
    q = posture(p, boom_angle, bucket_angle)
    arm_l, arm_t = moment_arms(q)
    fp, fv = np.asarray(push_force, dtype=float), np.asarray(vertical_load, dtype=float)
    m_b = -(q.Gk[0] - q.B[0]) * G * p.bucket_mass + (q.P[1] - q.B[1]) * fp - (q.P[0] - q.B[0]) * fv
    m_a = -q.Gb[0] * G * p.boom_mass - q.Gk[0] * G * p.bucket_mass + q.P[1] * fp - q.P[0] * fv
    return -m_a / arm_l, -m_b / arm_t


def pressures_for_force(force: ArrayLike, bore: float, rod: float, count: float = 1.0,
                        back_pressure: float = 1.0e6) -> tuple[np.ndarray, np.ndarray]:
    """(p_head, p_rod) in Pa giving net extending `force` (N); the lower of the two sits at `back_pressure`."""
    f = np.asarray(force, dtype=float)
    ah, ar = cylinder_areas(bore, rod, count)
    head_side = f >= back_pressure * (ah - ar)  # force the head side must carry above the back pressure
    head = np.where(head_side, (f + back_pressure * ar) / ah, back_pressure)
    rodp = np.where(head_side, back_pressure, (back_pressure * ah - f) / ar)
    return head, rodp


def first_order_lag(time: np.ndarray, x: np.ndarray, tau: float) -> np.ndarray:
    """Sensor lag τ·ẏ + y = x, exact for piecewise-constant input, starting at y = x[0]."""
    if tau <= 0:
        return np.asarray(x, dtype=float).copy()
    y = np.empty_like(x, dtype=float)
    y[0] = x[0]
    a = np.exp(-np.diff(time) / tau)
    for k in range(1, len(x)):
        y[k] = a[k - 1] * y[k - 1] + (1.0 - a[k - 1]) * x[k]
    return y
