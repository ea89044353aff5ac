"""Push-force pipeline: signals table → static estimate (calibrated map) → Kalman filter / RTS smoother.

Library entry points (used by `tcal calibrate-force` / `tcal estimate-force` and by replay):

* `calibrate_force(signals, implement, machine_name=...) -> ForceCalibration`
* `estimate_force(signals, cal, smooth=False) -> ForceEstimate`
* `run_calibrate_force(...)`, `run_estimate_force(...)`: the file-level versions the CLI calls.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from tcal.toolkit.errors import TcalError
from tcal.toolkit.filters import hold_last
from tcal.toolkit.implement import cylinder_forces
from tcal.toolkit.implement_params import ImplementParams

from .force_cal import (
    PRESSURES,
    REQUIRED,
    ForceCalibration,
    feedback_from_calibration,
    fit_force_map,
    load_calibration_for,
)
from .kalman import PushForceFilter

if TYPE_CHECKING:
    import pandas as pd

    from tcal.toolkit.params import MachineParams

OUT_OF_RANGE_WARN = 0.05  # warn when more than this fraction of samples leaves the calibrated range
#: a push force beyond this many times the machine's weight m g is impossible: no tyre's friction is that high
#: (μ_max ≈ 1 on dry rock; 1.5 leaves room for a heavy payload on a light chassis)
MAX_PUSH_WEIGHTS = 1.5
#: a push force further outside the calibration run's push_force range than this many range widths
PUSH_RANGE_WIDTHS = 1.0
#: the boom and bucket cylinders hold the implement's weight: pressures that never exceed this are in another unit
MIN_PRESSURE_PEAK_PA = 5e4


@dataclass
class ForceEstimate:
    """Estimated push force F_p (N) on the log's time base (s), with its 1σ (N)."""

    time: np.ndarray
    push_force: np.ndarray
    push_force_std: np.ndarray
    static: np.ndarray  # unfiltered calibrated static estimate (N)
    smoothed: bool
    reference: np.ndarray | None = None  # push_force_ref when the log has one
    warnings: list[str] = field(default_factory=list)

    @property
    def rmse_N(self) -> float | None:
        if self.reference is None:
            return None
        ok = np.isfinite(self.reference)
        return float(np.sqrt(np.mean((self.push_force[ok] - self.reference[ok]) ** 2)))

    def to_frame(self) -> pd.DataFrame:
        import pandas as pd

        return pd.DataFrame({"time": self.time, "push_force": self.push_force, "push_force_std": self.push_force_std})

    def to_dict(self) -> dict[str, Any]:
        """JSON summary: n, smooth, push_force_max_N, warnings; with a reference also the RMSEs, coverage, lag."""
        out: dict[str, Any] = {"n": int(len(self.time)), "smooth": self.smoothed,
                               "push_force_max_N": float(np.nanmax(self.push_force)) if len(self.time) else None}
        if self.reference is not None:
            from .force_cal import estimate_lag

            ok = np.isfinite(self.reference)
            ref, est = self.reference[ok], self.push_force[ok]
            out["rmse_N"] = self.rmse_N
            out["rmse_static_N"] = float(np.sqrt(np.mean((self.static[ok] - ref) ** 2)))
            # issue 5's checks of the band and the delay, for a log with a load cell
            out["sigma_coverage"] = float(np.mean(np.abs(est - ref) <= self.push_force_std[ok]))
            out["lag_s"] = estimate_lag(self.time[ok], est, ref) if ok.sum() > 30 else None
        out["warnings"] = list(self.warnings)
        return out


