"""Traction control: a per-wheel PID on the slip error acting on the brakes only (paper section 5) and
extremum seeking on the slip setpoint (section 6, after Ariyur & Krstić; fig. 6 standard, fig. 8 augmented).

The step functions work on scalars or numpy arrays and are compiled by numba inside the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import TcalError

ES_MODES = ("off", "standard", "augmented")
DEMODULATIONS = ("slip", "dither")
FEEDBACKS = ("ideal", "estimated", "pressure", "torque")


MAX_CONTROL_DT = 0.1  # s: the slowest sample period a slip controller can have (10 Hz) next to a 40 ms brake lag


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
        if self.dt > MAX_CONTROL_DT:
            raise TcalError(f"PID dt = {self.dt:g} s: a traction controller samples every "
                            f"1–{MAX_CONTROL_DT * 1e3:g} ms (the brakes' own lag is ≈ 40 ms)")
        if self.setpoint_weight < 0:
            raise TcalError(f"PID setpoint_weight must be >= 0 (b in u = kp (κ − b κ_ref) + …), got "
                            f"{self.setpoint_weight}")


@dataclass(frozen=True)
class ESParams:
    """Extremum seeking on the slip setpoint, objective J = ΣF_x / (m g) (eq. 14, normalised).

    κ_ref = κ̂ + a·sin(ωt); HPF with pole h (rad/s) removes J's mean; demodulation by sin(ωt − φ);
    optional low-pass (rad/s, 0 = off); κ̂̇ = k·ξ, clipped to [lower, upper].
    `mode`: "standard" (fig. 6) or "augmented" (fig. 8: κ̂ changes only while a wheel is braked) or "off".
    `per_wheel`: one κ̂ per wheel, dither frequencies frequency·(1, 1.13, 1.27, 1.41) (distinct, not harmonics).
    `brake_threshold`: TC command (Pa) above which a wheel counts as braked.
    `tracking_tolerance` (augmented, dither demodulation only; 0 disables): a braked wheel counts only while its
    slip is within this of its setpoint — a wheel held at a slip far above κ_ref (wound up at standstill, brakes
    saturated) is braked but its slip does not follow κ_ref, so J carries no information about κ_ref either.

    `demodulation`: "slip" (default, augmented with a shared setpoint only) or "dither" (the paper's fig. 6/8:
    ỹ·sin ωt with `amplitude`, `hpf`, `gain`, `lpf`, `phase`, `tracking_tolerance`). The slip variant:
    κ_ref = κ_c (1 + `relative_amplitude`·sin ωt), κ_c = `es_centre` (κ̂, not above the measured slip by more
    than `anchor_above`); ε̂ = d ln J / d ln κ from the high-passed measured slip and J averaged over
    `average_tau` s (`es_slip_regress`), both first low-passed alike with `prefilter_tau` (noise, no bias),
    ln κ̂ integrates `step_gain`·ε̂ while a wheel is braked, κ̂ anchored to
    [κ_m(1 − anchor_below), κ_m(1 + anchor_above)] (`es_log_step`); `excitation_floor` is the relative slip
    variance below which it hardly moves. Standard mode and per-wheel ES always use the dither variant.
    """

    mode: str = "augmented"
    amplitude: float = 0.03
    frequency: float = 0.6  # Hz (the dither variant was tuned at 0.3 Hz: `ESParams.paper()`)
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
    demodulation: str = "slip"  # "slip" (robust, issue 11) or "dither" (the paper's fig. 8)
    relative_amplitude: float = 0.08  # slip variant: dither amplitude as a fraction of the centre κ_c
    step_gain: float = 2.0  # 1/s, slip variant: d ln κ̂/dt = step_gain · ε̂
    average_tau: float = 0.4  # s, slip variant: memory of the gradient estimate (informative samples)
    excitation_floor: float = 1.0e-4  # slip variant: relative slip variance added to the regression's denominator
    anchor_above: float = 0.05  # slip variant: κ_c, κ̂ ≤ κ_m (1 + anchor_above)
    anchor_below: float = 0.15  # slip variant: κ̂ ≥ κ_m (1 − anchor_below) while braked
    prefilter_tau: float = 0.0  # s, slip variant: first-order low-pass on J and κ_m alike before the HPF (0 = off)
    significance: float = 0.0  # slip variant: ε̂ is shrunk by this many standard errors before the step

    def __post_init__(self) -> None:
        if self.mode not in ES_MODES:
            raise TcalError(f"ES mode must be one of {ES_MODES}, got {self.mode!r}")
        if self.demodulation not in DEMODULATIONS:
            raise TcalError(f"ES demodulation must be one of {DEMODULATIONS}, got {self.demodulation!r}")
        if not 0 < self.lower < self.upper:
            raise TcalError("ES bounds must satisfy 0 < lower < upper")
        if self.amplitude < 0 or self.frequency <= 0 or self.hpf < 0 or self.lpf < 0:
            raise TcalError("ES amplitude, frequency, hpf and lpf must be non-negative (frequency > 0)")
        for name in ("gain", "relative_amplitude", "step_gain", "excitation_floor", "anchor_above", "prefilter_tau",
                     "significance",
                     "brake_threshold", "hold_after_contact", "tracking_tolerance"):
            if getattr(self, name) < 0:
                raise TcalError(f"ES {name} must be >= 0, got {getattr(self, name)}")
        if self.average_tau <= 0:
            raise TcalError(f"ES average_tau must be > 0, got {self.average_tau}")
        if self.relative_amplitude >= 1:
            raise TcalError(f"ES relative_amplitude must be < 1 (the dither κ_c (1 ± a) would reach a slip ≤ 0), got "
                            f"{self.relative_amplitude}")
        if not 0 <= self.anchor_below < 1:
            raise TcalError(f"ES anchor_below must be in [0, 1), got {self.anchor_below}")

    @classmethod
    def paper(cls, **kw: object) -> ESParams:
        """The paper's augmented ES (fig. 8, dither demodulation) with the values tcal tuned for it before
        issue 11: a = 0.03, f = 0.3 Hz, h = 4 rad/s, k = 60, tracking tolerance 0.2."""
        base = dict(demodulation="dither", amplitude=0.03, frequency=0.3, hpf=4.0, gain=60.0,
                    tracking_tolerance=0.2)
        base.update(kw)
        return cls(**base)  # type: ignore[arg-type]

    @property
    def uses_slip_demodulation(self) -> bool:
        """True when the simulator runs the slip variant (augmented, shared setpoint, demodulation "slip")."""
        return self.mode == "augmented" and not self.per_wheel and self.demodulation == "slip"

    @property
    def mode_code(self) -> int:
        """0 off, 1 standard, 2 augmented (the simulator's integer code)."""
        return ES_MODES.index(self.mode)


@dataclass(frozen=True)
class FeedbackParams:
    """What the ES sees as its objective J (ΣF_x / ΣF_z).

    `source`:
    - "ideal": the simulator's ΣF_x (eq. 14).
    - "pressure": the pushing force from the cylinder pressures alone (paper §8) — ΣF_x through a first-order lag
      `lag` (s), plus a Gauss–Markov bias of standard deviation `bias` and correlation time `bias_tau` (s), plus
      white noise `noise` per controller sample; `bias` and `noise` relative to the machine's weight m g.
      Defaults: the shipped reference force calibration (sample_logs/reference_force_cal.json: meas σ 1.09 kN,
      lag 27 ms, bias σ 0.18 kN with τ 0.5 s) on the 3.6 t reference machine, rounded up: noise 0.03, bias
      0.006, lag 0.03 s, bias_tau 0.5 s. (Called "estimated" before the torque balance was added.)
    - "torque": ΣF_x from the four wheels' torque balance (eq. 2 summed, with eqs. 6, 8–9:
      Σ T_drive,i = R_diff T_E), computed from modelled sensor readings of the drive torque T_E, the caliper
      pressures and the wheel speeds (`torque_balance_force`). Errors, seeded, the constant ones drawn per run:
      a scale error of T_E (σ `torque_scale`: converter/engine torque model and driveline efficiency), an offset
      (σ `torque_offset` × the machine's stall torque), white noise (`torque_noise` × stall torque per sample),
      a lag behind the pressures `torque_lag` (s) and a resolution `torque_quantum` × stall torque; per wheel a
      brake-gain error (σ `brake_gain_error`, relative), pressure-sensor noise and resolution
      (`brake_pressure_noise`, `brake_pressure_quantum` × the maximum pressure); wheel-speed noise and
      resolution (`wheel_speed_noise`, `wheel_speed_quantum`, rad/s) that the inertia term differentiates;
      the estimator passes the pressure and wheel-speed readings through a first-order filter `align_tau` (s;
      default = the torque lag) so that every term of the balance is equally late — a 10 ms lag of T_E alone
      biased κ̂ low by 0.05 (docs/model.md);
      errors of the wheel inertia (σ `inertia_error`) and rolling radius (σ `radius_error`), relative. The brake
      torque is taken as k̂_b·p̂ (kinetic friction, forward rotation); a wheel the brake holds at rest takes
      less, so while any wheel reads slower than `stop_speed` (rad/s) the estimate keeps its last value.
      Defaults: UncertaintyParams' brake gain, inertia and radius σ; 5 % on the torque scale (the 3 % of the
      torque signal plus driveline efficiency); sensor noise and resolution a little worse than the sample
      logs'. Alone it is worse than "pressure" on the ES family: at standstill the brakes hold the wheels at
      rest most of the time (docs/model.md, "ES on an estimated force").
    - "estimated" (what a machine has; `replay`'s default): the two fused (`fusion_step`): while every wheel
      turns, J = J_torque + LPF_τc(J_pressure − J_torque) (crossover `crossover_tau`: the level from the
      pressures, the dither band from the torque balance); while a wheel is held, the pressure-based force
      low-passed with `held_tau`, and the ES's regression step is weighted by `held_weight` (the objective is
      then the noisy one): "auto" (default) `held_weight_for(noise)`, 0.31 at the default noise, → 1 for a quiet
      force estimate; or a number ≥ 0.
    `seed`: the noise generator's seed (runs are deterministic for a seed).
    """

    source: str = "ideal"
    noise: float = 0.03
    lag: float = 0.03
    bias: float = 0.006
    bias_tau: float = 0.5
    seed: int = 1
    crossover_tau: float = 1.0  # s, "estimated": the pressure-based force below, the torque balance above
    torque_scale: float = 0.05  # σ of a constant relative scale error of R_diff·T_E
    torque_offset: float = 0.02  # σ of a constant offset, × stall torque
    torque_noise: float = 0.005  # white σ per controller sample, × stall torque
    torque_lag: float = 0.01  # s, first-order lag of the drive-torque signal behind the pressures
    torque_quantum: float = 0.001  # resolution, × stall torque
    brake_gain_error: float = 0.15  # σ of each wheel's constant relative brake-gain error
    brake_pressure_noise: float = 0.002  # white σ per sample, × the brakes' maximum pressure
    brake_pressure_quantum: float = 1.0e-4  # resolution, × the maximum pressure (0.01 bar of 120 bar ≈ 1e-4)
    wheel_speed_noise: float = 0.005  # rad/s, white σ per sample
    wheel_speed_quantum: float = 0.001  # rad/s (0.01 rpm)
    inertia_error: float = 0.15  # σ of the wheel inertia's constant relative error
    radius_error: float = 0.015  # σ of the rolling radius's constant relative error
    stop_speed: float = 0.02  # rad/s: a wheel measured slower is taken as held by its brake (estimate held)
    held_tau: float = 0.1  # s, "estimated": low-pass on the pressure-based force while a wheel is held
    held_weight: float | str = "auto"  # "estimated": weight of the ES's step while a wheel is held ("auto": from noise)
    align_tau: float = 0.01  # s, torque balance: first-order filter on the pressure and wheel-speed readings

    def __post_init__(self) -> None:
        if self.source not in FEEDBACKS:
            raise TcalError(f"feedback must be one of {FEEDBACKS}, got {self.source!r}")
        for name in ("noise", "lag", "bias", "torque_scale", "torque_offset", "torque_noise", "torque_lag",
                     "torque_quantum", "brake_gain_error", "brake_pressure_noise", "brake_pressure_quantum",
                     "wheel_speed_noise", "wheel_speed_quantum", "inertia_error", "radius_error", "stop_speed",
                     "align_tau"):
            if getattr(self, name) < 0:
                raise TcalError(f"feedback {name} must be >= 0, got {getattr(self, name)}")
        hw = self.held_weight
        ok = hw == "auto" if isinstance(hw, str) else not isinstance(hw, bool) and hw >= 0
        if not ok:
            raise TcalError(f'feedback held_weight must be "auto" or a number >= 0, got {hw!r}')
        for name in ("bias_tau", "crossover_tau", "held_tau"):
            if getattr(self, name) <= 0:
                raise TcalError(f"feedback {name} must be > 0, got {getattr(self, name)}")
        if not 1 <= int(self.seed) < 2147483647:
            raise TcalError(f"feedback seed must be in [1, 2147483646], got {self.seed}")

    @property
    def source_code(self) -> int:
        """The simulator's integer code of `source` (index in FEEDBACKS: 0 ideal, 1 estimated, 2 pressure,
        3 torque)."""
        return FEEDBACKS.index(self.source)

    @property
    def held_weight_value(self) -> float:
        """`held_weight` as the simulator uses it ("auto" → `held_weight_for(noise)`)."""
        return held_weight_for(self.noise) if self.held_weight == "auto" else float(self.held_weight)


HELD_NOISE_REF = 0.02  # × m g per sample: the pressure-based force's white noise at which held phases weigh ½
#: × m g per sample: the pressure-based force's white noise (with its bias in proportion) below which the ES on the
#: estimated force reached 97 % of the best fixed force in ≈ 97 % of the seeded family (docs/model.md)
SETTLING_NOISE = 0.0075


def held_weight_for(noise: float, ref: float = HELD_NOISE_REF) -> float:
    """Weight of the ES's regression step while a brake holds a wheel ("estimated" feedback, `fusion_step`):
    1/(1 + (noise/ref)²), `noise` the pressure-based force's white noise per controller sample (× m g).

    While a wheel is held J is the pressure-based force alone, so its step is worth less the noisier that force
    is (an inverse-variance weight against the torque balance's phases). `ref` 0.02 and the form are measured, not
    derived: on the seeded family the best fixed weight was ≈ 1 for a tenth to half of the shipped calibration's
    errors, ≈ 0.5 at three quarters and 0.3 at the calibration's own 0.03 (docs/model.md, "What the criterion
    needs from the force estimate")."""
    return 1.0 / (1.0 + (max(float(noise), 0.0) / ref) ** 2)


WHEEL_FREQ_FACTORS = np.array([1.0, 1.13, 1.27, 1.41])


@dataclass(frozen=True)
class Controller:
    """One run's traction control, as tcal.toolkit.simulate.simulate takes it: TC on or off (off: the brakes
    see only the foot valve), the slip setpoint κ_ref (with ES: its starting value κ̂(0)), PID and ES settings,
    and what the ES sees as its objective (`feedback`: ideal ΣF_x or a force estimate, issue 11)."""

    tc_on: bool = True
    setpoint: float = 0.4
    pid: PIDParams = PIDParams()
    es: ESParams = ESParams(mode="off")
    feedback: FeedbackParams = FeedbackParams()

    def __post_init__(self) -> None:
        es = self.es
        if self.tc_on and es.mode != "off" and not es.lower <= self.setpoint <= es.upper:
            raise TcalError(f"the ES start setpoint κ0 = {self.setpoint:g} is outside the ES bounds [lower, upper] = "
                            f"[{es.lower:g}, {es.upper:g}]: κ̂ would start where the ES may never be")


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


# --------------------------------------------------------------------------------------------------------
# Robust augmented ES (issue 11): demodulation by the measured slip, log-domain step, anchoring on the slip.
# See docs/model.md "Extremum seeking" for what each piece is for and where it departs from fig. 8.
# --------------------------------------------------------------------------------------------------------
def es_slip_regress(eta_j, eta_k, eps, conf, res, pow_x, j, kappa_m, hpf_alpha, avg_alpha, active, q_floor,
                    j_floor, k_floor):
    """High-pass J and the measured slip and estimate ε = d ln J / d ln κ from them (fig. 8's HPF and
    demodulator, with the *measured* slip perturbation as the demodulating signal).

    ỹ = (J − η_J)/η_J and κ̃ = (κ_m − η_κ)/η_κ are relative (≈ logarithmic) deviations; η are first-order
    low-passes (HPF = identity − LPF). While `active` (1.0/0.0), a normalised-LMS step
    ε̂ ← ε̂ + α κ̃ (ỹ − ε̂ κ̃)/(κ̃² + q_floor), the confidence c ← c + α (κ̃²/(κ̃² + q_floor) − c), the residual
    power R ← R + α((ỹ − ε̂κ̃)² − R) and the excitation power X ← X + α(κ̃² − X) update (α = dt/average_tau);
    otherwise all stay exactly. ε̂ is the slope of the perturbation the wheels actually made — however much of
    the dither the slip loop passed, and including the slip's own drift — with a memory of `average_tau` of
    informative samples whatever their size (a pile-impact transient does not dominate it); c ∈ [0, 1] says how
    much the slip moved lately (no motion, no information); R and X give ε̂'s uncertainty (`es_significant`).
    Returns (η_J, η_κ, ε̂, c, R, X).
    """
    y = (j - eta_j) / max(eta_j, j_floor)
    x = (kappa_m - eta_k) / max(eta_k, k_floor)
    w = x * x / (x * x + q_floor)
    if active > 0.0:
        r = y - eps * x
        eps = eps + avg_alpha * x * r / (x * x + q_floor)
        conf = conf + avg_alpha * (w - conf)
        res = res + avg_alpha * (r * r - res)
        pow_x = pow_x + avg_alpha * (x * x - pow_x)
    eta_j = eta_j + hpf_alpha * (j - eta_j)
    eta_k = eta_k + hpf_alpha * (kappa_m - eta_k)
    return eta_j, eta_k, eps, conf, res, pow_x


def es_significant(eps, res, pow_x, avg_alpha, q_floor, z):
    """ε̂ shrunk towards 0 by `z` standard errors (soft threshold): sign(ε̂)·max(|ε̂| − z·σ_ε, 0).

    σ_ε² ≈ R·α/(2(X + q_floor)): the residual power over the excitation power of the ≈ 2/α samples in memory.
    With exact feedback R is small and ε̂ passes almost unchanged; with a noisy force estimate κ̂ moves
    only as far as the data are significant (at standstill a slip raised by a noise-driven step comes down
    again only at v_floor/B, docs/model.md item 7). Off by default (z = 0): see docs/model.md for what it does
    with a noisy force estimate.
    """
    sd = np.sqrt(res * avg_alpha / (2.0 * (pow_x + q_floor)))
    mag = abs(eps) - z * sd
    if mag <= 0.0:
        return 0.0
    return mag if eps > 0.0 else -mag


def es_log_step(khat, eps, conf, gain, kappa_env, kappa_m, saturated, anchor_above, anchor_below, lower, upper, dt):
    """Integrator in the log domain: ln κ̂ ← ln κ̂ + dt·k·c·ε̂, ε̂ clipped to [−1, 1], c the confidence.

    Normalised gradient: ε̂ = d ln J / d ln κ does not depend on μ* or the machine's weight, and a relative step
    makes the speed of approach the same for κ* = 0.12 and 0.6. The confidence c keeps the step small while the
    slip hardly moves (no information, no motion). Anti-windup on κ̂ (the gradient is
    measured at the wheels' slip, so it says nothing about a κ̂ far from it): κ̂ ≤ κ_env(1 + anchor_above),
    κ_env the slip's recent peak (`es_envelope`: a setpoint above the slip the wheels reach is not kept), and,
    while a brake is saturated (`saturated` 1.0: the slip cannot follow κ_ref down), κ̂ ≥ κ_m(1 − anchor_below);
    then κ̂ within [lower, upper]. Call only while the gate is open (a wheel braked); otherwise κ̂ is left
    exactly as it is.
    """
    eps = min(max(eps, -1.0), 1.0)
    k = khat * np.exp(dt * gain * conf * eps)
    k = min(k, kappa_env * (1.0 + anchor_above))
    if saturated > 0.0:
        k = max(k, kappa_m * (1.0 - anchor_below))
    return min(max(k, lower), upper)


def es_envelope(kappa_env, kappa_m, decay):
    """Peak-hold of the measured slip with exponential decay `decay` per sample (one dither period):
    κ_env ← max(κ_m, decay·κ_env). It does not fall with the slip during a braked half-wave."""
    return max(kappa_m, decay * kappa_env)


def es_centre(khat, kappa_env, anchor_above, lower):
    """Centre of the dither: κ̂, but not above the slip's recent peak κ_env by more than `anchor_above`
    (relative) nor below `lower`. While a setpoint is above the slip the wheels reach (gate shut, no brake),
    the dither then swings around the *measured* slip and its lower half-wave brakes, which opens the gate:
    learning re-arms wherever the wheels are, instead of waiting for a slip that never comes. κ̂ is not changed
    here.
    """
    return max(min(khat, kappa_env * (1.0 + anchor_above)), lower)


PM_MOD = 2147483647.0  # Park–Miller minimal standard generator (exact in float64)
PM_MULT = 16807.0


def pm_uniform(state):
    """One step of the Park–Miller generator: (new state, uniform in (0, 1)). Deterministic, float64-exact."""
    state = (PM_MULT * state) % PM_MOD
    return state, state / PM_MOD


def pm_normal(state):
    """A standard normal draw (Box–Muller on two Park–Miller uniforms): (new state, z). Written out (no call
    to `pm_uniform`) so that numba compiles it inside the simulator."""
    state = (PM_MULT * state) % PM_MOD
    u1 = state / PM_MOD
    state = (PM_MULT * state) % PM_MOD
    u2 = state / PM_MOD
    return state, np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


def feedback_step(j_true, lag_state, bias, rng, lag_alpha, bias_phi, bias_sigma, noise_sigma):
    """The objective as a machine measures it (paper §8: pushing force from the cylinder pressures):
    first-order sensor lag, a Gauss–Markov slow bias and white noise, all in units of J (ΣF_x / m g).

    lag ← lag + α(J − lag); b ← φ b + σ_b √(1 − φ²) z₁; J_est = lag + b + σ_n z₂. Returns
    (J_est, lag, b, rng state).
    """
    lag_state = lag_state + lag_alpha * (j_true - lag_state)
    # two Box–Muller normals from four Park–Miller uniforms (written out: numba inlines no Python calls)
    rng = (PM_MULT * rng) % PM_MOD
    u1 = rng / PM_MOD
    rng = (PM_MULT * rng) % PM_MOD
    u2 = rng / PM_MOD
    rng = (PM_MULT * rng) % PM_MOD
    u3 = rng / PM_MOD
    rng = (PM_MULT * rng) % PM_MOD
    u4 = rng / PM_MOD
    z1 = np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)
    z2 = np.sqrt(-2.0 * np.log(u3)) * np.cos(2.0 * np.pi * u4)
    bias = bias_phi * bias + bias_sigma * np.sqrt(max(1.0 - bias_phi * bias_phi, 0.0)) * z1
    return lag_state + bias + noise_sigma * z2, lag_state, bias, rng


