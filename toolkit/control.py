"""Traction control: a per-wheel PID on the slip error acting on the brakes only (paper section 5) and
extremum seeking on the slip setpoint (section 6, after Ariyur & Krstić; fig. 6 standard, fig. 8 augmented).

The step functions work on scalars or numpy arrays and are compiled by numba inside the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import TcalError

ES_MODES = ("off", "standard", "augmented")


@dataclass(frozen=True)
class PIDParams:
    """PID on e = κ − κ_ref (brake only when κ > κ_ref); output is a TC pressure command in Pa.

    kp: Pa per unit slip; ki: Pa per (unit slip · s); kd: Pa·s per unit slip (derivative on the measured
    slip, first-order filtered with `d_filter_tau`, so setpoint moves cause no derivative kick);
    `tracking_tau`: back-calculation anti-windup time constant (s); `setpoint_weight` b: P acts on
    κ − b·κ_ref (b < 1 softens setpoint steps; the integrator still removes the offset).
    `dt`: the controller's sample period (s), explicit.
    Bumpless: under ES the setpoint is continuous (integrator + sine dither) and the derivative acts on the
    measurement, so the command has no jumps; for stepwise setpoint changes set `setpoint_weight` = 0 (I-PD
    form: a step moves the command only through the integrator). b = 0 is not the default: it slows the
    slip loop enough that the ES replay of the sample logs no longer converges (κ̂ 0.59 / 0.80).
    """

    kp: float = 6.0e7
    ki: float = 4.0e8
    kd: float = 0.0
    d_filter_tau: float = 0.02
    tracking_tau: float = 0.05
    setpoint_weight: float = 1.0
    dt: float = 0.01

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            if getattr(self, name) < 0:
                raise TcalError(f"PID gain {name} must be >= 0")
        for name in ("d_filter_tau", "tracking_tau", "dt"):
            if getattr(self, name) <= 0:
                raise TcalError(f"PID {name} must be > 0")


@dataclass(frozen=True)
class ESParams:
    """Extremum seeking on the slip setpoint, objective J = ΣF_x / (m g) (eq. 14, normalised).

    κ_ref = κ̂ + a·sin(ωt); HPF with pole h (rad/s) removes J's mean; demodulation by sin(ωt − φ);
    optional low-pass (rad/s, 0 = off); κ̂̇ = k·ξ, clipped to [lower, upper].
    `mode`: "standard" (fig. 6) or "augmented" (fig. 8: κ̂ changes only while a wheel is braked) or "off".
    `per_wheel`: one κ̂ per wheel, dither frequencies frequency·(1, 1.13, 1.27, 1.41) (distinct, not harmonics).
    `brake_threshold`: TC command (Pa) above which a wheel counts as braked.
    `tracking_tolerance` (augmented only; 0 disables): a braked wheel counts only while its slip is within this
    of its setpoint — a wheel held at a slip far above κ_ref (wound up at standstill, brakes saturated) is
    braked but its slip does not follow κ_ref, so J carries no information about κ_ref either.
    """

    mode: str = "augmented"
    amplitude: float = 0.03
    frequency: float = 0.3  # Hz
    hpf: float = 4.0  # rad/s
    gain: float = 60.0
    lpf: float = 0.0  # rad/s, 0 = none
    phase: float = 0.0  # rad, demodulation phase lag
    lower: float = 0.05
    upper: float = 1.0
    per_wheel: bool = False
    brake_threshold: float = 1.0e4
    hold_after_contact: float = 0.2  # s, augmented only: no updates until this long after the first braking
    tracking_tolerance: float = 0.2  # augmented only: a braked wheel informs κ̂ only while |κ − κ_ref| ≤ this

    def __post_init__(self) -> None:
        if self.mode not in ES_MODES:
            raise TcalError(f"ES mode must be one of {ES_MODES}, got {self.mode!r}")
        if not 0 < self.lower < self.upper:
            raise TcalError("ES bounds must satisfy 0 < lower < upper")
        if self.amplitude < 0 or self.frequency <= 0 or self.hpf < 0 or self.lpf < 0:
            raise TcalError("ES amplitude, frequency, hpf and lpf must be non-negative (frequency > 0)")

    @property
    def mode_code(self) -> int:
        """0 off, 1 standard, 2 augmented (the simulator's integer code)."""
        return ES_MODES.index(self.mode)


WHEEL_FREQ_FACTORS = np.array([1.0, 1.13, 1.27, 1.41])


@dataclass(frozen=True)
class Controller:
    """One run's traction control, as tcal.toolkit.simulate.simulate takes it: TC on or off (off: the brakes
    see only the foot valve), the slip setpoint κ_ref (with ES: its starting value κ̂(0)), PID and ES settings."""

    tc_on: bool = True
    setpoint: float = 0.4
    pid: PIDParams = PIDParams()
    es: ESParams = ESParams(mode="off")


NO_TC = Controller(tc_on=False)


def pid_step(kappa, kappa_prev, kappa_ref, integ, dterm, kp, ki, kd, tau_d, tau_t, b, p_max, dt):
    """One PID sample per wheel. Returns (command Pa in [0, p_max], new integrator, new derivative term).

    u = kp (κ − b κ_ref) + I + D;  D: filtered kd·dκ/dt (on the measurement);  command = clip(u, 0, p_max);
    I ← I + dt [ki (κ − κ_ref) + (command − u)/tau_t]  (back-calculation anti-windup).
    """
    dterm = (tau_d * dterm + kd * (kappa - kappa_prev)) / (tau_d + dt)
    u = kp * (kappa - b * kappa_ref) + integ + dterm
    cmd = np.minimum(np.maximum(u, 0.0), p_max)
    integ = integ + dt * (ki * (kappa - kappa_ref) + (cmd - u) / tau_t)
    return cmd, integ, dterm


def es_filter_step(j, eta, hpf, dt):
    """High-pass filter of the objective: η ← η + dt·h (J − η) (exact for a first-order LPF); returns (J − η, η)."""
    alpha = 1.0 - np.exp(-hpf * dt)
    eta = eta + alpha * (j - eta)
    return j - eta, eta


def es_update(khat, xi_f, y_hp, demod, lpf, gain, lower, upper, active, dt):
    """Demodulate, low-pass (optional) and integrate: κ̂ ← clip(κ̂ + dt·k·ξ, lower, upper) where `active`.

    `active` is 1.0 or 0.0: the augmented ES passes 0 while no wheel is braked, which leaves κ̂ (and the
    demodulation filter) exactly unchanged.
    """
    xi = y_hp * demod
    alpha = 1.0 - np.exp(-lpf * dt) if lpf > 0 else 1.0
    xi_new = xi_f + alpha * (xi - xi_f)
    xi_f = active * xi_new + (1.0 - active) * xi_f
    k_new = np.minimum(np.maximum(khat + dt * gain * xi_f, lower), upper)
    khat = active * k_new + (1.0 - active) * khat
    return khat, xi_f
