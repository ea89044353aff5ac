"""Planar statics of the loader implement: cylinder pressures + angles ↔ pile force at the cutting edge.

Paper §6.3 / §8 propose estimating the pushing force from the boom and bucket cylinder pressures and
angles, as payload-weighing systems do. Geometry and frames: see `tcal.toolkit.implement_params`.

The pile (and payload) act on the bucket at the cutting edge P with a horizontal force −F_p (F_p > 0
pushes back against the machine's forward motion) and a vertical force −F_v (F_v > 0 downward, e.g.
payload weight; F_v < 0 is a ground reaction). Two static moment balances, neglecting inertia:

* bucket about its pin B:      a_t·F_t + M_g,k(B) + r_BP,z·F_p − r_BP,x·F_v = 0
* boom + bucket about pivot A: a_l·F_l + M_g(A)  + r_AP,z·F_p − r_AP,x·F_v = 0

(the tilt cylinder is internal to the second body), with a = moment arm (r × u) of each cylinder's
line of action and F = p_head·A_head − p_rod·A_rod (per cylinder, times the count). Solving the
2×2 system gives F_p and F_v linear in the two cylinder forces and the two weights:
F_p = c_l·F_l + c_t·F_t + c_mb·m_b + c_mk·m_k (`static_coefficients`).

The linkage kinematics, cylinder areas/forces and the inverse statics are the implement model in
tcal.toolkit.implement; synthetic implement channels (friction, lag, noise, trajectories) are made by
tcal.toolkit.synth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tcal.toolkit.implement import ArrayLike, cylinder_forces, moment_arms, posture
from tcal.toolkit.implement_params import ImplementParams
from tcal.toolkit.params import G


@dataclass(frozen=True)
class StaticCoefficients:
    """F_p = c_lift·F_l + c_tilt·F_t + c_boom_mass·m_b + c_bucket_mass·m_k (and d_* likewise for F_v)."""

    c_lift: np.ndarray  # 1
    c_tilt: np.ndarray  # 1
    c_boom_mass: np.ndarray  # N/kg
    c_bucket_mass: np.ndarray  # N/kg
    d_lift: np.ndarray
    d_tilt: np.ndarray
    d_boom_mass: np.ndarray
    d_bucket_mass: np.ndarray
    det: np.ndarray  # m², determinant of the 2×2 balance; near 0 = F_p and F_v not separable


def static_coefficients(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike) -> StaticCoefficients:
    """Coefficients of the two moment balances (module docstring) solved for (F_p, F_v) by Cramer's rule."""
    q = posture(p, boom_angle, bucket_angle)
    arm_l, arm_t = moment_arms(q)  # lift about A (origin), tilt about B
    rxa, rza = q.P
    rxb, rzb = q.P[0] - q.B[0], q.P[1] - q.B[1]
    # gravity moments per kg: about B (bucket) and about A (boom, bucket)
    gk_b = -(q.Gk[0] - q.B[0]) * G
    gk_a = -q.Gk[0] * G
    gb_a = -q.Gb[0] * G
    # [[rzb, -rxb], [rza, -rxa]] @ [Fp, Fv] = [b1, b2];  b1 = -arm_t Ft - gk_b mk,  b2 = -arm_l Fl - gb_a mb - gk_a mk
    det = -rzb * rxa + rxb * rza
    # Fp = (-rxa b1 + rxb b2)/det ; Fv = (rzb b2 - rza b1)/det
    return StaticCoefficients(
        c_lift=-rxb * arm_l / det, c_tilt=rxa * arm_t / det,
        c_boom_mass=-rxb * gb_a / det, c_bucket_mass=(rxa * gk_b - rxb * gk_a) / det,
        d_lift=-rzb * arm_l / det, d_tilt=rza * arm_t / det,
        d_boom_mass=-rzb * gb_a / det, d_bucket_mass=(rza * gk_b - rzb * gk_a) / det,
        det=np.asarray(det),
    )


def loads_from_forces(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike, lift_force: ArrayLike,
                      tilt_force: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Forward statics: cylinder forces (N) + angles → (F_p, F_v) at the cutting edge (N)."""
    k = static_coefficients(p, boom_angle, bucket_angle)
    fp = k.c_lift * lift_force + k.c_tilt * tilt_force + k.c_boom_mass * p.boom_mass + k.c_bucket_mass * p.bucket_mass
    fv = k.d_lift * lift_force + k.d_tilt * tilt_force + k.d_boom_mass * p.boom_mass + k.d_bucket_mass * p.bucket_mass
    return np.asarray(fp), np.asarray(fv)


def loads_from_pressures(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike, boom_head: ArrayLike,
                         boom_rod: ArrayLike, bucket_head: ArrayLike, bucket_rod: ArrayLike
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Forward statics from the four pressures (Pa) and the two angles (rad) → (F_p, F_v) in N."""
    fl, ft = cylinder_forces(p, boom_head, boom_rod, bucket_head, bucket_rod)
    return loads_from_forces(p, boom_angle, bucket_angle, fl, ft)
