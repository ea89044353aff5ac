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
  of eq. 10), so R = σ_w² + ((κ + κ_0) z)²: the measurement is as good as the slip is small. An update
  whose innovation exceeds `gate` standard deviations is refused (a spinning or skidding wheel).
* zero-velocity update: all four wheels below `still_speed` with no drive demand → z = 0 (a loader does
  not slide with its wheels stopped).

Offline (replay, `tcal decode`) the forward pass is followed by a Rauch–Tung–Striebel smoother. filterpy's
`rts_smoother` forms the prediction as F x and so drops the control input B u (the measured a_x); the
smoother here uses the forward pass's own priors x_{k+1|k}, which include it. While every wheel slips (a
pile push) the estimate is the integrated IMU and its variance grows; `speed_std` is that 1σ, which
replay turns into a wider interval.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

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
    gate: float = 4.0  # innovation gate in standard deviations

    def __post_init__(self) -> None:
        for name in ("accel_noise", "bias_walk", "bias0_std", "speed0_std", "wheel_noise", "slip_stiffness",
                     "still_noise", "gate"):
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
                          params: GroundSpeedParams | None = None, smooth: bool = True) -> GroundSpeedEstimate:
    """Ground speed from a_x (n,) m/s² and wheel speeds ω (n, 4) rad/s on a common time base (see the module).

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
    still = np.all(np.abs(w) < p.still_speed, axis=1) & (mu_d < p.max_demand)
    use_wheel = has_free & (mu_d < p.max_demand) & ~still
    kappa = np.where(np.isfinite(mu_d), mu_d, 0.0) / p.slip_stiffness + p.slip_floor
    r_wheel = p.wheel_noise ** 2 + (kappa * z_wheel) ** 2
    z_x, r_x = (np.full(n, np.nan), np.full(n, np.nan)) if extra is None else map(np.asarray, extra)
    use_x = np.isfinite(z_x) & np.isfinite(r_x) & ~use_wheel & ~still

    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.H = np.array([[1.0, 0.0]])
    first = int(np.argmax(use_wheel | still)) if (use_wheel | still).any() else 0
    kf.x = np.array([0.0 if still[first] else z_wheel[first], 0.0]) if (use_wheel | still).any() \
        else np.array([0.0, 0.0])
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
            kf.Q = np.diag([(p.accel_noise * dt) ** 2, p.bias_walk ** 2 * dt])
            kf.predict(u=np.array([a[k - 1]]))
            Fs[k] = F
        else:
            Fs[k] = np.eye(2)
        xp[k], Pp[k] = kf.x.copy(), kf.P.copy()
        if still[k] or use_wheel[k] or use_x[k]:
            z, r = ((0.0, p.still_noise ** 2) if still[k] else (z_wheel[k], r_wheel[k]) if use_wheel[k]
                    else (z_x[k], r_x[k]))
            s = kf.P[0, 0] + r
            if (z - kf.x[0]) ** 2 <= p.gate ** 2 * s:
                kf.update(np.array([z]), R=np.array([[r]]))
                measured[k] = True
        xs[k], Ps[k] = kf.x.copy(), kf.P.copy()
    if smooth and n > 1:
        xs, Ps = _rts(xs, Ps, xp, Pp, Fs)
    std = np.sqrt(np.maximum(Ps[:, 0, 0], 0.0))
    return GroundSpeedEstimate(t, xs[:, 0].copy(), std, xs[:, 1].copy(), measured, smooth)


def pile_speed_measurement(time: np.ndarray, push_force: np.ndarray, push_force_std: np.ndarray,
                           accel: np.ndarray, stiffness: float, damping: float, in_contact: np.ndarray, *,
                           window_s: float = 0.5, model_error: float = 0.5, floor: float = 0.02
                           ) -> tuple[np.ndarray, np.ndarray]:
    """Speed from the pile while in contact, eq. 5 differentiated: Ḟ_p = k_p v + c_p a → v = (Ḟ_p − c_p a)/k_p.

    Ḟ_p is the slope of a least-squares line through F_p over `window_s` (centred); its variance follows from
    the F_p estimate's 1σ. k_p and c_p need not be right: while the machine stalls against the pile v is
    small and an error of k_p scales it, so R = (σ_Ḟ/k_p)² + (model_error·z)² + floor². NaN outside contact.
    """
    t = np.asarray(time, dtype=float)
    fp = np.asarray(push_force, dtype=float)
    dt = float(np.median(np.diff(t)))
    h = max(2, int(round(0.5 * window_s / dt)))
    k = np.arange(-h, h + 1) * dt
    w = k / float(k @ k)  # LS slope weights
    slope = np.convolve(fp, w[::-1], mode="same")
    var = np.convolve(np.asarray(push_force_std, dtype=float) ** 2, (w ** 2)[::-1], mode="same")
    z = (slope - damping * np.asarray(accel, dtype=float)) / stiffness
    r = var / stiffness ** 2 + (model_error * z) ** 2 + floor ** 2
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
    cols = [f"brake_pressure_{x}" for x in WHEELS]
    brake = (np.stack([on_grid(c) for c in cols], axis=1)
             if all(c in signals and signals[c].notna().any() for c in cols) else None)
    if brake is None and "foot_brake_pressure" in signals and signals["foot_brake_pressure"].notna().any():
        brake = np.repeat(on_grid("foot_brake_pressure")[:, None], 4, axis=1)
    ch, dl, r_d = machine.chassis, machine.driveline, machine.wheel.dynamic_radius
    demand = traction_demand(torque, accel, dl.diff_ratio, r_d, ch.mass)
    est = estimate_ground_speed(grid, omega, accel, r_d, demand=demand, brake_pressure=brake, params=params,
                                smooth=smooth)
    if len(grid) == len(t_all) and np.allclose(grid, t_all):
        return est
    back = np.interp
    meas = np.interp(t_all, grid, est.measured.astype(float)) > 0.5
    return GroundSpeedEstimate(t_all, back(t_all, grid, est.speed), back(t_all, grid, est.speed_std),
                               back(t_all, grid, est.bias), meas, smooth)


def decode_with_speed_estimate(log_path, out_path, dbc=None, mapping=None, *, machine=None, absolute_time=False,
                               **options) -> dict:
    """`tcal decode --speed-estimate`: decode, add `vehicle_speed_est` (m/s, wheels + IMU) and write atomically;
    `absolute_time` adds the UTC `timestamp` column as decode's own table does.

    Returns the decode stats with `speed_estimate` (measured fraction, longest IMU-only gap, largest 1σ, bias).
    """
    from tcal.toolkit.io.decode import add_timestamp, check_matches, decode_log, table_outputs, write_signals
    from tcal.toolkit.io.reference import decode_files
    from tcal.toolkit.outputs import check_outputs
    from tcal.toolkit.params import MachineParams

    check_outputs(table_outputs(out_path), inputs=[log_path, dbc, mapping])
    dbc_p, map_p = decode_files(log_path, dbc, mapping)
    result = decode_log(log_path, dbc_p, map_p, **options)
    check_matches(result.stats, log_path, dbc_p)
    sig = result.signals.copy()
    est = estimate_from_signals(sig, machine or MachineParams(), source=str(log_path))
    sig["vehicle_speed_est"] = est.speed
    if absolute_time:
        sig = add_timestamp(sig, result.stats["start_time_utc"], log_path)
    write_signals(sig, out_path, units={**result.stats["units"], "vehicle_speed_est": "m/s"},
                  start_time_utc=result.stats["start_time_utc"], source=str(log_path))  # as decode's own table
    stats = dict(result.stats, output=str(out_path), rows=int(len(sig)))
    stats["channels"] = [*stats["channels"], "vehicle_speed_est"]
    stats["speed_estimate"] = est.to_dict()
    return stats
