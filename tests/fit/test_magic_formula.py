"""Fitter tests: recovery of known coefficients, interval calibration, robustness, load model."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from tcal.fit.magic_formula import CONSTANT, MF61, fit_mu, jacobian, predict, starting_values
from tcal.toolkit.errors import TcalError


def mf(k, B, C, D, E):
    """Eq. 10 written out here (not via tcal) for generating data."""
    bk = B * k
    return D * np.sin(C * np.arctan(bk - E * (bk - np.arctan(bk))))


def true_peak(B, C, E):
    """κ*, by brute force on a fine grid + golden refinement (independent of tcal.toolkit.tire)."""
    from scipy.optimize import minimize_scalar

    grid = np.linspace(1e-4, 5.0, 200001)
    i = int(np.argmax(mf(grid, B, C, 1.0, E)))
    r = minimize_scalar(lambda k: -mf(k, B, C, 1.0, E), bounds=(grid[max(i - 1, 0)], grid[i + 1]),
                        method="bounded", options={"xatol": 1e-12})
    return float(r.x)


TRUE = dict(B=8.0, C=1.6, D=0.8, E=0.2)
K_TRUE = true_peak(TRUE["B"], TRUE["C"], TRUE["E"])


def dataset(rng, n=300, noise=0.03, lo=-0.2, hi=1.0, coeffs=TRUE):
    k = rng.uniform(lo, hi, n)
    mu = mf(k, **coeffs) + rng.normal(0.0, noise * coeffs["D"], n)
    return k, mu


def test_recovers_known_coefficients_with_3pct_noise():
    rng = np.random.default_rng(11)
    k, mu = dataset(rng)
    res = fit_mu(k, mu)
    assert abs(res.values["kappa_peak"] - K_TRUE) < 0.02
    assert abs(res.values["mu_peak"] / TRUE["D"] - 1.0) < 0.02
    assert res.n == 300
    assert 0.98 < res.r2 <= 1.0
    assert 0.7 * 0.024 < res.rmse < 1.3 * 0.024  # noise σ = 3 % of D
    for name in ("B", "C", "D", "E", "kappa_peak", "mu_peak"):
        lo, hi = res.ci95[name]
        assert lo < res.values[name] < hi


def test_interval_coverage_is_calibrated():
    """100 seeded data sets: the 95 % delta-method intervals cover the truth in 90–99 % of them."""
    rng = np.random.default_rng(2026)
    truth = {**TRUE, "kappa_peak": K_TRUE, "mu_peak": TRUE["D"]}
    hits = {name: 0 for name in truth}
    for _ in range(100):
        k, mu = dataset(rng, n=120)
        res = fit_mu(k, mu)
        for name, v in truth.items():
            lo, hi = res.ci95[name]
            hits[name] += lo <= v <= hi
    assert all(90 <= h <= 99 for h in hits.values()), hits


def test_robust_intervals_stay_calibrated_with_outliers():
    """soft_l1 with 2 % gross outliers: the sandwich intervals still cover (50 sets, ≥ 88 %, not all)."""
    rng = np.random.default_rng(31)
    truth = {**TRUE, "kappa_peak": K_TRUE, "mu_peak": TRUE["D"]}
    hits = {name: 0 for name in truth}
    for _ in range(50):
        k, mu = dataset(rng, n=100)
        bad = rng.choice(k.size, 2, replace=False)
        mu[bad] += rng.choice([-1.0, 1.0], bad.size) * rng.uniform(0.4, 0.8, bad.size)
        res = fit_mu(k, mu, loss="soft_l1")
        for name, v in truth.items():
            lo, hi = res.ci95[name]
            hits[name] += lo <= v <= hi
    assert all(44 <= h <= 50 for h in hits.values()), hits
    assert sum(hits.values()) < 300, hits  # not trivially wide


def test_soft_l1_resists_two_percent_gross_outliers():
    rng = np.random.default_rng(5)
    k, mu = dataset(rng, n=400)
    bad = rng.choice(k.size, 8, replace=False)  # 2 %
    mu[bad] += rng.choice([-1.0, 1.0], bad.size) * rng.uniform(0.4, 0.8, bad.size)
    res = fit_mu(k, mu, loss="soft_l1")
    assert abs(res.values["kappa_peak"] - K_TRUE) < 0.02
    assert abs(res.values["mu_peak"] / TRUE["D"] - 1.0) < 0.02
    assert res.loss == "soft_l1" and res.f_scale > 0


def test_bootstrap_is_seeded_and_covers_truth():
    rng = np.random.default_rng(3)
    k, mu = dataset(rng, n=200)
    a = fit_mu(k, mu, bootstrap=60, seed=7)
    b = fit_mu(k, mu, bootstrap=60, seed=7)
    c = fit_mu(k, mu, bootstrap=60, seed=8)
    assert a.ci95 == b.ci95
    assert a.ci95 != c.ci95
    assert a.ci95["kappa_peak"][0] < K_TRUE < a.ci95["kappa_peak"][1]
    assert a.ci95["mu_peak"][0] < TRUE["D"] < a.ci95["mu_peak"][1]
    assert a.ci_method.startswith("bootstrap")
    ticks = []
    fit_mu(k, mu, bootstrap=5, seed=1, progress=ticks.append)
    assert ticks == [1] * 5


def test_flat_peak_gets_a_wide_kappa_interval():
    """A flat-topped curve (C near 1) pins μ* but not κ*: both interval methods must say so."""
    rng = np.random.default_rng(9)
    flat = dict(B=12.0, C=1.12, D=0.7, E=0.5)
    k_true = true_peak(flat["B"], flat["C"], flat["E"])
    k, mu = dataset(rng, n=300, coeffs=flat, hi=1.5)
    k2, mu2 = dataset(rng, n=300)
    sharp = fit_mu(k2, mu2).ci95["kappa_peak"]
    w_sharp = sharp[1] - sharp[0]
    for res in (fit_mu(k, mu), fit_mu(k, mu, bootstrap=60, seed=1)):
        lo, hi = res.ci95["kappa_peak"]
        assert lo <= k_true <= hi
        assert hi - lo > 20 * w_sharp
        assert hi - lo > 1.0  # the data cannot tell where on the plateau the maximum is
        assert abs(res.values["mu_peak"] / flat["D"] - 1) < 0.03
        m_lo, m_hi = res.ci95["mu_peak"]
        assert m_hi - m_lo < 0.1  # while μ* stays well determined


def test_braking_only_data_uses_odd_symmetry():
    rng = np.random.default_rng(4)
    k, mu = dataset(rng, n=300, lo=-1.0, hi=0.0)
    res = fit_mu(k, mu)
    assert abs(res.values["kappa_peak"] - K_TRUE) < 0.02
    assert abs(res.values["mu_peak"] / TRUE["D"] - 1) < 0.02


def test_wrong_sign_convention_is_an_error():
    rng = np.random.default_rng(4)
    k, mu = dataset(rng, n=100, lo=-1.0, hi=0.0)
    with pytest.raises(TcalError, match="sign"):
        fit_mu(k, -mu)


def test_mf61_load_model_recovers_load_coefficients():
    rng = np.random.default_rng(21)
    n, fnom = 800, 9000.0
    k = rng.uniform(-0.3, 1.0, n)
    fz = rng.uniform(6000.0, 12000.0, n)
    dfz = (fz - fnom) / fnom
    c, e, pd1, pd2, pk1, pk2, pk3 = 1.6, 0.2, 0.85, -0.12, 12.0, 2.0, 0.3
    d = pd1 + pd2 * dfz
    b = (pk1 + pk2 * dfz) * np.exp(pk3 * dfz) / (c * d)
    mu = mf(k, b, c, d, e) + rng.normal(0, 0.01, n)
    res = fit_mu(k, mu, fz, load_model="mf61", fnomin=fnom)
    truth = dict(C=c, E=e, PDX1=pd1, PDX2=pd2, PKX1=pk1, PKX2=pk2, PKX3=pk3, PEX2=0.0)
    for j, name in enumerate(MF61.names):
        lo, hi = res.theta_ci95[name]
        assert lo - 1e-9 <= truth[name] <= hi + 1e-9, (name, res.theta[j], lo, hi)
    assert abs(res.values["D"] - pd1) < 0.01
    assert abs(res.values["B"] - pk1 / (c * pd1)) < 0.3
    d_out = res.to_dict()
    assert d_out["load_model"] == "mf61" and d_out["fnomin"] == fnom
    assert set(d_out["load_coefficients"]) == {"PCX1", "PDX1", "PDX2", "PEX1", "PKX1", "PKX2", "PKX3", "PEX2"}


def test_mf61_needs_a_load_range():
    k = np.linspace(-0.2, 1, 50)
    with pytest.raises(TcalError, match="spans only"):
        fit_mu(k, mf(k, **TRUE), np.full(50, 9000.0), load_model="mf61")
    with pytest.raises(TcalError, match="fz"):
        fit_mu(k, mf(k, **TRUE), None, load_model="mf61")


def test_analytic_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    k = rng.uniform(-1, 1, 50)
    dfz = rng.uniform(-0.3, 0.3, 50)
    for model, th in ((CONSTANT, np.array([7.0, 1.5, 0.8, -0.4])),
                      (MF61, np.array([1.6, 0.3, 0.8, -0.1, 10.0, 1.0, 0.3, -0.8]))):
        jac = jacobian(model, th, k, dfz)
        for j in range(model.p):
            h = 1e-6 * max(1.0, abs(th[j]))
            tp, tm = th.copy(), th.copy()
            tp[j] += h
            tm[j] -= h
            num = (predict(model, tp, k, dfz) - predict(model, tm, k, dfz)) / (2 * h)
            np.testing.assert_allclose(jac[:, j], num, atol=1e-7)


def test_starting_values_track_the_data():
    k = np.linspace(0, 1, 200)
    starts = starting_values(k, mf(k, **TRUE))
    assert len(starts) >= 9
    assert all(abs(s[2] - TRUE["D"]) < 0.05 for s in starts)  # peak height


def test_too_few_points_is_an_error():
    k = np.array([0.05, 0.1, 0.2, 0.4])
    with pytest.raises(TcalError, match="need more than the 4 parameters"):
        fit_mu(k, mf(k, **TRUE))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(B=st.floats(4.0, 15.0), C=st.floats(1.3, 1.9), D=st.floats(0.3, 1.0), E=st.floats(-1.0, 0.5),
       seed=st.integers(0, 2**31 - 1))
def test_fitter_recovers_random_physical_coefficients(B, C, D, E, seed):
    rng = np.random.default_rng(seed)
    ks = true_peak(B, C, E)
    assume(0.03 < ks < 0.4)  # wheel-loader tyres: a peak at moderate slip
    hi = min(max(1.0, 3.0 * ks), 1.5)
    coeffs = dict(B=B, C=C, D=D, E=E)
    k, mu = dataset(rng, n=300, noise=0.01, lo=-0.2, hi=hi, coeffs=coeffs)
    res = fit_mu(k, mu)
    assert abs(res.values["kappa_peak"] - ks) < 0.02
    assert abs(res.values["mu_peak"] / D - 1.0) < 0.02
    assert res.values["C"] > 0 and res.values["D"] > 0 and res.values["E"] <= 1.0


def test_fit_mu_refuses_a_non_finite_or_non_positive_fnomin():
    """FNOMIN from Python (not only the CLI) must be a finite load > 0: NaN once wrote FNOMIN = 1 N."""
    import numpy as np
    import pytest

    from tcal.fit.magic_formula import fit_mu
    from tcal.toolkit.errors import TcalError

    k = np.linspace(0.02, 0.8, 40)
    mu = 0.6 * np.sin(1.6 * np.arctan(8.0 * k))
    fz = np.full_like(k, 9000.0)
    for bad in (float("nan"), float("inf"), 0.0, -5.0):
        with pytest.raises(TcalError, match="fnomin"):
            fit_mu(k, mu, fz, load_model="mf61", fnomin=bad)
    fz = np.linspace(8000.0, 10000.0, k.size)
    for far in (1e-200, 1e-3, 1e6):  # finite and > 0, but (Fz − FNOMIN)/FNOMIN would be meaningless
        with pytest.raises(TcalError, match="FNOMIN .* far from the data's loads"):
            fit_mu(k, mu, fz, load_model="mf61", fnomin=far)
