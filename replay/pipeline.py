"""`tcal replay`: predict the traction gain of a field log with PID + augmented extremum seeking.

Pipeline (issues 6, 12): decode → every push of the log (coarse, on the static F_p estimate) → per push
(`replay_push`): push force (cylinder pressures, RTS-smoothed Kalman filter) → slip, loads and fused ΣF_x →
dynamic radius identified from the push → surface (Magic Formula fit with interval, or `--tire`) → the same
identification with each uncertain machine parameter at ±1σ → replay the model from the log's state at the
start of the push, once open loop with the logged torque and foot brake (consistency check), and once with
PID + ES for the fitted surface, its draws and the ±1σ machines in one batch, the drive torque following the
torque–speed curve identified from the log → report per push with intervals and an uncertainty budget.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from tcal.estimators.ground_speed import DRIVE_TORQUE_MIN_SHARE, TORQUE_OVER_STALL_MAX
from tcal.toolkit.control import FEEDBACKS, SETTLING_NOISE, Controller, ESParams, FeedbackParams, PIDParams
from tcal.toolkit.errors import TcalError
from tcal.toolkit.filters import zero_phase_lowpass
from tcal.toolkit.params import MachineParams, load_machine, plausibility
from tcal.toolkit.tire import MagicFormula
from tcal.toolkit.vehicle import WHEELS, implement_axle_loads

from .identify import (
    DRIVE_LAG_MAX_S,
    PRESSURE_LAG_MIN_S,
    PUSH_MIN_FORCE_N,
    ROLLING_DEMAND_MAX,
    TIMING_TOL_S,
    DriveCurve,
    PileFit,
    PushPhase,
    accel_shift,
    best_shift,
    drive_lag,
    find_push,
    find_pushes,
    fit_drive_curve,
    fit_pile,
    wheel_lag,
)

DECODE_RATE_HZ = 100.0
CUT_OFF_CHANGE = 0.03  # a push cut by the log's end whose force still changes by more over the last second
LEAD_IN_S = 0.2  # the replay starts this long before pile contact
WINDOW_S = 1.0  # forces are compared over the last second of the push
DRIVE_FIT_LEAD_S = 0.5  # the torque–speed curve is fitted from this long before contact to the end of the push
CROP_BEFORE_S = 5.0  # rows kept before the coarse push start (lead-in, filter settling)
CROP_AFTER_S = 2.0
N_DRAWS = 48  # surfaces drawn from the fit's covariance for the gain interval
REQUIRED = tuple(f"wheel_speed_{w}" for w in WHEELS) + ("drive_torque", "engine_speed")


def replay_signals(log_path: str | os.PathLike[str], dbc: str | None, mapping: str | None) -> Any:
    """The log on a uniform DECODE_RATE_HZ grid with sample gaps filled (linear inside, nearest at the ends)."""
    from tcal.toolkit.io.load import load_log

    loaded = load_log(log_path, dbc, mapping, rate=DECODE_RATE_HZ)
    sig = loaded.signals
    if loaded.start_time is not None:  # epoch s of time = 0 (rerun's wall_time timeline)
        sig.attrs["start_time"] = float(loaded.start_time)
    p = Path(log_path)
    if len(sig) < 2 or float(sig["time"].iloc[-1] - sig["time"].iloc[0]) < 1.0:
        dur = float(sig["time"].iloc[-1] - sig["time"].iloc[0]) if len(sig) else 0.0
        raise TcalError(f"log is only {dur:.2f} s long; replay needs at least 1 s", path=p)
    def lacks(c: str) -> bool:
        return c not in sig.columns or not sig[c].notna().any()

    missing = [c for c in REQUIRED if lacks(c)]
    why = ""
    if lacks("vehicle_speed") and lacks("accel_x"):
        missing += ["vehicle_speed", "accel_x"]
        why = " (no radar and no accelerometer: the ground speed cannot be estimated)"
    if missing:
        raise TcalError(f"log lacks channel(s) {', '.join(missing)}{why}", path=p)
    return sig.interpolate(limit_direction="both")


def coarse_pushes(sig, cal, *, source: str) -> list[PushPhase]:
    """Every push of the log, located on the cheap static F_p estimate (low-passed, zero phase)."""
    from tcal.estimators.force import static_estimate

    t, z = static_estimate(sig, cal, source=source)
    fs = 1.0 / float(np.median(np.diff(t)))
    z = zero_phase_lowpass(z, fs, min(2.0, 0.4 * fs))
    return find_pushes(t, z, source=source)


def align_wheel_speeds(full, machine: MachineParams) -> tuple[Any, str, bool]:
    """The log with its wheel speeds moved onto the radar's time when, where the wheels roll with the ground
    (unbraked, traction demand under 0.1, moving), they lag or lead it (`identify.wheel_lag`; the back-offs and
    approaches of a loading cycle span enough speed change, a single push approached at constant speed does not),
    and a note; unchanged (and "") without a radar or a significant lag. Slip (eq. 13) needs ω and v of the
    same instant: wheel speeds 80 ms late gave κ* 0.68 for a true 0.50. The flag: whether the log could tell."""
    from tcal.estimators.ground_speed import traction_demand
    from tcal.toolkit.params import G

    if "vehicle_speed" not in full or not full["vehicle_speed"].notna().all():
        return full, "", False
    t = full["time"].to_numpy(float)
    cols = [f"wheel_speed_{w}" for w in WHEELS]
    omega = np.stack([full[c].to_numpy(float) for c in cols], axis=1)
    v = full["vehicle_speed"].to_numpy(float)
    accel = full["accel_x"].to_numpy(float) if "accel_x" in full else np.gradient(v, t)
    ch, r_d = machine.chassis, machine.wheel.dynamic_radius
    demand = traction_demand(full["drive_torque"].to_numpy(float), accel, machine.driveline.diff_ratio, r_d, ch.mass,
                             G)
    brakes = [f"brake_pressure_{w}" for w in WHEELS] + ["foot_brake_pressure"]
    braked = np.zeros(len(t), dtype=bool)
    for c in brakes:
        if c in full:
            braked |= np.nan_to_num(full[c].to_numpy(float)) >= 1e5  # 1 bar
    rolling = ~braked & (demand < ROLLING_DEMAND_MAX) & (np.abs(v) > 0.1)
    lag = wheel_lag(t, omega, v, rolling, r_d)
    if not lag.significant:
        return full, "", lag.identified
    ms = f"{abs(lag.lag_s) * 1e3:.0f} ms"
    late = which_is_late(t, omega.mean(axis=1) * r_d, v, full, rolling, lag.lag_s)
    full = full.copy()
    if late == "radar":  # the radar alone is late: it is the one channel moved (onto the wheels and the rest)
        full["vehicle_speed"] = np.interp(t - lag.lag_s, t, v)
        return full, (f"the radar's ground speed lags the wheel speeds by {ms} where the wheels roll ({lag.rows} "
                      "rows; the accelerometer a_x agrees with the wheels' rate of change, not the radar's): the "
                      "radar aligned to the other channels — check its timestamps (radar output filtering, message "
                      "latency)"), True
    if late != "wheels":
        return full, ("WARN:" + f"the wheel speeds and the radar's ground speed are offset by {ms} (the wheels "
                      f"{'lag' if lag.lag_s > 0 else 'lead'}) where the wheels roll ({lag.rows} rows), and the log "
                      "cannot tell which is late (" + late + "): nothing shifted, so the slip and the result may be "
                      "biased — check the channels' timestamps"), False
    for c, k in zip(cols, range(4), strict=True):
        full[c] = np.interp(t + lag.lag_s, t, omega[:, k])
    return full, (f"the wheel speeds {'lag' if lag.lag_s > 0 else 'lead'} the radar's ground speed by "
                  f"{ms} where the wheels roll ({lag.rows} rows; the accelerometer a_x agrees with the radar's "
                  "rate of change): aligned to it for the slip — check the channels' timestamps (message latency, "
                  "gateway buffering)"), True


def which_is_late(t: np.ndarray, rim: np.ndarray, v: np.ndarray, full, rolling: np.ndarray, lag_s: float) -> str:
    """"wheels" or "radar" when the accelerometer a_x, a third reference, times one of the two disagreeing speed
    channels at its own instant and the other `lag_s` off (`identify.accel_shift` over the rolling rows), else the
    reason it cannot tell. Moving a channel on a guess the log cannot check is worse than not moving it: the radar
    100 ms late once moved the four wheel speeds and then the drive torque, gain 1.19 for a true 0.47."""
    if "accel_x" not in full or not full["accel_x"].notna().all():
        return "no accelerometer a_x to check them against"
    a = full["accel_x"].to_numpy(float)
    inner = rolling & (t >= t[0] + DRIVE_LAG_MAX_S) & (t <= t[-1] - DRIVE_LAG_MAX_S)
    if inner.sum() < 50 or np.ptp(a[inner]) < 1e-6:  # a message whose a_x reads a constant (or too few rows)
        return "the accelerometer a_x is flat where the wheels roll"
    wheels, radar = accel_shift(t, rim, a, inner), accel_shift(t, v, a, inner)
    # the radar's rate of change matches a_x sharply (ground speed against ground acceleration); the rolling wheels'
    # less so (≈ 40 ms of spin-up against the tyre on the synthetic loader), so they need only side with the radar
    wheels_late = abs(radar.lag_s) <= TIMING_TOL_S and abs(wheels.lag_s - lag_s) < abs(wheels.lag_s)
    radar_late = abs(radar.lag_s + lag_s) <= TIMING_TOL_S and abs(wheels.lag_s) < abs(wheels.lag_s - lag_s)
    if wheels_late != radar_late:
        return "wheels" if wheels_late else "radar"
    return (f"against the accelerometer the wheels are {wheels.lag_s * 1e3:+.0f} ms, the radar "
            f"{radar.lag_s * 1e3:+.0f} ms")


def align_drive_torque(sig, t: np.ndarray, coarse: PushPhase, machine: MachineParams,
                       wheels_checked: bool = True, index: int = 1) -> tuple[Any, str]:
    """The push's rows with `drive_torque` and `engine_speed` moved onto the wheel speeds' time when the converter
    characteristic says they lag (`identify.drive_lag`, over the approach and the push), and a note saying so;
    unchanged (and "") otherwise. Everything downstream — the torque balance, the drive curve, the replay's
    converter — needs torque and wheel speed of the same instant. `wheels_checked` False: the wheel speeds could
    not be checked against the radar (`align_wheel_speeds`), which the note then says."""
    omega = np.stack([sig[f"wheel_speed_{w}"].to_numpy(float) for w in WHEELS], axis=1)
    shaft = 0.25 * machine.driveline.diff_ratio * omega.sum(axis=1)
    window = (t >= coarse.t_start - DRIVE_FIT_LEAD_S) & (t <= coarse.t_end)
    lag = drive_lag(t, shaft, sig["drive_torque"].to_numpy(float), sig["engine_speed"].to_numpy(float), window)
    if not lag.significant:
        return sig, ""
    sig = sig.copy()
    for c in ("drive_torque", "engine_speed"):
        sig[c] = np.interp(t + lag.lag_s, t, sig[c].to_numpy(float))
    return sig, (f"drive_torque and engine_speed {'lag' if lag.lag_s > 0 else 'lead'} the wheel speeds by "
                 f"{abs(lag.lag_s) * 1e3:.0f} ms (the converter characteristic fits with R² {lag.r2_logged:.3f} as "
                 f"logged, {lag.r2_aligned:.3f} shifted): aligned to the wheel speeds for push {index} — check the "
                 "channels' timestamps (message latency, gateway buffering)"
                 + ("" if wheels_checked else "; this log cannot check the wheel speeds against a radar where they "
                    "roll (no radar, or no rolling speed change), so if it is the wheels that are late the torque "
                    "should not have moved"))


IMPLEMENT_SENSORS = ("boom_head_pressure", "boom_rod_pressure", "bucket_head_pressure", "bucket_rod_pressure",
                     "boom_angle", "bucket_angle")


def align_implement(sig, t: np.ndarray, coarse: PushPhase, machine: MachineParams, cal: Any,
                    index: int = 1) -> tuple[Any, str]:
    """The push's rows with the cylinder pressures and implement angles moved onto the drive's time when the
    pile force they give lags (or leads) the one the wheels' torque balance sees, and a note; unchanged and ""
    otherwise. Around pile contact the pile's damping steps F_p by c_p v within milliseconds; the drive side,
    (R_diff T_E − I_w Σω̇ − ΣT_B)/r_d − m a_x − F_roll (eqs. 1–2 summed), sees the same step, so the static
    pressure estimate shifted by the lag matches it (`identify.best_shift`, −1 … +2 s around the coarse push
    start). The implement sensors' own ≈ 20 ms lag is the force calibration's and left alone (PRESSURE_LAG_MIN_S).
    Pressures 150 ms late gave gains 0.13–0.23 low with every interval missing."""
    from tcal.estimators.force import static_estimate
    from tcal.estimators.traction import measure_traction

    t_z, z = static_estimate(sig, cal)
    if len(t_z) != len(t):
        return sig, ""
    omega = np.stack([sig[f"wheel_speed_{w}"].to_numpy(float) for w in WHEELS], axis=1)
    if "vehicle_speed" in sig and sig["vehicle_speed"].notna().all():
        v = sig["vehicle_speed"].to_numpy(float)
    else:  # only F_roll's sign needs it here
        v = np.clip(machine.wheel.dynamic_radius * omega.min(axis=1), 0.0, None)
    accel = sig["accel_x"].to_numpy(float) if "accel_x" in sig else None
    bp = [f"brake_pressure_{w}" for w in WHEELS]
    brake = np.stack([sig[c].to_numpy(float) for c in bp], axis=1) if all(c in sig for c in bp) else None
    zero = np.zeros_like(t)
    meas = measure_traction(t, omega, v, sig["drive_torque"].to_numpy(float), zero, machine, accel=accel,
                            brake_pressure=brake)
    drive_pile = meas.fx_wheel - meas.fx_chassis  # chassis side with F_p = 0: m a_x + F_roll
    window = (t >= coarse.t_start - 1.0) & (t <= coarse.t_start + 2.0)
    fit = best_shift(t, z, drive_pile, window, PRESSURE_LAG_MIN_S)
    if not fit.significant:
        return sig, ""
    sig = sig.copy()
    for c in IMPLEMENT_SENSORS:
        if c in sig:
            sig[c] = np.interp(t + fit.lag_s, t, sig[c].to_numpy(float))
    return sig, (f"the cylinder pressures and implement angles {'lag' if fit.lag_s > 0 else 'lead'} the drive by "
                 f"{abs(fit.lag_s) * 1e3:.0f} ms at pile contact (the pile force from the pressures matches the "
                 f"torque balance's {fit.ssr_ratio:.1f} × better shifted): aligned for push {index} — check the "
                 "channels' timestamps")


def crop_to_push(sig, coarse: PushPhase, *, before_s: float = CROP_BEFORE_S, after_s: float = CROP_AFTER_S):
    """The rows around one push (lead-in and filter settling before it, a little after).

    Everything after this (Kalman smoothing, slip integration, the replay) then costs the push's length, not
    the log's: an hour of loading cycles is as quick to replay as its pushes.
    """
    t = sig["time"].to_numpy(float)
    keep = (t >= coarse.t_start - before_s) & (t <= coarse.t_end + after_s)
    return sig.loc[keep].reset_index(drop=True)


@dataclass
class SurfaceEstimate:
    """The surface used for the replay: nominal coefficients and draws for the interval."""

    nominal: MagicFormula
    draws: list[MagicFormula]
    source: str  # "log" or the --tire path
    ci95: dict[str, list[float]] = field(default_factory=dict)
    rmse: float | None = None
    r2: float | None = None
    n: int | None = None
    inflation: float = 1.0
    warnings: list[str] = field(default_factory=list)  # a --tire's own (a κ* or load outside its valid range)
    # --tire only: eq. 10 per wheel (fl, fr, rl, rr) at the machine's static wheel loads, what the report says
    # about the axles, the file's own ci95 (a FIT.json's; None for a .tir), notes and the parsed tyre
    wheels: list[MagicFormula] | None = None
    axles: dict[str, Any] | None = None
    tire_ci95: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)
    model: Any = field(default=None, repr=False)

    @property
    def sim(self) -> MagicFormula | list[MagicFormula]:
        """What the simulator gets (`surfaces_array`): the per-wheel curves of a --tire, else the one surface."""
        return self.wheels if self.wheels is not None else self.nominal

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {**self.nominal.to_dict(), "kappa_peak": self.nominal.kappa_peak,
                             "mu_peak": self.nominal.mu_peak}
        if self.source != "log":  # contract §5: pushes[].surface.ci95 — the FIT.json's, null for a .tir
            d["ci95"] = self.tire_ci95
            d.update(self.axles or {})
        elif self.ci95:
            d["ci95"] = self.ci95
        if self.n is not None:
            d.update({"rmse": self.rmse, "r2": self.r2, "n": self.n, "ci_inflation": self.inflation})
        return d


def _effective_inflation(resid: np.ndarray) -> float:
    """n / n_eff for AR(1)-correlated residuals: the factor by which i.i.d. variances understate the truth."""
    r = resid - resid.mean()
    denom = float(r @ r)
    if denom <= 0 or len(r) < 3:
        return 1.0
    rho = float(np.clip((r[1:] @ r[:-1]) / denom, 0.0, 0.99))
    return (1.0 + rho) / (1.0 - rho)


#: μ* above this, identified from a push, is no tyre on a pile or on the ground (rubber on dry asphalt ≈ 1.0–1.1;
#: earth, gravel and rock piles 0.3–0.9): a force calibration or [implement] for another machine
PILE_MU_MAX = 1.2


#: a logged drive torque above TORQUE_OVER_STALL_MAX × the machine file's stall torque is another machine's log; a
#: push whose drive torque stays below TORQUE_UNDER_STALL_MIN of it has a torque signal in the wrong unit/scale (a pile
#: push loads the converter towards stall: the sample pushes reach 0.35–0.6 of it). The same rules as decode's
#: speed estimate (one definition, in estimators.ground_speed).
TORQUE_UNDER_STALL_MIN = DRIVE_TORQUE_MIN_SHARE


def machine_mismatch(torque: np.ndarray, machine: MachineParams, surface: MagicFormula | None) -> list[str]:
    """Warnings that the log is not the machine file's (they lead replay's warnings): a drive torque well above the
    file's converter stall torque (a converter delivers at most its stall torque, eq. 12) or far below anything its
    drive produces in a push (a kN·m signal read as N·m), or a push surface whose κ* lies beyond full slip (the
    forces and wheel loads it came from are another machine's). A κ* that is not finite is no mismatch: the wheels
    never passed the friction peak (a drive-limited push), which `identify_surface`'s callers say."""
    out = []
    tq = np.abs(torque[np.isfinite(torque)])
    stall = machine.drive.stall_torque
    if tq.size and stall > 0:
        peak = float(np.percentile(tq, 99))
        if peak > TORQUE_OVER_STALL_MAX * stall:
            out.append(f"the log's drive torque reaches {peak:.4g} N·m, {peak / stall:.1f} × the machine file's stall "
                       f"torque ([drive] stall_torque {stall:.4g} N·m, machine {machine.name!r}): this log is not that "
                       "machine's — pass its machine file (--machine) and force calibration (--cal)")
        elif peak < TORQUE_UNDER_STALL_MIN * stall:
            out.append(f"the log's drive torque peaks at {peak:.4g} N·m during the push, {peak / stall:.2%} of the "
                       f"machine file's stall torque ([drive] stall_torque {stall:.4g} N·m): a pile push needs far "
                       "more — check drive_torque's unit and scale in the map/DBC (kN·m read as N·m?) and the machine "
                       "file")
    if surface is not None and math.isfinite(surface.kappa_peak) and surface.kappa_peak > 1.0:
        out.append(f"the push's friction peaks at κ* = {surface.kappa_peak:.2f}, beyond full slip: no tyre does — the "
                   "machine file (radius, mass) or the force calibration is not this log's machine's")
    return out


class PushSkipped(TcalError):
    """One push of a log that replay can say nothing about (too short in the tractive force, already under way
    when the log starts, not pushing over its last second): the other pushes are still replayed."""


def torque_scale_fault(torque: np.ndarray, machine: MachineParams) -> str | None:
    """Why the push cannot be found in the tractive force when the logged drive torque is not on the machine
    file's scale: its 99th percentile of |T| beyond TORQUE_OVER_STALL_MAX × or below TORQUE_UNDER_STALL_MIN × the
    file's stall torque (the wheel side of the fused ΣF_x, R_diff T_E / r_d, is then off by that factor). None when
    the torque is on scale."""
    tq = np.abs(torque[np.isfinite(torque)])
    stall = machine.drive.stall_torque
    if not tq.size or stall <= 0:
        return None
    peak = float(np.percentile(tq, 99))
    if TORQUE_UNDER_STALL_MIN * stall <= peak <= TORQUE_OVER_STALL_MAX * stall:
        return None
    return (f"the log's drive torque reaches {peak:.4g} N·m, {peak / stall:.3g} × the machine file's stall torque "
            f"([drive] stall_torque {stall:.4g} N·m, machine {machine.name!r}), so the wheels' torque balance "
            f"R_diff T_E / r_d is off by that factor — check drive_torque's unit and scale in the map/DBC (N·m vs "
            "kN·m, the DBC factor) or pass this log's machine file (--machine)")


RANGE_WARNING = "leaves the calibrated range"  # estimators.force.range_warnings' messages


def push_range_warnings(sig: Any, cal: Any, t: np.ndarray, t0: float, t1: float) -> list[str]:
    """The force calibration's range warnings (`estimators.force.range_warnings`) over the rows the push is
    replayed on, t0 … t1, not over the whole crop: in a V-cycle the crop's lead-in holds the previous back-off,
    where the boom is raised to dump far outside any push posture, which says nothing about this push's force."""
    from tcal.estimators.force import range_warnings
    from tcal.estimators.force_cal import PRESSURES

    rows = (t >= t0) & (t <= t1)
    chans = {c: sig[c].to_numpy(float)[rows] for c in (*PRESSURES, "boom_angle", "bucket_angle")}
    return range_warnings(cal, chans, cal.implement) if rows.any() else []


def identify_surface(kappa: np.ndarray, mu: np.ndarray, *, rng: np.random.Generator, label: str,
                     n_draws: int = N_DRAWS) -> SurfaceEstimate:
    """Fit eq. 10 to (κ, μ) samples of the push; draws from the covariance, inflated for correlated residuals."""
    from tcal.fit.magic_formula import fit_mu, predict

    res = fit_mu(kappa, mu, label=label, profile=False)  # θ and cov are used, not the intervals
    resid = predict(res.model, res.theta, kappa) - mu
    infl = _effective_inflation(resid)
    cov = res.cov * infl
    lo, hi = np.array(res.model.lower), np.array(res.model.upper)
    draws: list[MagicFormula] = []
    tries = 0
    while len(draws) < n_draws and tries < 20 * n_draws:
        tries += 1
        th = rng.multivariate_normal(res.theta, cov)
        if np.any(th < lo) or np.any(th > hi) or th[1] <= 1.0:
            continue
        draws.append(MagicFormula(*map(float, th)))
    B, C, D, E = map(float, res.theta)
    ks = np.array([d.kappa_peak for d in draws]) if draws else np.array([np.nan])
    ms = np.array([d.mu_peak for d in draws]) if draws else np.array([np.nan])
    ci = {"kappa_peak": [float(np.percentile(ks, 2.5)), float(np.percentile(ks, 97.5))],
          "mu_peak": [float(np.percentile(ms, 2.5)), float(np.percentile(ms, 97.5))]}
    return SurfaceEstimate(MagicFormula(B, C, D, E), draws, "log", ci95=ci, rmse=res.rmse, r2=res.r2, n=res.n,
                           inflation=infl)


@dataclass
class SpeedSource:
    """The ground speed replay uses: the radar's, or the Kalman estimate with its 1σ."""

    speed: np.ndarray
    std: np.ndarray
    estimated: bool
    estimate: Any = None  # GroundSpeedEstimate when estimated

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"source": "estimate" if self.estimated else "radar"}
        if self.estimate is not None:
            d.update(self.estimate.to_dict())
        return d


