"""Field calibration of the pushing-force map on a load-cell run (`push_force_ref`).

Model: a ridge regression on physically motivated features, shrunk towards the nominal linkage
statics. The statics (`linkage.static_coefficients`) give F_p = c_l·F_l + c_t·F_t + c_mb·m_b + c_mk·m_k;
the features are those four terms (prior weight 1 each, so the prior *is* the physics model), the
lift/tilt terms times (θ − θ̄) for both angles (first-order geometry errors), a constant, and the
cylinder-friction terms c·tanh(v/ε) and c·v on each cylinder's rod speed (prior 0). The penalty
λ·n·Σ s_j²(w_j − w_j⁰)² (s_j = RMS of feature j) is chosen by blocked cross-validation inside the
training part; the last `holdout` fraction of the run (in time) is the validation set.

Also fitted: the first-order time constant τ_m of the sensor chain (`estimate_sensor_lag`), the Kalman noise
levels (`kalman.estimate_noise`) with the measurement noise scaled per sample by the pressure sensors' gain into
the estimate (`pressure_noise_gain`, relative to its calibration mean `noise_gain_ref`), and the range of angles
and cylinder forces seen in calibration.
The machine identity (`machine_identity`) is a hash of the machine name and the implement geometry.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from tcal.toolkit.control import FeedbackParams
from tcal.toolkit.errors import TcalError, existing_file, read_json
from tcal.toolkit.filters import zero_phase_lowpass
from tcal.toolkit.implement import cylinder_forces, cylinder_lengths, first_order_lag
from tcal.toolkit.implement_params import ImplementParams
from tcal.toolkit.params import G, MachineParams

from . import linkage
from .kalman import ForceFilterParams, PushForceFilter, estimate_noise

FORMAT = "tcal.force_calibration/1"
PRESSURES = ("boom_head_pressure", "boom_rod_pressure", "bucket_head_pressure", "bucket_rod_pressure")
ANGLES = ("boom_angle", "bucket_angle")
REQUIRED = PRESSURES + ANGLES
FRICTION_EPS = 0.01  # m/s, ε of the tanh friction feature
RATE_WINDOW_S = 0.15  # s, causal difference window for cylinder speeds
FIT_CUTOFF_HZ = 3.0  # Hz, low-pass of regressors and reference for the fit only
FEATURES = ("lift", "tilt", "boom_weight", "bucket_weight", "lift_dboom", "lift_dbucket", "tilt_dboom",
            "tilt_dbucket", "bias", "lift_coulomb", "tilt_coulomb", "lift_viscous", "tilt_viscous")
PRIOR = np.array([1.0, 1.0, 1.0, 1.0] + [0.0] * 9)


def machine_identity(name: str, implement: ImplementParams) -> str:
    """Stable 16-hex-digit id of a machine: SHA-256 of its name and every implement value."""
    text = name + "|" + "|".join(f"{f.name}={float(getattr(implement, f.name))!r}" for f in fields(implement))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def causal_rate(time: np.ndarray, x: np.ndarray, window_s: float = RATE_WINDOW_S) -> np.ndarray:
    """Backward difference (x_k − x_j)/(t_k − t_j), t_j the latest sample ≤ t_k − window_s (causal)."""
    t = np.asarray(time, dtype=float)
    x = np.asarray(x, dtype=float)
    j = np.searchsorted(t, t - window_s, side="right") - 1
    valid = j >= 0
    out = np.zeros_like(x)
    out[valid] = (x[valid] - x[j[valid]]) / (t[valid] - t[j[valid]])
    first = int(np.argmax(valid)) if valid.any() else len(x)
    out[:first] = out[first] if first < len(x) else 0.0
    return out


def features(p: ImplementParams, time: np.ndarray, sig: dict[str, np.ndarray], center: tuple[float, float]
             ) -> np.ndarray:
    """Design matrix (n × len(FEATURES)) in N from pressures (Pa) and angles (rad)."""
    tb, tk = sig["boom_angle"], sig["bucket_angle"]
    fl, ft = cylinder_forces(p, *(sig[c] for c in PRESSURES))
    k = linkage.static_coefficients(p, tb, tk)
    ll, lt = cylinder_lengths(p, tb, tk)
    vl, vt = causal_rate(time, ll), causal_rate(time, lt)
    lift, tilt = k.c_lift * fl, k.c_tilt * ft
    db, dk = tb - center[0], tk - center[1]
    kn = 1000.0  # features in N-sized units
    cols = [lift, tilt, k.c_boom_mass * p.boom_mass, k.c_bucket_mass * p.bucket_mass,
            lift * db, lift * dk, tilt * db, tilt * dk, np.full_like(lift, kn),
            k.c_lift * kn * np.tanh(vl / FRICTION_EPS), k.c_tilt * kn * np.tanh(vt / FRICTION_EPS),
            k.c_lift * kn * vl / 0.05, k.c_tilt * kn * vt / 0.05]
    return np.column_stack(cols)


def pressure_noise_gain(p: ImplementParams, time: np.ndarray, sig: dict[str, np.ndarray],
                        center: tuple[float, float], weights: np.ndarray) -> np.ndarray:
    """Σ_j (∂F̂_p/∂p_j)² over the four pressure sensors (N²/Pa²) at each sample.

    The map is linear in the pressures (the cylinder forces enter linearly, times functions of the angles;
    the friction terms depend on the angles only), so one unit step per sensor gives the exact derivative.
    Times the pressure sensors' noise variance it is the static estimate's white-noise variance R_k: with
    the implement's moment arms changing with posture, R_k is not constant (±50 % in σ over a push).
    """
    base = features(p, time, sig, center) @ weights
    g2 = np.zeros_like(base)
    for c in PRESSURES:
        bumped = dict(sig)
        bumped[c] = np.asarray(sig[c], dtype=float) + 1.0e5
        g2 += ((features(p, time, bumped, center) @ weights - base) / 1.0e5) ** 2
    return g2


def ridge_to_prior(X: np.ndarray, y: np.ndarray, lam: float, prior: np.ndarray = PRIOR) -> np.ndarray:
    """argmin ‖y − Xw‖² + λ·n·Σ s_j²(w_j − w⁰_j)², s_j = RMS of column j."""
    n = len(y)
    s2 = np.mean(X**2, axis=0) + 1e-12
    A = X.T @ X + lam * n * np.diag(s2)
    b = X.T @ y + lam * n * s2 * prior
    return np.linalg.solve(A, b)


def choose_lambda(X: np.ndarray, y: np.ndarray, folds: int = 5, grid: np.ndarray | None = None) -> float:
    """λ of `ridge_to_prior` with the smallest blocked (contiguous-in-time) cross-validation error."""
    grid = np.logspace(-7, 1, 17) if grid is None else grid
    idx = np.array_split(np.arange(len(y)), folds)
    best, best_err = float(grid[-1]), np.inf
    for lam in grid:
        err = 0.0
        for f in idx:
            train = np.ones(len(y), bool)
            train[f] = False
            w = ridge_to_prior(X[train], y[train], lam)
            err += float(np.sum((X[f] @ w - y[f]) ** 2))
        if err < best_err:
            best, best_err = float(lam), err
    return best


def estimate_lag(time: np.ndarray, est: np.ndarray, ref: np.ndarray, max_lag_s: float = 0.2) -> float:
    """Delay τ (s) of `est` behind `ref`: minimises ‖est(t) − ref(t − τ)‖, parabola-refined."""
    t = np.asarray(time, dtype=float)
    dt = float(np.median(np.diff(t)))
    lags = np.arange(-1, int(max_lag_s / dt) + 1) * dt  # one negative step so a lag near 0 can be refined
    err = np.array([np.mean((est - np.interp(t - lag, t, ref)) ** 2) for lag in lags])
    i = int(np.argmin(err))
    lag = float(lags[i])
    if 0 < i < len(lags) - 1:
        a, b, c = err[i - 1], err[i], err[i + 1]
        den = a - 2 * b + c
        lag += 0.5 * (a - c) / den * dt if den > 0 else 0.0
    return float(max(0.0, lag))


def estimate_sensor_lag(time: np.ndarray, est: np.ndarray, ref: np.ndarray, max_lag_s: float = 0.2) -> float:
    """Time constant τ (s) of a first-order lag τ·ẏ + y = ref that best explains `est` (least squares).

    The pressure and angle sensors are first-order lags and the map is linear in the pressures, so the
    static estimate is ≈ a first-order lag of the true force; the filter models exactly that.
    """
    from scipy.optimize import minimize_scalar

    t = np.asarray(time, dtype=float)
    ok = np.isfinite(est) & np.isfinite(ref)
    t, est, ref = t[ok], np.asarray(est, float)[ok], np.asarray(ref, float)[ok]
    skip = min(len(t) // 10, 50)

    def mse(tau: float) -> float:
        return float(np.mean((est - first_order_lag(t, ref, tau))[skip:] ** 2))

    res = minimize_scalar(mse, bounds=(0.0, max_lag_s), method="bounded", options={"xatol": 1e-4})
    tau = float(res.x)
    return tau if mse(tau) < mse(0.0) else 0.0


@dataclass
class ForceCalibration:
    """Result of `calibrate_force`; JSON round-trips through `to_dict` / `calibration_from_dict`."""

    machine_name: str
    machine_id: str
    implement: ImplementParams
    weights: np.ndarray
    lam: float
    center: tuple[float, float]  # rad, (θ̄_b, θ̄_k) of the calibration run
    filter: ForceFilterParams
    ranges: dict[str, tuple[float, float]]  # calibrated range: angles (rad), cylinder forces (N), push_force (N)
    validation: dict[str, float]  # held out: rmse_N (static map), rmse_filtered_N, rmse_physics_N; peak_N, …
    feature_names: tuple[str, ...] = FEATURES
    noise_gain_ref: float = 0.0  # N²/Pa², mean Σ(∂F̂_p/∂p_j)² of the calibration run's training part (0: none)
    extra: dict[str, Any] = field(default_factory=dict)

    def predict(self, time: np.ndarray, sig: dict[str, np.ndarray]) -> np.ndarray:
        """Static (unfiltered) F_p estimate (N)."""
        return features(self.implement, time, sig, self.center) @ self.weights

    def meas_scale(self, time: np.ndarray, sig: dict[str, np.ndarray]) -> np.ndarray | None:
        """R_k / R of the filter: the pressure noise's gain into F̂_p at each posture, relative to calibration."""
        if self.noise_gain_ref <= 0:
            return None  # a calibration written before the posture-dependent noise model: constant R
        g2 = pressure_noise_gain(self.implement, time, sig, self.center, self.weights) / self.noise_gain_ref
        return np.maximum(g2, 1e-3)  # a posture where the map hardly sees the pressures keeps a finite R

    def to_dict(self) -> dict[str, Any]:
        """The CAL.json content (`calibration_from_dict` reads it back)."""
        return {
            "format": FORMAT, "machine_name": self.machine_name, "machine_id": self.machine_id,
            "implement": asdict(self.implement), "features": list(self.feature_names),
            "weights": [float(w) for w in self.weights], "lambda": self.lam, "center": list(self.center),
            "filter": self.filter.to_dict(), "ranges": {k: list(v) for k, v in self.ranges.items()},
            "validation": self.validation, "noise_gain_ref": self.noise_gain_ref, **self.extra,
        }


