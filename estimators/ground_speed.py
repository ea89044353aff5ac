"""Ground speed without a radar: a Kalman filter (filterpy) on the IMU's a_x and the slowest free wheel.

Most 4WD loaders have no ground-speed radar. Between wheel measurements the speed is the integral of the
longitudinal accelerometer, whose bias is a state; whenever a wheel rolls freely its circumference speed is
a measurement of the ground speed:

* state x = [v, b] (m/s, m/s²): v̇ = a_m − b − w_a, ḃ = w_b (random walk); a_m is the measured a_x. Discrete
  per step dt: v ← v + dt (a_m − b), Q = diag(σ_a² dt², σ_b² dt) — σ_a is the accelerometer's white noise
  per sample (plus what a flat-ground, rigid-body a_x leaves out: pitch, vibration), σ_b the bias walk.
* measurement z = r_d ω_j of the slowest wheel j (smallest |ω|) among the wheels that are not braked (caliper
  pressure below `brake_threshold`), taken only while the drive demands little traction: μ_d =
  |R_diff T_E| / (r_d m g) (eq. 2 summed, the wheel-side ΣF_x over the weight) below `max_demand`. A wheel
  that transmits μ_d slips by κ ≈ μ_d / C_κ (C_κ = `slip_stiffness`, a conservative small-slip slope BCD
  of eq. 10), so R = σ_w² + ((κ + κ_0) z)² × N, N the samples in the tyre's relaxation time B/|v| (eq. 13: the
  slip error holds that long, it is not averaged away sample by sample): as good as the slip is small. An update
  whose innovation exceeds `gate` standard deviations is refused (a spinning or skidding wheel). A wheel whose
  rim acceleration r_d ω̇ disagrees with a_x (`rolls_with_chassis`) is no measurement either: at a torque step
  the drive spins the wheels up ahead of the ground while the tyre force (eq. 13) and so the demand lag.
  The prior at the first sample is that sample's own slowest wheel.
* `tcal decode` (`estimate_from_signals`) has no pushing force, so it takes the pile from the drive side:
  F_ext = (R_diff T_E − ΣT_b − I_w Σω̇)/r_d − m a_x − f_rr m g (`drive_balance_push_force`), and where it
  exceeds `max_demand` m g, eq. 5 differentiated (`pile_speed_measurement`, its model error counted once per
  0.5 s window, not per sample). Without a usable drive torque (missing, or max |T| < 5 % of the stall torque:
  `drive_torque_unusable`) there is no pile measurement, the estimate warns, and a wheel counts only once seen to
  roll with the chassis (`proven_rolling`): a push is then IMU integration with its growing 1σ.
* a_x enters as the trapezoid over each step, with its change in the step as process noise (an impact's jerk).
* zero-velocity update: all four wheels below `still_speed` with no drive demand and the accelerometer calm
  over `still_window_s` → z = 0 (a loader does not slide with its wheels stopped; while it still rocks on its
  tyres after a braked stop a_x says so). Not gated: it is the physics, not a wheel that may slip.

Offline (replay, `tcal decode`) the forward pass is followed by a Rauch–Tung–Striebel smoother. filterpy's
`rts_smoother` forms the prediction as F x and so drops the control input B u (the measured a_x); the
smoother here uses the forward pass's own priors x_{k+1|k}, which include it. While every wheel slips (a
pile push) the estimate is the integrated IMU and its variance grows; `speed_std` is that 1σ, which
replay turns into a wider interval.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.ndimage import maximum_filter1d

from tcal.toolkit.errors import TcalError


@dataclass(frozen=True)
class GroundSpeedParams:
    """Noise model and measurement gates of the ground-speed filter (SI)."""

    accel_noise: float = 0.05  # σ_a, m/s² per sample (sensor noise + unmodelled pitch/vibration)
    bias_walk: float = 2.0e-3  # σ_b, m/s²/√s
    bias0_std: float = 0.1  # m/s², prior 1σ of the accelerometer bias
    speed0_std: float = 0.5  # m/s, prior 1σ of the initial speed
    wheel_noise: float = 0.005  # σ_w, m/s: encoder noise and quantisation at the rim
    slip_stiffness: float = 2.0  # C_κ, dμ/dκ at small slip, conservative (eq. 10: B·C·D ≈ 2.4–3.1 here)
    slip_floor: float = 0.005  # κ_0, slip of a free-rolling wheel (rolling resistance, tyre deflection)
    max_demand: float = 0.1  # μ_d above which the wheels slip too much to measure the ground
    brake_threshold: float = 1.0e5  # Pa: a wheel above this caliper pressure is braked
    still_speed: float = 0.05  # rad/s: all wheels slower than this (and no demand) → v = 0
    still_noise: float = 0.005  # m/s, 1σ of the zero-velocity update
    relaxation_length: float = 0.25  # m, B of eq. 13 (the machine's, from `estimate_from_signals`)
    still_window_s: float = 0.5  # s, the accelerometer must be calm over this window for a zero-velocity update
    gate: float = 4.0  # innovation gate in standard deviations
    rolling_window_s: float = 0.1  # s, window of the rim-vs-chassis acceleration check (a free wheel tracks a_x)
    proof_accel: float = 0.3  # m/s², |a_x| at which a wheel that follows the chassis shows it rolls (no drive torque)

    def __post_init__(self) -> None:
        for name in ("accel_noise", "bias_walk", "bias0_std", "speed0_std", "wheel_noise", "slip_stiffness",
                     "still_noise", "gate", "rolling_window_s", "still_window_s", "relaxation_length",
                     "proof_accel"):
            if not getattr(self, name) > 0:
                raise TcalError(f"ground-speed filter: {name} must be > 0, got {getattr(self, name)}")


@dataclass
class GroundSpeedEstimate:
    """Estimated ground speed on the input's time base, its 1σ, the accelerometer bias, and where it was seen."""

    time: np.ndarray
    speed: np.ndarray  # m/s
    speed_std: np.ndarray  # m/s, 1σ (smoothed when smooth=True)
    bias: np.ndarray  # m/s², estimated accelerometer bias
    measured: np.ndarray  # bool (n,): a wheel (or the zero-velocity update) corrected the speed here
    smoothed: bool
    warnings: list[str] = field(default_factory=list)  # e.g. the drive balance could not be used

    @property
    def measured_fraction(self) -> float:
        """Fraction of the samples with a wheel / zero-velocity measurement."""
        return float(np.mean(self.measured)) if len(self.measured) else 0.0

    @property
    def longest_gap_s(self) -> float:
        """Longest stretch (s) of pure IMU integration (between two measured samples, or to the ends)."""
        if not len(self.time) or self.measured.all():
            return 0.0
        edges = np.diff(np.concatenate([[0], (~self.measured).astype(np.int8), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        lo = self.time[np.maximum(starts - 1, 0)]
        hi = self.time[np.minimum(ends, len(self.time) - 1)]
        return float(np.max(hi - lo))

    def to_dict(self) -> dict[str, float]:
        return {"measured_fraction": self.measured_fraction, "longest_gap_s": self.longest_gap_s,
                "speed_std_max_m_s": float(np.max(self.speed_std)) if len(self.speed_std) else 0.0,
                "accel_bias_m_s2": float(np.median(self.bias)) if len(self.bias) else 0.0}


def traction_demand(drive_torque: np.ndarray | None, accel: np.ndarray, diff_ratio: float, r_d: float,
                    mass: float, g: float = 9.81) -> np.ndarray:
    """μ_d: the traction the wheels must transmit, over the weight.

    From the drive torque (eq. 2 summed over the wheels with Σ T_drive = R_diff T_E, eqs. 6–9) when the log has
    it, and never less than |a_x|/g (eq. 1 on flat ground: m a_x = ΣF_x − F_roll − F_p).
    """
    d = np.abs(np.asarray(accel, dtype=float)) / g
    if drive_torque is not None:
        d = np.maximum(d, np.abs(diff_ratio * np.asarray(drive_torque, dtype=float)) / (r_d * mass * g))
    return d


def estimate_ground_speed(time: np.ndarray, omega: np.ndarray, accel: np.ndarray, r_d: float, *,
                          demand: np.ndarray | None = None, brake_pressure: np.ndarray | None = None,
                          extra: tuple[np.ndarray, np.ndarray] | None = None,
                          params: GroundSpeedParams | None = None, smooth: bool = True,
                          demand_known: bool = True) -> GroundSpeedEstimate:
    """Ground speed from a_x (n,) m/s² and wheel speeds ω (n, 4) rad/s on a common time base (see the module).

    demand_known=False (no usable drive torque: the demand is only the |a_x|/g lower bound): a wheel that turns
    steadily on a chassis stalled against a pile looks like a free wheel at steady speed, so a wheel is a
    ground measurement only after it was seen to roll with the chassis (`proven_rolling`).

    demand: μ_d (n,) (`traction_demand`; None = 0); brake_pressure: (n, 4) Pa at the calipers (None = unbraked);
    extra: another speed measurement (z, R) (n,) each, NaN where there is none (e.g. `pile_speed_measurement`),
    used where no wheel measures.
    """
    p = params or GroundSpeedParams()
    t = np.asarray(time, dtype=float)
    w = np.asarray(omega, dtype=float)
    a = np.asarray(accel, dtype=float)
    n = len(t)
    if w.shape != (n, 4) or a.shape != (n,):
        raise TcalError(f"ground-speed filter: need ω (n, 4) and a_x (n,), got {w.shape} and {a.shape}")
    if n == 0:
        z0 = np.zeros(0)
        return GroundSpeedEstimate(t, z0, z0, z0, np.zeros(0, bool), smooth)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(w)) and np.all(np.isfinite(a))):
        raise TcalError("ground-speed filter: time, wheel speeds and a_x must be finite (fill gaps first)")
    dts = np.diff(t)
    if np.any(dts <= 0):
        raise TcalError("ground-speed filter: time must increase")
    mu_d = np.zeros(n) if demand is None else np.nan_to_num(np.asarray(demand, dtype=float), nan=np.inf)
    free = np.ones((n, 4), bool)
    if brake_pressure is not None:
        free = ~(np.nan_to_num(np.asarray(brake_pressure, dtype=float)) > p.brake_threshold)
    absw = np.where(free, np.abs(w), np.inf)
    j = np.argmin(absw, axis=1)
    has_free = np.isfinite(absw[np.arange(n), j])
    z_wheel = r_d * w[np.arange(n), j]
    # standing: every wheel held or turning slowly, no drive demand, and the accelerometer calm (within its bias
    # prior and `gate` × its noise) at every sample of a `still_window_s` window: wheels held while the chassis
    # still rocks on its tyres after a braked stop are not a standstill
    win = max(1, int(round(p.still_window_s / float(np.median(dts))))) if n > 1 else 1
    calm = maximum_filter1d(np.abs(a), size=win, mode="nearest") <= p.bias0_std + p.gate * p.accel_noise
    still = np.all(np.abs(w) < p.still_speed, axis=1) & (mu_d < p.max_demand) & calm
    kappa = np.where(np.isfinite(mu_d), mu_d, 0.0) / p.slip_stiffness + p.slip_floor
    rolls = rolls_with_chassis(t, r_d * w[np.arange(n), j], a, kappa, p)
    use_wheel = has_free & (mu_d < p.max_demand) & ~still & rolls
    if not demand_known:
        use_wheel &= proven_rolling(t, r_d * w[np.arange(n), j], a, kappa, mu_d, still, p)
    # the slip is no white noise: it holds while the tyre's slip does, B/|v| (eq. 13), so the samples within that
    # time carry one sample's information about it (its variance × the samples it spans; |v| ≥ 0.1 m/s)
    n_corr = (np.maximum(1.0, p.relaxation_length / np.maximum(np.abs(z_wheel), 0.1) / float(np.median(dts)))
              if n > 1 else np.ones(n))
    r_wheel = p.wheel_noise ** 2 + (kappa * z_wheel) ** 2 * n_corr
    z_x, r_x = (np.full(n, np.nan), np.full(n, np.nan)) if extra is None else map(np.asarray, extra)
    use_x = np.isfinite(z_x) & np.isfinite(r_x) & ~use_wheel & ~still

    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.H = np.array([[1.0, 0.0]])
    # the prior at the first sample is that sample's own slowest wheel (0 if all stand): a wheel seen later would
    # be this sample's speed only if the machine did not accelerate in between
    kf.x = np.array([0.0 if still[0] or not has_free[0] else z_wheel[0], 0.0])
    kf.P = np.diag([p.speed0_std ** 2, p.bias0_std ** 2])
    xs = np.empty((n, 2))
    Ps = np.empty((n, 2, 2))
    xp = np.empty((n, 2))  # priors x_{k|k-1} (with the control input) for the smoother
    Pp = np.empty((n, 2, 2))
    Fs = np.empty((n, 2, 2))
    measured = np.zeros(n, bool)
    for k in range(n):
        if k > 0:
            dt = dts[k - 1]
            F = np.array([[1.0, -dt], [0.0, 1.0]])
            kf.F = F
            kf.B = np.array([[dt], [0.0]])
            # a_x sampled: the trapezoid over the step, and as its error the change within the step (where in
            # the step it happened is unknown: an impact's jerk is integrated to ± Δa dt / 2)
            da = 0.5 * abs(a[k] - a[k - 1]) * dt
            kf.Q = np.diag([(p.accel_noise * dt) ** 2 + da ** 2, p.bias_walk ** 2 * dt])
            kf.predict(u=np.array([0.5 * (a[k - 1] + a[k])]))
            Fs[k] = F
        else:
            Fs[k] = np.eye(2)
        xp[k], Pp[k] = kf.x.copy(), kf.P.copy()
        if still[k] or use_wheel[k] or use_x[k]:
            z, r = ((0.0, p.still_noise ** 2) if still[k] else (z_wheel[k], r_wheel[k]) if use_wheel[k]
                    else (z_x[k], r_x[k]))
            s = kf.P[0, 0] + r
            # a standstill is not gated: held wheels and a calm accelerometer are the physics, and an estimate
            # that drifted while the machine was braked must not lock it out
            if still[k] or (z - kf.x[0]) ** 2 <= p.gate ** 2 * s:
                kf.update(np.array([z]), R=np.array([[r]]))
                measured[k] = True
        xs[k], Ps[k] = kf.x.copy(), kf.P.copy()
    if smooth and n > 1:
        xs, Ps = _rts(xs, Ps, xp, Pp, Fs)
    std = np.sqrt(np.maximum(Ps[:, 0, 0], 0.0))
    return GroundSpeedEstimate(t, xs[:, 0].copy(), std, xs[:, 1].copy(), measured, smooth)


def ls_slope(t: np.ndarray, x: np.ndarray, window_s: float, x_std: np.ndarray | float = 0.0
             ) -> tuple[np.ndarray, np.ndarray]:
    """Slope of a centred least-squares line through x over `window_s` (uniform time base t), and its variance
    for white noise of 1σ `x_std` per sample; the half window at each end uses the nearest full window."""
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    h = max(1, int(round(0.5 * window_s / dt)))
    k = np.arange(-h, h + 1) * dt
    wts = k / float(k @ k)
    xp = np.pad(np.asarray(x, dtype=float), h, mode="edge")
    var_in = np.pad(np.broadcast_to(np.asarray(x_std, dtype=float) ** 2, np.shape(x)), h, mode="edge")
    slope = np.convolve(xp, wts[::-1], mode="valid")
    var = np.convolve(var_in, (wts ** 2)[::-1], mode="valid")
    return slope, var


def rolls_with_chassis(t: np.ndarray, rim_speed: np.ndarray, accel: np.ndarray, kappa: np.ndarray,
                       params: GroundSpeedParams) -> np.ndarray:
    """True where the wheel's rim acceleration r_d ω̇ agrees with the accelerometer, as a wheel rolling at a
    steady slip must: r_d ω = (1 + κ) v → r_d ω̇ ≈ (1 + κ) v̇. A wheel the drive spins up (or a brake or the
    ground slows) faster than the chassis moves is not measuring the ground, whatever the traction demand says:
    at a torque step the tyre force lags the slip by the relaxation length (eq. 13), so a wheel can run
    tens of % ahead of the ground while the demand is small. Both slopes over `rolling_window_s`; the
    allowance is `gate` × their noise (σ_w per wheel sample, σ_a per accelerometer sample) plus κ |a|; the test
    must hold over ± `rolling_window_s` around the sample.
    """
    if len(t) < 3:
        return np.ones(len(t), bool)
    bad, _, _ = _roll_disagreement(t, rim_speed, accel, kappa, params)
    # over the whole neighbourhood: a wheel that rocks with the driveline matches a_x at its speed peaks only
    win = max(1, int(round(2 * params.rolling_window_s / float(np.median(np.diff(t))))) + 1)
    return ~maximum_filter1d(bad, size=win, mode="nearest")


def _roll_disagreement(t: np.ndarray, rim_speed: np.ndarray, accel: np.ndarray, kappa: np.ndarray,
                       p: GroundSpeedParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per sample: rim acceleration disagrees with a_x (bool), the window's mean a_x, the allowance's 1σ."""
    s_w, v_w = ls_slope(t, rim_speed, p.rolling_window_s, p.wheel_noise)
    a_bar, _ = ls_slope(t, np.cumsum(np.concatenate([[0.0], 0.5 * (accel[1:] + accel[:-1]) * np.diff(t)])),
                        p.rolling_window_s)  # slope of ∫a: the window's mean a_x
    dt = float(np.median(np.diff(t)))
    n_win = max(3, int(round(p.rolling_window_s / dt)) + 1)
    sd = np.sqrt(v_w + p.accel_noise ** 2 / n_win)
    bad = np.abs(s_w - a_bar) > p.gate * sd + kappa * np.abs(a_bar)
    return bad, a_bar, sd


def proven_rolling(t: np.ndarray, rim_speed: np.ndarray, accel: np.ndarray, kappa: np.ndarray, demand: np.ndarray,
                   still: np.ndarray, params: GroundSpeedParams) -> np.ndarray:
    """Where a wheel has been seen to roll with the chassis and has not parted from it since (for a log without a
    usable drive torque). Seen: the chassis accelerates or brakes (|mean a_x| ≥ `proof_accel` and above the check's
    noise) at a small demand (|a_x|/g < `max_demand`) and the rim follows it over ± `rolling_window_s`, or the
    machine stands still. Parted: any sample where the rim's acceleration disagrees with a_x (a wheel the drive
    spins up against a pile, eq. 13). A wheel spinning steadily on a stalled chassis is never seen to roll: the
    kinematics of wheel and chassis cannot tell it from a free wheel at steady speed — only the drive balance can.
    """
    p = params
    n = len(t)
    if n < 3:
        return np.zeros(n, bool)
    bad, a_bar, sd = _roll_disagreement(t, rim_speed, accel, kappa, p)
    win = max(1, int(round(2 * p.rolling_window_s / float(np.median(np.diff(t))))) + 1)
    parted = maximum_filter1d(bad, size=win, mode="nearest")
    seen = (~parted & (np.abs(a_bar) >= np.maximum(p.proof_accel, p.gate * sd)) & (demand < p.max_demand)) | still
    out = np.zeros(n, bool)
    ok = False
    for k in range(n):
        ok = bool(seen[k]) or (ok and not parted[k])
        out[k] = ok
    return out


def drive_balance_push_force(time: np.ndarray, omega: np.ndarray, accel: np.ndarray, drive_torque: np.ndarray,
                             brake_pressure: np.ndarray | None, machine) -> tuple[np.ndarray, np.ndarray]:
    """The resistance no flat-ground model explains, from the drive side (eq. 1 with eq. 2 summed over the wheels):
    F_ext = (R_diff T_E − Σ T_b,i − I_w Σ ω̇_i)/r_d − m a_x − f_rr m g — on a pile push that is F_p (eq. 5).

    On a grade the accelerometer reads the gravity component with the acceleration (specific force), so the grade
    does not enter F_ext. The brake torque T_b = k_b p of a turning wheel opposes its rotation; a held braked wheel's
    torque is unknown (NaN there). Returns F_ext (n,) N and the 1σ of its white noise per sample, from the data
    (median absolute first difference / (0.6745 √2)), for `pile_speed_measurement`.
    """
    from tcal.toolkit.params import G

    t = np.asarray(time, dtype=float)
    w = np.asarray(omega, dtype=float)
    ch, dl, wh = machine.chassis, machine.driveline, machine.wheel
    torque = dl.diff_ratio * np.asarray(drive_torque, dtype=float)
    if len(t) > 1:
        torque = torque - wh.inertia * np.gradient(w, t, axis=0).sum(axis=1)
    f = torque / wh.dynamic_radius - ch.mass * np.asarray(accel, dtype=float) - ch.rolling_resistance * ch.mass * G
    if brake_pressure is not None:
        pb = np.nan_to_num(np.asarray(brake_pressure, dtype=float))
        turning = np.abs(w) >= GroundSpeedParams().still_speed
        t_b = machine.brake.torque_per_pressure * pb * np.sign(w)
        f = f - np.where(turning, t_b, 0.0).sum(axis=1) / wh.dynamic_radius
        held = ((pb > GroundSpeedParams().brake_threshold) & ~turning).any(axis=1)
        f = np.where(held, np.nan, f)
    d = np.diff(f[np.isfinite(f)])
    sd = float(np.median(np.abs(d - np.median(d))) / (0.6745 * np.sqrt(2.0))) if len(d) > 2 else 0.0
    return f, np.full(len(t), sd)


def pile_speed_measurement(time: np.ndarray, push_force: np.ndarray, push_force_std: np.ndarray,
                           accel: np.ndarray, stiffness: float, damping: float, in_contact: np.ndarray, *,
                           window_s: float = 0.5, model_error: float = 0.5, floor: float = 0.02,
                           per_window: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Speed from the pile while in contact, eq. 5 differentiated: Ḟ_p = k_p v + c_p a → v = (Ḟ_p − c_p a)/k_p.

    Ḟ_p is the slope of a least-squares line through F_p over `window_s` (centred); its variance follows from
    the F_p estimate's 1σ. k_p and c_p need not be right: while the machine stalls against the pile v is
    small and an error of k_p scales it, so R = (σ_Ḟ/k_p)² + (model_error·z)² + floor². NaN outside contact.
    """
    t = np.asarray(time, dtype=float)
    fp = np.asarray(push_force, dtype=float)
    n = len(t)
    nan = np.full(n, np.nan)
    if n < 9:  # no window of 5 samples fits with its whole span in contact: no pile measurement
        return nan, nan.copy()
    dt = float(np.median(np.diff(t)))
    # a log shorter than twice the window: the window shrinks to the data (a sample is measured only if its whole
    # window lies inside the log's inner part, [2h, n − 1 − 2h]; np.convolve's "same" would otherwise return the
    # window's length, not the log's)
    h = min(max(2, int(round(0.5 * window_s / dt))), (n - 1) // 4)
    k = np.arange(-h, h + 1) * dt
    w = k / float(k @ k)  # LS slope weights
    slope = np.convolve(fp, w[::-1], mode="same")
    var = np.convolve(np.asarray(push_force_std, dtype=float) ** 2, (w ** 2)[::-1], mode="same")
    z = (slope - damping * np.asarray(accel, dtype=float)) / stiffness
    r = var / stiffness ** 2 + (model_error * z) ** 2 + floor ** 2
    if per_window:  # the model error is shared by the 2h + 1 samples of a window: one window, one measurement
        r = var / stiffness ** 2 + ((model_error * z) ** 2 + floor ** 2) * (2 * h + 1)
    ok = np.asarray(in_contact, bool).copy()
    ok[:h] = False
    ok[-h:] = False
    inner = np.convolve(ok.astype(float), np.ones(2 * h + 1), mode="same") >= 2 * h + 1  # whole window in contact
    return np.where(inner, z, np.nan), np.where(inner, r, np.nan)


def _rts(xs: np.ndarray, Ps: np.ndarray, xp: np.ndarray, Pp: np.ndarray, Fs: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray]:
    """Rauch–Tung–Striebel backward pass using the forward priors (which contain the control input)."""
    x, P = xs.copy(), Ps.copy()
    for k in range(len(xs) - 2, -1, -1):
        C = Ps[k] @ Fs[k + 1].T @ np.linalg.inv(Pp[k + 1])
        x[k] = xs[k] + C @ (x[k + 1] - xp[k + 1])
        P[k] = Ps[k] + C @ (P[k + 1] - Pp[k + 1]) @ C.T
    return x, P


def estimate_from_signals(signals, machine, *, params: GroundSpeedParams | None = None, smooth: bool = True,
                          source: str = "<signals>", rate: float = 100.0) -> GroundSpeedEstimate:
    """`estimate_ground_speed` on a decoded signals table (any time base: sparse columns are interpolated
    onto a uniform `rate` grid and the estimate is returned on the table's own `time`).

    Needs accel_x and the four wheel speeds; a TcalError names the missing channels.
    """
    from tcal.toolkit.vehicle import WHEELS

    need = ["accel_x", *(f"wheel_speed_{x}" for x in WHEELS)]
    missing = [c for c in need if c not in signals.columns or not signals[c].notna().any()]
    if missing:
        raise TcalError(f"no radar (vehicle_speed) and no {', '.join(missing)}: the ground speed cannot be "
                        "estimated", path=source)
    t_all = signals["time"].to_numpy(float)
    grid = np.arange(t_all[0], t_all[-1] + 0.5 / rate, 1.0 / rate) if len(t_all) > 1 else t_all.copy()

    def on_grid(col: str) -> np.ndarray:
        v = signals[col].to_numpy(float)
        ok = np.isfinite(v)
        return np.interp(grid, t_all[ok], v[ok])

    omega = np.stack([on_grid(f"wheel_speed_{x}") for x in WHEELS], axis=1)
    accel = on_grid("accel_x")
    torque = on_grid("drive_torque") if "drive_torque" in signals and signals["drive_torque"].notna().any() else None
    warnings: list[str] = []
    reason = drive_torque_unusable(torque, machine)
    if reason:
        torque = None
        warnings.append(f"drive_torque {reason}: the drive balance (eq. 1/2) cannot be used — no pile measurement, "
                        "and a wheel counts as a ground measurement only after it was seen to roll with the "
                        "chassis; during a push the estimate is the integrated a_x and its 1σ grows accordingly")
    cols = [f"brake_pressure_{x}" for x in WHEELS]
    brake = (np.stack([on_grid(c) for c in cols], axis=1)
             if all(c in signals and signals[c].notna().any() for c in cols) else None)
    if brake is None and "foot_brake_pressure" in signals and signals["foot_brake_pressure"].notna().any():
        brake = np.repeat(on_grid("foot_brake_pressure")[:, None], 4, axis=1)
    ch, dl, r_d = machine.chassis, machine.driveline, machine.wheel.dynamic_radius
    demand = traction_demand(torque, accel, dl.diff_ratio, r_d, ch.mass)
    p = params or GroundSpeedParams(relaxation_length=machine.wheel.relaxation_length)
    pile = None
    if torque is not None and len(grid) > 10:
        # the pile from the drive side: while the wheels push against a resistance (F_ext above the demand at
        # which the wheels stop measuring the ground) eq. 5 gives the speed, v = (Ḟ_p − c_p a)/k_p
        f_ext, f_std = drive_balance_push_force(grid, omega, accel, torque, brake, machine)
        from tcal.toolkit.params import G
        contact = np.nan_to_num(f_ext, nan=-np.inf) > p.max_demand * ch.mass * G
        pile = pile_speed_measurement(grid, np.nan_to_num(f_ext), f_std, accel, machine.pile.stiffness,
                                      machine.pile.damping, contact, per_window=True)
    est = estimate_ground_speed(grid, omega, accel, r_d, demand=demand, brake_pressure=brake, extra=pile,
                                params=p, smooth=smooth, demand_known=torque is not None)
    est.warnings = warnings
    if len(grid) == len(t_all) and np.allclose(grid, t_all):
        return est
    back = np.interp
    meas = np.interp(t_all, grid, est.measured.astype(float)) > 0.5
    return GroundSpeedEstimate(t_all, back(t_all, grid, est.speed), back(t_all, grid, est.speed_std),
                               back(t_all, grid, est.bias), meas, smooth, warnings)


#: a drive torque whose largest |T| over the log is below this share of [drive] stall_torque is no drive torque
#: of that machine (a DBC scale giving kN·m as N·m: 0.1 %); a loader's drive reaches well above it on any move
DRIVE_TORQUE_MIN_SHARE = 0.05
#: a logged drive torque above this multiple of the machine file's stall torque is another machine's log (a
#: converter delivers at most its stall torque, eq. 12)
TORQUE_OVER_STALL_MAX = 1.5


def drive_torque_unusable(torque: np.ndarray | None, machine) -> str | None:
    """Why the log's drive torque cannot enter the drive balance (None if it can): missing, or its largest |T|
    below `DRIVE_TORQUE_MIN_SHARE` of the machine's stall torque."""
    if torque is None or not np.isfinite(torque).any():
        return "is missing (no such channel in the log or the map)"
    peak = float(np.nanmax(np.abs(torque)))
    stall = machine.drive.stall_torque
    if stall > 0 and peak < DRIVE_TORQUE_MIN_SHARE * stall:
        return (f"reaches only max |T| {peak:.4g} N·m, {100 * peak / stall:.2g} % of [drive] stall_torque "
                f"{stall:.4g} N·m (below {100 * DRIVE_TORQUE_MIN_SHARE:g} %: a wrong DBC scale or unit?)")
    return None


def torque_over_stall(torque: np.ndarray, machine) -> float | None:
    """The drive torque peak (99th percentile of |T|, as replay's `machine_mismatch`) if it exceeds
    `TORQUE_OVER_STALL_MAX` × the machine's stall torque — the log is not that machine's — else None."""
    tq = np.asarray(torque, dtype=float)
    tq = np.abs(tq[np.isfinite(tq)])
    stall = machine.drive.stall_torque
    if tq.size and stall > 0:
        peak = float(np.percentile(tq, 99))
        if peak > TORQUE_OVER_STALL_MAX * stall:
            return peak
    return None


def decode_with_speed_estimate(log_path, out_path, dbc=None, mapping=None, *, machine=None, absolute_time=False,
                               **options) -> dict:
    """`tcal decode --speed-estimate`: decode, add `vehicle_speed_est` (m/s, wheels + IMU + the pile from the drive
    balance) and its 1σ `vehicle_speed_est_std`, and write atomically;
    `absolute_time` adds the UTC `timestamp` column as decode's own table does.

    `machine`: MachineParams, a machine file, or None → the reference machine file next to the log, else the
    built-in one (as replay; a note says when it is the built-in one).

    Returns the decode stats with `speed_estimate` (measured fraction, longest IMU-only gap, largest 1σ, bias),
    `warnings` (the drive torque unusable for the drive balance, or another machine's) and extra `notes`.
    """
    from tcal.toolkit.io.decode import add_timestamp, check_matches, decode_log, table_outputs, write_signals
    from tcal.toolkit.io.reference import builtin_file, decode_files, reference_file
    from tcal.toolkit.outputs import check_outputs
    from tcal.toolkit.params import MachineParams, load_machine

    builtin = False
    if not isinstance(machine, MachineParams):
        machine_file = reference_file("machine", log_path, machine)
        builtin = machine is None and machine_file == builtin_file("machine")
        machine = load_machine(machine_file)
    check_outputs(table_outputs(out_path), inputs=[log_path, dbc, mapping])
    dbc_p, map_p = decode_files(log_path, dbc, mapping)
    result = decode_log(log_path, dbc_p, map_p, **options)
    check_matches(result.stats, log_path, dbc_p)
    sig = result.signals.copy()
    est = estimate_from_signals(sig, machine, source=str(log_path))
    warnings = list(est.warnings)
    if "drive_torque" in sig:
        peak = torque_over_stall(sig["drive_torque"].to_numpy(float), machine)
        if peak is not None:
            stall = machine.drive.stall_torque
            warnings.insert(0, f"the log's drive torque reaches {peak:.4g} N·m, {peak / stall:.1f} × the machine "
                            f"file's stall torque ([drive] stall_torque {stall:.4g} N·m, machine {machine.name!r}): "
                            "this log is not that machine's — pass its machine file (--machine); the speed "
                            "estimate uses its wheel radius, mass and tyre")
    sig["vehicle_speed_est"] = est.speed
    sig["vehicle_speed_est_std"] = est.speed_std
    if absolute_time:
        sig = add_timestamp(sig, result.stats["start_time_utc"], log_path)
    write_signals(sig, out_path, units={**result.stats["units"], "vehicle_speed_est": "m/s",
                                        "vehicle_speed_est_std": "m/s"},
                  start_time_utc=result.stats["start_time_utc"], source=str(log_path))  # as decode's own table
    stats = dict(result.stats, output=str(out_path), rows=int(len(sig)))
    stats["channels"] = [*stats["channels"], "vehicle_speed_est", "vehicle_speed_est_std"]
    stats["speed_estimate"] = est.to_dict()
    stats["warnings"] = [*stats.get("warnings", []), *warnings]
    if builtin:
        stats["notes"] = [f"machine: the built-in {machine.chassis.mass / 1000:.1f} t reference machine (no "
                          "--machine, no tcal.toml naming one, no reference_machine.toml next to the log)",
                          *stats["notes"]]
    return stats