def ground_speed(sig, omega: np.ndarray, accel: np.ndarray | None, torque: np.ndarray, brake: np.ndarray,
                 est: Any, machine: MachineParams) -> SpeedSource:
    """The radar's `vehicle_speed`, else the estimate from a_x, the wheels and the pile (eq. 5)."""
    if "vehicle_speed" in sig and sig["vehicle_speed"].notna().any():
        v = sig["vehicle_speed"].to_numpy(float)
        return SpeedSource(v, np.zeros_like(v), False)
    from tcal.estimators.ground_speed import (
        GroundSpeedParams,
        estimate_ground_speed,
        pile_speed_measurement,
        traction_demand,
    )
    from tcal.toolkit.params import G

    t = sig["time"].to_numpy(float)
    fp = est.push_force
    peak = float(np.nanmax(fp)) if len(fp) else 0.0
    contact = fp > max(2000.0, 0.1 * peak)
    pile = pile_speed_measurement(t, fp, est.push_force_std, accel, machine.pile.stiffness, machine.pile.damping,
                                  contact)
    ch, dl, r_d = machine.chassis, machine.driveline, machine.wheel.dynamic_radius
    demand = traction_demand(torque, accel, dl.diff_ratio, r_d, ch.mass, G)
    e = estimate_ground_speed(t, omega, accel, r_d, demand=demand, brake_pressure=brake, extra=pile,
                              params=GroundSpeedParams(relaxation_length=machine.wheel.relaxation_length))
    return SpeedSource(e.speed, e.speed_std, True, e)


