"""Tyre tables in, FIT.json / .tir out, load_tire round trips."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from tcal.fit.tire_io import fit_tire_file, load_tire, read_tire_data, tire_info
from tcal.toolkit.errors import TcalError


def mf(k, B, C, D, E):
    bk = B * k
    return D * np.sin(C * np.arctan(bk - E * (bk - np.arctan(bk))))


def table(n=300, seed=0, surfaces=None, load_range=(8000.0, 8000.0)):
    rng = np.random.default_rng(seed)
    k = rng.uniform(-0.3, 1.0, n)
    fz = rng.uniform(*load_range, n)
    dfz = (fz - np.mean(load_range)) / np.mean(load_range)
    d = 0.8 - 0.1 * dfz
    b = (10.0 + 1.0 * dfz) * np.exp(0.2 * dfz) / (1.6 * d)
    mu = mf(k, b, 1.6, d, 0.2) + rng.normal(0, 0.01, n)
    df = pd.DataFrame({"slip_ratio": k, "fx": mu * fz, "fz": fz})
    if surfaces:
        df["surface"] = [surfaces[i % len(surfaces)] for i in range(n)]
    return df


def test_rows_with_nan_or_large_slip_are_dropped_and_counted(tmp_path):
    df = table(50)
    df.loc[[1, 2], "fx"] = np.nan
    df.loc[3, "slip_ratio"] = -1.6
    df.loc[4, "slip_ratio"] = 1.51
    df.loc[5, "fz"] = 0.0
    f = tmp_path / "t.csv"
    df.to_csv(f, index=False)
    data = read_tire_data(f)
    assert data.dropped == {"nan": 2, "slip_out_of_range": 2, "fz_nonpositive": 1}
    assert data.kappa.size == 45
    np.testing.assert_allclose(data.mu, (df.fx / df.fz).drop(index=[1, 2, 3, 4, 5]).to_numpy())


def test_mu_column_renamed_columns_and_parquet(tmp_path):
    df = table(60)
    alt = pd.DataFrame({"kappa": df.slip_ratio, "friction": df.fx / df.fz})
    f = tmp_path / "t.parquet"
    alt.to_parquet(f)
    data = read_tire_data(f, slip_col="kappa", mu_col="friction")
    assert data.fz is None and data.columns == {"slip": "kappa", "mu": "friction"}
    np.testing.assert_allclose(data.mu, alt.friction.to_numpy())


@pytest.mark.parametrize(("frame", "pattern"), [
    (pd.DataFrame({"slip": [0.1], "fx": [1.0], "fz": [1.0]}), "missing column 'slip_ratio'"),
    (pd.DataFrame({"slip_ratio": [0.1], "fx": [1.0]}), "missing column 'fz'"),
    (pd.DataFrame({"slip_ratio": [np.nan] * 5, "mu": [np.nan] * 5}),
     r"no usable rows: 5 rows, 5 non-finite \(NaN or inf\)"),
    (pd.DataFrame({"slip_ratio": [0.1, 0.2, 0.3], "mu": [0.1, 0.2, 0.3]}), "only 3 usable rows"),
    (pd.DataFrame({"slip_ratio": ["0.1", "x", "0.3"], "mu": [0.1, 0.2, 0.3]}), "line 3: column 'slip_ratio'"),
])
def test_bad_tables_are_one_line_errors(tmp_path, frame, pattern):
    f = tmp_path / "bad.csv"
    frame.to_csv(f, index=False)
    with pytest.raises(TcalError, match=pattern) as exc:
        fit_tire_file(f)
    assert "\n" not in str(exc.value) and str(f) in str(exc.value)


def test_fit_json_to_tir_to_tire_info_is_the_same_curve(tmp_path):
    f = tmp_path / "t.csv"
    table(400).to_csv(f, index=False)
    res = fit_tire_file(f, outputs=(str(tmp_path / "fit.json"), str(tmp_path / "fit.tir")))
    doc = json.loads((tmp_path / "fit.json").read_text())
    for key in ("B", "C", "D", "E", "kappa_peak", "mu_peak", "rmse", "r2", "n", "ci95"):
        assert key in doc
    assert set(doc["ci95"]) == {"B", "C", "D", "E", "kappa_peak", "mu_peak"}
    a, b = load_tire(tmp_path / "fit.json"), load_tire(tmp_path / "fit.tir")
    k = np.linspace(-1.5, 1.5, 301)
    np.testing.assert_allclose(b.mu(k), a.mu(k), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.mu(k), mf(k, res["B"], res["C"], res["D"], res["E"]), rtol=1e-12, atol=1e-15)
    info = tire_info(tmp_path / "fit.tir")
    for key in ("B", "C", "D", "E", "kappa_peak", "mu_peak"):
        assert info[key] == pytest.approx(doc[key], rel=1e-9)
    assert info["mf_version"] == "61" and info["fz"] == pytest.approx(doc["fnomin"])


def test_mf61_round_trip_at_several_loads(tmp_path):
    f = tmp_path / "t.csv"
    table(600, load_range=(6000.0, 10000.0)).to_csv(f, index=False)
    fit_tire_file(f, outputs=(str(tmp_path / "fit.json"), str(tmp_path / "fit.tir")), load_model="mf61",
                  fnomin=8000.0)
    k = np.linspace(-1.0, 1.0, 201)
    for fz in (6000.0, 8000.0, 10000.0):
        a, b = load_tire(tmp_path / "fit.json", fz=fz), load_tire(tmp_path / "fit.tir", fz=fz)
        np.testing.assert_allclose(b.mu(k), a.mu(k), rtol=1e-9, atol=1e-12)
        assert b.kappa_peak == pytest.approx(a.kappa_peak, rel=1e-9)
        assert tuple(a.coefficients) == pytest.approx(tuple(b.coefficients), rel=1e-9)
    lo, hi = load_tire(tmp_path / "fit.json", fz=6000.0), load_tire(tmp_path / "fit.json", fz=10000.0)
    assert lo.coefficients.D > hi.coefficients.D  # the data were made with pDx2 < 0


def test_surfaces_give_separate_fits_and_load_tire_needs_a_surface(tmp_path):
    df = table(400, surfaces=["gravel", "clay"])
    df.loc[df.surface == "clay", "fx"] *= 0.5
    f = tmp_path / "t.csv"
    df.to_csv(f, index=False)
    res = fit_tire_file(f, outputs=(str(tmp_path / "fit.json"), str(tmp_path / "fit.tir")))
    assert set(res["fits"]) == {"gravel", "clay"}
    assert res["fits"]["clay"]["D"] == pytest.approx(0.5 * res["fits"]["gravel"]["D"], rel=0.03)
    with pytest.raises(TcalError, match="several surfaces"):
        load_tire(tmp_path / "fit.json")
    with pytest.raises(TcalError, match="no surface 'ice'"):
        load_tire(tmp_path / "fit.json", surface="ice")
    clay = load_tire(tmp_path / "fit.json", surface="clay")
    assert clay.mu_peak == pytest.approx(res["fits"]["clay"]["mu_peak"])
    tir = load_tire(tmp_path / "fit_clay.tir")
    np.testing.assert_allclose(tir.mu([0.05, 0.5]), clay.mu([0.05, 0.5]), rtol=1e-9)


def test_plot_is_written(tmp_path):
    f = tmp_path / "t.csv"
    table(200).to_csv(f, index=False)
    fit_tire_file(f, plot=str(tmp_path / "fit.png"))
    assert (tmp_path / "fit.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_load_tire_rejects_non_fits(tmp_path):
    f = tmp_path / "x.json"
    f.write_text('{"a": 1}')
    with pytest.raises(TcalError, match="not a tcal fit"):
        load_tire(f)
    f.write_text("{oops")
    with pytest.raises(TcalError, match="line 1"):
        load_tire(f)


def test_mf61_bootstrap_intervals_bracket_the_estimate(tmp_path):
    f = tmp_path / "t.csv"
    table(400, load_range=(6000.0, 10000.0)).to_csv(f, index=False)
    res = fit_tire_file(f, load_model="mf61", bootstrap=40, seed=3)
    delta = fit_tire_file(f, load_model="mf61")
    assert res["ci_method"].startswith("bootstrap") and res["bootstrap_failures"] == 0
    for key in ("B", "C", "D", "E", "kappa_peak", "mu_peak"):
        lo, hi = res["ci95"][key]
        dlo, dhi = delta["ci95"][key]
        assert lo <= res[key] <= hi
        assert 1 / 3 < (hi - lo) / (dhi - dlo) < 3, key  # the two methods agree on the scale


def test_output_suffix_is_checked(tmp_path):
    f = tmp_path / "t.csv"
    table(50).to_csv(f, index=False)
    with pytest.raises(TcalError, match=r"\.json or \.tir"):
        fit_tire_file(f, outputs=(str(tmp_path / "fit.txt"),))
    assert not (tmp_path / "fit.txt").exists()
