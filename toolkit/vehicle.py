"""Longitudinal wheel-loader model: paper eqs. 1–9 and 12–13, written once for numpy and numba.

Every function uses only arithmetic and numpy ufuncs (no np.where, no Python branches on values), so it
broadcasts over numpy arrays (wheels, scenarios) and also compiles unchanged with numba: the simulator's step
loop (tcal.toolkit._kernel) runs these very functions. Eq. 10 is tcal.toolkit.tire.mf_mu.
Wheel order everywhere: 0 = front-left, 1 = front-right, 2 = rear-left, 3 = rear-right.
"""

from __future__ import annotations

import numpy as np

WHEELS = ("fl", "fr", "rl", "rr")


def static_axle_loads(mass, g, l1, l2, h_p, f_pile):
    """Eqs. 3–4 without the acceleration term, per wheel (N): returns (front wheel, rear wheel).

    Physically consistent per-wheel form: every term of the axle moment balance is halved,
        F_z,front wheel = (m g l2 − F_p h_p) / (2 l),   F_z,rear wheel = (m g l1 + F_p h_p) / (2 l).
    (The paper halves the weight and inertia terms but not the pile term; that would not sum to m·g.)
    """
    wheelbase = l1 + l2
    front = 0.5 * (mass * g * l2 - f_pile * h_p) / wheelbase
    rear = 0.5 * (mass * g * l1 + f_pile * h_p) / wheelbase
    return front, rear


def load_transfer_gain(mass, h_cg, l1, l2):
    """d F_z,wheel / d a_x of eqs. 3–4 (N per m/s²): returns (front wheel, rear wheel) = (−m h/(2l), +m h/(2l))."""
    c = 0.5 * mass * h_cg / (l1 + l2)
    return -c, c


def wheel_loads(mass, g, l1, l2, h_cg, h_p, a_x, f_pile):
    """Eqs. 3–4, per wheel (N): (front wheel, rear wheel) normal loads at acceleration a_x and pile force F_p.

    Sum over the four wheels is m·g for any a_x and F_p (load transfer is internal).
    """
    f0, r0 = static_axle_loads(mass, g, l1, l2, h_p, f_pile)
    cf, cr = load_transfer_gain(mass, h_cg, l1, l2)
    return f0 + cf * a_x, r0 + cr * a_x


def implement_axle_loads(f_vertical, edge_ahead, l1, l2):
    """Eqs. 3–4 extended by the vertical force at the cutting edge, per wheel (N): (front wheel, rear wheel).

    F_v > 0 (payload weight, pressing down; F_v < 0 is the ground carrying the bucket) acts `edge_ahead` m in
    front of the front axle. Moments about the other axle's contact, halved per wheel like eqs. 3–4:
        ΔF_z,front wheel = F_v (l + d) / (2 l),   ΔF_z,rear wheel = −F_v d / (2 l)    (sum: F_v).
    Not in the paper (it has no implement load); added to `wheel_loads` so ΣF_z = m g + F_v.
    """
    wheelbase = l1 + l2
    return 0.5 * f_vertical * (wheelbase + edge_ahead) / wheelbase, -0.5 * f_vertical * edge_ahead / wheelbase


def pile_force(x_into_pile, v, k_p, c_p):
    """Eq. 5, pile force on the machine (N, ≥ 0, opposing forward motion).

    F_p = max(0, k_p x_p + c_p ẋ_p) while in contact (x_p > 0), else 0. The paper switches the whole force off
    when ẋ_p < 0; that makes F_p jump at every tiny rebound (chatter at standstill). The max(0, ·) form is the
    same while pushing, continuous at ẋ_p = 0, and never pulls the machine.
    """
    return np.maximum(k_p * x_into_pile + c_p * v, 0.0) * (x_into_pile > 0.0)


def rolling_resistance(f_rr, mass, g, v, v_stick):
    """F_roll·sgn(v_x) of eq. 1 (N) with sgn regularised linearly over |v| < v_stick (no chatter at standstill)."""
    return f_rr * mass * g * np.minimum(np.maximum(v / v_stick, -1.0), 1.0)


def driveshaft_torques(t_e, twist, twist_rate, k_ds, c_ds):
    """Eqs. 8–9: (T_DS,F, T_DS,R) from transfer-case torque T_E and shaft twist θ_F − θ_R and its rate.

    T_DS,F + T_DS,R = T_E exactly (the locked transfer case only redistributes torque).
    """
    spring = 0.5 * k_ds * twist + 0.5 * c_ds * twist_rate
    return 0.5 * t_e - spring, 0.5 * t_e + spring


def axle_shaft_speed(r_diff, w_left, w_right):
    """Eq. 7: driveshaft speed of an axle from its wheel speeds, θ̇_DS = R_diff (ω_L + ω_R) / 2 (rad/s)."""
    return 0.5 * r_diff * (w_left + w_right)


def twist_mode(r_diff, inertia, k_ds, c_ds):
    """Eqs. 2 and 6–9 linearised: the front–rear shaft-twist mode θ̈ + a θ̇ + b θ = 0 with every wheel rolling
    freely (both axles' inertias in series, the fastest case): returns (a, b) = (c_DS, k_DS)·R_diff²/(2 I_w).

    Derivation: the spring-damper torque S = ½(k θ + c θ̇) takes R/2·S off each front wheel and gives it to each
    rear wheel (eq. 8–9 with eq. 6), and θ̇ = R (ω̄_F − ω̄_R) (eq. 7), so θ̈ = −R² S / I_w. A braked axle held at
    rest leaves the other axle alone on the spring: half these rates, so the free mode bounds the step.
    """
    return c_ds * r_diff * r_diff / (2.0 * inertia), k_ds * r_diff * r_diff / (2.0 * inertia)