#: the top-level keys of CAL.json (`ForceCalibration.to_dict`)
CAL_KEYS = ("format", "machine_name", "machine_id", "implement", "features", "weights", "lambda", "center",
            "filter", "ranges", "validation", "noise_gain_ref")


def calibration_from_dict(d: dict[str, Any], source: str = "<calibration>") -> ForceCalibration:
    """Rebuild a ForceCalibration; a wrong format, a missing or unknown top-level key is a TcalError naming the
    file."""
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise TcalError(f"not a force calibration (expected format {FORMAT!r})", path=source)
    unknown = [k for k in d if k not in CAL_KEYS]
    if unknown:  # as machine and controller files: a misspelt or foreign key is an error, not ignored
        raise TcalError(f"unknown key {unknown[0]!r} (known: {', '.join(CAL_KEYS)})", path=source)
    try:
        feats = tuple(d["features"])
        if feats != FEATURES:
            raise TcalError(f"feature set {feats} is not the one this tcal uses", path=source)
        impl = ImplementParams(**{k: float(v) for k, v in d["implement"].items()})
        try:
            impl.validate()
        except TcalError as exc:
            raise TcalError(str(exc), path=source) from None
        return ForceCalibration(
            machine_name=str(d["machine_name"]), machine_id=str(d["machine_id"]), implement=impl,
            weights=np.asarray(d["weights"], dtype=float), lam=float(d["lambda"]),
            center=(float(d["center"][0]), float(d["center"][1])),
            filter=ForceFilterParams.from_dict(d["filter"]),
            ranges={k: (float(v[0]), float(v[1])) for k, v in d["ranges"].items()},
            validation=dict(d["validation"]), noise_gain_ref=float(d.get("noise_gain_ref", 0.0)))
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise TcalError(f"malformed force calibration ({type(exc).__name__}: {exc})", path=source) from None


