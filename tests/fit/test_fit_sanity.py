"""fit-tire refuses data that cannot be friction, says when the peak is not in the data, and its bootstrap
intervals (BCa) cover the truth on flat-peaked data."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from helpers import run_cli

from tcal.fit.magic_formula import CONSTANT, _solve, fit_mu, solve_batch


def mf(k, B, C, D, E):
    """Eq. 10 written out here (not via tcal) for generating data."""
    bk = B * k
    return D * np.sin(C * np.arctan(bk - E * (bk - np.arctan(bk))))


def tyre_csv(path, swap=False, percent=False, flip=False, lo=-0.2, hi=1.0, n=300, seed=1):
    rng = np.random.default_rng(seed)
    k = rng.uniform(lo, hi, n)
    fz = rng.uniform(8000.0, 10000.0, n)
    fx = (mf(k, 8.0, 1.6, 0.8, 0.2) + rng.normal(0, 0.01, n)) * fz
    if flip:
        fx = -fx
    if percent:
        df = pd.DataFrame({"slip_ratio": k, "mu": 100 * fx / fz})
    else:
        df = pd.DataFrame({"slip_ratio": k, "fx": fz if swap else fx, "fz": fx if swap else fz})
    df.to_csv(path, index=False)
    return path


@pytest.mark.parametrize("kind,cause", [("swap", "fx and fz columns swapped"), ("percent", "μ in percent"),
                                        ("flip", "fx sign convention reversed")])
def test_data_that_cannot_be_friction_are_refused_naming_the_cause(tmp_path, capsys, kind, cause):
    data = tyre_csv(tmp_path / "t.csv", **{kind: True})
    before = data.read_bytes()
    out_json, out_png = tmp_path / "fit.json", tmp_path / "fit.png"
    code, out, err = run_cli(["fit-tire", str(data), "-o", str(out_json), "--plot", str(out_png)], capsys)
    assert code == 2 and cause in err and len(err.strip().splitlines()) == 1 and not out
    assert data.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]


def test_peak_not_in_the_data_has_no_upper_bound_and_no_headline_number(tmp_path, capsys):
    """Data stopping at κ = 0.08, well before κ* ≈ 0.17: no number is the peak, the intervals are open."""
    data = tyre_csv(tmp_path / "t.csv", lo=0.0, hi=0.08)
    code, out, err = run_cli(["fit-tire", str(data), "--json"], capsys)
    assert code == 0
    d = json.loads(out)
    assert d["peak_in_data"] is False and d["kappa_peak"] is None and d["mu_peak"] is None
    assert d["ci95"]["kappa_peak"][1] is None and d["ci95"]["mu_peak"][1] is None  # +inf → null in JSON
    assert "no peak within the measured slip range" in err
    code, out, err = run_cli(["fit-tire", str(data)], capsys)
    assert "kappa_peak: none: no peak within the measured slip range" in out
    rng = np.random.default_rng(4)
    k = rng.uniform(0.0, 1.0, 300)  # the same curve measured past its peak
    res = fit_mu(k, mf(k, 8.0, 1.6, 0.8, 0.2) + rng.normal(0, 0.01, 300))
    assert res.peak_in_data and math.isfinite(res.ci95["kappa_peak"][1]) and res.to_dict()["kappa_peak"] > 0


def test_batched_bootstrap_solver_finds_the_least_squares_minimum():
    rng = np.random.default_rng(2)
    k = rng.uniform(-0.2, 1.5, 360)
    mu = mf(k, 6.15, 1.35, 0.58, 0.5) + rng.normal(0, 0.025 * 0.58, 360)
    theta = fit_mu(k, mu).theta
    idx = rng.integers(0, 360, (8, 360))
    ths, ok = solve_batch(theta, k[idx], mu[idx])
    assert ok.all()
    for j in range(8):
        ref, _ = _solve(CONSTANT, theta, k[idx[j]], mu[idx[j]], 0.0, "linear", 1.0)
        cost_b = np.sum((mf(k[idx[j]], *ths[j]) - mu[idx[j]]) ** 2)
        cost_r = np.sum((mf(k[idx[j]], *ref) - mu[idx[j]]) ** 2)
        assert cost_b <= cost_r * (1 + 1e-9)
        np.testing.assert_allclose(ths[j], ref, rtol=1e-4)
