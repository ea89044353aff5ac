"""Tractive force, slip and wheel loads measured from a log (the inputs of replay's surface identification).

ΣF_x is estimated two ways and fused:
- chassis side (the contract's definition, eq. 1): ΣF_x = m a_x + F_roll + F_p, with F_p from the cylinder
  pressures (tcal.estimators.force) — unbiased when the force calibration is, but the Kalman estimate of F_p
  cannot follow the step of c_p·v (≈ 10 kN) at pile contact and smears it over ±0.2 s;
- wheel side (eq. 2 summed over the wheels, eqs. 6–9 summed over the axles: Σ T_drive = R_diff T_E):
  ΣF_x = (R_diff T_E − I_w Σ ω̇_i − Σ T_B,i) / r_d — independent of F_p and immediate, but it inherits any bias
  of the drive-torque signal, and is unknown while a braked wheel is held (T_B is then not k_b·p).
They are fused complementarily: ΣF_x = wheel + LPF(chassis − wheel), zero-phase (offline), 0.5 Hz crossover:
the level comes from the chassis side, the fast part from the wheels. Where the wheel side is invalid, the
chassis side is used alone.

Normal loads are eqs. 3–4 per wheel plus the implement's vertical force F_v at the cutting edge
(`tcal.toolkit.vehicle.implement_axle_loads`), when the caller passes it: F_v comes from the same linkage
statics as F_p (`implement_vertical_load`), so a payload or a bucket lifted into the pile raises ΣF_z to
m g + F_v and moves load to the front axle instead of reading as a higher μ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tcal.toolkit import vehicle as v
from tcal.toolkit.filters import zero_phase_lowpass
from tcal.toolkit.params import G, MachineParams

FUSION_CROSSOVER_HZ = 0.5
VERTICAL_LOAD_CUTOFF_HZ = 2.0  # zero-phase low-pass of the static F_v (pressure noise through the statics)
HELD_WHEEL_SPEED = 0.05  # rad/s: below this with brake pressure applied, the brake torque is unknown
SLIP_V_FLOOR = 0.02  # m/s, the same floor of eq. 13 as the simulator (tcal.toolkit.simulate.SimConfig)


@dataclass
class TractionMeasurement:
    """Per-sample measured quantities on the log's time base (SI)."""

    time: np.ndarray
    kappa: np.ndarray  # (n, 4) relaxation slip of eq. 13 from measured ω and v
    kappa_algebraic: np.ndarray  # (n, 4) eq. 12 with a 0.1 m/s guard
    fz: np.ndarray  # (n, 4) eqs. 3–4
    fx_total: np.ndarray  # fused ΣF_x
    fx_chassis: np.ndarray
    fx_wheel: np.ndarray
    wheel_valid: np.ndarray  # bool (n,)
    accel: np.ndarray

    @property
    def kappa_mean(self) -> np.ndarray:
        """Load-weighted mean slip (n,): the slip that ΣF_x/ΣF_z belongs to on a uniform surface."""
        return (self.kappa * self.fz).sum(axis=1) / self.fz.sum(axis=1)

    @property
    def mu(self) -> np.ndarray:
        """ΣF_x / ΣF_z (n,)."""
        return self.fx_total / self.fz.sum(axis=1)


def relaxation_slip(time: np.ndarray, omega: np.ndarray, v_x: np.ndarray, r_d: float, relax_len: float,
                    v_floor: float = SLIP_V_FLOOR, kappa0: np.ndarray | float = 0.0) -> np.ndarray:
    """Eq. 13 integrated along measured wheel speeds (n, 4) and vehicle speed (n,), same scheme as the simulator.

    The implicit step (`vehicle.slip_step`) is the linear recursion κ_i = a_i κ_{i−1} + a_i c_i with
    a_i = 1 / (1 + dt |v|_floor / B) and c_i = dt (r_d ω_i − v_i) / B, solved in closed form block by block:
    κ_i = P_i (κ_s + Σ_{j≤i} a_j c_j / P_j) with P_i = Π a_j from the block start s. A block ends before P
    would fall below e^−RELAX_LOG_SPAN (for the smallest a over the wheels, so for every wheel), far from
    underflow; the result equals the step-by-step loop to rounding (tests/estimators/test_relaxation_slip.py)."""
    omega = np.asarray(omega, dtype=float)
    n = len(time)
    out = np.empty((n, omega.shape[1]))
    out[0] = np.broadcast_to(np.asarray(kappa0, dtype=float), (omega.shape[1],))
    dt = np.diff(np.asarray(time, dtype=float))[:, None]
    vx = np.asarray(v_x, dtype=float)[1:, None]
    a = 1.0 / (1.0 + dt * v.slip_speed(vx, v_floor) / relax_len)
    b = a * dt * (r_d * omega[1:] - vx) / relax_len
    drop = -np.cumsum(np.log(a.min(axis=1)))  # non-decreasing: how far the smallest P has fallen (log)
    lo = 0
    while lo < n - 1:
        start = drop[lo - 1] if lo else 0.0
        hi = max(lo + 1, int(np.searchsorted(drop, start + RELAX_LOG_SPAN, side="right")))
        p = np.exp(np.cumsum(np.log(a[lo:hi]), axis=0))
        out[lo + 1:hi + 1] = p * (out[lo] + np.cumsum(b[lo:hi] / p, axis=0))
        lo = hi
    return out


