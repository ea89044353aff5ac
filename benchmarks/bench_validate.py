"""Benchmark: `tcal validate --fit-params` on the shipped drive cycle; batched Jacobian vs scipy's own differences.

    python benchmarks/bench_validate.py [--params mass,rolling_resistance,inertia] [--repeat 3]

tcal = `calibrate` (forward differences, the p perturbed machines in one `simulate` call, parallel over
scenarios). Peer = the same residuals and bounds with `scipy.optimize.least_squares(jac="2-point")`, which
simulates one machine per call. Both start from the machine with the mass 25 % high. Reported: wall time,
simulator calls, the fitted values, and the open-loop validation alone (decode excluded, simulator compiled).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from tcal.fit.validate import calibrate, fit_keys, prepare_log, simulate_log, speed_residuals, tire_surfaces
from tcal.toolkit.io.decode import decode_log
from tcal.toolkit.params import MachineParams

LOG = Path(__file__).resolve().parents[1] / "sample_logs" / "drive_cycle.blf"


def peer(inputs, machine, surfaces, names):  # noqa: ANN001, ANN201
    """scipy's 2-point Jacobian: one simulated machine per residual evaluation."""
    from scipy.optimize import least_squares

    keys = fit_keys(names)
    p0 = np.array([machine.get(k) for k in keys])
    calls = [0]

    def fun(x: np.ndarray) -> np.ndarray:
        P = machine.with_values(dict(zip(keys, (x * p0).tolist(), strict=True)))
        calls[0] += 1
        return speed_residuals(inputs, simulate_log(inputs, P, surfaces), machine.wheel.dynamic_radius)[0]

    sol = least_squares(fun, np.ones(p0.size), jac="2-point", bounds=(np.full(p0.size, 1e-3), np.inf),
                        method="trf")
    return sol.x * p0, calls[0]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--params", default="mass,rolling_resistance,inertia")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    names = args.params.split(",")
    m = MachineParams().with_values({"mass": 4500.0})
    signals = decode_log(LOG).signals
    inputs = prepare_log(signals, m)
    surf = tire_surfaces(None, m)[0]
    simulate_log(inputs, m, surf)  # compile / load the simulator
    t = time.perf_counter()
    for _ in range(args.repeat):
        simulate_log(inputs, m, surf)
    t_sim = (time.perf_counter() - t) / args.repeat

    best_tcal, best_peer = np.inf, np.inf
    calls: list[int] = []  # simulator calls so far, as calibrate's callback reports them
    for _ in range(args.repeat):
        t = time.perf_counter()
        cal = calibrate(inputs, m, surf, names, callback=calls.append)
        best_tcal = min(best_tcal, time.perf_counter() - t)
        t = time.perf_counter()
        values, n_peer = peer(inputs, m, surf, names)
        best_peer = min(best_peer, time.perf_counter() - t)
    print(f"log {LOG.name}: {inputs.duration:.1f} s at dt = 1 ms, cores = {os.cpu_count()}")
    print(f"open-loop run (one machine): {t_sim * 1e3:.1f} ms")
    print(f"fit {','.join(cal.names)}")
    print(f"  tcal  (batched forward diff.): {best_tcal:.2f} s, {calls[-1]} simulator calls, values "
          + ", ".join(f"{v:.6g}" for v in cal.values))
    print(f"  scipy (2-point, serial):       {best_peer:.2f} s, {n_peer} simulations, values "
          + ", ".join(f"{v:.6g}" for v in values))
    print(f"  speed-up {best_peer / best_tcal:.2f}x")


if __name__ == "__main__":
    main()
