"""`tcal replay`: predict the traction gain of a field log with PID + augmented extremum seeking.

Pipeline (issue 6): decode → push phase → push force (cylinder pressures, RTS-smoothed Kalman filter) → slip,
loads and fused ΣF_x → surface (Magic Formula fit with interval, or `--tire`) → replay the model from the log's
state at the start of the push, once open loop with the logged torque and foot brake (consistency check), and
once with PID + ES, the drive torque following the torque–speed curve identified from the log → report.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from tcal.toolkit.control import Controller, ESParams, PIDParams
from tcal.toolkit.errors import TcalError
from tcal.toolkit.filters import zero_phase_lowpass
from tcal.toolkit.params import MachineParams, load_machine
from tcal.toolkit.tire import MagicFormula
from tcal.toolkit.vehicle import WHEELS

from .identify import DriveCurve, PileFit, PushPhase, find_push, fit_drive_curve, fit_pile

DECODE_RATE_HZ = 100.0
LEAD_IN_S = 0.2  # the replay starts this long before pile contact
WINDOW_S = 1.0  # forces are compared over the last second of the push
DRIVE_FIT_LEAD_S = 0.5  # the torque–speed curve is fitted from this long before contact to the end of the push
CROP_BEFORE_S = 5.0  # rows kept before the coarse push start (lead-in, filter settling)
CROP_AFTER_S = 2.0
N_DRAWS = 48  # surfaces drawn from the fit's covariance for the gain interval
REQUIRED = tuple(f"wheel_speed_{w}" for w in WHEELS) + ("vehicle_speed", "drive_torque")


def replay_signals(log_path: str | os.PathLike[str], dbc: str | None, mapping: str | None) -> Any:
    """The log on a uniform DECODE_RATE_HZ grid with sample gaps filled (linear inside, nearest at the ends)."""
    from tcal.toolkit.io.load import load_log

    sig = load_log(log_path, dbc, mapping, rate=DECODE_RATE_HZ).signals
    p = Path(log_path)
    if len(sig) < 2 or float(sig["time"].iloc[-1] - sig["time"].iloc[0]) < 1.0:
        dur = float(sig["time"].iloc[-1] - sig["time"].iloc[0]) if len(sig) else 0.0
        raise TcalError(f"log is only {dur:.2f} s long; replay needs at least 1 s", path=p)
    missing = [c for c in REQUIRED if c not in sig.columns or not sig[c].notna().any()]
    if missing:
        raise TcalError(f"log lacks channel(s) {', '.join(missing)}", path=p)
    return sig.interpolate(limit_direction="both")


def crop_to_push(sig, cal, *, source: str, before_s: float = CROP_BEFORE_S, after_s: float = CROP_AFTER_S):
    """The rows around the longest push, located on the cheap static F_p estimate (low-passed, zero phase).

    Everything after this (Kalman smoothing, slip integration, the replay) then costs the push's length, not
    the log's: an hour of driving with one push is as quick to replay as the push.
    """
    from tcal.estimators.force import static_estimate

    t, z = static_estimate(sig, cal, source=source)
    fs = 1.0 / float(np.median(np.diff(t)))
    z = zero_phase_lowpass(z, fs, min(2.0, 0.4 * fs))
    coarse = find_push(t, z, source=source)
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

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {**self.nominal.to_dict(), "kappa_peak": self.nominal.kappa_peak,
                             "mu_peak": self.nominal.mu_peak}
        if self.ci95:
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


def identify_surface(kappa: np.ndarray, mu: np.ndarray, *, rng: np.random.Generator, label: str,
                     n_draws: int = N_DRAWS) -> SurfaceEstimate:
    """Fit eq. 10 to (κ, μ) samples of the push; draws from the covariance, inflated for correlated residuals."""
    from tcal.fit.magic_formula import fit_mu, predict

    res = fit_mu(kappa, mu, label=label)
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
    return SurfaceEstimate(MagicFormula(B, C, D, E), draws, "log", ci, res.rmse, res.r2, res.n, infl)


def surface_from_tire(path: str) -> SurfaceEstimate:
    """`--tire FIT.json|FIT.tir`: the given curve, no interval from the surface."""
    from tcal.fit.tire_io import load_tire

    curve = load_tire(path)
    B, C, D, E = (float(x) for x in curve.coefficients)
    return SurfaceEstimate(MagicFormula(B, C, D, E), [], str(path))


@dataclass
class ReplayReport:
    """Contract §5 of `tcal replay`, plus what stands behind the numbers."""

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
            "push": {"t_start_s": self.push.t_start, "t_end_s": self.push.t_end,
                     "duration_s": self.push.duration, "threshold_N": self.push.threshold_N,
                     "pushes_in_log": self.push.n_pushes},
            "force_window_s": WINDOW_S,
            "baseline_std_N": self.baseline_std_N,
            "open_loop_fit_pct": {k: v["fit_pct"] for k, v in self.open_loop.items()},
            "open_loop": self.open_loop,
            "drive_curve": {"stall_torque_Nm": self.drive.stall_torque, "free_speed_rad_s": self.drive.free_speed,
                            "r2": self.drive.r2, "identified": self.drive.identified},
            "pile": {"stiffness_N_m": self.pile.stiffness, "damping_N_s_m": self.pile.damping,
                     "r2": self.pile.r2, "identified": self.pile.identified},
            "setpoint_path": self.setpoint_path,
            "warnings": self.warnings,
            "notes": self.notes,
        }

    def plot(self, path: str | os.PathLike[str]) -> None:
        """Log vs replay (speed, ΣF_x, slips and κ̂) to a PNG, written atomically."""
        from .plot import plot_replay

        plot_replay(path, self)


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


def replay_log(log_path: str | os.PathLike[str], *, dbc: str | None = None, mapping: str | None = None,
               machine: str | None = None, cal: str | None = None, tire: str | None = None,
               setpoint0: float = 0.4, es_mode: str = "augmented", seed: int = 0,
               es_params: ESParams | None = None, progress: Any = None) -> ReplayReport:
    """Run the whole replay pipeline on one log (see the module docstring).

    `dbc`, `mapping`, `machine`, `cal`: files; None → the reference file next to the log, else the built-in one.
    """
    from tcal.estimators.force import estimate_force
    from tcal.estimators.force_cal import load_calibration_for
    from tcal.estimators.traction import measure_traction
    from tcal.toolkit.io.reference import reference_file
    from tcal.toolkit.simulate import SimConfig, SimInputs, simulate, surfaces_array

    step = progress or (lambda _x: None)
    if es_mode not in ("augmented", "standard"):
        raise TcalError(f"--es must be augmented or standard, got {es_mode!r}")
    if not 0.0 < setpoint0 < 1.5:
        raise TcalError(f"--setpoint0 must be in (0, 1.5), got {setpoint0}")
    src = str(log_path)
    machine = load_machine(reference_file("machine", log_path, machine))
    cal = load_calibration_for(reference_file("cal", log_path, cal), machine.name, machine.implement)
    sig = crop_to_push(replay_signals(log_path, dbc, mapping), cal, source=src)
    step(1)
    t = sig["time"].to_numpy(float)
    omega = np.stack([sig[f"wheel_speed_{w}"].to_numpy(float) for w in WHEELS], axis=1)
    v_x = sig["vehicle_speed"].to_numpy(float)
    torque = sig["drive_torque"].to_numpy(float)
    foot = sig["foot_brake_pressure"].to_numpy(float) if "foot_brake_pressure" in sig else np.zeros_like(t)
    bp_cols = [f"brake_pressure_{w}" for w in WHEELS]
    brake = (np.stack([sig[c].to_numpy(float) for c in bp_cols], axis=1) if all(c in sig for c in bp_cols)
             else np.repeat(foot[:, None], 4, axis=1))
    accel = sig["accel_x"].to_numpy(float) if "accel_x" in sig else None
    est = estimate_force(sig, cal, smooth=True, source=src)
    if len(est.time) != len(t):  # the grid is filled, so the estimator runs on every row
        raise TcalError("push-force estimate is not on the log's time grid", path=src)
    warnings = list(est.warnings)
    notes: list[str] = []
    meas = measure_traction(t, omega, v_x, torque, est.push_force, machine, accel=accel, brake_pressure=brake)
    # The pile sees what the tyres push minus inertia and rolling resistance: the fused ΣF_x follows the
    # contact step that the filtered F_p smears over ±0.2 s, so the push phase and eq. 5 use ΣF_x − m a − F_roll.
    f_roll = meas.fx_chassis - machine.chassis.mass * meas.accel - est.push_force
    f_pile_meas = meas.fx_total - machine.chassis.mass * meas.accel - f_roll
    push = find_push(t, f_pile_meas, source=src)
    step(1)
    sl = slice(push.i_start, push.i_end + 1)
    rng = np.random.default_rng(seed)
    if tire is None:
        surface = identify_surface(meas.kappa_mean[sl], meas.mu[sl], rng=rng, label=src)
    else:
        surface = surface_from_tire(tire)
    shaft = 0.25 * machine.driveline.diff_ratio * omega.sum(axis=1)
    around = (t >= push.t_start - DRIVE_FIT_LEAD_S) & (t <= push.t_end)  # the approach and the push itself
    drive = fit_drive_curve(shaft[around], torque[around])
    if not drive.identified:
        warnings.append(f"{drive.note}; the ES replay uses the logged torque, so it cannot show the extra "
                        "torque a converter delivers when the wheels are braked (gain understated)")
    pile = fit_pile(t, v_x, f_pile_meas, push, (machine.pile.stiffness, machine.pile.damping))
    if not pile.identified:
        warnings.append(f"pile force does not follow eq. 5 (R² {pile.r2:.2f}); using the machine file's pile")
    if push.duration < 4.0:
        warnings.append(f"push lasts {push.duration:.1f} s: extremum seeking needs ≈ 3–5 s to converge")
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
    pid = PIDParams()
    es = replace(es_params, mode=es_mode) if es_params is not None else ESParams(mode=es_mode)

    # Each axle starts with both wheels at their mean speed: past the friction peak the left–right mode of an
    # open differential is unstable (one wheel spins up), and sensor noise in the initial speeds would seed a
    # one-wheel spin that the log does not show. See docs/replay.md.
    omega0 = omega[i_s].copy()
    omega0[:2] = omega0[:2].mean()
    omega0[2:] = omega0[2:].mean()
    kappa0 = meas.kappa[i_s].copy()
    kappa0[:2] = kappa0[:2].mean()
    kappa0[2:] = kappa0[2:].mean()

    def inputs(surfs: list[MagicFormula], with_series: bool) -> SimInputs:
        return SimInputs(surfaces=np.stack([surfaces_array(s) for s in surfs]), v0=v_x[i_s],
                         pile_x=max(pile_x, 0.0), omega0=omega0, kappa0=kappa0,
                         torque=np.interp(grid, t, torque) if with_series else None, foot=np.interp(grid, t, foot))

    open_loop = simulate(m_sim, Controller(False, setpoint0, pid), inputs([surface.nominal], True), duration, cfg)
    step(1)
    surfs = [surface.nominal, *surface.draws]
    closed = simulate(m_sim, Controller(True, setpoint0, pid, es), inputs(surfs, not drive.identified), duration,
                      cfg)
    step(1)

    # --- compare and report ---------------------------------------------------------------------------------
    sim_t = t0 + closed.time
    win_log = (t >= t[push.i_end] - WINDOW_S) & (t <= t[push.i_end])
    win_sim = (sim_t >= t[push.i_end] - WINDOW_S - 1e-9) & (sim_t <= t[push.i_end] + 1e-9)
    baseline = float(meas.fx_total[win_log].mean())
    if baseline <= 0:
        raise TcalError(f"the logged tractive force over the last second is {baseline:.0f} N; no gain can be "
                        "predicted from a push that does not push", path=src)
    baseline_std = float(np.sqrt(np.mean(est.push_force_std[win_log] ** 2)))
    fx = closed.total_fx()
    predicted_all = fx[:, win_sim].mean(axis=1)
    predicted = float(predicted_all[0])
    gain = predicted / baseline - 1.0
    if surface.draws:
        b_draws = baseline + baseline_std * rng.standard_normal(len(surface.draws))
        g = predicted_all[1:] / b_draws - 1.0
        ci = [float(np.percentile(g, 2.5)), float(np.percentile(g, 97.5))]
    else:
        b_lo, b_hi = baseline + 1.96 * baseline_std, baseline - 1.96 * baseline_std
        ci = [predicted / b_lo - 1.0, predicted / b_hi - 1.0]
    ol_t = t0 + open_loop.time
    in_win = (t >= t0) & (t <= t[push.i_end])
    ol = {"vehicle_speed": fit_metrics(v_x[in_win], np.interp(t[in_win], ol_t, open_loop["v"][0]), t[in_win])}
    for i, w in enumerate(WHEELS):
        ol[f"wheel_speed_{w}"] = fit_metrics(omega[in_win, i],
                                             np.interp(t[in_win], ol_t, open_loop.wheels("omega")[0, :, i]),
                                             t[in_win])
    worst_wheel = min(ol[f"wheel_speed_{w}"]["fit_pct"] for w in WHEELS)
    if not worst_wheel >= 50.0:
        sl_push = slice(push.i_start, push.i_end + 1)
        gap = float(np.mean(meas.fx_wheel[sl_push] - meas.fx_chassis[sl_push]) / np.mean(meas.fx_chassis[sl_push]))
        note = (f"open-loop wheel speeds drift from the log (worst fit {worst_wheel:.0f} %): past the friction peak a "
                "wheel under a prescribed torque has no restoring force, so the open-loop check speaks for the "
                f"vehicle speed; the logged torque and the chassis-side force agree to {gap:+.1%}")
        if abs(gap) > 0.03:
            warnings.append(note + " — check the drive-torque signal or the force calibration")
        else:
            notes.append(note)
    k_hat = closed["kappa_hat_fl"][0]
    dec = max(1, int(round(0.1 / (closed.time[1] - closed.time[0]))))
    path = {"time_s": [float(x) for x in sim_t[::dec]], "kappa_hat": [float(x) for x in k_hat[::dec]]}
    report = ReplayReport(
        log=src, baseline_force_N=baseline, predicted_force_N=predicted, traction_gain=gain,
        traction_gain_ci95=ci, kappa_setpoint_final=float(k_hat[-1]), surface=surface, push=push,
        open_loop=ol, drive=drive, pile=pile, setpoint_path=path, es_mode=es_mode, setpoint0=setpoint0,
        baseline_std_N=baseline_std, warnings=warnings, notes=notes)
    report.recording = _recording(t, omega, v_x, meas, brake, est.push_force, sim_t, closed, m_sim)
    return report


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