def surface_from_tire(path: str, surface: str | None = None, machine: MachineParams | None = None,
                      model: Any = None) -> SurfaceEstimate:
    """`--tire FIT.json|FIT.tir` (`--surface NAME`: one of a FIT.json's several fits) at the machine's static
    wheel loads (tcal.fit.tire_io.tire_at_machine, as `tcal validate`; the reference machine when None): the
    simulator gets each axle's curve, the report the curve at the mean wheel load m g / 4. No draws: the gain's
    interval has no surface part. A curve without a traction-side peak at any of these loads is refused.
    `model`: an already parsed `tire_model` of `path` (the ±1σ machines re-evaluate it at their loads)."""
    from tcal.fit.tire_io import require_traction_peak, tire_at_machine, tire_model

    model = model if model is not None else tire_model(path, surface)
    at = tire_at_machine(model, machine if machine is not None else MachineParams())
    for curve in (at.front, at.rear, at.mean):
        require_traction_peak(curve)
    warns = [f"--tire {path}: {w}" for w in at.warnings]
    notes = [f"--tire {path}: {n}" for n in [at.shift_note()] if n]
    ci95 = at.mean.extras.get("fit_ci95")  # a FIT.json's own intervals; a .tir has none
    ci_source = "the FIT.json's own 95 % intervals" if ci95 is not None else "none: a .tir has no intervals"
    extra: dict[str, Any] = {}
    if ci95 is not None and at.mean.extras.get("load_model") == "mf61":
        # they hold at the fit's FNOMIN only; the file has no covariance to carry them to the machine's loads
        fnomin = at.mean.extras.get("fnomin")
        extra["ci95_at_fnomin"], ci95 = ci95, None
        ci_source = (f"none at the machine's loads: the FIT.json's intervals hold at its FNOMIN = {fnomin:.6g} N "
                     "(ci95_at_fnomin) and it has no covariance to carry them to other loads")
    axles = {"fz_N": at.loads["mean"], "load_basis": "static wheel loads (eqs. 3–4 at a = 0, no pile); headline at "
             "the mean wheel load m g / 4, the simulator uses each axle's curve",
             **{axle: {**mf.to_dict(), "kappa_peak": mf.kappa_peak, "mu_peak": mf.mu_peak, "fz_N": at.loads[axle]}
                for axle, mf in (("front", at.wheels[0]), ("rear", at.wheels[2]))}}
    axles = {"ci95_source": ci_source + "; the tyre's own uncertainty is not part of traction_gain_ci95", **extra,
             **axles}
    return SurfaceEstimate(at.wheels_mean, [], str(path), warnings=warns, wheels=at.wheels, axles=axles,
                           tire_ci95=ci95, notes=notes, model=model)