def _arrays(signals: pd.DataFrame, source: str, need_ref: bool = False) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Time base + required channels as float arrays (missing channels / bad time are TcalErrors naming them).

    A decoded log is a wide table with NaN where a channel's message did not arrive: the time base is
    the rows with a boom_head_pressure sample (the estimator runs when pressures arrive); the other
    channels are held at their last sample (what a controller on the machine sees), and the load-cell
    reference, an offline quantity, is interpolated linearly onto that time base.
    """
    cols = set(signals.columns)
    if "time" not in cols:
        raise TcalError("no 'time' column", path=source)
    missing = [c for c in REQUIRED if c not in cols]
    if missing:
        raise TcalError(f"missing channel(s) {', '.join(missing)} needed for the push-force estimate", path=source)
    has_ref = "push_force_ref" in cols and bool(np.isfinite(signals["push_force_ref"].to_numpy(dtype=float)).any())
    if need_ref and not has_ref:
        raise TcalError("no push_force_ref samples: a calibration run needs the load-cell reference", path=source)
    t_all = signals["time"].to_numpy(dtype=float)
    bad = np.nonzero(~(np.diff(t_all) >= 0))[0]
    if bad.size:
        raise TcalError(f"time decreases at row {int(bad[0]) + 1}", path=source)
    raw = {c: signals[c].to_numpy(dtype=float) for c in REQUIRED}
    for c, x in raw.items():
        if not np.isfinite(x).any():
            raise TcalError(f"channel {c} has no valid samples", path=source)
    base = np.isfinite(raw["boom_head_pressure"])
    t = t_all[base]
    keep = np.concatenate([[True], np.diff(t) > 0])  # duplicate timestamps: first sample wins
    t = t[keep]
    if len(t) < 2:
        raise TcalError(f"only {len(t)} pressure samples", path=source)
    sig = {c: hold_last(x)[base][keep] for c, x in raw.items()}
    if has_ref:
        r = signals["push_force_ref"].to_numpy(dtype=float)
        ok = np.isfinite(r)
        sig["push_force_ref"] = np.interp(t, t_all[ok], r[ok], left=np.nan, right=np.nan)
    return t, sig


def calibrate_force(signals: pd.DataFrame, implement: ImplementParams | None = None, *,
                    machine_name: str = "reference", holdout: float = 0.25,
                    source: str = "<signals>") -> ForceCalibration:
    """Fit the force map on a load-cell run (needs `push_force_ref`); last `holdout` of the run validates."""
    impl = implement or ImplementParams()
    t, sig = _arrays(signals, source, need_ref=True)
    ref = sig["push_force_ref"]
    ok = np.isfinite(ref)
    if ok.sum() < 400:
        raise TcalError(f"push_force_ref has only {int(ok.sum())} valid samples (need >= 400)", path=source)
    t, ref = t[ok], ref[ok]
    sig = {k: v[ok] for k, v in sig.items()}
    return fit_force_map(t, sig, ref, impl, machine_name=machine_name, holdout=holdout)


def range_warnings(cal: ForceCalibration, sig: dict[str, np.ndarray], implement: ImplementParams) -> list[str]:
    """One message per quantity of which more than 5 % of the samples leave the calibrated range."""
    fl, ft = cylinder_forces(implement, *(sig[c] for c in PRESSURES))
    vals = {"boom_angle": sig["boom_angle"], "bucket_angle": sig["bucket_angle"], "lift_force": fl, "tilt_force": ft}
    out = []
    for name, x in vals.items():
        lo, hi = cal.ranges[name]
        frac = float(np.mean((x < lo) | (x > hi)))
        if frac > OUT_OF_RANGE_WARN:
            out.append(f"{name} leaves the calibrated range [{lo:.4g}, {hi:.4g}] in {100 * frac:.0f} % of samples "
                       f"(seen {np.min(x):.4g}..{np.max(x):.4g}); the estimate is extrapolated there")
    return out


def plausibility_warnings(est: ForceEstimate, cal: ForceCalibration, machine: MachineParams,
                          pressure_peak: float | None = None) -> list[str]:
    """Warnings for a push force no machine can produce: |F_p| above MAX_PUSH_WEIGHTS · m g (the wheels cannot
    push harder than friction allows), or far (PUSH_RANGE_WIDTHS range widths) outside the push_force range of
    the calibration run — typically pressures in another unit, or a calibration for another machine; and for
    cylinder pressures that never reach MIN_PRESSURE_PEAK_PA (`pressure_peak`: their largest sample, Pa)."""
    from tcal.toolkit.params import G

    out = []
    if pressure_peak is not None and 0 < pressure_peak < MIN_PRESSURE_PEAK_PA:
        out.append(f"the cylinder pressures peak at {pressure_peak:.4g} Pa ({pressure_peak / 1e5:.3g} bar): a loaded "
                   "hydraulic cylinder holds far more; pressures in bar (or MPa) read as Pa?")
    f = est.push_force[np.isfinite(est.push_force)]
    if not f.size:
        return out
    peak = float(f[np.argmax(np.abs(f))])
    weight = machine.chassis.mass * G
    if abs(peak) > MAX_PUSH_WEIGHTS * weight:
        out.append(f"push force reaches {peak:.4g} N = {abs(peak) / weight:.3g} × the machine's weight m g "
                   f"({weight:.4g} N): physically impossible (above {MAX_PUSH_WEIGHTS:g} m g); pressures in another "
                   "unit, or a calibration for another machine?")
    if "push_force" in cal.ranges:
        lo, hi = cal.ranges["push_force"]
        pad = PUSH_RANGE_WIDTHS * max(hi - lo, 0.0)
        outside = (f < lo - pad) | (f > hi + pad)
        if outside.mean() > OUT_OF_RANGE_WARN:
            out.append(f"push force lies far outside the calibrated push_force range [{lo:.4g}, {hi:.4g}] N in "
                       f"{100 * outside.mean():.0f} % of samples (seen {f.min():.4g}..{f.max():.4g} N)")
    return out


def static_estimate(signals: pd.DataFrame, cal: ForceCalibration, *, source: str = "<signals>"
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(time, unfiltered calibrated F_p) — cheap: no Kalman filter; used to locate pushes in long logs."""
    t, sig = _arrays(signals, source)
    return t, cal.predict(t, sig)