RELAX_LOG_SPAN = 500.0  # a closed-form block of relaxation_slip spans P from 1 down to e^−500 at most


def implement_vertical_load(time: np.ndarray, signals, machine: MachineParams) -> tuple[np.ndarray, np.ndarray]:
    """(F_v (n,) N, lever d (n,) m): the vertical force at the cutting edge from the cylinder pressures and
    angles (linkage statics, low-passed at VERTICAL_LOAD_CUTOFF_HZ, zero phase) and the edge's distance ahead of
    the front axle (`chassis.boom_pivot_x` + the linkage's forward kinematics)."""
    from tcal.toolkit.implement import edge_ahead_of_axle

    from .linkage import loads_from_pressures

    col = {c: np.asarray(signals[c], dtype=float) for c in ("boom_angle", "bucket_angle", "boom_head_pressure",
                                                            "boom_rod_pressure", "bucket_head_pressure",
                                                            "bucket_rod_pressure")}
    imp = machine.implement
    _, fv = loads_from_pressures(imp, col["boom_angle"], col["bucket_angle"], col["boom_head_pressure"],
                                 col["boom_rod_pressure"], col["bucket_head_pressure"], col["bucket_rod_pressure"])
    fs = 1.0 / float(np.median(np.diff(np.asarray(time, dtype=float))))
    fv = zero_phase_lowpass(np.asarray(fv, dtype=float), fs, VERTICAL_LOAD_CUTOFF_HZ)
    lever = edge_ahead_of_axle(imp, col["boom_angle"], col["bucket_angle"], machine.chassis.boom_pivot_x)
    return fv, zero_phase_lowpass(np.asarray(lever, dtype=float), fs, VERTICAL_LOAD_CUTOFF_HZ)


def normal_loads(machine: MachineParams, accel: np.ndarray, push_force: np.ndarray,
                 vertical_force: np.ndarray | None = None, edge_ahead: np.ndarray | float = 0.0) -> np.ndarray:
    """Per-wheel normal loads (n, 4): eqs. 3–4 plus the implement's F_v (`implement_axle_loads`)."""
    ch = machine.chassis
    fzf, fzr = v.wheel_loads(ch.mass, G, ch.cg_to_front, ch.cg_to_rear, ch.cg_height, machine.pile.force_height,
                             accel, push_force)
    if vertical_force is not None:
        df, dr = v.implement_axle_loads(np.asarray(vertical_force, dtype=float), edge_ahead, ch.cg_to_front,
                                        ch.cg_to_rear)
        fzf, fzr = fzf + df, fzr + dr
    return np.stack([fzf, fzf, fzr, fzr], axis=1)


def measure_traction(time: np.ndarray, omega: np.ndarray, v_x: np.ndarray, drive_torque: np.ndarray,
                     push_force: np.ndarray, machine: MachineParams, *, accel: np.ndarray | None = None,
                     brake_pressure: np.ndarray | None = None, vertical_force: np.ndarray | None = None,
                     edge_ahead: np.ndarray | float = 0.0) -> TractionMeasurement:
    """Slip, wheel loads and fused ΣF_x from measured signals on a uniform time base.

    omega (n, 4) rad/s; v_x (n,) m/s; drive_torque (n,) N·m (T_E); push_force (n,) N; accel (n,) m/s² (from
    v_x when None); brake_pressure (n, 4) Pa at the calipers (None = no braking); vertical_force (n,) N, F_v
    at the cutting edge, `edge_ahead` m ahead of the front axle (None = eqs. 3–4 alone, ΣF_z = m g).
    """
    t = np.asarray(time, dtype=float)
    dt = float(np.median(np.diff(t)))
    ch, wh, dl = machine.chassis, machine.wheel, machine.driveline
    a = np.gradient(v_x, t) if accel is None else np.asarray(accel, dtype=float)
    f_roll = v.rolling_resistance(ch.rolling_resistance, ch.mass, G, v_x, 0.01)
    fx_chassis = ch.mass * a + f_roll + push_force
    wdot = np.gradient(omega, t, axis=0)
    t_brake = np.zeros_like(omega)
    valid = np.ones(len(t), dtype=bool)
    if brake_pressure is not None:
        bp = np.nan_to_num(np.asarray(brake_pressure, dtype=float))
        t_brake = machine.brake.torque_per_pressure * bp * np.sign(omega)
        held = (np.abs(omega) < HELD_WHEEL_SPEED) & (bp > 1e4)
        valid = ~held.any(axis=1)
    fx_wheel = (dl.diff_ratio * drive_torque - wh.inertia * wdot.sum(axis=1) - t_brake.sum(axis=1)) / wh.dynamic_radius
    wheel_side = np.where(valid, fx_wheel, fx_chassis)
    fused = wheel_side + zero_phase_lowpass(fx_chassis - wheel_side, 1.0 / dt, FUSION_CROSSOVER_HZ)
    fz = normal_loads(machine, a, push_force, vertical_force, edge_ahead)
    kap = relaxation_slip(t, omega, v_x, wh.dynamic_radius, wh.relaxation_length)
    kap_alg = v.slip_algebraic(omega, v_x[:, None], wh.dynamic_radius, 0.1)
    return TractionMeasurement(time=t, kappa=kap, kappa_algebraic=kap_alg, fz=fz, fx_total=fused,
                               fx_chassis=fx_chassis, fx_wheel=fx_wheel, wheel_valid=valid, accel=a)