@dataclass
class ReplayReport:
    """Contract §5 of `tcal replay` for one push, plus what stands behind the numbers.

    A log with several pushes gives one report per push; the one with the largest baseline force carries the
    others in `pushes` (itself included) and their `summary`, so that its `to_dict()` is the whole report.
    """

    log: str
    baseline_force_N: float
    predicted_force_N: float
    traction_gain: float
    traction_gain_ci95: list[float]
    kappa_setpoint_final: float
    surface: SurfaceEstimate
    push: PushPhase
    open_loop: dict[str, dict[str, float]]
    drive: DriveCurve
    pile: PileFit
    setpoint_path: dict[str, list[float]]
    es_mode: str
    setpoint0: float
    baseline_std_N: float
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # expected behaviour worth knowing, not a problem
    recording: Any = None  # RecordingData for rerun
    index: int = 0  # 1-based number of the push in the log (0: not set)
    t_contact: float = float("nan")  # s, pile contact (the pile force starts rising)
    uncertainty_budget: dict[str, Any] = field(default_factory=dict)
    pushes: list[ReplayReport] = field(default_factory=list)  # every replayed push (on the headline report)
    wheel: WheelFit | None = None  # r_d identified from the push (None with --tire)
    ground_speed: dict[str, Any] = field(default_factory=dict)  # radar or estimate (and how good)
    es_active_fraction: float | None = None  # share of the replayed push during which κ̂ was updating
    es_settled: bool | None = None  # κ̂ stayed within ES_SETTLE_BAND over the end of the push
    feedback: str = "estimated"  # what the replayed ES maximised (control.FEEDBACKS): ΣF_x or an estimate of it
    skipped: list[dict[str, Any]] = field(default_factory=list)  # pushes found but not replayable (PushSkipped)

    def push_dict(self) -> dict[str, Any]:
        """The contract's per-push object (`pushes` list)."""
        return {"index": self.index, "t_start_s": self.push.t_start, "t_end_s": self.push.t_end,
                "t_contact_s": self.t_contact, "duration_s": self.push.duration,
                "baseline_force_N": self.baseline_force_N, "predicted_force_N": self.predicted_force_N,
                "traction_gain": self.traction_gain, "traction_gain_ci95": self.traction_gain_ci95,
                "kappa_setpoint_final": self.kappa_setpoint_final, "surface": self.surface.to_dict(),
                "largest_uncertainties": self.uncertainty_budget.get("largest", []),
                "es_active_fraction": self.es_active_fraction, "es_settled": self.es_settled,
                "warnings": self.warnings, "notes": self.notes}

    def summary(self) -> dict[str, Any]:
        """`n_pushes`, `median_gain`, `gain_range` over the replayed pushes (and which one heads the report)."""
        g = [p.traction_gain for p in (self.pushes or [self])]
        return {"n_pushes": len(g), "median_gain": float(np.median(g)), "gain_range": [float(min(g)), float(max(g))],
                "headline_push": self.index, "n_skipped": len(self.skipped)}

    def to_dict(self) -> dict[str, Any]:
        return {
            "log": self.log,
            "baseline_force_N": self.baseline_force_N,
            "predicted_force_N": self.predicted_force_N,
            "traction_gain": self.traction_gain,
            "traction_gain_ci95": self.traction_gain_ci95,
            "kappa_setpoint_final": self.kappa_setpoint_final,
            "surface": self.surface.to_dict(),
            "tire_source": self.surface.source,
            "es_mode": self.es_mode,
            "setpoint0": self.setpoint0,
            "es_active_fraction": self.es_active_fraction, "es_settled": self.es_settled,
            "feedback": self.feedback,
            "push": {"index": self.index, "t_start_s": self.push.t_start, "t_end_s": self.push.t_end,
                     "t_contact_s": self.t_contact, "duration_s": self.push.duration,
                     "threshold_N": self.push.threshold_N, "pushes_in_log": self.push.n_pushes},
            "force_window_s": WINDOW_S,
            "baseline_std_N": self.baseline_std_N,
            "open_loop_fit_pct": {k: v["fit_pct"] for k, v in self.open_loop.items()},
            "open_loop": self.open_loop,
            "drive_curve": {"stall_torque_Nm": self.drive.stall_torque, "free_speed_rad_s": self.drive.free_speed,
                            "r2": self.drive.r2, "identified": self.drive.identified,
                            "engine_speed_ref_rad_s": self.drive.engine_ref},
            "pile": {"stiffness_N_m": self.pile.stiffness, "damping_N_s_m": self.pile.damping,
                     "r2": self.pile.r2, "identified": self.pile.identified},
            "setpoint_path": self.setpoint_path,
            "uncertainty_budget": self.uncertainty_budget,
            "wheel": None if self.wheel is None else self.wheel.to_dict(),
            "pushes": [p.push_dict() for p in (self.pushes or [self])],
            "skipped_pushes": self.skipped,
            "summary": self.summary(),
            "warnings": [f"skipped: {sk['reason']}" for sk in self.skipped] + self.warnings,
            "notes": self.notes,
            "ground_speed": self.ground_speed,
        }

    def plot(self, path: str | os.PathLike[str]) -> None:
        """The plot report of `tcal replay --report` (log vs replay per push: speeds, slips, brake pressures,
        ΣF_x; the paper's figs. 10–12) to a .png, .pdf or .html, written atomically."""
        from .report_plot import pages_from_report, write_report

        write_report(path, pages_from_report(self), skipped=self.skipped)


def fit_metrics(y: np.ndarray, yhat: np.ndarray, t: np.ndarray) -> dict[str, float]:
    """`fit.validate.channel_metrics` on the finite samples, without the count (the report's keys)."""
    from tcal.fit.validate import channel_metrics

    ok = np.isfinite(yhat - y)
    d = channel_metrics(t[ok], y[ok], yhat[ok]).to_dict()
    del d["n"]
    return d


def _sim_machine(machine: MachineParams, drive: DriveCurve, pile: PileFit) -> MachineParams:
    m = replace(machine, pile=replace(machine.pile, stiffness=pile.stiffness, damping=pile.damping))
    if drive.identified:
        m = replace(m, drive=replace(m.drive, stall_torque=drive.stall_torque, free_speed=drive.free_speed))
    return m


# --- machine-parameter uncertainty ------------------------------------------------------------------------

# [uncertainty] key → the machine parameter it perturbs (None: the logged drive-torque signal is scaled)
UNCERTAIN_PARAMS: dict[str, str | None] = {
    "dynamic_radius": "wheel.dynamic_radius", "relaxation_length": "wheel.relaxation_length",
    "mass": "chassis.mass", "wheel_inertia": "wheel.inertia", "brake_gain": "brake.torque_per_pressure",
    "drive_torque_scale": None,
}
# |κ̂_final / κ* − 1| within which a replayed ES counts as having found its surface's optimum. Relative, because
# eq. 10 is one curve in κ/κ* for given C and E (B only scales slip): 0.15 of slip at κ* 0.4 (between the sample
# logs' 0.36 and 0.50), where the absolute 0.15 was set. An absolute 0.15 let a replay on a κ* 0.13 surface end at
# 0.22 — 1.6 κ*, well down the far side of the peak — and count that ES's path as a machine parameter's effect.
ES_SETTLED_REL = 0.375


def es_found_optimum(k_hat: float, kappa_peak: float) -> bool:
    """Whether a replayed ES that ends at `k_hat` found the optimum of a surface with peak slip `kappa_peak`."""
    return bool(kappa_peak > 0) and abs(k_hat / kappa_peak - 1.0) <= ES_SETTLED_REL
CONFOUND_CORRELATION = 0.98  # |correlation| of two parameters' effects on the log above which they are confounded


@dataclass
class _Log:
    """One push's rows of the log as arrays (SI), and what the machine file says."""

    t: np.ndarray
    omega: np.ndarray
    v_x: np.ndarray
    torque: np.ndarray
    foot: np.ndarray
    brake: np.ndarray
    accel: np.ndarray | None
    push_force: np.ndarray
    push_force_std: np.ndarray
    source: str
    engine: np.ndarray | None = None  # rad/s, the operator's throttle through the governor
    f_v: np.ndarray | None = None  # N, the implement's vertical force at the cutting edge
    lever: np.ndarray | float = 0.0  # m, the cutting edge ahead of the front axle


@dataclass
class _Identified:
    """Everything replay identifies from one push for one set of machine parameters."""

    machine: MachineParams
    torque_scale: float
    meas: Any  # TractionMeasurement
    f_pile: np.ndarray
    push: PushPhase
    surface: MagicFormula | None
    drive: DriveCurve
    pile: PileFit
    wheels: list[MagicFormula] | None = None  # --tire: the curves at this machine's wheel loads (fl, fr, rl, rr)


def _identify(log: _Log, machine: MachineParams, push: PushPhase | None, near: tuple[float, float] | None,
              torque_scale: float = 1.0, fit: bool = True, theta0: np.ndarray | None = None) -> _Identified:
    """Slip, loads, fused ΣF_x, push phase, surface (nominal fit), drive curve and pile for one machine.

    With `theta0` (the nominal surface, for the ±1σ machines) the surface is refitted from it by one
    least-squares run instead of the multi-start: the perturbed data lie next to the nominal ones, so the
    multi-start lands in the same basin (it is the fallback if the refit fails) at 10–20× the cost."""
    from tcal.estimators.traction import measure_traction
    from tcal.fit.magic_formula import fit_mu, refit_mu

    torque = log.torque * torque_scale
    meas = measure_traction(log.t, log.omega, log.v_x, torque, log.push_force, machine, accel=log.accel,
                            brake_pressure=log.brake, vertical_force=log.f_v, edge_ahead=log.lever)
    # The pile sees what the tyres push minus inertia and rolling resistance: the fused ΣF_x follows the
    # contact step that the filtered F_p smears over ±0.2 s, so the push phase and eq. 5 use ΣF_x − m a − F_roll.
    f_roll = meas.fx_chassis - machine.chassis.mass * meas.accel - log.push_force
    f_pile = meas.fx_total - machine.chassis.mass * meas.accel - f_roll
    if push is None:
        push = find_push(log.t, f_pile, source=log.source, near=near)
    surf = None
    if fit:
        sl = slice(push.i_start, push.i_end + 1)
        th, ssr = (None, np.nan) if theta0 is None else refit_mu(meas.kappa_mean[sl], meas.mu[sl], theta0)
        if th is None or not np.isfinite(ssr):
            th = fit_mu(meas.kappa_mean[sl], meas.mu[sl], label=log.source, profile=False).theta
        surf = MagicFormula(*map(float, th))
    shaft = 0.25 * machine.driveline.diff_ratio * log.omega.sum(axis=1)
    around = (log.t >= push.t_start - DRIVE_FIT_LEAD_S) & (log.t <= push.t_end)  # the approach and the push
    drive = fit_drive_curve(shaft[around], torque[around], None if log.engine is None else log.engine[around])
    pile = fit_pile(log.t, log.v_x, f_pile, push, (machine.pile.stiffness, machine.pile.damping))
    return _Identified(machine, torque_scale, meas, f_pile, push, surf, drive, pile)


@dataclass(frozen=True)
class WheelFit:
    """The dynamic radius r_d as the push tells it: the maximum a posteriori value with the machine file's value
    and [uncertainty] as a Gaussian prior and the residual of the MF fit as the likelihood.

    A wrong r_d shifts every slip by ≈ δr·(1 + κ), more at high slip than at low, which bends the (κ, μ) cloud
    off one curve (the rise and the fall of the slip no longer overlap): the residual of eq. 10 is smallest near
    the true radius. The relaxation length B changes the residual too little, and in the wrong direction when
    other small model errors are present, to be identified the same way (docs/replay.md): it keeps the machine
    file's value and uncertainty, and r_d is re-identified for each B the interval tries. `sigma_rel` is the
    posterior 1σ relative to r_d, from the curvature of −2 log posterior, floored at RADIUS_SIGMA_FLOOR.
    """

    dynamic_radius: float
    sigma_rel: float
    prior: float
    prior_sigma_rel: float
    n_eff: float
    identified: bool

    def to_dict(self) -> dict[str, Any]:
        return {"dynamic_radius_m": self.dynamic_radius, "sigma_rel": self.sigma_rel,
                "machine_file_m": self.prior, "machine_file_sigma_rel": self.prior_sigma_rel,
                "n_eff": self.n_eff, "identified": self.identified}


RADIUS_SIGMA_FLOOR = 0.003  # r_d known from a push to no better than 0.3 % (force and load model errors)


