"""Benchmark `tcal fit-tire`'s fitter against plain scipy.optimize.curve_fit on the same data.

Prints: a 10 000-point fit (tcal: multi-start + covariance + delta-method intervals; peer: one curve_fit from
a fixed p0) and a 200-resample pairs bootstrap (tcal fit_mu(bootstrap=200); peer: 200 curve_fit calls on the
same resamples), with times, ratios (tcal / peer) and both κ*.

    /tmp/venv/bin/python benchmarks/bench_fit.py [--n 10000] [--resamples 200] [--repeat 3]
"""

from __future__ import annotations

import argparse

import numpy as np
from _timing import best_of
from scipy.optimize import curve_fit

from tcal.fit.magic_formula import fit_mu
from tcal.toolkit.tire import kappa_peak, mf_mu

TRUE = (8.0, 1.6, 0.8, 0.2)


def peer_fit(k, mu):
    popt, _ = curve_fit(mf_mu, k, mu, p0=(5.0, 1.5, float(np.max(np.abs(mu))), 0.0),
                        bounds=([1e-9, 1e-9, 1e-9, -50.0], [1e3, 3.0, 10.0, 1.0]))
    return popt


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--resamples", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    k = rng.uniform(-0.3, 1.0, args.n)
    mu = mf_mu(k, *TRUE) + rng.normal(0.0, 0.03 * TRUE[2], args.n)
    k_true = float(kappa_peak(TRUE[0], TRUE[1], TRUE[3]))
    fit_mu(k[:200], mu[:200])  # warm up imports

    t_tcal, _, res = best_of(lambda: fit_mu(k, mu), args.repeat)
    t_peer, _, popt = best_of(lambda: peer_fit(k, mu), args.repeat)
    k_peer = float(kappa_peak(popt[0], popt[1], popt[3]))
    print(f"fit, n = {args.n}:  tcal {t_tcal * 1e3:8.1f} ms   curve_fit {t_peer * 1e3:8.1f} ms   "
          f"ratio {t_tcal / t_peer:5.2f}")
    print(f"   kappa* true {k_true:.5f}   tcal {res.values['kappa_peak']:.5f} "
          f"[{res.ci95['kappa_peak'][0]:.5f}, {res.ci95['kappa_peak'][1]:.5f}]   curve_fit {k_peer:.5f}")

    seed = 1
    t_tb, _, boot = best_of(lambda: fit_mu(k, mu, bootstrap=args.resamples, seed=seed), 1)
    r = np.random.default_rng(seed)

    def peer_bootstrap() -> list[float]:
        fits = (peer_fit(k[idx], mu[idx]) for idx in (r.integers(0, args.n, args.n) for _ in range(args.resamples)))
        return [float(kappa_peak(p[0], p[1], p[3])) for p in fits]

    t_pb, _, peer_k = best_of(peer_bootstrap, 1)
    lo, hi = np.percentile(peer_k, [2.5, 97.5])
    print(f"bootstrap, {args.resamples} resamples of {args.n}:  tcal {t_tb:6.2f} s   curve_fit loop {t_pb:6.2f} s   "
          f"ratio {t_tb / t_pb:5.2f}")
    print(f"   kappa* 95 % tcal [{boot.ci95['kappa_peak'][0]:.5f}, {boot.ci95['kappa_peak'][1]:.5f}]   "
          f"curve_fit [{lo:.5f}, {hi:.5f}]")


if __name__ == "__main__":
    main()