def check_calibration(cal: ForceCalibration, source: str) -> ForceCalibration:
    """TcalError naming the key unless every number is finite and physical: len(weights) = len(features),
    λ ≥ 0, ranges low ≤ high, filter variances and time constants ≥ 0 (R > 0), 0 ≤ step α < 1."""
    def bad(key: str, why: str) -> TcalError:
        return TcalError(f"{key} {why}", path=source)

    w = cal.weights
    if w.ndim != 1 or w.size != len(cal.feature_names):
        raise bad("weights", f"must hold {len(cal.feature_names)} numbers, got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise bad("weights", "must be finite")
    for key, v in (("lambda", cal.lam), ("noise_gain_ref", cal.noise_gain_ref)):
        if not (math.isfinite(v) and v >= 0):
            raise bad(key, f"must be finite and >= 0, got {v}")
    if not all(math.isfinite(c) for c in cal.center):
        raise bad("center", f"must be finite, got {list(cal.center)}")
    for k, (lo, hi) in cal.ranges.items():
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise bad(f"ranges.{k}", f"must be finite with low <= high, got [{lo}, {hi}]")
    f = cal.filter
    for key in ("meas_var", "accel_psd", "bias_var", "bias_tau", "meas_lag", "step_threshold"):
        v = float(getattr(f, key))
        if not (math.isfinite(v) and v >= 0):
            raise bad(f"filter.{key}", f"must be finite and >= 0, got {v}")
    if not f.meas_var > 0:
        raise bad("filter.meas_var", f"must be > 0, got {f.meas_var}")
    if not 0 <= f.step_alpha < 1:
        raise bad("filter.step_alpha", f"must be in [0, 1), got {f.step_alpha}")
    return cal


def load_calibration_for(path: str | os.PathLike[str], machine_name: str, implement: ImplementParams, *,
                         named: bool = True) -> ForceCalibration:
    """`load_calibration`, refusing a calibration made for another machine (name + implement geometry).

    `named` False: the user gave no --cal and `path` is a default (the reference calibration next to the log or
    built in); a mismatch then says that this machine has no calibration yet and how to make one."""
    cal = load_calibration(path)
    mid = machine_identity(machine_name, implement)
    if cal.machine_id != mid and not named:
        raise TcalError(f"no force calibration for machine {machine_name!r}: no --cal was given, and the default "
                        f"({path}) is the calibration of machine {cal.machine_name!r}; calibrate this machine from a "
                        "load-cell run (tcal calibrate-force RUN.blf --machine M.toml -o CAL.json) and pass --cal "
                        "CAL.json")
    if cal.machine_id != mid:
        raise TcalError(f"calibrated for machine {cal.machine_name!r} (id {cal.machine_id}), but this machine is "
                        f"{machine_name!r} (id {mid}){_identity_diff(cal, machine_name, implement)}; recalibrate or "
                        "pass the right --machine", path=path)
    return cal


def _identity_diff(cal: ForceCalibration, machine_name: str, implement: ImplementParams) -> str:
    """What makes the ids differ: the name and each [implement] value (calibration's → this machine's)."""
    parts = [] if cal.machine_name == machine_name else ["the name"]
    mine, theirs = asdict(implement), asdict(cal.implement)
    parts += [f"[implement] {k} {theirs[k]:g} → {mine[k]:g}" for k in mine if theirs.get(k) != mine[k]]
    if not parts:
        return " (the CAL.json's machine_id does not match its own name and [implement]: edited by hand?)"
    shown = ", ".join(parts[:4]) + (f" and {len(parts) - 4} more" if len(parts) > 4 else "")
    return f": they differ in {shown}"


def feedback_from_calibration(filt: ForceFilterParams, machine: MachineParams,
                              base: FeedbackParams | None = None) -> FeedbackParams:
    """The pressure-based part of the ES's feedback model (`FeedbackParams` noise, lag, bias, bias_tau) from a
    force calibration's filter noise model: white noise √R, sensor lag τ_m, bias σ_b with correlation time τ_b,
    the forces relative to the machine's weight m g. Every other field comes from `base` (default: the defaults;
    `held_weight` "auto" then follows the calibration's noise)."""
    w = machine.chassis.mass * G
    return replace(base or FeedbackParams(), noise=float(np.sqrt(max(filt.meas_var, 0.0))) / w,
                   lag=float(max(filt.meas_lag, 0.0)), bias=float(np.sqrt(max(filt.bias_var, 0.0))) / w,
                   bias_tau=float(filt.bias_tau) if filt.bias_tau > 0 else 0.5)


def load_feedback(path: str | os.PathLike[str], machine: MachineParams,
                  base: FeedbackParams | None = None) -> FeedbackParams:
    """`feedback_from_calibration` of the calibration file at `path`, which must be `machine`'s."""
    return feedback_from_calibration(load_calibration_for(path, machine.name, machine.implement).filter, machine,
                                     base)


def load_calibration(path: str | os.PathLike[str]) -> ForceCalibration:
    """Read CAL.json written by `tcal calibrate-force`."""
    p = existing_file(path, missing="calibration file not found")
    d = read_json(p)
    return check_calibration(calibration_from_dict(d, source=str(p)), str(p))


def _range(x: np.ndarray, margin: float) -> tuple[float, float]:
    lo, hi = np.nanpercentile(x, [0.5, 99.5])
    pad = margin * (hi - lo)
    return float(lo - pad), float(hi + pad)


def fit_force_map(time: np.ndarray, sig: dict[str, np.ndarray], ref: np.ndarray, implement: ImplementParams, *,
                  machine_name: str = "reference", holdout: float = 0.25) -> ForceCalibration:
    """Fit the force map, lag and filter noise on arrays (see module docstring). All inputs SI."""
    t = np.asarray(time, dtype=float)
    n = len(t)
    n_val = int(round(holdout * n))
    n_train = n - n_val
    if n_train < 200 or n_val < 50:
        raise TcalError(f"calibration run too short: {n} samples (need >= 400 with a load-cell reference)")
    tr = slice(0, n_train)
    center = (float(np.mean(sig["boom_angle"][tr])), float(np.mean(sig["bucket_angle"][tr])))
    X = features(implement, t, sig, center)
    phys = X @ PRIOR
    # fit on zero-phase low-passed copies: the map is linear in the pressures, so smoothing both sides
    # removes the sensor noise from the regressors (no errors-in-variables bias) without biasing the fit
    fs = 1.0 / float(np.median(np.diff(t)))
    Xs = features(implement, t, {k: zero_phase_lowpass(v, fs, FIT_CUTOFF_HZ) for k, v in sig.items()}, center)

    def fit(lag: float, lam: float | None) -> tuple[np.ndarray, np.ndarray, float]:
        y = first_order_lag(t, ref, lag)  # the reference as the (first-order lag) sensors see it
        ys = zero_phase_lowpass(y, fs, FIT_CUTOFF_HZ)
        lam = choose_lambda(Xs[tr], ys[tr]) if lam is None else lam
        return y, ridge_to_prior(Xs[tr], ys[tr], lam), lam

    # the lag from the uncalibrated statics is confounded by their geometry error (which scales with the
    # force): estimate it again on the calibrated map and refit with the same λ
    _, w, lam = fit(estimate_sensor_lag(t[tr], phys[tr], ref[tr]), None)
    lag = estimate_sensor_lag(t[tr], (X @ w)[tr], ref[tr])
    y, w, lam = fit(lag, lam)
    est = X @ w
    val = slice(n_train, n)
    rmse = float(np.sqrt(np.mean((est[val] - ref[val]) ** 2)))
    rmse_phys = float(np.sqrt(np.mean((phys[val] - ref[val]) ** 2)))
    peak = float(np.max(np.abs(ref)))
    g2 = pressure_noise_gain(implement, t, sig, center, w)
    g2_ref = float(np.mean(g2[tr]))
    scale = np.maximum(g2 / g2_ref, 1e-3) if g2_ref > 0 else np.ones_like(g2)
    filt = estimate_noise(t, est, y, meas_lag=lag, validation=val, meas_scale=scale)
    filtered = PushForceFilter(filt).run(t[val], est[val], meas_scale=scale[val]).mean
    rmse_filt = float(np.sqrt(np.mean((filtered - ref[val]) ** 2)))
    fl, ft = cylinder_forces(implement, *(sig[c] for c in PRESSURES))
    ranges = {"boom_angle": _range(sig["boom_angle"], 0.05), "bucket_angle": _range(sig["bucket_angle"], 0.05),
              "lift_force": _range(fl, 0.10), "tilt_force": _range(ft, 0.10), "push_force": _range(ref, 0.10)}
    return ForceCalibration(
        machine_name=machine_name, machine_id=machine_identity(machine_name, implement), implement=implement,
        weights=w, lam=lam, center=center, filter=filt, ranges=ranges, noise_gain_ref=max(g2_ref, 0.0),
        validation={"rmse_N": rmse, "rmse_filtered_N": rmse_filt, "rmse_physics_N": rmse_phys, "peak_N": peak,
                    "rel_rmse": rmse / peak if peak > 0 else float("nan"), "n_train": n_train, "n_val": n_val,
                    "lag_s": lag})
