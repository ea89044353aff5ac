"""Session 8 audit, fit-tire's data side: unit mistakes (3), slip in percent (4), an explicit --mu-col (5), the
outputs of several surfaces checked up front and written together (14), `warnings` in --json (17), CSV
separators and padded headers (19), rows without a surface label (23)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers import run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcal.fit.tire_io import fit_tire_file, read_tire_data
from tcal.toolkit.errors import TcalError

SAMPLE = Path(__file__).resolve().parents[2] / "sample_logs" / "tyre_test.csv"


def mf(k, B, C, D, E):
    bk = B * k
    return D * np.sin(C * np.arctan(bk - E * (bk - np.arctan(bk))))


def curve(n=120, D=0.8, fz=9000.0, kmax=0.6, seed=0, noise=0.005):
    """A clean eq. 10 curve (B 10, C 1.6, E 0.3) as a force table in N."""
    rng = np.random.default_rng(seed)
    k = np.linspace(0.0025, kmax, n)
    mu = mf(k, 10.0, 1.6, D, 0.3) + rng.normal(0.0, noise * D, n)
    return pd.DataFrame({"slip_ratio": k, "fx": mu * fz, "fz": np.full(n, fz)})


def high_mu() -> pd.DataFrame:
    df = pd.read_csv(SAMPLE)
    return df[df.surface == "high_mu"].drop(columns="surface").reset_index(drop=True)


def one_line_error(argv, capsys, match: str) -> str:
    code, out, err = run_cli(argv, capsys)
    assert code == 2 and not out and "Traceback" not in err, (code, out, err)
    assert len(err.strip().splitlines()) == 1 and match in err, err
    return err


# ------------------------------------------------------------------------------------- 3: unit mistakes


def test_fx_in_kN_is_refused_with_a_hint(tmp_path, capsys):
    df = high_mu()
    df["fx"] /= 1000.0
    df.to_csv(tmp_path / "kn.csv", index=False)
    one_line_error(["fit-tire", str(tmp_path / "kn.csv")], capsys, "fx in kN while fz is in N?")


@pytest.mark.parametrize(("fx_scale", "hint"), [(1e-3, "fx and fz in kN?"), (1.0, "fz in kN while fx is in N?")])
def test_loads_of_a_few_newtons_are_refused(tmp_path, capsys, fx_scale, hint):
    rng = np.random.default_rng(2)
    fz = rng.uniform(4000.0, 20000.0, 200)
    k = rng.uniform(-0.2, 0.8, 200)
    mu = mf(k, 10.0, 1.6, 0.8, 0.3)
    pd.DataFrame({"slip_ratio": k, "fx": mu * fz * fx_scale, "fz": fz / 1000.0}).to_csv(tmp_path / "t.csv",
                                                                                      index=False)
    err = one_line_error(["fit-tire", str(tmp_path / "t.csv"), "--load-model", "mf61"], capsys, hint)
    assert "fz in kN" in err or "fx and fz in kN" in err


def test_a_slippery_but_real_tyre_still_fits(tmp_path):
    """Wet ice (μ* 0.06) under a bicycle-wheel load (400 N): the unit checks must not refuse real data."""
    curve(D=0.06, fz=400.0).to_csv(tmp_path / "ice.csv", index=False)
    res = fit_tire_file(tmp_path / "ice.csv")
    assert res["mu_peak"] == pytest.approx(0.06, rel=0.03) and res["warnings"] == []


def test_the_sample_table_fits_unchanged():
    res = fit_tire_file(SAMPLE)
    assert set(res["fits"]) == {"high_mu", "low_mu"} and res["n_dropped"] == 0
    assert all(f["n"] == 200 for f in res["fits"].values())


@pytest.mark.parametrize(("extra", "match"), [([], "far from the data's loads (median Fz 9000 N)"),
                                               (["--load-model", "mf61"], "far from the data's loads")])
def test_fnomin_far_from_the_loads_is_refused_for_both_load_models(tmp_path, capsys, extra, match):
    df = curve()
    df["fz"] = np.linspace(8000.0, 10000.0, len(df))
    df.to_csv(tmp_path / "t.csv", index=False)
    one_line_error(["fit-tire", str(tmp_path / "t.csv"), "--fnomin", "9", *extra], capsys, match)
    assert fit_tire_file(tmp_path / "t.csv", fnomin=9500.0)["fnomin"] == 9500.0


def test_fnomin_of_a_few_newtons_is_refused_without_loads(tmp_path, capsys):
    df = curve()
    pd.DataFrame({"slip_ratio": df.slip_ratio, "mu": df.fx / df.fz}).to_csv(tmp_path / "mu.csv", index=False)
    one_line_error(["fit-tire", str(tmp_path / "mu.csv"), "--fnomin", "9"], capsys, "lighter than any wheel load")


# ------------------------------------------------------------------------------------- 4: slip in percent


def test_slip_in_percent_is_refused_not_dropped(tmp_path, capsys):
    df = curve(kmax=0.3)
    df["slip_ratio"] *= 100.0
    df.to_csv(tmp_path / "pct.csv", index=False)
    one_line_error(["fit-tire", str(tmp_path / "pct.csv")], capsys, "slip in percent? divide by 100")


def test_a_few_wild_slips_are_still_dropped_and_counted(tmp_path):
    df = curve()
    df.loc[[3, 9], "slip_ratio"] = [2.0, 40.0]
    df.to_csv(tmp_path / "t.csv", index=False)
    data = read_tire_data(tmp_path / "t.csv")
    assert data.dropped["slip_out_of_range"] == 2 and data.kappa.size == len(df) - 2


def test_too_few_usable_rows_says_why_rows_were_dropped(tmp_path, capsys):
    df = curve(n=10)
    df.loc[:6, "fx"] = np.nan
    df.to_csv(tmp_path / "t.csv", index=False)
    one_line_error(["fit-tire", str(tmp_path / "t.csv")], capsys,
                   "only 3 usable rows, need more than the 4 parameters of the eq. 10 model (7 of the file's 10 rows "
                   "were dropped: 7 non-finite")


# ------------------------------------------------------------------------------------- 5: --mu-col


@pytest.fixture
def both(tmp_path) -> Path:
    df = curve()
    df["mu_meas"] = 0.5 * df.fx / df.fz  # a second source of μ that disagrees with fx/fz by a factor 2
    df["mu"] = df.fx / df.fz
    f = tmp_path / "both.csv"
    df.to_csv(f, index=False)
    return f


def test_an_explicit_mu_col_wins_over_fx_fz(both, capsys):
    code, out, _ = run_cli(["fit-tire", str(both), "--mu-col", "mu_meas", "--json"], capsys)
    assert code == 0
    half = json.loads(out)
    full = fit_tire_file(both)  # default names: fx/fz win over the `mu` column (contract §4)
    assert full["columns"] == {"slip": "slip_ratio", "fx": "fx", "fz": "fz"}
    assert half["columns"] == {"slip": "slip_ratio", "mu": "mu_meas"}
    # μ halved: eq. 10's D halves, B, C, E and κ* stay (the model is linear in D)
    assert half["D"] == pytest.approx(0.5 * full["D"], rel=1e-6)
    assert half["kappa_peak"] == pytest.approx(full["kappa_peak"], rel=1e-5)


def test_mu_col_with_fx_col_is_a_conflict_and_a_missing_mu_col_is_named(both, capsys):
    one_line_error(["fit-tire", str(both), "--mu-col", "mu_meas", "--fx-col", "fx"], capsys, "two sources of μ")
    one_line_error(["fit-tire", str(both), "--mu-col", "grip"], capsys, "missing column 'grip' (--mu-col)")


# ----------------------------------------------------------------------- 14: every output, up front, together


@pytest.fixture
def surfaces(tmp_path) -> Path:
    f = tmp_path / "tyre.csv"
    f.write_bytes(SAMPLE.read_bytes())
    return f


def test_a_derived_tir_that_cannot_be_written_is_refused_before_anything(surfaces, capsys, monkeypatch):
    out = surfaces.parent / "out"
    out.mkdir()
    (out / "F_low_mu.tir").mkdir()
    import tcal.fit.magic_formula as mfit

    monkeypatch.setattr(mfit, "fit_mu", lambda *a, **k: pytest.fail("fitted before checking the outputs"))
    code, stdout, err = run_cli(["fit-tire", str(surfaces), "-o", str(out / "F.json"), "-o", str(out / "F.tir"),
                                 "--json"], capsys)
    assert code == 2 and "wrote" not in err
    (doc,) = [json.loads(ln) for ln in stdout.splitlines()]  # exactly one JSON object: the error
    assert "F_low_mu.tir" in doc["error"] and "surface 'low_mu'" in doc["error"] and "folder" in doc["error"]
    assert sorted(p.name for p in out.iterdir()) == ["F_low_mu.tir"]


def test_two_surfaces_on_one_derived_name_are_refused(tmp_path, capsys):
    df = pd.concat([curve().assign(surface="wet grass"), curve(seed=1).assign(surface="wet_grass")])
    df.to_csv(tmp_path / "t.csv", index=False)
    one_line_error(["fit-tire", str(tmp_path / "t.csv"), "-o", str(tmp_path / "F.tir")], capsys,
                   "two outputs on the same path")
    assert not (tmp_path / "F_wet_grass.tir").exists()


def test_a_rename_failing_at_the_end_leaves_nothing_one_json_object_and_no_wrote_line(surfaces, capsys, monkeypatch):
    out = surfaces.parent / "out"
    out.mkdir()
    real = os.replace

    def replace(src, dst, *a, **k):
        if str(dst).endswith("F_low_mu.tir"):
            raise OSError(28, "No space left on device")
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", replace)
    code, stdout, err = run_cli(["fit-tire", str(surfaces), "-o", str(out / "F.json"), "-o", str(out / "F.tir"),
                                 "--json"], capsys)
    assert code == 2 and "wrote" not in err
    (doc,) = [json.loads(ln) for ln in stdout.splitlines()]
    assert "F_low_mu.tir" in doc["error"] and "No space left" in doc["error"]
    assert list(out.iterdir()) == []  # F.json and F_high_mu.tir, renamed first, are undone; no temporary file left


def test_all_outputs_of_several_surfaces_are_written_and_reported(surfaces, capsys):
    out = surfaces.parent / "out"
    out.mkdir()
    code, stdout, err = run_cli(["fit-tire", str(surfaces), "-o", str(out / "F.json"), "-o", str(out / "F.tir"),
                                 "--json"], capsys)
    assert code == 0
    doc = json.loads(stdout)
    names = ["F.json", "F_high_mu.tir", "F_low_mu.tir"]
    assert sorted(p.name for p in out.iterdir()) == names
    assert [Path(w).name for w in doc["written"]] == names
    assert [ln.split("/")[-1] for ln in err.splitlines() if ln.startswith("wrote ")] == names


# ------------------------------------------------------------------------------------- 17: warnings in --json


def test_warnings_list_in_json(tmp_path, capsys):
    df = curve(kmax=0.05)  # stops before the peak (κ* ≈ 0.2)
    df.loc[0, "fx"] = np.nan
    df.to_csv(tmp_path / "t.csv", index=False)
    code, out, err = run_cli(["fit-tire", str(tmp_path / "t.csv"), "--json"], capsys)
    assert code == 0
    w = json.loads(out)["warnings"]
    assert any(x.startswith("dropped 1 of 120 rows (1 non-finite") for x in w)
    assert any("no peak within the measured slip range" in x for x in w)
    assert all(f"warning: {x}" in err for x in w)
    curve().to_csv(tmp_path / "clean.csv", index=False)
    assert fit_tire_file(tmp_path / "clean.csv")["warnings"] == []


def test_warnings_of_several_surfaces_name_the_surface(tmp_path):
    df = pd.concat([curve().assign(surface="dry"), curve(kmax=0.05).assign(surface="short")])
    df.to_csv(tmp_path / "t.csv", index=False)
    res = fit_tire_file(tmp_path / "t.csv")
    assert [w.split(":")[0] for w in res["warnings"]] == ["surface short"]
    assert res["fits"]["dry"]["warnings"] == [] and res["fits"]["short"]["warnings"]


# ------------------------------------------------------------------------------------- 19: separators, headers


def _cell(v: float, decimal: str) -> str:
    return repr(float(v)).replace(".", decimal)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sep=st.sampled_from([",", ";", "\t", "|"]), comma=st.booleans(), pad=st.lists(st.sampled_from(["", " ", "  "]),
       min_size=8, max_size=8), order=st.permutations(["slip_ratio", "fx", "fz", "surface"]),
       rows=st.lists(st.tuples(st.floats(-1.5, 1.5, allow_nan=False), st.floats(-5e4, 5e4, allow_nan=False),
                               st.floats(1.0, 1e5, allow_nan=False), st.sampled_from(["dry", "wet"])),
                     min_size=1, max_size=12))
def test_any_separator_decimal_comma_and_padded_header_read_the_same_numbers(tmp_path, sep, comma, pad, order, rows):
    decimal = "," if comma and sep != "," else "."
    header = sep.join(f"{pad[2 * i]}{name}{pad[2 * i + 1]}" for i, name in enumerate(order))
    lines = [header]
    for k, fx, fz, s in rows:
        cells = {"slip_ratio": _cell(k, decimal), "fx": _cell(fx, decimal), "fz": _cell(fz, decimal), "surface": s}
        lines.append(sep.join(cells[c] for c in order))
    f = tmp_path / "t.csv"
    f.write_text("\n".join(lines) + "\n")
    data = read_tire_data(f)
    arr = np.array([r[:3] for r in rows])
    np.testing.assert_array_equal(data.kappa, arr[:, 0])
    np.testing.assert_array_equal(data.fz, arr[:, 2])
    np.testing.assert_array_equal(data.mu, arr[:, 1] / arr[:, 2])
    assert data.surface.tolist() == [r[3] for r in rows]
    assert data.csv_format == {"separator": sep, "decimal": decimal}


def test_european_excel_export_fits_like_the_comma_file(tmp_path):
    df = high_mu()
    df.to_csv(tmp_path / "us.csv", index=False)
    df.to_csv(tmp_path / "eu.csv", index=False, sep=";", decimal=",")
    assert fit_tire_file(tmp_path / "eu.csv")["B"] == fit_tire_file(tmp_path / "us.csv")["B"]


def test_whitespace_separated_table_is_read(tmp_path):
    (tmp_path / "t.txt").write_text("slip_ratio   fx    fz\n0.1  800.5  9000\n-0.2 -1200 9000\n")
    data = read_tire_data(tmp_path / "t.txt")
    np.testing.assert_array_equal(data.kappa, [0.1, -0.2])
    assert data.csv_format["separator"] == "whitespace"


def test_a_header_that_is_one_column_says_so(tmp_path):
    (tmp_path / "t.csv").write_text("slip_ratio:fx:fz\n0.1:800:9000\n")
    with pytest.raises(TcalError, match="the header is one column 'slip_ratio:fx:fz'"):
        read_tire_data(tmp_path / "t.csv")


def test_header_names_clashing_after_stripping_are_an_error(tmp_path):
    (tmp_path / "t.csv").write_text("slip_ratio,fx, fx,fz\n0.1,1,2,3\n")
    with pytest.raises(TcalError, match="two columns named 'fx'"):
        read_tire_data(tmp_path / "t.csv")


# ------------------------------------------------------------------------------------- 23: no surface label


def test_rows_without_a_surface_label_have_their_own_count(tmp_path):
    df = curve().assign(surface="dry")
    df.loc[[0, 1, 2], "surface"] = np.nan
    df.loc[3, "surface"] = "  "
    df.loc[4, ["surface", "fx"]] = [np.nan, np.nan]  # non-finite first: one reason per row
    df.to_csv(tmp_path / "t.csv", index=False)
    data = read_tire_data(tmp_path / "t.csv")
    assert data.dropped == {"nan": 1, "no_surface": 4, "slip_out_of_range": 0, "fz_nonpositive": 0}
    res = fit_tire_file(tmp_path / "t.csv")
    assert "4 without a surface label" in res["warnings"][0] and "1 non-finite" in res["warnings"][0]
    assert res["surfaces"] == ["dry"]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(head=st.sampled_from(["slip_ratio,fx,fz\n", "slip_ratio;fx;fz\n", "slip_ratio\tmu\n", "",
                             "surface,slip_ratio,mu\n"]),
       body=st.text(alphabet=st.sampled_from(list("0123456789.,;\t -+eEnaif\"'\n\r\x00|sx")), max_size=120))
def test_a_damaged_table_is_read_or_refused_with_one_tcal_error(tmp_path, head, body):
    f = tmp_path / "t.csv"
    f.write_text(head + body)
    try:
        data = read_tire_data(f)
    except TcalError as exc:
        assert str(f) in str(exc) and "\n" not in str(exc)
    else:
        assert data.kappa.size == data.mu.size > 0 and np.all(np.isfinite(data.mu))


def test_an_implausible_fitted_peak_is_a_warning(tmp_path):
    """μ* = 0.04 passes the unit checks (|μ| reaches 0.04 > 0.03) but no tyre peaks that low: a warning, as on load."""
    curve(D=0.04).to_csv(tmp_path / "t.csv", index=False)
    res = fit_tire_file(tmp_path / "t.csv")
    assert res["mu_peak"] == pytest.approx(0.04, rel=0.03)
    assert any(w.startswith("μ* = 0.04") and "implausible" in w for w in res["warnings"])
