"""Fixed-step simulator of the wheel loader with PID traction control and extremum seeking.

Integrator: semi-implicit (symplectic) Euler at dt = 1 ms by default — wheel speeds first (with the brake as a
friction element that can stop a wheel exactly within a step), then chassis speed/position, shaft twist, and
eq. 13's slip implicitly in its decay term. The longitudinal acceleration of eqs. 3–4 is solved exactly each
step (the a_x ↔ F_z loop is linear), so there is no algebraic-loop lag. The controller (PID + ES) samples at
its own period (10 ms by default) with zero-order hold. Deterministic: no randomness inside.

All scenarios of a batch are integrated in one compiled loop (numba, parallel over scenarios); the leading
dimension of every input/output array is the scenario.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import vehicle as _v
from .control import WHEEL_FREQ_FACTORS, ESParams, PIDParams
from .errors import TcalError
from .params import G, MachineParams
from .simulate_layout import *  # noqa: F403,E402
from .simulate_layout import NCTL, NPAR, NREC, REC, REC_NAMES  # noqa: E402,F401
from .tire import MagicFormula


@dataclass(frozen=True)
class SimConfig:
    """Numerical settings. `v_floor`: eq. 13's low-speed floor (m/s); `v_stick`: rolling-resistance sign band."""

    dt: float = 1.0e-3
    record_dt: float = 0.01
    v_floor: float = 0.02
    v_stick: float = 0.01

    def __post_init__(self) -> None:
        if not 0 < self.dt <= 0.005:
            raise TcalError(f"simulation step dt must be in (0, 5 ms], got {self.dt}")
        if self.record_dt < self.dt:
            raise TcalError("record_dt must be >= dt")


@dataclass
class SimInputs:
    """Per-scenario inputs of one batch (leading dimension S).

    surfaces: (S, 4, 4) Magic Formula B, C, D, E per wheel. v0: (S,) initial speed (m/s).
    pile_x: (S,) position (m) where pile contact starts (inf = no pile).
    torque: (S, n) drive torque T_E (N·m) per step when `torque_mode` is TORQUE_SERIES, else None.
    foot: (S, n) foot-valve pressure (Pa) per step, or None (0).
    omega0: (S, 4) initial wheel speeds (rad/s) or None (rolling at v0).
    """

    surfaces: np.ndarray
    v0: np.ndarray
    pile_x: np.ndarray
    torque: np.ndarray | None = None
    foot: np.ndarray | None = None
    omega0: np.ndarray | None = None
    kappa0: np.ndarray | None = None


@dataclass
class SimResult:
    """Recorded time series: `time` (n,), `rec` (S, n, NREC) in SI units; columns named by REC_NAMES."""

    time: np.ndarray
    rec: np.ndarray
    dt: float
    integrator: str = "semi-implicit Euler"
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        """Channel `name` as (S, n)."""
        return self.rec[:, :, REC[name]]

    def wheels(self, prefix: str) -> np.ndarray:
        """(S, n, 4) of a per-wheel channel, e.g. ``"kappa"``."""
        return self.rec[:, :, [REC[f"{prefix}_{w}"] for w in _v.WHEELS]]

    def total_fx(self) -> np.ndarray:
        """ΣF_x (eq. 14), (S, n)."""
        return self.wheels("fx").sum(axis=2)

    def window_mean(self, values: np.ndarray, t0: float, t1: float) -> np.ndarray:
        """Mean of (S, n) values over t0 ≤ t ≤ t1."""
        sel = (self.time >= t0 - 1e-9) & (self.time <= t1 + 1e-9)
        return values[:, sel].mean(axis=1)


def machine_vector(m: MachineParams) -> np.ndarray:
    """Pack MachineParams into the simulator's parameter vector (pile position and v0 are set per scenario)."""
    p = np.zeros(NPAR)
    p[P_M], p[P_L1], p[P_L2], p[P_H], p[P_FRR] = (m.chassis.mass, m.chassis.cg_to_front, m.chassis.cg_to_rear,
                                                  m.chassis.cg_height, m.chassis.rolling_resistance)
    p[P_R], p[P_IW], p[P_BRELAX] = m.wheel.dynamic_radius, m.wheel.inertia, m.wheel.relaxation_length
    p[P_RDIFF], p[P_KDS], p[P_CDS] = m.driveline.diff_ratio, m.driveline.shaft_stiffness, m.driveline.shaft_damping
    p[P_TSTALL], p[P_WFREE] = m.drive.stall_torque, m.drive.free_speed
    p[P_KB], p[P_TAUB], p[P_PMAX] = m.brake.torque_per_pressure, m.brake.time_constant, m.brake.max_pressure
    p[P_KP], p[P_CP], p[P_HP] = m.pile.stiffness, m.pile.damping, m.pile.force_height
    return p


