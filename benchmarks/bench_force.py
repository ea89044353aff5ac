"""Benchmark the push-force estimator: noise fitting and filtering against plain filterpy loops.

Prints, for a synthetic calibration run and a long push log at 100 Hz:
- one innovation log-likelihood evaluation (the inner loop of the q fit): tcal's steady-state filter
  (`steady_state_log_likelihood`, Riccati + lfilter) vs the peer, filterpy's time-varying
  `KalmanFilter.batch_filter` with the same model, and the two log-likelihoods (equal after burn-in);
- the whole `calibrate_force` (map fit, λ CV, lag, q fit, bias) and `estimate_force` (causal, and RTS);
with times and ratios (peer / tcal).

    /tmp/venv/bin/python benchmarks/bench_force.py [--cal-seconds 90] [--log-seconds 600] [--repeat 3]
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd
from _timing import best_of

from tcal.estimators.force import calibrate_force, estimate_force
from tcal.estimators.kalman import PushForceFilter, steady_state_log_likelihood
from tcal.toolkit.synth import implement as L


def log(t: np.ndarray, truth: dict, seed: int, ref: bool) -> pd.DataFrame:
    s = L.synthesize_implement(t, **truth, rng=np.random.default_rng(seed))
    s["time"] = t
    if ref:
        s["push_force_ref"] = truth["push_force"]
    return pd.DataFrame(s)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cal-seconds", type=float, default=90.0)
    ap.add_argument("--log-seconds", type=float, default=600.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    tc = np.arange(0, a.cal_seconds, 0.01)
    cal_df = log(tc, L.calibration_trajectory(tc, rng=np.random.default_rng(1)), 2, True)
    t_cal, _, cal = best_of(lambda: calibrate_force(cal_df), a.repeat)
    z = cal.predict(tc, {c: cal_df[c].to_numpy() for c in cal_df.columns})
    t_ss, _, ll_ss = best_of(lambda: steady_state_log_likelihood(tc, z, cal.filter), a.repeat)

    def peer() -> float:
        out = PushForceFilter(cal.filter).run(tc, z)
        burn = min(len(z) // 10, 500)
        e, s = out.innovation[burn:], out.innovation_var[burn:]
        return float(-0.5 * np.sum(np.log(2 * np.pi * s) + e**2 / s))

    t_kf, _, ll_kf = best_of(peer, a.repeat)
    print(f"log-likelihood, {len(tc)} samples: tcal {1e3 * t_ss:.1f} ms, filterpy {1e3 * t_kf:.0f} ms, "
          f"ratio {t_kf / t_ss:.0f}x; ll {ll_ss:.1f} vs {ll_kf:.1f}")
    print(f"calibrate_force, {a.cal_seconds:g} s run: {t_cal:.2f} s")
    tl = np.arange(0, a.log_seconds, 0.01)
    n_push = int(a.log_seconds // 8)
    push = L.push_trajectory(np.arange(0, 8, 0.01), rng=np.random.default_rng(3))
    truth = {k: np.tile(v, n_push + 1)[: len(tl)] for k, v in push.items()}
    df = log(tl, truth, 4, False)
    t_est, _, _ = best_of(lambda: estimate_force(df, cal), a.repeat)
    t_rts, _, _ = best_of(lambda: estimate_force(df, cal, smooth=True), a.repeat)
    print(f"estimate_force, {a.log_seconds:g} s log ({len(tl)} samples): causal {t_est:.2f} s "
          f"({len(tl) / t_est / 1e3:.0f} k samples/s, {a.log_seconds / t_est:.0f}x real time), RTS {t_rts:.2f} s")


if __name__ == "__main__":
    main()