def identify_radius(log: _Log, machine: MachineParams, push: PushPhase, theta0: np.ndarray,
                    inflation: float) -> WheelFit:
    """r_d from the push (see WheelFit): minimise n_eff·log(SSR) + u² over the standardised deviation u of r_d
    from the machine file (n_eff = n / inflation for the residuals' autocorrelation); σ from the curvature."""
    from scipy.optimize import minimize_scalar

    from tcal.estimators.traction import measure_traction
    from tcal.fit.magic_formula import refit_mu

    r0 = machine.wheel.dynamic_radius
    ps = float(machine.uncertainty.dynamic_radius)
    sl = slice(push.i_start, push.i_end + 1)
    n = push.i_end - push.i_start + 1
    n_eff = n / max(inflation, 1.0)
    if ps <= 0:
        return WheelFit(r0, 0.0, r0, ps, n_eff, False)

    def objective(u: float) -> float:
        m = machine.with_values({"wheel.dynamic_radius": r0 * (1.0 + ps * u)})
        meas = measure_traction(log.t, log.omega, log.v_x, log.torque, log.push_force, m, accel=log.accel,
                                brake_pressure=log.brake, vertical_force=log.f_v, edge_ahead=log.lever)
        _, ssr = refit_mu(meas.kappa_mean[sl], meas.mu[sl], theta0)
        return n_eff * float(np.log(max(ssr / n, 1e-300))) + u * u if np.isfinite(ssr) else 1e12

    res = minimize_scalar(objective, bounds=(-3.0, 3.0), method="bounded", options={"xatol": 0.01})
    u = float(res.x)
    h = 0.1
    curv = (objective(u + h) - 2 * float(res.fun) + objective(u - h)) / h ** 2
    ok = bool(curv > 0) and abs(u) < 2.99
    sd = min(float(np.sqrt(2.0 / curv)), 1.0) if curv > 0 else 1.0
    return WheelFit(r0 * (1.0 + ps * u), max(ps * sd, min(RADIUS_SIGMA_FLOOR, ps)), r0, ps, float(n_eff), ok)


def _perturbations(machine: MachineParams) -> list[tuple[str, float, MachineParams, float]]:
    """(key, sign, machine, torque scale) for each [uncertainty] entry with σ > 0, at +1σ and −1σ."""
    out = []
    for key, target in UNCERTAIN_PARAMS.items():
        sigma = float(getattr(machine.uncertainty, key))
        if sigma <= 0:
            continue
        for sign in (1.0, -1.0):
            if target is None:
                out.append((key, sign, machine, 1.0 + sign * sigma))
            else:
                out.append((key, sign, machine.with_values({target: machine.get(target) * (1.0 + sign * sigma)}),
                            1.0))
    return out


def _combine(nominal: float, lo: float, hi: float, sigma_params: float) -> list[float]:
    """95 % interval: the fit's (asymmetric) half-widths and 1.96 σ of the machine parameters in quadrature."""
    z = 1.96 * sigma_params
    return [nominal - float(np.hypot(nominal - lo, z)), nominal + float(np.hypot(hi - nominal, z))]


def kappa_peak_interval(nominal: float, lo: float, hi: float, sigma_params: float) -> list[float]:
    """κ*'s 95 % interval (`_combine`), its lower end at no less than 0: eq. 10 peaks at a positive slip for any
    B, C > 1 (κ* = tan(π / 2C) / B … > 0 on the traction side), so an interval reaching below 0 only says the
    symmetric 1.96 σ of the parameters ran past a bound the quantity cannot cross."""
    a, b = _combine(nominal, lo, hi, sigma_params)
    return [max(a, 0.0), b]


def _confounded(base: _Identified, ids: list[tuple[str, float, _Identified]]) -> list[str]:
    """Pairs of parameters whose effects on the logged slip and force are (anti-)parallel: the log cannot
    tell them apart, so their intervals rest on the machine file's stated uncertainties alone."""
    sl = slice(base.push.i_start, base.push.i_end + 1)
    k0, m0 = base.meas.kappa_mean[sl], base.meas.mu[sl]
    sk, sm = max(float(np.std(k0)), 1e-9), max(float(np.std(m0)), 1e-9)
    effects: dict[str, np.ndarray] = {}
    for key, sign, ident in ids:
        if sign > 0:
            e = np.concatenate([(ident.meas.kappa_mean[sl] - k0) / sk, (ident.meas.mu[sl] - m0) / sm])
            if np.linalg.norm(e) > 1e-9:
                effects[key] = e / np.linalg.norm(e)
    out = []
    keys = list(effects)
    for i, a in enumerate(keys):
        for b in keys[i + 1:]:
            c = float(effects[a] @ effects[b])
            if abs(c) >= CONFOUND_CORRELATION:
                out.append(f"the log cannot tell {a} and {b} apart (their effects on the logged slip and force "
                           f"correlate {c:+.2f}); the interval takes both from the machine file's [uncertainty]")
    return out


def _budget(names: list[str], kap: dict[str, float], gain: dict[str, float], fit_k: float, fit_g: float,
            base_g: float) -> dict[str, Any]:
    """1σ contributions to κ* and to the gain, largest first."""
    def order(d: dict[str, float]) -> dict[str, float]:
        return dict(sorted(d.items(), key=lambda kv: -kv[1]))

    k_items = order({"surface_fit": fit_k, **{n: kap[n] for n in names}})
    g_items = order({"surface_fit": fit_g, "baseline_force": base_g, **{n: gain[n] for n in names}})
    return {"kappa_peak_1sigma": k_items, "traction_gain_1sigma": g_items,
            "largest": list(g_items)[:3], "kappa_peak_largest": list(k_items)[:3]}


ES_SETTLE_BAND = 0.03  # κ̂ range over the end of the push below which the ES counts as settled
ES_FROZEN_WARN = 0.5  # warn when κ̂ was updating for less than this share of the push


def channel_noise(x: np.ndarray) -> tuple[float, float]:
    """(white-noise σ, resolution) of a logged channel sampled on a uniform grid: σ from the median absolute
    second difference (a second difference of white noise has variance 6σ²; a push's signals change little
    within 20 ms), the resolution as the smallest non-zero step between samples. NaN, NaN for < 20 samples."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) < 20:
        return float("nan"), float("nan")
    d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
    sigma = 1.4826 * float(np.median(np.abs(d2 - np.median(d2)))) / np.sqrt(6.0)
    steps = np.abs(np.diff(x))
    steps = steps[steps > 1e-12 * max(float(np.max(np.abs(x))), 1.0)]
    return sigma, float(steps.min()) if len(steps) else 0.0


def feedback_from_log(filt: Any, machine: MachineParams, sig: Any, *, stall_torque: float, source: str = "estimated",
                      seed: int = 1) -> FeedbackParams:
    """The ES's feedback model for a replay (`FeedbackParams`): the pressure-based force's noise, lag and bias
    from the log's force calibration (`feedback_from_calibration`); the torque balance's constant errors from
    the machine file's [uncertainty] (drive-torque scale, brake gain, wheel inertia, dynamic radius, 1σ); its
    sensor noise and resolution from the log's own drive-torque, brake-pressure and wheel-speed channels
    (`channel_noise`; brake pressures only over rows with pressure, else the default). `stall_torque`: the
    replayed machine's (N·m), which the simulator scales the torque errors by."""
    from tcal.estimators.force_cal import feedback_from_calibration

    fb = feedback_from_calibration(filt, machine, FeedbackParams(source=source, seed=seed))
    u = machine.uncertainty
    kw: dict[str, float] = {"torque_scale": u.drive_torque_scale, "brake_gain_error": u.brake_gain,
                            "inertia_error": u.wheel_inertia, "radius_error": u.dynamic_radius}
    if "drive_torque" in sig:
        s_t, q_t = channel_noise(sig["drive_torque"].to_numpy(float))
        if np.isfinite(s_t) and stall_torque > 0:
            kw["torque_noise"], kw["torque_quantum"] = s_t / stall_torque, q_t / stall_torque
    pmax = machine.brake.max_pressure
    sp, qp = [], []
    for w in WHEELS:
        if f"brake_pressure_{w}" in sig:
            p = sig[f"brake_pressure_{w}"].to_numpy(float)
            on = p > 0.01 * pmax
            if on.sum() >= 50:
                a, b = channel_noise(p[on])
                sp.append(a)
                qp.append(b)
    if sp and np.all(np.isfinite(sp)):
        kw["brake_pressure_noise"], kw["brake_pressure_quantum"] = float(np.median(sp)) / pmax, min(qp) / pmax
    sw, qw = [], []
    for w in WHEELS:
        if f"wheel_speed_{w}" in sig:
            a, b = channel_noise(sig[f"wheel_speed_{w}"].to_numpy(float))
            sw.append(a)
            qw.append(b)
    if sw and np.all(np.isfinite(sw)):
        kw["wheel_speed_noise"], kw["wheel_speed_quantum"] = float(np.median(sw)), min(qw)
    return replace(fb, **kw)


def es_diagnostics(time: np.ndarray, k_hat: np.ndarray, braked: np.ndarray, hold: float,
                   feedback: FeedbackParams | None = None) -> dict[str, Any]:
    """What the augmented ES did during a replayed push.

    `active_fraction`: share of the push during which κ̂ could update (a wheel braked, past the hold after the
    first braking); `settled`: κ̂'s range over the last quarter of the push (at least 1 s) ≤ ES_SETTLE_BAND;
    `warnings` when it never settled (saying so when `feedback`'s pressure-based force is noisier than the ES
    needs to settle within a push, SETTLING_NOISE) or was frozen for most of the push.
    """
    any_b = braked.max(axis=1) > 0
    active = np.zeros(len(time), dtype=bool)
    if any_b.any():
        active = any_b & (time >= time[np.argmax(any_b)] + hold - 1e-9)
    frac = float(active.mean()) if len(time) else 0.0
    tail = time >= time[-1] - max(1.0, 0.25 * (time[-1] - time[0]))
    settled = bool(np.ptp(k_hat[tail]) <= ES_SETTLE_BAND) if tail.any() else False
    warnings = []
    if frac < ES_FROZEN_WARN:
        warnings.append(f"the ES setpoint was frozen for {1 - frac:.0%} of the replayed push (no wheel braked): "
                        "the predicted gain reflects the start setpoint more than the optimum")
    if not settled:
        why = ""
        if feedback is not None and feedback.source in ("estimated", "pressure") and feedback.noise > SETTLING_NOISE:
            why = (f"; the force calibration's pushing-force noise, {feedback.noise:.1%} of the machine's weight per "
                   f"sample, is above the ≈ {SETTLING_NOISE:.2%} the ES needs to settle within a push "
                   "(docs/model.md)")
        warnings.append(f"the ES setpoint had not settled by the end of the push (κ̂ moved "
                        f"{np.ptp(k_hat[tail]):.3f} over the last {time[-1] - time[tail][0]:.1f} s){why}")
    return {"active_fraction": frac, "settled": settled, "warnings": warnings}