def wheel_tyre_mode(radius, inertia, relaxation_length, f_z, slip_stiffness):
    """Eqs. 2 and 12–13 linearised at standstill: I_w ω̇ = −r_d F_z μ'(0) κ with B κ̇ ≈ r_d ω gives an undamped
    wheel–tyre mode of ω_n² = r_d² F_z μ'(0) / (I_w B) (rad²/s²); `slip_stiffness` μ'(0) = B·C·D of eq. 10."""
    return radius * radius * f_z * slip_stiffness / (inertia * relaxation_length)


def pile_mode(mass, k_p, c_p):
    """Eqs. 1 and 5 linearised in contact: m ẍ = −k_p x − c_p ẋ, i.e. (a, b) = (c_p/m, k_p/m) of
    ẍ + a ẋ + b x = 0."""
    return c_p / mass, k_p / mass


def wheel_drive_torque(r_diff, t_ds_axle):
    """Eq. 6: each wheel of an open-differential axle gets T = R_diff T_DS / 2 (N·m)."""
    return 0.5 * r_diff * t_ds_axle


def converter_torque(shaft_speed, stall_torque, free_speed):
    """Torque-converter-like drive curve for scenarios (N·m): full torque at stall, falling linearly to 0 at
    `free_speed` (rad/s of the driveshaft), clipped to [0, stall_torque]. Not a paper equation (the paper takes
    T_E as known); it keeps spinning wheels bounded as a real converter does."""
    return stall_torque * np.minimum(np.maximum(1.0 - shaft_speed / free_speed, 0.0), 1.0)


def converter_torque_engine(shaft_speed, stall_torque, free_speed, engine_ratio):
    """`converter_torque` at engine speed ω_e = r·ω_ref (N·m), by the torque converter's affinity law.

    A converter with capacity factor K and torque ratio TR(SR), SR = ω_turbine/ω_e, delivers
    T = TR(SR)·(ω_e/K)². With K constant over the low speed ratios of a push and TR linear in SR, the line
    T_stall (1 − ω_DS/ω_free) identified at ω_ref becomes r² T_stall (1 − ω_DS/(r ω_free)) at r = ω_e/ω_ref:
    the stall torque scales with r², the free speed with r. r = 1 is `converter_torque`. Not a paper equation.
    """
    r = engine_ratio
    return r * r * stall_torque * np.minimum(np.maximum(1.0 - shaft_speed / (r * free_speed), 0.0), 1.0)


def slip_algebraic(omega, v, r_d, v_min):
    """Eq. 12 with a low-speed guard: κ = (r_d ω − v) / max(|v|, v_min)."""
    return (r_d * omega - v) / np.maximum(np.abs(v), v_min)


def slip_rate(kappa, omega, v, r_d, relax_len, v_floor):
    """Eq. 13: κ̇ = (r_d ω − v)/B − (|v|/B) κ, with |v| → sqrt(v² + v_floor²).

    At v_floor = 0 this is the paper's equation: at standstill with a turning wheel κ grows without bound
    (the spinning-wheel force tends to D·sin(Cπ/2)), and a held wheel keeps its slip (a wound-up tyre).
    A small v_floor lets slip relax slowly at standstill (rate v_floor/B); see docs/model.md.
    """
    speed = np.sqrt(v * v + v_floor * v_floor)
    return (r_d * omega - v) / relax_len - speed / relax_len * kappa


def slip_speed(v, v_floor):
    """The speed |v| of eq. 13's decay term with its low-speed floor: sqrt(v² + v_floor²) (m/s)."""
    return np.sqrt(v * v + v_floor * v_floor)


def slip_step_at(kappa, omega, v, speed, r_d, relax_len, dt):
    """One step of eq. 13 given the floored speed (`slip_speed`), implicit in the decay term."""
    return (kappa + dt * (r_d * omega - v) / relax_len) / (1.0 + dt * speed / relax_len)


def slip_step(kappa, omega, v, r_d, relax_len, v_floor, dt):
    """One step of eq. 13, implicit in the decay term (unconditionally stable at any speed)."""
    return slip_step_at(kappa, omega, v, slip_speed(v, v_floor), r_d, relax_len, dt)


def brake_torque(omega, t_other, capacity, inertia, dt):
    """Brake torque T_B·sgn(ω) of eq. 2 for one fixed step (N·m), as a friction element.

    The brake applies the torque that would bring the wheel exactly to rest within this step, saturated at its
    capacity k_b·p: it always opposes rotation, never reverses the wheel, and at ω = 0 it holds the wheel against
    any net torque up to its capacity (no sign chattering). `t_other` is every other torque on the wheel.
    """
    t_stop = inertia * omega / dt + t_other
    return np.minimum(np.maximum(t_stop, -capacity), capacity)


def caliper_pressure(p_foot, p_tc):
    """Section 3.4: the shuttle (check) valve sends the higher of foot-valve and TC pressure to the caliper."""
    return np.maximum(p_foot, p_tc)


def valve_gain(tau, dt):
    """Section 3.4: the exact discrete gain 1 − e^{−dt/τ} of the first-order valve + line lag."""
    return 1.0 - np.exp(-dt / tau)


def valve_step_gain(p_actual, p_command, gain):
    """One step of the valve lag with a precomputed `valve_gain`."""
    return p_actual + gain * (p_command - p_actual)


def valve_step(p_actual, p_command, tau, dt):
    """Section 3.4: first-order valve + line lag, discretised exactly: p ← p + (1 − e^{−dt/τ})(p_cmd − p)."""
    return valve_step_gain(p_actual, p_command, valve_gain(tau, dt))