def controller_vector(tc_on: bool, setpoint: float, pid: PIDParams, es: ESParams) -> np.ndarray:
    """Pack controller settings into the simulator's controller vector."""
    c = np.zeros(NCTL)
    c[C_TCMODE] = TC_ON if tc_on else TC_OFF
    c[C_K0] = setpoint
    c[C_KP], c[C_KI], c[C_KD], c[C_TAUD], c[C_TAUT], c[C_B], c[C_DTC] = (
        pid.kp, pid.ki, pid.kd, pid.d_filter_tau, pid.tracking_tau, pid.setpoint_weight, pid.dt)
    c[C_ESMODE] = es.mode_code if tc_on else 0
    c[C_A], c[C_W], c[C_HPF], c[C_GAIN], c[C_LPF], c[C_PHASE] = (
        es.amplitude, 2 * np.pi * es.frequency, es.hpf, es.gain, es.lpf, es.phase)
    c[C_LO], c[C_HI], c[C_PERWHEEL], c[C_BTHR] = es.lower, es.upper, float(es.per_wheel), es.brake_threshold
    c[C_HOLD] = es.hold_after_contact
    c[C_TRACK] = es.tracking_tolerance
    return c


def surfaces_array(surfaces: list[MagicFormula] | MagicFormula) -> np.ndarray:
    """(4, 4) array of B, C, D, E per wheel from one surface (all wheels) or four."""
    if isinstance(surfaces, MagicFormula):
        surfaces = [surfaces] * 4
    if len(surfaces) != 4:
        raise TcalError("give one surface or one per wheel (fl, fr, rl, rr)")
    return np.array([[s.B, s.C, s.D, s.E] for s in surfaces], dtype=float)


# --------------------------------------------------------------------------------------------------------
# The compiled step loop
# --------------------------------------------------------------------------------------------------------
def _kernel():
    from ._kernel import kernel

    return kernel


def run_batch(machines: np.ndarray, controllers: np.ndarray, inputs: SimInputs, duration: float,
              config: SimConfig | None = None) -> SimResult:
    """Integrate a batch: machines (S, NPAR), controllers (S, NCTL), inputs with leading dimension S."""
    config = config or SimConfig()
    machines = np.ascontiguousarray(machines, dtype=float)
    controllers = np.ascontiguousarray(controllers, dtype=float)
    S = machines.shape[0]
    if controllers.shape[0] != S:
        raise TcalError("machines and controllers must have the same batch size")
    n_steps = int(round(duration / config.dt))
    rec_every = max(1, int(round(config.record_dt / config.dt)))
    n_rec = n_steps // rec_every
    P = machines.copy()
    P[:, P_XPILE] = np.broadcast_to(inputs.pile_x, (S,))
    P[:, P_V0] = np.broadcast_to(inputs.v0, (S,))
    surf = np.ascontiguousarray(np.broadcast_to(inputs.surfaces, (S, 4, 4)), dtype=float)
    omega0 = (np.broadcast_to(inputs.omega0, (S, 4)) if inputs.omega0 is not None
              else np.repeat((P[:, P_V0] / P[:, P_R])[:, None], 4, axis=1))
    kappa0 = (np.broadcast_to(inputs.kappa0, (S, 4)) if inputs.kappa0 is not None else np.zeros((S, 4)))
    if inputs.torque is not None:
        torque = np.ascontiguousarray(np.broadcast_to(inputs.torque, (S, inputs.torque.shape[-1])), dtype=float)
        if torque.shape[1] < n_steps:
            raise TcalError("torque series shorter than the simulation")
        mode = TORQUE_SERIES
    else:
        torque, mode = np.zeros((S, 1)), TORQUE_CURVE
    if inputs.foot is not None:
        foot = np.ascontiguousarray(np.broadcast_to(inputs.foot, (S, inputs.foot.shape[-1])), dtype=float)
        if foot.shape[1] < n_steps:
            raise TcalError("foot-brake series shorter than the simulation")
    else:
        foot = np.zeros((S, 1))
    out = np.empty((S, n_rec, NREC))  # the kernel writes every entry (all NREC columns of all n_rec rows)
    _kernel()(P, controllers, surf, np.ascontiguousarray(omega0, dtype=float),
              np.ascontiguousarray(kappa0, dtype=float), torque, foot, mode, n_steps, config.dt, rec_every,
              config.v_floor, config.v_stick, G, WHEEL_FREQ_FACTORS.copy(), out)
    time = (np.arange(n_rec) + 1) * rec_every * config.dt
    return SimResult(time=time, rec=out, dt=config.dt, meta={"record_dt": rec_every * config.dt})
