"""tune-es benchmark: batched case evaluation against the same cases simulated one by one, and a full tune.

Usage: python benchmarks/bench_tune.py [--json] [--cases 48] [--no-tune]

Measured in one run (after a warm-up call that compiles the kernel):
  1. batched: `--cases` family pushes (reference machine, seeded surfaces × κ0, 10 s each) in ONE
     `simulate` call — cases/s;
  2. peer: the same cases, one `simulate` call each — cases/s; the ratio is what batching buys;
  3. a full `tune_es` on the reference machine with the defaults of `tcal tune-es` (16 surfaces × 3 κ0, ideal
     feedback, 12 candidates, + the fixed-setpoint sweep), wall time.
The two paths must give the same forces (checked to 1e-9 relative: batching changes nothing but the speed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--cases", type=int, default=48)
    ap.add_argument("--no-tune", action="store_true")
    a = ap.parse_args()

    from tcal.toolkit.control import Controller, ESParams, PIDParams
    from tcal.toolkit.es_tune import PUSH_S, Case, final_force, run_cases, surface_family, tune_es
    from tcal.toolkit.params import MachineParams

    m = MachineParams()
    rng = np.random.default_rng(0)
    surfs = surface_family(a.cases, rng)
    cases = [Case(m, sf, float(k0)) for sf, k0 in zip(surfs, rng.uniform(0.1, 0.8, a.cases), strict=True)]
    ctl = [Controller(True, c.kappa0, PIDParams(), ESParams()) for c in cases]
    run_cases([m], [cases[0].surface], [ctl[0]], duration=1.0)  # compile / load the cache

    t = time.perf_counter()
    batched = final_force(run_cases([m] * len(cases), [c.surface for c in cases], ctl))
    t_batch = time.perf_counter() - t
    t = time.perf_counter()
    single = np.array([final_force(run_cases([m], [c.surface], [k]))[0] for c, k in zip(cases, ctl, strict=True)])
    t_single = time.perf_counter() - t
    assert np.allclose(batched, single, rtol=1e-9), "batched and one-by-one runs differ"
    out = {
        "cases": len(cases), "simulated_s_per_case": PUSH_S,
        "batched_cases_per_s": len(cases) / t_batch, "one_by_one_cases_per_s": len(cases) / t_single,
        "ratio_batched_over_one_by_one": t_single / t_batch,
        "cpu_count": os.cpu_count(), "python": platform.python_version(),
        "load_avg": os.getloadavg()[0],
    }
    if not a.no_tune:
        t = time.perf_counter()
        res = tune_es(m)
        out["tune_es_wall_s"] = time.perf_counter() - t
        out["tune_es_cases"] = res.n_cases
        out["tune_es_candidates"] = res.n_candidates
        out["tune_es_default_median_settle_s"] = res.default_score.to_dict()["settle_s"]["median"]
        out["tune_es_tuned_median_settle_s"] = res.chosen_score.to_dict()["settle_s"]["median"]
    if a.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:<36} {v:.4g}" if isinstance(v, float) else f"{k:<36} {v}")


if __name__ == "__main__":
    main()
