"""Session 10 (s10b): fit-tire's 95 % intervals over a family of surfaces, not one curve (the guide: surfaces
κ* 0.12–0.6; "an interval must cover the truth about as often as it claims").

A CI subset of benchmarks/bench_fit_coverage.py: the truth is eq. 10 written here with its peak found by bounded
scalar search (not tcal's κ*); B, C, E and κ* get profile-likelihood intervals (the delta method covered B, C, E
in 87–88 % of 100 such sets at 3 % noise and left κ* unbounded in 16 %)."""

import numpy as np
from scipy.optimize import minimize_scalar

from tcal.fit.magic_formula import fit_mu, profile_intervals

N_SETS = 40


def mf(k, b, c, d, e):
    return d * np.sin(c * np.arctan(b * k - e * (b * k - np.arctan(b * k))))


def family(seed=11, noise=0.03, n=120):
    rng = np.random.default_rng(seed)
    for _ in range(N_SETS):
        ks, e, c, d = rng.uniform(0.12, 0.6), rng.uniform(-1.0, 0.9), rng.uniform(1.2, 1.9), rng.uniform(0.3, 1.0)
        x = minimize_scalar(lambda x, c=c, e=e: -mf(x, 1.0, c, 1.0, e), bounds=(1e-6, 1e4), method="bounded",
                            options={"xatol": 1e-12}).x
        b = x / ks
        k = rng.uniform(0.0, min(1.0, 2.5 * ks), n)
        yield k, mf(k, b, c, d, e) + noise * d * rng.standard_normal(n), {"B": b, "C": c, "D": d, "E": e,
                                                                           "kappa_peak": ks, "mu_peak": d}


def test_profile_intervals_cover_the_family():
    hits = dict.fromkeys(("B", "C", "D", "E", "kappa_peak", "mu_peak"), 0)
    unbounded, widths = 0, []
    for k, mu, truth in family():
        res = fit_mu(k, mu)
        assert res.ci_method.startswith("profile")
        for q in hits:
            lo, hi = res.ci95[q]
            hits[q] += lo <= truth[q] <= hi
        lo, hi = res.ci95["kappa_peak"]
        unbounded += not np.isfinite(hi)
        widths.append((hi - lo) / truth["kappa_peak"])
    assert all(hits[q] >= 35 for q in hits), hits  # ≥ 87.5 % of 40 (95 %: P(X < 35) ≈ 5 %)
    assert sum(hits.values()) < 6 * N_SETS, hits  # not everything, always
    assert unbounded <= 2, unbounded  # the peak is in every set's data: an upper bound exists
    assert np.median([w for w in widths if np.isfinite(w)]) < 0.3


def test_profile_end_is_where_the_refit_cost_reaches_the_threshold():
    """At each end of the C interval, the best fit with C held there costs SSR_min·(1 + t²/(n − p)) (to the
    2 % tolerance of the search), checked with an independent scipy least_squares over B, D, E."""
    from scipy.optimize import least_squares
    from scipy.special import stdtrit

    rng = np.random.default_rng(5)
    k = rng.uniform(0.0, 0.6, 150)
    mu = mf(k, 8.0, 1.5, 0.8, 0.3) + 0.02 * rng.standard_normal(k.size)
    res = fit_mu(k, mu, profile=False)
    ci = profile_intervals(res.theta, k, mu, res.ci95)
    ssr_min = float(np.sum((mf(k, *res.theta) - mu) ** 2))
    t = float(stdtrit(k.size - 4, 0.975))
    for c_end in ci["C"]:
        r = least_squares(lambda x, c=c_end: mf(k, x[0], c, x[1], x[2]) - mu, [res.theta[0], res.theta[2],
                          res.theta[3]], bounds=([1e-9, 1e-9, -50], [1e3, 10, 1]), xtol=1e-12, ftol=1e-12)
        dev = np.sqrt((2 * r.cost - ssr_min) / (ssr_min / (k.size - 4)))
        assert abs(dev - t) < 0.03 * t, (c_end, dev, t)


def test_five_points_give_kappa_star_ends_that_are_bounds_or_zero_and_infinity():
    """n − p = 1 often excludes nothing: the ends are then 0 and ∞, never the search's limits (1e-9, 50·|κ|max)."""
    rng = np.random.default_rng(0)
    ends = []
    for _ in range(6):
        k = np.sort(rng.uniform(0.0, 0.8, 5))
        res = fit_mu(k, mf(k, 10.0, 1.5, 0.9, -1.0) + 0.03 * rng.standard_normal(5))
        ends.append(res.ci95["kappa_peak"])
    assert all(lo == 0.0 or lo > 1e-3 for lo, _ in ends), ends
    assert all(hi == float("inf") or hi < 1.0 for _, hi in ends), ends
    assert sum(lo == 0.0 for lo, _ in ends) >= 2, ends