def replay_log(log_path: str | os.PathLike[str], *, dbc: str | None = None, mapping: str | None = None,
               machine: str | MachineParams | None = None, cal: str | None = None, tire: str | None = None,
               setpoint0: float = 0.4, es_mode: str = "augmented", seed: int = 0,
               es_params: ESParams | None = None, progress: Any = None,
               push_index: int | None = None, controller: Any = None, feedback: str = "estimated",
               surface: str | None = None) -> ReplayReport:
    """Run the replay pipeline on every push of a log (see the module docstring), or only push `push_index`
    (1-based). Returns the report of the push with the largest baseline force, carrying all in `.pushes`.

    `dbc`, `mapping`, `machine`, `cal`: files (`machine` may also be MachineParams); None → the reference file
    next to the log, else the built-in one.
    `controller`: a ControllerConfig (PID and ES from a controller file; `es_params` overrides its ES); None (and
    no `es_params`): the defaults, with a warning where the machine lies outside the family they were tuned on
    (`es_tune.es_defaults_notice`).
    `feedback`: what the replayed ES maximises (`FeedbackParams.source`): "estimated" (default) the pushing force
    from the cylinder pressures fused with the wheels' torque balance, "pressure" or "torque" either alone —
    with the errors of the log's force calibration, its channels and the machine file's [uncertainty]
    (`feedback_from_log`) — or "ideal", the simulator's ΣF_x (docs/model.md, "ES on an estimated force").
    `surface`: with a `tire` FIT.json of several surfaces, the one to use.
    """
    from tcal.estimators.force_cal import load_calibration_for
    from tcal.toolkit.io.reference import builtin_file, reference_file

    step = progress or (lambda _x: None)
    if es_mode not in ("augmented", "standard"):
        raise TcalError(f"--es must be augmented or standard, got {es_mode!r}")
    if not 0.0 < setpoint0 < 1.5:
        raise TcalError(f"--setpoint0 must be in (0, 1.5), got {setpoint0}")
    if feedback not in FEEDBACKS:
        raise TcalError(f"--feedback must be one of {', '.join(FEEDBACKS)}, got {feedback!r}")
    if surface is not None and tire is None:
        raise TcalError("--surface picks one fit of a --tire FIT.json, but no --tire was given")
    src = str(log_path)
    builtin_machine = False
    machine_file = None
    if not isinstance(machine, MachineParams):
        machine_file = reference_file("machine", log_path, machine)
        builtin_machine = machine is None and machine_file == builtin_file("machine")
        machine = load_machine(machine_file)
    cal_obj = load_calibration_for(reference_file("cal", log_path, cal), machine.name, machine.implement,
                                   named=cal is not None)
    if tire is not None:
        surface_from_tire(tire, surface, machine)  # a --tire without a traction-side peak is refused before any work
    full = replay_signals(log_path, dbc, mapping)
    full, wheel_note, wheels_checked = align_wheel_speeds(full, machine)
    coarse = coarse_pushes(full, cal_obj, source=src)
    if push_index is not None:
        if not 1 <= push_index <= len(coarse):
            raise TcalError(f"--push {push_index}: the log has {len(coarse)} push(es) (1 … {len(coarse)})", path=src)
        chosen = [(push_index, coarse[push_index - 1])]
    else:
        chosen = list(enumerate(coarse, start=1))
    step(1)
    share = 1.0 / len(chosen)  # each push advances the bar by its share of the three replay steps

    def push_step(x: float) -> None:
        step(x * share)

    reports, skipped, first_skip = [], [], None
    for k, c in chosen:
        try:
            reports.append(replay_push(full, c, k, len(coarse), machine=machine, cal=cal_obj, source=src, tire=tire,
                                       setpoint0=setpoint0, es_mode=es_mode, seed=seed, es_params=es_params,
                                       progress=push_step, controller=controller, feedback=feedback,
                                       tire_surface=surface, wheels_checked=wheels_checked,
                                       speeds_offset=wheel_note.startswith("WARN:")))
        except PushSkipped as exc:  # `--push N` of such a push, or a log of only such pushes, is refused below
            if push_index is not None:
                raise
            first_skip = first_skip or exc
            why = str(exc).split(": ", 1)[1] if str(exc).startswith(src) else str(exc)
            skipped.append({"index": k, "t_start_s": c.t_start, "t_end_s": c.t_end, "reason": why})
            push_step(3)
    if not reports:
        raise first_skip
    if controller is None and es_params is None:  # the ES defaults: say if they were not tuned on such a machine
        from tcal.toolkit.es_tune import es_defaults_notice

        notice = es_defaults_notice(machine, None if machine_file is None else str(machine_file))
        for r in reports if notice else ():
            r.warnings.append(notice)
    head = max(reports, key=lambda r: r.baseline_force_N)
    head.skipped = skipped
    if wheel_note.startswith("WARN:"):  # the wheels and the radar disagree and nothing was moved
        head.warnings.insert(0, wheel_note[5:])
    elif wheel_note:
        head.notes.insert(0, wheel_note)
    if builtin_machine:
        head.notes.insert(0, f"machine: the built-in {machine.chassis.mass / 1000:.1f} t reference machine (no "
                          "--machine, no tcal.toml naming one, no reference_machine.toml next to the log)")
    head.pushes = reports
    head.recording = _merge_recordings(full["time"].to_numpy(float), reports)
    step(1)
    return head