def estimate_force(signals: pd.DataFrame, cal: ForceCalibration, smooth: bool = False, *,
                   source: str = "<signals>") -> ForceEstimate:
    """Push force F_p from pressures + angles: calibrated static map, then Kalman filter (RTS if `smooth`)."""
    t, sig = _arrays(signals, source)
    z = cal.predict(t, sig)
    out = PushForceFilter(cal.filter).run(t, z, smooth=smooth, meas_scale=cal.meas_scale(t, sig))
    ref = sig.get("push_force_ref")
    if ref is not None and not np.isfinite(ref).any():
        ref = None
    return ForceEstimate(time=t, push_force=out.mean, push_force_std=out.std, static=z, smoothed=smooth,
                         reference=ref, warnings=range_warnings(cal, sig, cal.implement))


# ------------------------------------------------------------------------------------------- file level


def run_calibrate_force(log_path: str | os.PathLike[str], out_path: str | os.PathLike[str], *,
                        dbc: str | None = None, mapping: str | None = None, machine: str | None = None
                        ) -> dict[str, Any]:
    """`tcal calibrate-force`: fit on a load-cell log, write CAL.json atomically, return the summary.

    `rmse_N` (contract §5) is the held-out RMSE of what `estimate-force` outputs (causal filter);
    `rmse_val_N` that of the static map alone, `rmse_physics_val_N` that of the uncalibrated statics.
    `es_objective`: the map's errors as the ES's objective sees them (`feedback_from_calibration`: white noise
    and bias relative to the machine's weight) and whether the noise is below what the ES needs to settle
    within a push (`SETTLING_NOISE`, docs/model.md).
    """
    from tcal.toolkit.atomic import write_text_atomic
    from tcal.toolkit.io.load import load_log
    from tcal.toolkit.io.reference import reference_file
    from tcal.toolkit.params import load_machine

    m = load_machine(reference_file("machine", log_path, machine))
    signals = load_log(log_path, dbc, mapping).signals
    cal = calibrate_force(signals, m.implement, machine_name=m.name, source=str(log_path))
    write_text_atomic(out_path, json.dumps(cal.to_dict(), indent=2))
    v = cal.validation
    return {"n": int(v["n_train"] + v["n_val"]), "rmse_N": v["rmse_filtered_N"],
            "n_train": int(v["n_train"]), "n_val": int(v["n_val"]), "rmse_val_N": v["rmse_N"],
            "rmse_physics_val_N": v["rmse_physics_N"], "rel_rmse_val": v["rel_rmse"],
            "peak_N": v["peak_N"], "lag_s": v["lag_s"], "machine": cal.machine_name, "machine_id": cal.machine_id,
            "es_objective": es_objective(cal, m), "output": str(out_path)}


