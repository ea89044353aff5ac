"""BCa bootstrap intervals: the bias correction against the analytic normal case, and coverage of κ*, μ* on
flat-peaked data (the case where percentile intervals were biased)."""

from __future__ import annotations

import numpy as np
from scipy.stats import norm

from tcal.fit.magic_formula import _bca_interval, fit_mu
from tcal.toolkit.tire import kappa_peak

FLAT = dict(B=6.15, C=1.35, D=0.58, E=0.5)


def mf(k, B, C, D, E):
    bk = B * k
    return D * np.sin(C * np.arctan(bk - E * (bk - np.arctan(bk))))


def test_bca_moves_a_biased_bootstrap_back_by_its_bias():
    """Resamples ~ N(θ̂ + b, s²) and no skew: z0 = −b/s, so BCa gives θ̂ − b ± 1.96 s (percentile: θ̂ + b ± 1.96 s)."""
    rng = np.random.default_rng(0)
    est, b, s = 1.0, 0.1, 0.2  # z0 = −0.5: the BCa quantiles Φ(2z0 ± 1.96) = 0.15 %, 83 % are well sampled
    samples = rng.normal(est + b, s, 400_000)
    lo, hi = _bca_interval(samples, est, np.zeros(50))
    z = norm.ppf(0.975)
    assert abs(lo - (est - b - z * s)) < 0.01 and abs(hi - (est - b + z * s)) < 0.01
    lo0, hi0 = _bca_interval(rng.normal(est, s, 400_000), est, np.zeros(50))  # unbiased: the percentile interval
    assert abs(lo0 - (est - z * s)) < 0.01 and abs(hi0 - (est + z * s)) < 0.01


def test_bca_intervals_cover_the_flat_peak_truth():
    """20 seeded data sets like the issue's flat-peak case (360 rows, 2.5 % noise, 200 resamples): the 95 % BCa
    intervals of κ* and μ* hold the truth in at least 17 (binomial 5 % tail for a true 95 % rate is 16) and
    stay bounded. (With 100 resamples the tails are noisy: 16 of 20 on other seeds.)"""
    k_true = float(kappa_peak(FLAT["B"], FLAT["C"], FLAT["E"]))
    hits = {"kappa_peak": 0, "mu_peak": 0}
    widths = []
    for s in range(20):
        rng = np.random.default_rng(s)
        k = rng.uniform(-0.2, 1.5, 360)
        mu = mf(k, **FLAT) + rng.normal(0.0, 0.025 * FLAT["D"], 360)
        res = fit_mu(k, mu, bootstrap=200, seed=s)
        assert res.ci_method.endswith("BCa)")
        for name, truth in (("kappa_peak", k_true), ("mu_peak", FLAT["D"])):
            lo, hi = res.ci95[name]
            hits[name] += lo <= truth <= hi
        widths.append(res.ci95["kappa_peak"][1] - res.ci95["kappa_peak"][0])
    assert hits["kappa_peak"] >= 17 and hits["mu_peak"] >= 17, hits
    assert np.all(np.isfinite(widths)) and np.median(widths) < 0.25, widths