def replay_push(full, coarse: PushPhase, index: int, n_pushes: int, *, machine: MachineParams, cal: Any,
                source: str, tire: str | None = None, setpoint0: float = 0.4, es_mode: str = "augmented",
                seed: int = 0, es_params: ESParams | None = None, progress: Any = None, controller: Any = None,
                feedback: str = "estimated", tire_surface: str | None = None,
                wheels_checked: bool = True, speeds_offset: bool = False) -> ReplayReport:
    """Replay one push of a decoded, gap-filled log (`full`); `coarse` locates it (see `coarse_pushes`);
    `wheels_checked`: whether `align_wheel_speeds` could check the wheel speeds' timing; `speeds_offset`: the wheels
    and the radar disagree and the log cannot tell which is late, so the drive-side pile force (its m a_x, F_roll)
    cannot time the cylinder pressures either and they are left as logged."""
    from tcal.estimators.force import estimate_force
    from tcal.estimators.traction import implement_vertical_load
    from tcal.toolkit.simulate import SimConfig, SimInputs, simulate, surfaces_array

    step = progress or (lambda _x: None)
    src = source
    sig = crop_to_push(full, coarse)
    t = sig["time"].to_numpy(float)
    sig, lag_note = align_drive_torque(sig, t, coarse, machine, wheels_checked, index)
    sig, impl_note = (sig, "") if speeds_offset else align_implement(sig, t, coarse, machine, cal, index)
    foot = sig["foot_brake_pressure"].to_numpy(float) if "foot_brake_pressure" in sig else np.zeros_like(t)
    bp_cols = [f"brake_pressure_{w}" for w in WHEELS]
    est = estimate_force(sig, cal, smooth=True, source=src)
    if len(est.time) != len(t):  # the grid is filled, so the estimator runs on every row
        raise TcalError("push-force estimate is not on the log's time grid", path=src)
    f_v, lever = implement_vertical_load(t, sig, machine)  # payload / ground reaction on the axles
    log = _Log(t=t, omega=np.stack([sig[f"wheel_speed_{w}"].to_numpy(float) for w in WHEELS], axis=1),
               v_x=np.zeros_like(t), torque=sig["drive_torque"].to_numpy(float), foot=foot,
               brake=(np.stack([sig[c].to_numpy(float) for c in bp_cols], axis=1) if all(c in sig for c in bp_cols)
                      else np.repeat(foot[:, None], 4, axis=1)),
               accel=sig["accel_x"].to_numpy(float) if "accel_x" in sig else None,
               push_force=est.push_force, push_force_std=est.push_force_std, source=src,
               engine=sig["engine_speed"].to_numpy(float), f_v=f_v, lever=lever)
    # a machine file unlike a wheel loader first; the calibrated-range warnings follow once the push is known
    warnings = plausibility(machine) + [w for w in est.warnings if RANGE_WARNING not in w]
    n_first = len(warnings)
    notes: list[str] = [n for n in (lag_note, impl_note) if n]
    speed = ground_speed(sig, log.omega, log.accel, log.torque, log.brake, est, machine)
    log.v_x = speed.speed
    if speed.estimated:
        notes.append(f"no radar: ground speed estimated from a_x and the wheels (Kalman filter; "
                     f"1σ up to {speed.std.max():.3f} m/s), the interval includes it")
    omega, v_x, torque, brake, meas_t = log.omega, log.v_x, log.torque, log.brake, t
    where = f"push {index} ({coarse.t_start:.2f}–{coarse.t_end:.2f} s)"
    try:
        base = _identify(log, machine, None, (coarse.t_start, coarse.t_end), fit=False)
    except TcalError as exc:  # no push in the tractive force: a torque on another scale says why, for every push
        fault = torque_scale_fault(log.torque, machine)
        if fault is not None:
            raise TcalError(f"{where}: no push phase in the tractive force: {fault}", path=src) from None
        why = str(exc).split("no push phase: ", 1)[-1]
        raise PushSkipped(f"{where}: the cylinder pressures show a push, but the tractive force against the pile does "
                          f"not ({why}): too short to replay", path=src) from None
    push = replace(base.push, n_pushes=n_pushes)
    t_log0, t_log1 = float(full["time"].iloc[0]), float(full["time"].iloc[-1])
    t_contact = _contact_time(t, base.f_pile, push)
    if t_contact - t_log0 < LEAD_IN_S:
        raise PushSkipped(f"{where}: already under way when the log starts (pile contact at {t_contact:.2f} s, "
                          f"{t_contact - t_log0:.2f} s after the first sample; the replay starts from the log's state "
                          f"{LEAD_IN_S:g} s before contact): nothing to replay it from", path=src)
    warnings[n_first:n_first] = push_range_warnings(sig, cal, t, t_contact - LEAD_IN_S, push.t_end)
    sl = slice(push.i_start, push.i_end + 1)
    rng = np.random.default_rng(seed)
    wheel = None
    if tire is None:
        # r_d and B from the push itself (the machine file's values as priors), then everything on them
        first = identify_surface(base.meas.kappa_mean[sl], base.meas.mu[sl], rng=rng, label=src, n_draws=0)
        nom = first.nominal
        theta0 = np.array([nom.B, nom.C, nom.D, nom.E])
        wheel = identify_radius(log, machine, push, theta0, first.inflation)
        machine = replace(machine.with_values({"wheel.dynamic_radius": wheel.dynamic_radius}),
                          uncertainty=replace(machine.uncertainty, dynamic_radius=wheel.sigma_rel))
        base = _identify(log, machine, push, None, fit=False)
        surface = identify_surface(base.meas.kappa_mean[sl], base.meas.mu[sl], rng=rng, label=src)
    else:
        surface = surface_from_tire(tire, tire_surface, machine)
    meas, drive, pile = base.meas, base.drive, base.pile
    base.surface = surface.nominal
    if tire is not None:
        warnings += surface.warnings
        notes += surface.notes
        mu_log = float(np.nanpercentile(meas.mu[sl], 95))
        if mu_log > 1.1 * surface.nominal.mu_peak:  # the log reached friction the given curve does not have
            warnings.append(f"the log's friction during the push (μ = ΣF_x/ΣF_z up to {mu_log:.2f}) is above the "
                            f"--tire curve's peak μ* {surface.nominal.mu_peak:.2f}: that curve does not describe "
                            "this surface, and the predicted gain with it is not this machine's")
    warnings[:0] = machine_mismatch(torque[sl], machine, surface.nominal if tire is None else None)
    if tire is None and surface.nominal.mu_peak > PILE_MU_MAX:
        warnings.append(f"the log's friction peaks at μ* = ΣF_x/ΣF_z = {surface.nominal.mu_peak:.2f}, above any tyre "
                        f"on a pile or on the ground (≤ {PILE_MU_MAX:g}): the pushing force is overstated — check the "
                        "force calibration (--cal) and the machine file's [implement]")
    if not drive.identified:
        warnings.append(f"{drive.note}; the ES replay uses the logged torque, so it cannot show the extra "
                        "torque a converter delivers when the wheels are braked (gain understated)")
    if not pile.identified:
        warnings.append(f"pile force does not follow eq. 5 (R² {pile.r2:.2f}); using the machine file's pile")
    cut_off = push.t_end >= t_log1 - 2.0 / DECODE_RATE_HZ
    if push.duration < 4.0:
        warnings.append(f"push lasts {push.duration:.1f} s: extremum seeking needs ≈ 3–5 s to converge")
    # the same push replayed with each uncertain machine parameter at ±1σ (the surface refitted from the log)
    perturbed = []
    nominal = surface.nominal
    theta_nom = np.array([nominal.B, nominal.C, nominal.D, nominal.E])
    for key, sign, m_j, ts in _perturbations(machine):
        if key == "relaxation_length" and wheel is not None:  # r_d as this B would have it identified
            w_j = identify_radius(log, m_j, push, theta0, first.inflation)
            m_j = m_j.with_values({"wheel.dynamic_radius": w_j.dynamic_radius})
        perturbed.append((key, sign, _identify(log, m_j, push, None, torque_scale=ts, fit=tire is None,
                                               theta0=theta_nom)))
    if speed.estimated:  # the estimated ground speed at ±1σ(t) (an integrated accelerometer's error is slow)
        for sign in (1.0, -1.0):
            log_s = replace(log, v_x=v_x + sign * speed.std)
            perturbed.append(("ground_speed", sign, _identify(log_s, machine, push, None, fit=tire is None,
                                                              theta0=theta_nom)))
    for _, _, ident in perturbed:
        if tire is not None:  # the tyre at this machine's wheel loads (a ±1σ mass moves them)
            at = surface_from_tire(tire, tire_surface, ident.machine, model=surface.model)
            ident.surface, ident.wheels = at.nominal, at.wheels
        elif ident.surface is None:
            ident.surface = surface.nominal
    step(1)

    # --- replay from the log's state LEAD_IN_S before contact ---------------------------------------------
    dt_log = float(np.median(np.diff(t)))
    i_s = max(0, push.i_start - int(round(LEAD_IN_S / dt_log)))
    t0 = float(t[i_s])
    seg = slice(i_s, push.i_start + 1)
    pile_x = float(np.trapezoid(v_x[seg], t[seg])) if push.i_start > i_s else 0.0
    duration = float(t[push.i_end] - t0)
    cfg = SimConfig()
    n_steps = int(round(duration / cfg.dt)) + 2
    grid = t0 + np.arange(n_steps) * cfg.dt
    m_sim = _sim_machine(machine, drive, pile)
    pid = controller.pid if controller is not None else PIDParams()
    es_base = es_params if es_params is not None else (controller.es if controller is not None else ESParams())
    es = replace(es_base, mode=es_mode)
    fb = (FeedbackParams() if feedback == "ideal" else
          feedback_from_log(cal.filter, machine, sig, stall_torque=m_sim.drive.stall_torque, source=feedback,
                            seed=seed + index))

    # Each axle starts with both wheels at their mean speed: past the friction peak the left–right mode of an
    # open differential is unstable (one wheel spins up), and sensor noise in the initial speeds would seed a
    # one-wheel spin that the log does not show. See docs/replay.md.
    omega0 = omega[i_s].copy()
    omega0[:2] = omega0[:2].mean()
    omega0[2:] = omega0[2:].mean()

    def kappa_start(m: Any) -> np.ndarray:
        k0 = m.kappa[i_s].copy()
        k0[:2] = k0[:2].mean()
        k0[2:] = k0[2:].mean()
        return k0

    ch = machine.chassis
    dfz = np.stack(implement_axle_loads(np.interp(grid, t, f_v), np.interp(grid, t, lever), ch.cg_to_front,
                                        ch.cg_to_rear), axis=1)
    engine_ratio = None if drive.engine_ref is None else np.interp(grid, t, log.engine / drive.engine_ref)

    def inputs(surfs: list[Any], kappa0: np.ndarray, torques: np.ndarray | None) -> SimInputs:
        return SimInputs(surfaces=np.stack([surfaces_array(s) for s in surfs]), v0=v_x[i_s],
                         pile_x=max(pile_x, 0.0), omega0=omega0, kappa0=kappa0,
                         torque=None if torques is None else np.stack([np.interp(grid, t, q) for q in torques]),
                         foot=np.interp(grid, t, foot), fz_extra=dfz, engine_ratio=engine_ratio)

    k0_nom = kappa_start(meas)
    open_loop = simulate(m_sim, Controller(False, setpoint0, pid), inputs([surface.sim], k0_nom, torque[None]),
                         duration, cfg)
    step(1)
    # one batch: the fitted surface, its draws, and the ±1σ machines (each with its own surface and curves)
    rows_m = [m_sim] * (1 + len(surface.draws)) + [_sim_machine(i.machine, i.drive if drive.identified else drive,
                                                                  i.pile) for _, _, i in perturbed]
    surfs = [surface.sim, *surface.draws] + [i.wheels or i.surface for _, _, i in perturbed]
    kap0 = np.stack([k0_nom] * (1 + len(surface.draws)) + [kappa_start(i.meas) for _, _, i in perturbed])
    torques = None if drive.identified else np.stack([torque] * (1 + len(surface.draws))
                                                     + [torque * i.torque_scale for _, _, i in perturbed])
    closed = simulate(rows_m, Controller(True, setpoint0, pid, es, fb), inputs(surfs, kap0, torques), duration, cfg)
    step(1)

    # --- compare and report ---------------------------------------------------------------------------------
    sim_t = t0 + closed.time
    win_log = (t >= t[push.i_end] - WINDOW_S) & (t <= t[push.i_end])
    win_sim = (sim_t >= t[push.i_end] - WINDOW_S - 1e-9) & (sim_t <= t[push.i_end] + 1e-9)
    baseline = float(meas.fx_total[win_log].mean())
    if baseline <= 0:
        raise PushSkipped(f"push {index}: the logged tractive force over the last second is {baseline:.0f} N; no gain "
                        "can be predicted from a push that does not push", path=src)
    baseline_std = float(np.sqrt(np.mean(est.push_force_std[win_log] ** 2)))
    if cut_off:  # a push that is still building or fading when the log ends is not the settled push it seems
        change = float(np.polyfit(t[win_log], meas.fx_total[win_log], 1)[0]) * WINDOW_S / baseline
        if abs(change) > CUT_OFF_CHANGE:
            notes.append(f"push {index} is still under way when the log ends ({t_log1:.2f} s): its tractive force "
                         f"{'rises' if change > 0 else 'falls'} {abs(change):.0%} over its last logged second, "
                         "the baseline and prediction are of that second, not of a settled push")
    fx = closed.total_fx()
    predicted_all = fx[:, win_sim].mean(axis=1)
    predicted = float(predicted_all[0])
    gain = predicted / baseline - 1.0
    n_d = len(surface.draws)
    if n_d:
        b_draws = baseline + baseline_std * rng.standard_normal(n_d)
        g = predicted_all[1:1 + n_d] / b_draws - 1.0
        ci_fit = [float(np.percentile(g, 2.5)), float(np.percentile(g, 97.5))]
        ci_surf = [float(np.percentile(predicted_all[1:1 + n_d] / baseline - 1.0, p)) for p in (2.5, 97.5)]
    else:
        b_lo, b_hi = baseline + 1.96 * baseline_std, baseline - 1.96 * baseline_std
        ci_fit = [predicted / b_lo - 1.0, predicted / b_hi - 1.0]
        ci_surf = [gain, gain]
    # machine parameters: the larger of the ±1σ moves of the gain and of κ* is that parameter's 1σ
    g_j: dict[str, list[float]] = {}
    k_j: dict[str, list[float]] = {}
    k_hat_end = closed["kappa_hat_fl"][:, -1]
    nominal_settled = es_found_optimum(float(k_hat_end[0]), surface.nominal.kappa_peak)
    for r, (key, sign, ident) in enumerate(perturbed, start=1 + n_d):
        k_j.setdefault(key, []).append(abs(ident.surface.kappa_peak - surface.nominal.kappa_peak))
        b_j = float(ident.meas.fx_total[win_log].mean())
        g_j.setdefault(key, [])
        if nominal_settled and not es_found_optimum(float(k_hat_end[r]), ident.surface.kappa_peak):
            # the ES of this replay does not find its surface's optimum within the push: a limit of the push's
            # length, not a sensitivity of the gain (the prediction assumes the TC settles)
            notes.append(f"with {key} {sign:+.0f}σ the replayed ES ends at κ̂ {float(k_hat_end[r]):.2f}, not at that "
                         f"surface's κ* {ident.surface.kappa_peak:.2f}; left out of the gain's uncertainty")
            continue
        g_j[key].append(abs(float(predicted_all[r]) / b_j - 1.0 - gain) if b_j > 0 else np.inf)
    g_j = {k: v or [0.0] for k, v in g_j.items()}
    sg = {k: float(max(v)) for k, v in g_j.items()}
    sk = {k: float(max(v)) for k, v in k_j.items()}
    names = list(sg)
    sigma_g = float(np.sqrt(sum(x ** 2 for x in sg.values())))
    sigma_k = float(np.sqrt(sum(x ** 2 for x in sk.values())))
    ci = _combine(gain, *ci_fit, sigma_g)
    k_nom = surface.nominal.kappa_peak
    if "kappa_peak" in surface.ci95:
        surface.ci95["kappa_peak_fit"] = list(surface.ci95["kappa_peak"])
        surface.ci95["kappa_peak"] = kappa_peak_interval(k_nom, *surface.ci95["kappa_peak"], sigma_k)
    fit_k = (surface.ci95["kappa_peak_fit"][1] - surface.ci95["kappa_peak_fit"][0]) / 3.92 \
        if "kappa_peak_fit" in surface.ci95 else 0.0
    budget = _budget(names, sk, sg, fit_k, (ci_surf[1] - ci_surf[0]) / 3.92,
                     (baseline_std / baseline) * (1.0 + gain))
    budget["sigma_rel"] = {k: float(getattr(machine.uncertainty, k)) for k in UNCERTAIN_PARAMS}
    budget["kappa_peak_ci95_fit_only"] = surface.ci95.get("kappa_peak_fit")
    budget["traction_gain_ci95_fit_only"] = ci_fit
    warnings += _confounded(base, perturbed)
    ol_t = t0 + open_loop.time
    in_win = (t >= t0) & (t <= t[push.i_end])
    ol = {"vehicle_speed": fit_metrics(v_x[in_win], np.interp(t[in_win], ol_t, open_loop["v"][0]), t[in_win])}
    for i, w in enumerate(WHEELS):
        ol[f"wheel_speed_{w}"] = fit_metrics(omega[in_win, i],
                                             np.interp(t[in_win], ol_t, open_loop.wheels("omega")[0, :, i]),
                                             t[in_win])
    worst_wheel = min(ol[f"wheel_speed_{w}"]["fit_pct"] for w in WHEELS)
    if not worst_wheel >= 50.0:
        gap = float(np.mean(meas.fx_wheel[sl] - meas.fx_chassis[sl]) / np.mean(meas.fx_chassis[sl]))
        drift = max(ol[f"wheel_speed_{w}"]["rmse"] for w in WHEELS)
        note = (f"open-loop wheel speeds drift from the log (RMS error up to {drift:.1f} rad/s): past the friction "
                "peak a wheel under a prescribed torque has no restoring force, so the open-loop check speaks for the "
                f"vehicle speed; the logged torque and the chassis-side force agree to {gap:+.1%}")
        if abs(gap) > 0.03:
            warnings.append(note + " — check the drive-torque signal or the force calibration")
        else:
            notes.append(note)
    k_hat = closed["kappa_hat_fl"][0]
    es_diag = es_diagnostics(closed.time, k_hat, closed.wheels("braked")[0], es.hold_after_contact, fb)
    warnings += es_diag.pop("warnings")
    if not math.isfinite(surface.nominal.kappa_peak):
        warnings.append("κ* is not identified from this push: the wheels never passed the friction peak (the drive "
                        "limits the push, not the ground), so traction control, which only brakes, has little to add; "
                        "pass the surface's curve with --tire for a prediction at its κ*")
    elif not nominal_settled:
        k_end, k_star = float(k_hat_end[0]), surface.nominal.kappa_peak
        warnings.append(f"the replayed ES ends at κ̂ {k_end:.2f}, {k_end / k_star:.2g} × the surface's κ* {k_star:.2f}: "
                        f"it has not found the optimum within this {push.duration:.1f} s push, so the gain is what "
                        "this ES reaches here, below what TC holding κ* would; the interval covers the machine's "
                        "parameters, not the ES's path (a start setpoint nearer κ*, --setpoint0, or a tuned "
                        "--controller shows how much more is there)")
    dec = max(1, int(round(0.1 / (closed.time[1] - closed.time[0]))))
    path = {"time_s": [float(x) for x in sim_t[::dec]], "kappa_hat": [float(x) for x in k_hat[::dec]]}
    report = ReplayReport(
        log=src, baseline_force_N=baseline, predicted_force_N=predicted, traction_gain=gain,
        traction_gain_ci95=ci, kappa_setpoint_final=float(k_hat[-1]), surface=surface, push=push,
        open_loop=ol, drive=drive, pile=pile, setpoint_path=path, es_mode=es_mode, setpoint0=setpoint0,
        baseline_std_N=baseline_std, warnings=warnings, notes=notes, index=index,
        t_contact=t_contact, uncertainty_budget=budget, wheel=wheel,
        ground_speed=speed.to_dict(),
        es_active_fraction=es_diag["active_fraction"], es_settled=es_diag["settled"], feedback=feedback)
    report.recording = _recording(meas_t, omega, v_x, meas, brake, est.push_force, sim_t, closed, m_sim)
    report.recording = replace(report.recording, **_recording_extras(sig, meas_t, sim_t, fx[1:1 + n_d]))
    return report