def es_objective(cal: ForceCalibration, machine: MachineParams) -> dict[str, Any]:
    """The calibration's errors as the ES's objective (noise, bias relative to m g; lag, bias_tau in s) and
    `settles`: the white noise is at most SETTLING_NOISE, where the ES on the fused estimate reached about 97 %
    of the best fixed force on the seeded family (docs/model.md, "What the criterion needs from the force
    estimate")."""
    from tcal.toolkit.control import SETTLING_NOISE

    fb = feedback_from_calibration(cal.filter, machine)
    return {"noise": fb.noise, "bias": fb.bias, "lag_s": fb.lag, "bias_tau_s": fb.bias_tau,
            "settling_noise": SETTLING_NOISE, "settles": bool(fb.noise <= SETTLING_NOISE)}


#: units of the force table's columns (its Parquet field metadata / CSV sidecar, as `tcal decode` writes them)
FORCE_TABLE_UNITS = {"time": "s", "push_force": "N", "push_force_std": "N"}


def run_estimate_force(log_path: str | os.PathLike[str], cal_path: str | os.PathLike[str],
                       out_path: str | os.PathLike[str], *, smooth: bool = False, dbc: str | None = None,
                       mapping: str | None = None, machine: str | None = None) -> dict[str, Any]:
    """`tcal estimate-force`: check the calibration is for this machine, estimate, write OUT.csv atomically.

    The table is written as `tcal decode` writes its own (`write_signals`): a CSV gets the sidecar
    `OUT.csv-metadata.json` with the column units and the log's absolute start time (when it records one).
    """
    from tcal.toolkit.io.decode import table_outputs, write_signals
    from tcal.toolkit.io.info import iso_utc
    from tcal.toolkit.io.load import load_log
    from tcal.toolkit.io.reference import reference_file
    from tcal.toolkit.outputs import check_outputs
    from tcal.toolkit.params import load_machine

    inputs = (log_path, cal_path, dbc, mapping, machine)
    check_outputs(table_outputs(out_path, "force table"), inputs=inputs)
    m = load_machine(reference_file("machine", log_path, machine))
    cal = load_calibration_for(cal_path, m.name, m.implement)
    loaded = load_log(log_path, dbc, mapping)
    est = estimate_force(loaded.signals, cal, smooth=smooth, source=str(log_path))
    peak = max(float(np.nanmax(np.abs(loaded.signals[c].to_numpy(dtype=float)))) for c in PRESSURES)
    est.warnings.extend(plausibility_warnings(est, cal, m, peak))
    start = None if loaded.start_time is None else iso_utc(loaded.start_time)
    write_signals(est.to_frame(), out_path, units=FORCE_TABLE_UNITS, start_time_utc=start, source=str(log_path),
                  inputs=inputs)
    return {**est.to_dict(), "notes": list(loaded.notes), "output": str(out_path)}
