"""Open-loop validation of the vehicle model against a log (the paper's fig. 9), and machine-parameter calibration.

The logged transfer-case torque T_E (`drive_torque`) and brake pressure drive the simulator of
tcal.toolkit.simulate (traction control off, no pile) from the log's initial state; simulated vehicle speed and
wheel speeds are compared with the measured ones. `calibrate` fits chosen machine parameters to the speed
residuals by least squares, with finite-difference Jacobians evaluated as one simulator batch.
Design choices are in docs/fit.md ("Validation").
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tcal.toolkit.errors import TcalError
from tcal.toolkit.params import MachineParams, resolve_key
from tcal.toolkit.vehicle import WHEELS

SPEED_CHANNELS = ("vehicle_speed",) + tuple(f"wheel_speed_{w}" for w in WHEELS)
UNITS = {"vehicle_speed": "m/s", **{f"wheel_speed_{w}": "rad/s" for w in WHEELS}}
CALIPERS = tuple(f"brake_pressure_{w}" for w in WHEELS)
MIN_DURATION_S = 1.0
# Initial slip from eq. 12 with this low-speed guard (m/s): at standstill the measured wheel-speed noise
# (a few mrad/s) must not become a wound-up tyre, which would push the model off at t = 0.
KAPPA0_V_MIN = 1.0
INTERPOLATIONS = ("linear", "zoh")
MAX_RECORD_BYTES = 2.5e8  # cap on the simulator's recorded arrays per run_batch call
INPUT_GAP_NOTE_S = 0.25  # an input channel with a longer gap between samples gets a note
# A pile push shows in the measurement itself: the wheels spin against a stalled machine. Drive cycles of the
# 3.2–12 t machine files have measured slip above PILE_SLIP on 2–5 % of their driving time, pile pushes and the
# loading cycle on 93–100 % (s10b FINDINGS 2); half the driving time separates them.
PILE_SLIP = 0.15
PILE_SHARE = 0.5
# Torque-lag scan: the logged drive torque shifted by these lags (s; positive: logged late) drives the model
# (one simulator call), then ±TORQUE_LAG_STEP around the best by TORQUE_LAG_FINE; reported when the best lag
# is at least TORQUE_LAG_NOTE_S and lowers the vehicle-speed RMS below TORQUE_LAG_GAIN of the unshifted run.
TORQUE_LAGS_S = tuple(round(-0.2 + 0.05 * i, 3) for i in range(21))  # −0.2 … +0.8 s
TORQUE_LAG_STEP, TORQUE_LAG_FINE = 0.05, 0.005
TORQUE_LAG_NOTE_S, TORQUE_LAG_GAIN = 0.02, 0.8
# a best lag at an end of the scan is said when it lowers the RMS below this of the unshifted run: the scan saw
# only the start of the improvement, so the 0.8 above would hide a lag far outside (a --torque-lag 2 s too late)
TORQUE_LAG_EDGE_GAIN = 0.95
TORQUE_LAG_SCAN_S = 120.0  # the scan runs on the first 2 minutes of a longer log
TORQUE_LAG_RANGE_S = (round(TORQUE_LAGS_S[0] - TORQUE_LAG_STEP, 4), round(TORQUE_LAGS_S[-1] + TORQUE_LAG_STEP, 4))

# Machine parameters that act on the open-loop drive model (dotted keys).
FITTABLE = (
    "chassis.mass", "chassis.cg_to_front", "chassis.cg_to_rear", "chassis.cg_height", "chassis.rolling_resistance",
    "wheel.dynamic_radius", "wheel.inertia", "wheel.relaxation_length", "driveline.diff_ratio",
    "driveline.shaft_stiffness", "driveline.shaft_damping", "brake.torque_per_pressure",
)
_NONNEG = {"chassis.cg_to_front", "chassis.cg_to_rear", "chassis.cg_height", "chassis.rolling_resistance",
           "driveline.shaft_damping"}


# ------------------------------------------------------------------------------------------ log → inputs
@dataclass(frozen=True)
class LogInputs:
    """Everything the open-loop run needs, taken from a log (SI).

    torque, brake: (n_steps,) T_E (N·m) and caliper pressure (Pa) applied during step k (t0 + k·dt).
    measured: channel → (time s, values) of the compared channels inside [t0, t0 + n_steps·dt].
    """

    t0: float
    dt: float
    n_steps: int
    torque: np.ndarray
    brake: np.ndarray
    v0: float
    omega0: np.ndarray
    kappa0: np.ndarray
    measured: dict[str, tuple[np.ndarray, np.ndarray]]
    interp: str
    brake_source: str
    notes: tuple[str, ...] = ()

    @property
    def duration(self) -> float:
        """Simulated time (s)."""
        return self.n_steps * self.dt

    @property
    def grid(self) -> np.ndarray:
        """Start time of every simulator step (s, log time)."""
        return self.t0 + np.arange(self.n_steps) * self.dt


def _numbers(signals: Any, name: str, source: str) -> np.ndarray:
    """Column `name` as floats; a cell that is not a number is a TcalError naming the column and row."""
    try:
        return np.asarray(signals[name], dtype=float)
    except (TypeError, ValueError):
        import pandas as pd

        raw = pd.Series(list(signals[name]))
        bad = pd.to_numeric(raw, errors="coerce").isna() & raw.notna()
        i = int(np.flatnonzero(bad.to_numpy())[0]) if bad.any() else 0
        where = f"line {i + 2}" if str(source).lower().endswith(".csv") else f"row {i}"  # CSV: after the header
        raise TcalError(f"column {name!r} is not numeric: {raw.iloc[i]!r}", path=source, where=where) from None


def _column(signals: Any, name: str, source: str = "log") -> tuple[np.ndarray, np.ndarray] | None:
    """(time, values) of the finite samples of channel `name`, or None if it has none."""
    if name not in signals.columns:
        return None
    t = _numbers(signals, "time", source)
    y = _numbers(signals, name, source)
    ok = np.isfinite(y) & np.isfinite(t)
    if not ok.any():
        return None
    t, y = t[ok], y[ok]
    if np.any(np.diff(t) < 0):
        order = np.argsort(t, kind="stable")
        t, y = t[order], y[order]
    return t, y


def resample(t: np.ndarray, y: np.ndarray, grid: np.ndarray, interp: str = "linear") -> np.ndarray:
    """Values of samples (t, y) at `grid`: linear interpolation or zero-order hold (last sample at or before).

    Outside [t[0], t[-1]] the end values are held (callers keep the grid inside the samples).
    """
    if interp == "linear":
        return np.interp(grid, t, y)
    if interp == "zoh":
        k = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 1)
        return y[k]
    raise TcalError(f"unknown interpolation {interp!r} (use {' or '.join(INTERPOLATIONS)})")


Series = dict[str, tuple[np.ndarray, np.ndarray]]


def _brake_series(signals: Any, source: str = "log") -> tuple[Series, str, list[str]]:
    """The brake input: the four caliper pressures if logged, else the foot-valve pressure, else none."""
    calipers = {c: _column(signals, c, source) for c in CALIPERS}
    present = {c: s for c, s in calipers.items() if s is not None}
    if len(present) == 4:
        return present, "brake_pressure_fl/fr/rl/rr (mean of the four calipers)", []
    foot = _column(signals, "foot_brake_pressure", source)
    if foot is not None:
        note = ("" if not present else f" (only {', '.join(present)} of the caliper pressures logged)")
        return {"foot_brake_pressure": foot}, "foot_brake_pressure" + note, []
    if present:
        return (present, f"mean of {', '.join(present)} (no foot_brake_pressure)",
                ["not every caliper pressure is logged: the mean of the logged ones brakes all four wheels"])
    return {}, "none", ["no brake pressure in the log: the brakes are taken as released throughout"]


def _gap_note(name: str, t: np.ndarray, t0: float, t1: float) -> str | None:
    """A note if `name` has a gap longer than INPUT_GAP_NOTE_S inside [t0, t1] (bridged by the interpolation)."""
    k0, k1 = np.searchsorted(t, t0, side="right") - 1, np.searchsorted(t, t1, side="left") + 1
    seg = t[max(k0, 0):k1]
    if seg.size < 2:
        return None
    gaps = np.diff(seg)
    k = int(np.argmax(gaps))
    if gaps[k] <= INPUT_GAP_NOTE_S:
        return None
    return f"{name} has no samples for {gaps[k]:.2f} s from t = {seg[k]:.3f} s (bridged by the interpolation)"


def prepare_log(signals: Any, machine: MachineParams, *, dt: float = 1.0e-3, interp: str = "linear",
                source: str = "log", torque_lag: float = 0.0) -> LogInputs:
    """Inputs, initial state and measured speeds of a decoded log (`time` + canonical SI channels).

    The run covers the time where every used channel has samples. Inputs are interpolated onto the 1 ms grid
    (`interp`: linear or zoh). Initial state: vehicle and wheel speeds at t0 (linear), slip from eq. 12 with a
    1 m/s low-speed guard. `torque_lag` (s): the drive torque was logged this late; step k gets the torque
    logged at t0 + k·dt + torque_lag (the last sample held at the end).
    """
    if not (np.isfinite(torque_lag) and abs(torque_lag) <= 10.0):
        raise TcalError(f"torque lag {torque_lag!r} s: give a lag within ±10 s")
    if interp not in INTERPOLATIONS:
        raise TcalError(f"unknown interpolation {interp!r} (use {' or '.join(INTERPOLATIONS)})")
    needed = ("drive_torque",) + SPEED_CHANNELS
    cols = {c: _column(signals, c, source) for c in needed}
    missing = [c for c, s in cols.items() if s is None]
    if missing:
        raise TcalError(f"no samples of {', '.join(missing)} (validate needs drive_torque, vehicle_speed and "
                        "the four wheel speeds)", path=source)
    brakes, brake_source, notes = _brake_series(signals, source)
    for c in needed + tuple(c for c in brakes if c in signals.columns):
        n_inf = int(np.sum(np.isinf(_numbers(signals, c, source))))
        if n_inf:  # NaN is "no sample here" in a decoded table; ±inf is a broken value: dropped, and said
            notes.append(f"{c}: {n_inf} sample{'s' if n_inf > 1 else ''} ±inf dropped")
    used = [s for s in cols.values() if s is not None] + list(brakes.values())
    t0 = max(float(t[0]) for t, _ in used)
    t1 = min(float(t[-1]) for t, _ in used)
    n_steps = int(np.floor((t1 - t0) / dt + 1e-9))
    if t1 > t0 and abs(torque_lag) >= t1 - t0:
        raise TcalError(f"torque lag {torque_lag:g} s is not shorter than the {t1 - t0:.3f} s where drive_torque, the "
                        "speeds and the brake pressure all have samples (every step would get the held end "
                        "sample): give a lag shorter than the log", path=source)
    if n_steps * dt < MIN_DURATION_S:
        span = max(t1 - t0, 0.0)
        raise TcalError(f"only {span:.3f} s where drive_torque, the speeds and the brake pressure all have "
                        f"samples; validate needs at least {MIN_DURATION_S:g} s", path=source)
    grid = t0 + np.arange(n_steps) * dt
    t_end = t0 + n_steps * dt
    torque = resample(*cols["drive_torque"], grid + torque_lag, interp)
    for name, (t, _) in {"drive_torque": cols["drive_torque"], **brakes}.items():
        note = _gap_note(name, t, t0, t_end)
        if note:
            notes.append(note)
    brake = (np.clip(np.mean([resample(t, y, grid, interp) for t, y in brakes.values()], axis=0), 0.0, None)
             if brakes else np.zeros(n_steps))
    v0 = float(np.interp(t0, *cols["vehicle_speed"]))
    omega0 = np.array([np.interp(t0, *cols[f"wheel_speed_{w}"]) for w in WHEELS])
    r = machine.wheel.dynamic_radius
    kappa0 = (r * omega0 - v0) / max(abs(v0), KAPPA0_V_MIN)
    measured = {}
    for c in SPEED_CHANNELS:
        t, y = cols[c]
        inside = (t >= t0) & (t <= t_end + 1e-12)
        measured[c] = (t[inside], y[inside])
    return LogInputs(t0=t0, dt=dt, n_steps=n_steps, torque=torque, brake=brake, v0=v0, omega0=omega0,
                     kappa0=kappa0, measured=measured, interp=interp, brake_source=brake_source,
                     notes=tuple(notes))


# ------------------------------------------------------------------------------------------ simulation
def tire_surfaces(tire: str | os.PathLike[str] | None, machine: MachineParams, surface: str | None = None
                  ) -> tuple[np.ndarray, str, dict]:
    """(4, 4) B, C, D, E per wheel, the tyre source text, and the coefficients (front/rear, `fz_N`) for the report.
    `surface`: with a FIT.json of several fits, the one to use.

    A --tire file is evaluated at each axle's static wheel load (m g l2 / 2l front, m g l1 / 2l rear); without
    one the high-μ reference surface tcal.toolkit.tire.HIGH_MU is used on every wheel.
    """
    from tcal.toolkit.tire import HIGH_MU

    from .tire_io import machine_wheel_loads, tire_at_machine

    loads = machine_wheel_loads(machine)
    note = None
    if tire is None:
        front = rear = HIGH_MU
        source = "default: HIGH_MU (the high-μ reference surface; no --tire given)"
    else:
        at = tire_at_machine(tire, machine, surface)
        front, _, rear, _ = at.wheels
        note = at.shift_note()
        source = os.fspath(tire)
    surf = np.array([[s.B, s.C, s.D, s.E] for s in (front, front, rear, rear)], dtype=float)
    coeffs = {axle: {**{k: float(getattr(s, k)) for k in "BCDE"}, "fz_N": loads[axle]}
              for axle, s in (("front", front), ("rear", rear))}
    if note:
        coeffs["note"] = note
    return surf, source, coeffs


def record_every(n_steps: int, max_bytes: float | None = None) -> int:
    """Simulator steps per recorded sample: every step unless two scenarios' records would exceed `max_bytes`
    (default MAX_RECORD_BYTES: a 1 ms record up to about 5 min of log)."""
    from tcal.toolkit.simulate import NREC

    return max(1, int(np.ceil(2 * n_steps * NREC * 8 / (max_bytes or MAX_RECORD_BYTES))))


def simulate_log(inputs: LogInputs, machines: MachineParams | Sequence[MachineParams],
                 surfaces: np.ndarray) -> dict[str, np.ndarray]:
    """Open-loop run of every machine (S of them): channel → (S, m) simulated at the measurement times.

    Traction control off, no pile; the brake input acts as the foot-valve pressure, i.e. directly at every
    caliper (the kernel's shuttle valve max(p_foot, p_TC) with p_TC = 0). Recorded every step (coarser only for
    logs of hours, see `record_every`), then linearly interpolated onto the measurement times. Rows are run in
    chunks that keep the recorded arrays below MAX_RECORD_BYTES.
    """
    from tcal.toolkit.control import NO_TC
    from tcal.toolkit.simulate import NREC, SimConfig, SimInputs, simulate

    machines = [machines] if isinstance(machines, MachineParams) else list(machines)
    S = len(machines)
    every = record_every(inputs.n_steps)
    n_rec = inputs.n_steps // every
    chunk = max(2, int(MAX_RECORD_BYTES // max(n_rec * NREC * 8, 1)))
    cfg = SimConfig(dt=inputs.dt, record_dt=every * inputs.dt)
    pad = lambda a: np.concatenate([a, a[-1:]])[None, :]  # noqa: E731  (one spare step for rounding)
    rec_name = {"vehicle_speed": "v", **{f"wheel_speed_{w}": f"omega_{w}" for w in WHEELS}}
    initial = {"vehicle_speed": inputs.v0, **{f"wheel_speed_{w}": inputs.omega0[i] for i, w in enumerate(WHEELS)}}
    out = {c: np.empty((S, inputs.measured[c][0].size)) for c in SPEED_CHANNELS}
    for lo in range(0, S, chunk):
        rows = machines[lo:lo + chunk]
        n = len(rows)
        sim_in = SimInputs(surfaces=surfaces, v0=inputs.v0, torque=pad(inputs.torque), foot=pad(inputs.brake),
                           omega0=inputs.omega0, kappa0=inputs.kappa0)
        res = simulate(rows, NO_TC, sim_in, inputs.duration, cfg)
        t_sim = inputs.t0 + np.concatenate([[0.0], res.time])
        for c in SPEED_CHANNELS:
            rec = res[rec_name[c]]
            tm = inputs.measured[c][0]
            for s in range(n):
                out[c][lo + s] = np.interp(tm, t_sim, np.concatenate([[initial[c]], rec[s]]))
    return out


# ------------------------------------------------------------------------------------------ metrics
@dataclass(frozen=True)
class ChannelMetrics:
    """Agreement of a simulated with a measured channel (units of the channel)."""

    n: int
    rmse: float
    nrmse: float  # RMSE / (max − min of the measurement)
    fit_pct: float  # 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖)
    max_error: float  # max |y − ŷ|
    t_max_error: float  # s, log time of the worst error

    def to_dict(self) -> dict[str, float]:
        """JSON keys."""
        return {"n": self.n, "rmse": self.rmse, "nrmse": self.nrmse, "fit_pct": self.fit_pct,
                "max_error": self.max_error, "t_max_error_s": self.t_max_error}


def channel_metrics(t: np.ndarray, y: np.ndarray, y_hat: np.ndarray) -> ChannelMetrics:
    """RMSE, NRMSE (by the measurement's range), fit % (NRMSE by the deviation from the mean), max error and when.

    NRMSE / fit % are NaN for a constant measurement (range / deviation zero).
    """
    y, y_hat = np.asarray(y, dtype=float), np.asarray(y_hat, dtype=float)
    if y.size == 0:
        raise TcalError("no measured samples to compare")
    e = y - y_hat
    rmse = float(np.sqrt(np.mean(e * e)))
    span = float(y.max() - y.min())
    dev = float(np.linalg.norm(y - y.mean()))
    k = int(np.argmax(np.abs(e)))
    return ChannelMetrics(
        n=int(y.size), rmse=rmse, nrmse=rmse / span if span > 0 else float("nan"),
        fit_pct=100.0 * (1.0 - float(np.linalg.norm(e)) / dev) if dev > 0 else float("nan"),
        max_error=float(abs(e[k])), t_max_error=float(np.asarray(t)[k]))


def compare(inputs: LogInputs, predicted: dict[str, np.ndarray]) -> dict[str, ChannelMetrics]:
    """Metrics of every speed channel; `predicted` channel → (m,) at the measurement times."""
    return {c: channel_metrics(inputs.measured[c][0], inputs.measured[c][1], predicted[c]) for c in SPEED_CHANNELS}


def overall(metrics: dict[str, ChannelMetrics]) -> dict[str, Any]:
    """Summary over channels: mean and minimum fit %, the worst channel, largest NRMSE."""
    fits = {c: m.fit_pct for c, m in metrics.items() if np.isfinite(m.fit_pct)}
    worst = min(fits, key=fits.get) if fits else None  # type: ignore[arg-type]
    nr = [m.nrmse for m in metrics.values() if np.isfinite(m.nrmse)]
    return {"fit_pct_mean": float(np.mean(list(fits.values()))) if fits else float("nan"),
            "fit_pct_min": fits[worst] if worst else float("nan"), "worst_channel": worst,
            "nrmse_max": float(max(nr)) if nr else float("nan")}


def speed_residuals(inputs: LogInputs, predicted: dict[str, np.ndarray], r_d: float) -> np.ndarray:
    """(S, N) simulated − measured speeds in m/s: vehicle speed, then the four wheel speeds × r_d (fixed)."""
    return np.concatenate([(1.0 if c == "vehicle_speed" else r_d) * (predicted[c] - inputs.measured[c][1][None, :])
                           for c in SPEED_CHANNELS], axis=1)


def pile_share(inputs: LogInputs, r_d: float) -> float:
    """Share of the driving time (drive torque above 20 % of its largest value) in which the measured slip
    (r_d·mean wheel speed − v)/max(|v|, 0.5 m/s) exceeds `PILE_SLIP`: near 1 for a pile push (the wheels spin
    against a stalled machine), a few % on a drive cycle. NaN without driving."""
    tv, v = inputs.measured["vehicle_speed"]
    if tv.size == 0:
        return float("nan")
    w = np.mean([np.interp(tv, *inputs.measured[f"wheel_speed_{c}"]) for c in WHEELS], axis=0)
    slip = (r_d * w - v) / np.maximum(np.abs(v), 0.5)
    tq = np.interp(tv, inputs.grid, inputs.torque)
    peak = float(np.max(tq)) if tq.size else 0.0
    drive = tq > 0.2 * peak if peak > 0 else np.zeros(tv.size, dtype=bool)
    return float(np.mean(slip[drive] > PILE_SLIP)) if drive.any() else float("nan")


@dataclass(frozen=True)
class TorqueLag:
    """Result of `torque_lag_scan`: the lag (s) of the logged drive torque that makes the open-loop vehicle
    speed closest to the measured one, and the vehicle-speed RMS (m/s) with it and without a shift."""

    lag_s: float
    rms_best: float
    rms_zero: float
    scanned_s: float  # the length of log the scan ran on
    #: the lags (s, on top of the applied --torque-lag) the scan covers; a best lag on either end is no answer
    scan_range_s: tuple[float, float] = TORQUE_LAG_RANGE_S

    @property
    def significant(self) -> bool:
        return abs(self.lag_s) >= TORQUE_LAG_NOTE_S and self.rms_best < TORQUE_LAG_GAIN * self.rms_zero

    @property
    def at_edge(self) -> bool:
        """The best lag is an end of the scanned range: the true lag is at or beyond it, not known."""
        lo, hi = self.scan_range_s
        return self.lag_s <= lo + 1e-9 or self.lag_s >= hi - 1e-9

    def to_dict(self) -> dict[str, Any]:
        return {"lag_s": self.lag_s, "rms_vehicle_speed_at_lag_m_s": self.rms_best,
                "rms_vehicle_speed_unshifted_m_s": self.rms_zero, "scanned_s": self.scanned_s,
                "significant": self.significant, "scan_range_s": list(self.scan_range_s),
                "at_scan_edge": self.at_edge}


def _vehicle_speed_rms(inputs: LogInputs, machine: MachineParams, surfaces: np.ndarray, lags: np.ndarray,
                       n: int) -> np.ndarray:
    """Vehicle-speed RMS (m/s) of the open-loop run over the first n steps with the torque shifted by each
    lag (one simulator call, one scenario per lag, 10 ms records)."""
    from tcal.toolkit.control import NO_TC
    from tcal.toolkit.simulate import SimConfig, SimInputs, simulate

    shift = np.rint(lags / inputs.dt).astype(int)
    idx = np.clip(np.arange(n + 1)[None, :] + shift[:, None], 0, inputs.n_steps - 1)
    foot = np.broadcast_to(inputs.brake[np.minimum(np.arange(n + 1), inputs.n_steps - 1)], idx.shape)
    sim_in = SimInputs(surfaces=surfaces, v0=inputs.v0, torque=inputs.torque[idx], foot=np.ascontiguousarray(foot),
                       omega0=inputs.omega0, kappa0=inputs.kappa0)
    res = simulate([machine] * lags.size, NO_TC, sim_in, n * inputs.dt, SimConfig(dt=inputs.dt, record_dt=0.01))
    tm, vm = inputs.measured["vehicle_speed"]
    inside = tm <= inputs.t0 + n * inputs.dt
    ts = inputs.t0 + np.concatenate([[0.0], res.time])
    rec = res["v"]
    return np.array([np.sqrt(np.mean((np.interp(tm[inside], ts, np.concatenate([[inputs.v0], rec[s]]))
                                       - vm[inside]) ** 2)) for s in range(lags.size)])


def torque_lag_scan(inputs: LogInputs, machine: MachineParams, surfaces: np.ndarray) -> TorqueLag:
    """How late the drive torque seems logged: the model is driven with T(t + τ) for τ in `TORQUE_LAGS_S`
    (−0.2…0.8 s), then ±50 ms around the best by 5 ms, and τ minimising the vehicle-speed RMS is returned.
    A CAN torque signal filtered or sent late by the ECU shows here as τ > 0; the brake input is not shifted.
    Runs on the first `TORQUE_LAG_SCAN_S` of the log."""
    n = min(inputs.n_steps, int(TORQUE_LAG_SCAN_S / inputs.dt))
    coarse = np.array(TORQUE_LAGS_S)
    rms = _vehicle_speed_rms(inputs, machine, surfaces, np.concatenate([coarse, [0.0]]), n)
    zero, rms = float(rms[-1]), rms[:-1]
    best = float(coarse[int(np.argmin(rms))])
    fine = np.round(best + np.arange(-TORQUE_LAG_STEP, TORQUE_LAG_STEP + 1e-9, TORQUE_LAG_FINE), 4)
    rf = _vehicle_speed_rms(inputs, machine, surfaces, fine, n)
    i = int(np.argmin(rf))
    return TorqueLag(lag_s=float(fine[i]) + 0.0, rms_best=float(rf[i]), rms_zero=zero, scanned_s=n * inputs.dt)


# ------------------------------------------------------------------------------------------ calibration
@dataclass
class Calibration:
    """Least-squares calibration of machine parameters (dotted keys) against the speed residuals."""

    names: list[str]
    initial: np.ndarray
    values: np.ndarray
    stderr: np.ndarray  # approximate: s² (JᵀJ)⁻¹, residuals taken as independent
    machine: MachineParams
    cost_before: float  # RMS speed residual, m/s
    cost_after: float
    nfev: int
    status: int
    message: str
    metrics_before: dict[str, ChannelMetrics] = field(default_factory=dict)
    metrics_after: dict[str, ChannelMetrics] = field(default_factory=dict)
    predicted: dict[str, np.ndarray] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON keys."""
        params = {}
        for i, k in enumerate(self.names):
            se = float(self.stderr[i])
            params[k] = {"initial": float(self.initial[i]), "value": float(self.values[i]), "stderr": se,
                         "rel_stderr": se / abs(self.values[i]) if self.values[i] != 0 else float("nan")}
        return {
            "params": params,
            "fit_pct_before": {c: m.fit_pct for c, m in self.metrics_before.items()},
            "fit_pct_after": {c: m.fit_pct for c, m in self.metrics_after.items()},
            "channels": {c: m.to_dict() for c, m in self.metrics_after.items()},
            "overall": overall(self.metrics_after),
            "rms_speed_residual_before_m_s": self.cost_before, "rms_speed_residual_after_m_s": self.cost_after,
            "nfev": self.nfev, "status": self.status, "message": self.message,
            "stderr_method": "s²(JᵀJ)⁻¹ at the optimum, central-difference Jacobian; residuals taken as "
                             "independent, so optimistic for autocorrelated model error",
        }


def fit_keys(names: Sequence[str]) -> list[str]:
    """Dotted keys of the parameters to fit; unknown or non-fittable names are TcalErrors."""
    keys: list[str] = []
    for name in names:
        name = name.strip()
        if not name:
            continue
        section, key = resolve_key(name)
        dotted = f"{section}.{key}"
        if dotted not in FITTABLE:
            short = ", ".join(k.split(".", 1)[1] for k in FITTABLE)
            raise TcalError(f"--fit-params: {name!r} does not act on the open-loop drive model (fittable: {short})")
        if dotted in keys:
            raise TcalError(f"--fit-params: {name!r} given twice")
        keys.append(dotted)
    if not keys:
        raise TcalError("--fit-params: no parameter named")
    return keys


def calibrate(inputs: LogInputs, machine: MachineParams, surfaces: np.ndarray, names: Sequence[str], *,
              rel_step: float = 1.0e-3, max_nfev: int = 50,
              callback: Callable[[int], None] | None = None) -> Calibration:
    """Fit machine parameters `names` to the log by least squares on the speed residuals (scipy least_squares).

    Parameters are scaled by their starting values (a zero start is scaled by 1). The Jacobian is by forward
    differences (relative step `rel_step`) during the iterations — the p perturbed machines simulated as one
    simulator call — and by central differences (2p machines, one call) at the optimum for the standard errors.
    `callback(n_calls)` is called after each simulator call (for a progress bar).
    """
    from scipy.optimize import least_squares

    keys = fit_keys(names)
    p0 = np.array([machine.get(k) for k in keys])
    scale = np.where(p0 != 0, np.abs(p0), 1.0)
    r_d = machine.wheel.dynamic_radius
    lower = np.array([0.0 if k in _NONNEG else 1e-3 * abs(v) for k, v in zip(keys, p0, strict=True)])
    calls = [0]

    def run(xs: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        P = [machine.with_values(dict(zip(keys, row.tolist(), strict=True))) for row in xs * scale]
        calls[0] += 1
        if callback:
            callback(calls[0])
        pred = simulate_log(inputs, P, surfaces)
        return speed_residuals(inputs, pred, r_d), pred

    last: dict[bytes, tuple[np.ndarray, dict[str, np.ndarray]]] = {}

    def fun_pred(x: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        key = x.tobytes()
        if key not in last:
            last.clear()
            r, pred = run(x[None, :])
            last[key] = (r[0], {c: v[0] for c, v in pred.items()})
        return last[key]

    def fun(x: np.ndarray) -> np.ndarray:
        return fun_pred(x)[0]

    def jac(x: np.ndarray, central: bool = False) -> np.ndarray:
        """Forward differences (p machines in one batch; the base run is cached) or central (2p machines)."""
        h = rel_step * np.maximum(np.abs(x), 1.0)
        p = x.size
        up = x[None, :] + np.diag(h)
        if not central:
            return ((run(up)[0] - fun(x)[None, :]) / h[:, None]).T
        down = x[None, :] - np.diag(h)
        down = np.maximum(down, np.where(lower > 0, lower / scale, -np.inf)[None, :])
        r = run(np.concatenate([up, down]))[0]
        step = up[np.arange(p), np.arange(p)] - down[np.arange(p), np.arange(p)]
        return ((r[:p] - r[p:]) / step[:, None]).T

    x0 = p0 / scale
    r0, pred_before = fun_pred(x0)
    lb = lower / scale
    sol = least_squares(fun, x0, jac=jac, bounds=(lb, np.full(x0.size, np.inf)), method="trf", x_scale=1.0,
                        max_nfev=max_nfev)
    r1, pred_after = fun_pred(sol.x)
    J = jac(sol.x, central=True)
    dof = max(r1.size - x0.size, 1)
    s2 = float(r1 @ r1) / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None)) * scale
    values = sol.x * scale
    fitted = machine.with_values(dict(zip(keys, values.tolist(), strict=True)))
    return Calibration(
        names=keys, initial=p0, values=values, stderr=stderr, machine=fitted,
        cost_before=float(np.sqrt(np.mean(r0 * r0))), cost_after=float(np.sqrt(np.mean(r1 * r1))),
        nfev=int(sol.nfev), status=int(sol.status), message=str(sol.message),
        metrics_before=compare(inputs, pred_before), metrics_after=compare(inputs, pred_after),
        predicted=pred_after)


# ------------------------------------------------------------------------------------------ the command
@dataclass
class ValidationResult:
    """Outcome of `validate_log`; `to_dict` is the JSON of `tcal validate`."""

    log: str
    machine_source: str
    tire_source: str
    surface: dict[str, dict[str, float]]
    inputs: LogInputs
    predicted: dict[str, np.ndarray]
    metrics: dict[str, ChannelMetrics]
    calibration: Calibration | None = None
    written: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    machine_warnings: list[str] = field(default_factory=list)  # `params.plausibility` of the machine
    torque_lag: TorqueLag | None = None  # `torque_lag_scan` (None: not run, e.g. a pile push)
    torque_lag_applied: float = 0.0  # --torque-lag

    @property
    def warnings(self) -> list[str]:
        """What makes the numbers unfit to read as a validation: a channel the model follows worse than the
        measured channel's own mean (fit % < 0), typically a pile push or a loading cycle; and a machine file
        unlike a wheel loader (`params.plausibility`)."""
        metrics = self.calibration.metrics_after if self.calibration is not None else self.metrics
        worse = [c for c, m in metrics.items() if m.fit_pct == m.fit_pct and m.fit_pct < 0.0]
        out = list(self.machine_warnings)
        lag = self.torque_lag
        if (lag is not None and lag.at_edge and abs(lag.lag_s) >= TORQUE_LAG_NOTE_S
                and lag.rms_best < TORQUE_LAG_EDGE_GAIN * lag.rms_zero):
            lo, hi = (self.torque_lag_applied + x + 0.0 for x in lag.scan_range_s)
            late = lag.lag_s > 0
            out.append(f"the speeds fit best with drive_torque shifted {1e3 * lag.lag_s:+.0f} ms, the end of the scan "
                       f"(total lags {lo:.3f}…{hi:.3f} s scanned; vehicle-speed RMS {lag.rms_zero:.4g} → "
                       f"{lag.rms_best:.4g} m/s): the torque lag is beyond the scanned range, "
                       f"{'above' if late else 'below'} {hi if late else lo:.3f} s (or the speeds differ for "
                       f"another reason); rerun with --torque-lag {hi if late else lo:.3f} to scan further")
        elif lag is not None and lag.significant:
            total = self.torque_lag_applied + lag.lag_s + 0.0
            out.append(f"the speeds fit best with drive_torque shifted {1e3 * lag.lag_s:+.0f} ms (vehicle-speed RMS "
                       f"{lag.rms_zero:.4g} → {lag.rms_best:.4g} m/s): the torque channel seems logged "
                       f"{'late' if lag.lag_s > 0 else 'early'} (a filtered or delayed CAN signal?); "
                       f"rerun with --torque-lag {total:.3f} if that is the cause, before --fit-params")
        if not worse:
            return out
        return out + [
            f"fit % below 0 on {', '.join(worse)}: the simulated speeds are further from the measured ones than "
            "their mean — validate drives the model without a pile, so a pile push or a loading cycle cannot "
            "be validated this way (replay it with tcal replay); on a drive cycle check the machine file, the "
            "tyre and the torque channel's sign and scale"]

    def to_dict(self) -> dict[str, Any]:
        """JSON: per-channel metrics, overall, tyre source, fitted parameters (or null), warnings."""
        i = self.inputs
        return {
            "log": self.log, "machine": self.machine_source, "tire_source": self.tire_source,
            "surface": self.surface,
            "t0_s": i.t0, "duration_s": i.duration, "dt_s": i.dt, "interpolation": i.interp,
            "inputs": {"torque": "drive_torque", "brake": i.brake_source, "torque_lag_s": self.torque_lag_applied},
            "torque_lag_scan": None if self.torque_lag is None else self.torque_lag.to_dict(),
            "initial_state": {"vehicle_speed": i.v0, "wheel_speeds": i.omega0.tolist(), "kappa": i.kappa0.tolist()},
            "channels": {c: dict(m.to_dict(), unit=UNITS[c]) for c, m in self.metrics.items()},
            "overall": overall(self.metrics),
            "fit": None if self.calibration is None else self.calibration.to_dict(),
            "written": list(self.written), "notes": list(i.notes) + list(self.notes), "warnings": self.warnings,
        }

    def plot(self, path: str | os.PathLike[str]) -> None:
        """Measured vs simulated (and calibrated) speeds with the inputs below (fig. 9 style) to a PNG."""
        from .validate_plot import plot_validation

        plot_validation(path, self)


def validate_log(log_path: str | os.PathLike[str], *, machine: str | os.PathLike[str] | None = None,
                 tire: str | os.PathLike[str] | None = None, dbc: str | os.PathLike[str] | None = None,
                 mapping: str | os.PathLike[str] | None = None, fit_params: Sequence[str] | None = None,
                 output: str | os.PathLike[str] | None = None, plot_path: str | os.PathLike[str] | None = None,
                 interp: str = "linear", callback: Callable[[int], None] | None = None,
                 surface: str | None = None, torque_lag: float = 0.0) -> ValidationResult:
    """`tcal validate`: decode the log, run the model open loop on its inputs, compare; optionally calibrate.

    `machine`, `dbc`, `mapping`: None → the reference file next to the log, else the built-in one.
    `surface`: with a `tire` FIT.json of several fits, the one to use.
    `output` (needs `fit_params`) receives the calibrated machine TOML; `plot_path` the fig. 9 style plot.
    """
    from tcal.toolkit.atomic import write_text_atomic
    from tcal.toolkit.io.load import load_log
    from tcal.toolkit.io.reference import builtin_file, reference_file
    from tcal.toolkit.outputs import check_outputs
    from tcal.toolkit.params import load_machine, machine_to_toml, plausibility

    if output is not None and not fit_params:
        raise TcalError("-o writes the calibrated machine: give --fit-params too")
    keys = fit_keys(fit_params) if fit_params else None  # check before the (slow) decode and run
    check_outputs([(output, (), "machine file"), (plot_path, (), "plot")], inputs=[log_path, machine, tire])
    machine_file = reference_file("machine", log_path, machine)
    machine_source = (os.fspath(machine) if machine is not None else "reference (built-in)"
                      if machine_file == builtin_file("machine") else f"{machine_file} (next to the log)")
    machine = load_machine(machine_file)
    if surface is not None and tire is None:
        raise TcalError("--surface picks one fit of a --tire FIT.json, but no --tire was given")
    surfaces, tire_source, coeffs = tire_surfaces(tire, machine, surface)
    signals = load_log(log_path, dbc, mapping).signals
    inputs = prepare_log(signals, machine, interp=interp, source=os.fspath(log_path), torque_lag=torque_lag)
    pred = simulate_log(inputs, machine, surfaces)
    predicted = {c: v[0] for c, v in pred.items()}
    result = ValidationResult(log=os.fspath(log_path), machine_source=machine_source, tire_source=tire_source,
                              surface=coeffs, inputs=inputs, predicted=predicted, metrics=compare(inputs, predicted),
                              machine_warnings=plausibility(machine), torque_lag_applied=float(torque_lag))
    share = pile_share(inputs, machine.wheel.dynamic_radius)
    if not share > PILE_SHARE:  # a pile push runs away open loop whatever the lag
        result.torque_lag = torque_lag_scan(inputs, machine, surfaces)
    if "note" in coeffs:
        result.notes.append(coeffs.pop("note"))
    if keys:
        worse = [c for c, m in result.metrics.items() if m.fit_pct == m.fit_pct and m.fit_pct < 0.0]
        if worse and share > PILE_SHARE:  # after the (cheap) open-loop run, before the (slow) calibration
            raise TcalError(f"--fit-params needs a log the model can follow: fit % is below 0 on {', '.join(worse)} "
                            f"before calibration and the wheels slip more than {PILE_SLIP:g} on {100 * share:.0f} % "
                            "of the driving time (a pile push or a loading cycle? validate has no pile); calibrating "
                            "on it would fit the pile force into the machine parameters — use a drive cycle",
                            path=log_path)
        # A drive cycle the starting machine cannot follow (a mass 2× off) is what calibration is for; the
        # result is judged instead: still below 0 after it, the cause is not in these parameters.
        result.calibration = calibrate(inputs, machine, surfaces, keys, callback=callback)
        still = [c for c, m in result.calibration.metrics_after.items() if m.fit_pct == m.fit_pct
                 and m.fit_pct < 0.0]
        if still:
            raise TcalError(f"--fit-params {','.join(fit_params or [])}: the calibrated model still cannot follow "
                            f"the log (fit % below 0 on {', '.join(still)}); check the machine file, the tyre and "
                            "the torque channel's sign and scale — nothing written", path=log_path)
        result.machine_warnings += [f"after --fit-params: {w}" for w in plausibility(result.calibration.machine)
                                    if w not in result.machine_warnings]
        if output is not None:
            header = (f"# calibrated by tcal validate against {os.fspath(log_path)}: "
                      + ", ".join(f"{k} = {v:.6g}" for k, v in zip(keys, result.calibration.values, strict=True))
                      + "\n")
            write_text_atomic(output, header + machine_to_toml(result.calibration.machine))
            result.written.append(os.fspath(output))
    if plot_path is not None:
        result.plot(plot_path)
        result.written.append(os.fspath(plot_path))
    return result