def _contact_time(t: np.ndarray, f_pile: np.ndarray, push: PushPhase) -> float:
    """Pile contact: the last sample within 1 s before the push phase where the pile force is still below a
    quarter of the detection floor (the push phase starts once it exceeds max(2 kN, 10 % of the peak))."""
    lo = int(np.searchsorted(t, push.t_start - 1.0))
    below = np.flatnonzero(f_pile[lo:push.i_start + 1] < 0.25 * PUSH_MIN_FORCE_N)
    return float(t[lo + below[-1]]) if below.size else float(push.t_start)


def _merge_recordings(time: np.ndarray, reports: list[ReplayReport]) -> Any:
    """One RecordingData on the whole log's time base: each push's rows pasted where they belong (NaN
    elsewhere, the measured wheel and vehicle speeds everywhere), and every push's markers."""
    from dataclasses import fields as dc_fields

    from .recording import PushMarker, RecordingData

    parts = [r.recording for r in reports]
    if len(parts) == 1 and len(reports[0].pushes) <= 1:
        merged = parts[0]
    else:
        values: dict[str, Any] = {"time": time}
        for f in dc_fields(RecordingData):
            arrs = [getattr(p, f.name) for p in parts]
            if f.name in ("time", "geometry", "pushes", "start_time") or all(a is None for a in arrs):
                continue
            shape = next(np.shape(a) for a in arrs if a is not None)[1:]
            out = np.full((len(time), *shape), np.nan)
            for p, a in zip(parts, arrs, strict=True):
                if a is not None:
                    idx = np.clip(np.searchsorted(time, p.time - 1e-9), 0, len(time) - 1)
                    out[idx] = a
            values[f.name] = out
        merged = RecordingData(**values, geometry=parts[0].geometry, start_time=parts[0].start_time)
    merged.pushes = [PushMarker(index=r.index, t_contact=r.t_contact, t_start=r.push.t_start, t_end=r.push.t_end,
                                window=(r.push.t_end - WINDOW_S, r.push.t_end), gain=r.traction_gain)
                     for r in reports]
    return merged


IMPLEMENT_CHANNELS = ("boom_angle", "bucket_angle", "boom_head_pressure", "boom_rod_pressure",
                      "bucket_head_pressure", "bucket_rod_pressure")


def _recording_extras(sig: Any, t: np.ndarray, sim_t: np.ndarray, fx_draws: np.ndarray) -> dict[str, Any]:
    """Implement angles and pressures from the log, the predicted ΣF_x band over the surface draws (2.5 and
    97.5 % of `fx_draws`, on the log's time base, NaN outside the replay) and the log's absolute start time."""
    out: dict[str, Any] = {c: sig[c].to_numpy(float) for c in IMPLEMENT_CHANNELS if c in sig}
    out["start_time"] = sig.attrs.get("start_time")
    if fx_draws.shape[0] > 1:
        outside = (t < sim_t[0]) | (t > sim_t[-1])
        for key, q in (("force_total_replay_lo", 2.5), ("force_total_replay_hi", 97.5)):
            band = np.interp(t, sim_t, np.percentile(fx_draws, q, axis=0))
            band[outside] = np.nan
            out[key] = band
    return out


def _recording(t, omega, v_x, meas, brake, push_force, sim_t, closed, machine):
    """RecordingData on the log's time base: measured, and the ES replay resampled (NaN outside it)."""
    from .recording import RecordingData, SceneGeometry

    def on_log(values: np.ndarray) -> np.ndarray:
        out = np.interp(t, sim_t, values)
        out[(t < sim_t[0]) | (t > sim_t[-1])] = np.nan
        return out

    def wheels(name: str) -> np.ndarray:
        return np.stack([on_log(closed.wheels(name)[0, :, i]) for i in range(4)], axis=1)

    x_meas = np.concatenate([[0.0], np.cumsum(0.5 * (v_x[1:] + v_x[:-1]) * np.diff(t))])
    i0 = int(np.searchsorted(t, sim_t[0]))
    x_rep = on_log(closed["x"][0]) + x_meas[min(i0, len(t) - 1)]
    return RecordingData(
        time=t, wheel_speed=omega, wheel_speed_replay=wheels("omega"), vehicle_speed=v_x,
        vehicle_speed_replay=on_log(closed["v"][0]), kappa=meas.kappa, kappa_replay=wheels("kappa"),
        kappa_ref=wheels("kappa_ref"), kappa_hat=on_log(closed["kappa_hat_fl"][0]), brake_pressure=brake,
        brake_pressure_replay=wheels("p_brake"), force_total=meas.fx_total,
        force_total_replay=on_log(closed.total_fx()[0]), push_force=push_force,
        push_force_replay=on_log(closed["f_pile"][0]), position_x=x_meas, position_x_replay=x_rep,
        wheel_angle_replay=wheels("theta"), geometry=SceneGeometry.from_machine(machine))

