"""What replay identifies from a log: the push phase, the drive-torque curve and the pile."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tcal.toolkit.errors import TcalError

PUSH_MIN_FORCE_N = 2000.0
PUSH_REL_THRESHOLD = 0.1
PUSH_MIN_DURATION_S = 1.0
PUSH_MERGE_GAP_S = 0.5


@dataclass(frozen=True)
class PushPhase:
    """Indices (inclusive) and times (s) of the push: pile contact to the end of the push."""

    i_start: int
    i_end: int
    t_start: float
    t_end: float
    threshold_N: float
    n_pushes: int = 1  # pushes found in the log

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


def push_segments(time: np.ndarray, push_force: np.ndarray, threshold: float,
                  merge_gap_s: float = PUSH_MERGE_GAP_S) -> list[tuple[int, int]]:
    """Runs (first, last index) where F_p > threshold; runs separated by less than `merge_gap_s` are joined."""
    above = np.asarray(push_force) > threshold
    if not above.any():
        return []
    edges = np.diff(np.concatenate([[0], above.astype(np.int8), [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1
    runs: list[tuple[int, int]] = [(int(starts[0]), int(ends[0]))]
    for a, b in zip(starts[1:], ends[1:], strict=True):
        if time[a] - time[runs[-1][1]] < merge_gap_s:
            runs[-1] = (runs[-1][0], int(b))
        else:
            runs.append((int(a), int(b)))
    return runs


def _threshold(fp: np.ndarray) -> tuple[float, float]:
    peak = float(fp.max()) if fp.size else 0.0
    return max(PUSH_MIN_FORCE_N, PUSH_REL_THRESHOLD * peak), peak


def find_pushes(time: np.ndarray, push_force: np.ndarray, *, source: str = "log") -> list[PushPhase]:
    """Every push of a log (a loading cycle: approach, push, back off, push again …), in time order.

    A push is where F_p exceeds max(2 kN, 10 % of the log's peak), dips shorter than 0.5 s joined, lasting at
    least 1 s; a log without one is a TcalError (no report claims a gain without a push).
    """
    fp = np.nan_to_num(np.asarray(push_force, dtype=float), nan=0.0)
    thr, peak = _threshold(fp)
    runs = push_segments(time, fp, thr) if peak > PUSH_MIN_FORCE_N else []
    if not runs:
        raise TcalError(f"no push phase: the estimated pushing force never exceeds {PUSH_MIN_FORCE_N:.0f} N "
                        f"(peak {peak:.0f} N)", path=source)
    long = [r for r in runs if time[r[1]] - time[r[0]] >= PUSH_MIN_DURATION_S]
    if not long:
        dur = max(float(time[b] - time[a]) for a, b in runs)
        raise TcalError(f"no push phase: the longest push lasts only {dur:.2f} s (need ≥ {PUSH_MIN_DURATION_S:g} s)",
                        path=source)
    return [PushPhase(a, b, float(time[a]), float(time[b]), thr, len(long)) for a, b in long]


def find_push(time: np.ndarray, push_force: np.ndarray, *, source: str = "log",
              near: tuple[float, float] | None = None) -> PushPhase:
    """The push: where F_p exceeds max(2 kN, 10 % of its peak), pile contact to the end of the push.

    Of several pushes, the one overlapping the window `near` (t0, t1) most, else the longest (the latest of
    equals); see `find_pushes`.
    """
    phases = find_pushes(time, push_force, source=source)
    if near is not None:
        def overlap(p: PushPhase) -> float:
            return min(p.t_end, near[1]) - max(p.t_start, near[0])

        return max(phases, key=lambda p: (overlap(p), p.duration))
    return max(phases, key=lambda p: (p.duration, p.i_start))


@dataclass(frozen=True)
class DriveCurve:
    """T_E = r² stall_torque (1 − ω_DS/(r free_speed)), r = ω_e/engine_ref (`vehicle.converter_torque_engine`);
    `r2` of the fit. engine_ref None: no engine speed was used (r = 1, the plain line)."""

    stall_torque: float
    free_speed: float
    r2: float
    identified: bool
    note: str = ""
    engine_ref: float | None = None  # rad/s, engine speed at which stall_torque / free_speed hold


def fit_drive_curve(shaft_speed: np.ndarray, torque: np.ndarray, engine_speed: np.ndarray | None = None, *,
                    min_r2: float = 0.8) -> DriveCurve:
    """Least squares of the logged T_E on the converter characteristic; identified when the torque falls with
    speed (slope < 0, R² ≥ min_r2).

    With the engine speed ω_e (the operator's throttle through the governor), the affinity law of a converter
    with constant capacity factor K and a torque ratio linear in the speed ratio SR = ω_DS/ω_e gives
    T_E = TR(SR) (ω_e/K)² = c₀ ω_e² + c₁ ω_e ω_DS, linear in (c₀, c₁); at the reference speed ω_ref (the 95th
    percentile of ω_e: full pedal) T_stall = c₀ ω_ref² and ω_free = −c₀ ω_ref / c₁. Without it the line
    T_E = T_stall (1 − ω_DS/ω_free). The closed-loop replay needs the curve: braking a spinning wheel set lowers
    the driveshaft speed, and a converter then delivers more torque — replaying the logged torque instead would
    cap the force at the logged value; and with the engine speed the replay sees the operator's throttle too.
    """
    w = np.asarray(shaft_speed, dtype=float)
    tq = np.asarray(torque, dtype=float)
    we = None if engine_speed is None else np.asarray(engine_speed, dtype=float)
    ok = np.isfinite(w) & np.isfinite(tq) & (True if we is None else np.isfinite(we) & (we > 0))
    w, tq = w[ok], tq[ok]
    if we is not None:
        we = we[ok]
    if len(w) < 10 or np.ptp(w) < 1.0:
        return DriveCurve(float(np.nanmean(tq)) if len(tq) else 0.0, np.inf, 0.0, False,
                          "driveshaft speed hardly varies: torque–speed curve not identifiable")
    ref = 1.0 if we is None else float(np.percentile(we, 95))
    r = np.ones_like(w) if we is None else we / ref
    A = np.stack([r * r, r * w], axis=1)  # T_E = a r² + b r ω_DS; r ≡ 1: the line a + b ω_DS
    (a, b), *_ = np.linalg.lstsq(A, tq, rcond=None)
    res = tq - A @ np.array([a, b])
    r2 = 1.0 - float(res @ res) / max(float(((tq - tq.mean()) ** 2).sum()), 1e-300)
    eref = None if we is None else ref
    if b >= 0 or a <= 0 or r2 < min_r2:
        return DriveCurve(float(a), np.inf, r2, False,
                          f"logged torque does not fall with driveshaft speed (slope {b:.3g} N·m·s, R² {r2:.2f})",
                          eref)
    return DriveCurve(float(a), float(-a / b), r2, True, "", eref)


@dataclass(frozen=True)
class PileFit:
    """Eq. 5 parameters fitted to the estimated push force: F_p = k_p x_p + c_p ẋ_p (x_p from pile contact)."""

    stiffness: float
    damping: float
    r2: float
    identified: bool


def fit_pile(time: np.ndarray, v_x: np.ndarray, push_force: np.ndarray, phase: PushPhase,
             default: tuple[float, float]) -> PileFit:
    """Non-negative least squares of F_p on (x_p, ẋ_p) over the push; falls back to `default` if R² < 0.5."""
    from scipy.optimize import nnls

    sl = slice(phase.i_start, phase.i_end + 1)
    t, v, fp = time[sl], v_x[sl], push_force[sl]
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    A = np.stack([x, v], axis=1)
    (k, c), _ = nnls(A, fp)
    res = fp - A @ np.array([k, c])
    r2 = 1.0 - float(res @ res) / max(float(((fp - fp.mean()) ** 2).sum()), 1e-300)
    if r2 < 0.5 or k <= 0:
        return PileFit(default[0], default[1], r2, False)
    return PileFit(float(k), float(c), r2, True)


DRIVE_LAG_MAX_S = 0.3  # the drive torque's lag against the wheel speeds is searched within ±this
DRIVE_LAG_STEP_S = 0.01  # one 100 Hz sample
DRIVE_LAG_MIN_S = 0.03  # a lag below this (three samples) is left alone
DRIVE_LAG_GAIN = 2.0  # aligning must cut the converter fit's unexplained variance 1 − R² by at least this factor


@dataclass(frozen=True)
class DriveLag:
    """How late the logged drive torque is against the wheel speeds (s; > 0: the torque lags), from the converter
    characteristic: the fit's R² unshifted (`r2_logged`) and at the best shift (`r2_aligned`); `significant` when
    the lag is at least DRIVE_LAG_MIN_S and aligning cuts 1 − R² by DRIVE_LAG_GAIN."""

    lag_s: float
    r2_logged: float
    r2_aligned: float
    significant: bool


def drive_lag(time: np.ndarray, shaft_speed: np.ndarray, torque: np.ndarray, engine_speed: np.ndarray | None,
              window: np.ndarray) -> DriveLag:
    """The shift of the drive torque (and the engine speed with it: one ECU's message) that best fits the converter
    characteristic T_E = c₀ ω_e² + c₁ ω_e ω_DS to the driveshaft speed over `window` (`fit_drive_curve`).

    A torque converter's torque follows its speed ratio instantaneously (the turbine's inertia is in the
    driveline, not in T_E), so a drive torque read late against the wheel speeds shows as a lower R²: at pile
    contact the wheels slow and the converter's torque rises within tens of ms. A 100 ms lag of the drive-torque
    channel made replay predict +118 % for a true +47 %; the fit's R² falls from 0.999 to 0.95 there.
    """
    t = np.asarray(time, dtype=float)
    tq = np.asarray(torque, dtype=float)
    we = None if engine_speed is None else np.asarray(engine_speed, dtype=float)

    def r2_at(lag: float) -> float:
        tq_s = np.interp(t + lag, t, tq)  # the torque that belongs to time t, read `lag` later
        we_s = None if we is None else np.interp(t + lag, t, we)[window]
        return fit_drive_curve(shaft_speed[window], tq_s[window], we_s).r2

    n = int(round(DRIVE_LAG_MAX_S / DRIVE_LAG_STEP_S))
    lags = np.arange(-n, n + 1) * DRIVE_LAG_STEP_S
    r2 = np.array([r2_at(float(x)) for x in lags])
    r2 = np.where(np.isfinite(r2), r2, -np.inf)
    k = int(np.argmax(r2))
    r0, rb = float(r2[n]), float(r2[k])
    sig = bool(abs(lags[k]) >= DRIVE_LAG_MIN_S - 1e-9 and rb > 0 and (1.0 - r0) >= DRIVE_LAG_GAIN * (1.0 - rb))
    return DriveLag(float(lags[k]), r0, rb, sig)


WHEEL_LAG_MIN_SPREAD = 0.5  # m/s of ground-speed change the rolling rows must span for the wheels' lag to be told
ROLLING_DEMAND_MAX = 0.1  # traction demand R |T_E| / (r_d m g) below which a wheel rolls with the ground


@dataclass(frozen=True)
class WheelLag:
    """How late the wheel speeds are against the radar's ground speed (s; > 0: the wheels lag), from the rows where
    the wheels roll with the ground; `identified` False when those rows do not span WHEEL_LAG_MIN_SPREAD of speed
    change (a push approached at constant speed), `significant` as `DriveLag`'s, on the rolling residual."""

    lag_s: float
    rows: int
    identified: bool
    significant: bool


def wheel_lag(time: np.ndarray, omega: np.ndarray, v_x: np.ndarray, rolling: np.ndarray,
              dynamic_radius: float) -> WheelLag:
    """The shift of the wheel speeds that best makes the rolling wheels' mean rim speed r_d ω̄ equal the ground speed
    v over the `rolling` rows (unbraked, little traction demand, moving): a wheel rolling without slip has
    r_d ω = v (eq. 13 at κ = 0), so a lag shows as r_d ω̄(t) = v(t − lag) while the machine speeds up or slows."""
    t = np.asarray(time, dtype=float)
    rim = dynamic_radius * np.asarray(omega, dtype=float).mean(axis=1)
    v = np.asarray(v_x, dtype=float)
    n = int(round(DRIVE_LAG_MAX_S / DRIVE_LAG_STEP_S))
    lags = np.arange(-n, n + 1) * DRIVE_LAG_STEP_S
    inner = rolling & (t >= t[0] + DRIVE_LAG_MAX_S) & (t <= t[-1] - DRIVE_LAG_MAX_S)
    if inner.sum() < 50 or np.ptp(v[inner]) < WHEEL_LAG_MIN_SPREAD:
        return WheelLag(0.0, int(inner.sum()), False, False)
    ssr = np.array([float(np.sum((np.interp(t[inner] + x, t, rim) - v[inner]) ** 2)) for x in lags])
    k = int(np.argmin(ssr))
    sig = bool(abs(lags[k]) >= DRIVE_LAG_MIN_S - 1e-9 and ssr[n] >= DRIVE_LAG_GAIN * max(ssr[k], 1e-300))
    return WheelLag(float(lags[k]), int(inner.sum()), True, sig)


PRESSURE_LAG_MIN_S = 0.05  # the implement sensors' own first-order lag (≈ 20 ms) is the calibration's, left alone


@dataclass(frozen=True)
class ShiftFit:
    """The shift (s) of a signal x that best matches y over a window (least squares), and the SSR ratio
    unshifted / shifted; `significant` when |shift| ≥ the given minimum and the ratio ≥ DRIVE_LAG_GAIN."""

    lag_s: float
    ssr_ratio: float
    significant: bool


def best_shift(time: np.ndarray, x: np.ndarray, y: np.ndarray, window: np.ndarray, min_lag: float) -> ShiftFit:
    """x(t + lag) ≈ y(t) over `window`, lag within ±DRIVE_LAG_MAX_S in 10 ms steps (x lags y by `lag` > 0)."""
    t = np.asarray(time, dtype=float)
    n = int(round(DRIVE_LAG_MAX_S / DRIVE_LAG_STEP_S))
    lags = np.arange(-n, n + 1) * DRIVE_LAG_STEP_S
    ok = window & np.isfinite(y)
    if ok.sum() < 50:
        return ShiftFit(0.0, 1.0, False)
    ssr = np.array([float(np.sum((np.interp(t[ok] + s, t, x) - y[ok]) ** 2)) for s in lags])
    k = int(np.argmin(ssr))
    ratio = float(ssr[n] / max(ssr[k], 1e-300))
    return ShiftFit(float(lags[k]), ratio, bool(abs(lags[k]) >= min_lag - 1e-9 and ratio >= DRIVE_LAG_GAIN))


ACCEL_SMOOTH_S = 0.2  # moving-average span for comparing a speed's rate of change with the accelerometer
TIMING_TOL_S = 0.03  # a channel within this of the accelerometer's time counts as on time


def accel_shift(time: np.ndarray, speed: np.ndarray, accel: np.ndarray, window: np.ndarray) -> ShiftFit:
    """How late a speed channel is against the accelerometer a_x (s; > 0: the speed lags): the shift of its rate of
    change d(speed)/dt that best matches a_x over `window`, both smoothed over ACCEL_SMOOTH_S alike (so the
    smoothing delays neither). The accelerometer is a third reference, independent of both the radar and the
    wheel speeds, so it tells which of the two is late when they disagree."""
    t = np.asarray(time, dtype=float)
    n = max(1, int(round(ACCEL_SMOOTH_S / max(float(np.median(np.diff(t))), 1e-6))))
    k = np.ones(n) / n
    rate = np.convolve(np.gradient(np.asarray(speed, dtype=float), t), k, mode="same")
    a = np.convolve(np.nan_to_num(np.asarray(accel, dtype=float)), k, mode="same")
    return best_shift(t, rate, a, window, TIMING_TOL_S)