def sensor_reading(x, lag_state, lag_alpha, gain, offset, sigma, z, quantum):
    """A sensor's sample of `x`: first-order lag (α = 1 − e^(−dt/τ); 1 = none), constant gain and offset
    errors, white noise σ·z (z standard normal) and resolution `quantum` (0 = none):
    l ← l + α(x − l);  y = round_q((1 + gain)·l + offset + σ z). Returns (y, l)."""
    lag_state = lag_state + lag_alpha * (x - lag_state)
    y = (1.0 + gain) * lag_state + offset + sigma * z
    if quantum > 0.0:
        y = np.floor(y / quantum + 0.5) * quantum
    return y, lag_state


def torque_balance_force(t_drive, r_diff, brake_torque_sum, inertia, wheel_accel_sum, radius):
    """ΣF_x from the wheels' torque balance: eq. 2 (I_w ω̇ = T_drive − T_B − r_d F_x) summed over the four
    wheels, with eqs. 6 and 8–9 giving Σ T_drive,i = R_diff (T_DS,F + T_DS,R) = R_diff T_E whatever the shaft
    twist: ΣF_x = (R_diff T_E − Σ T_B,i − I_w Σ ω̇_i) / r_d (N). Used with *measured* T_E, brake torques k̂_b p̂
    and differentiated wheel speeds as the ES's feedback (`FeedbackParams(source="torque")`)."""
    return (r_diff * t_drive - brake_torque_sum - inertia * wheel_accel_sum) / radius


def fusion_step(j_low, j_high, valid, was_valid, j_fused, diff_state, alpha, alpha_held):
    """Complementary fusion while the torque balance is valid (every wheel turning: `valid` True):
    J = J_high + LPF(J_low − J_high), the LPF first order with α = 1 − e^(−dt/τc), so J_low (the pressure-based
    force: no level error) counts below 1/(2π τc) and J_high (the torque balance: little noise in the dither
    band) above. While a brake holds a wheel at rest (the balance says nothing then) J follows the
    pressure-based force through a first-order low-pass (α_held = 1 − e^(−dt/τ_held)); when the balance becomes
    valid again the level correction is re-based so that J continues without a jump. Returns (J, new
    level-correction state)."""
    if valid:
        if not was_valid:
            diff_state = j_fused - j_high
        diff_state = diff_state + alpha * ((j_low - j_high) - diff_state)
        return j_high + diff_state, diff_state
    return j_fused + alpha_held * (j_low - j_fused), diff_state
