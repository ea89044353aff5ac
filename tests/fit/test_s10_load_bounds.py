"""Session 10 (s10b, audit13 #6, #11): wheel loads read in the wrong force unit are refused both ways.

`--force-unit kN` on a table in newtons once gave 9 MN wheel loads and a .tir with FNOMIN 9e6, exit 0. The bound is
physics, not the code: the machines tcal is made for (2–20 t) carry 5–50 kN per wheel, a loaded 100 t dump truck
about 170 kN; 500 kN is refused. The data are an independent eq. 10 curve written here, in N."""

import numpy as np
import pandas as pd
import pytest
from helpers import run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcal.fit.tire_io import check_units

HEAVIEST_PLAUSIBLE = 500e3  # N per wheel


def table(load_scale: float = 1.0, n: int = 60) -> pd.DataFrame:
    """Eq. 10 (B 9, C 1.6, D 0.85, E 0.2) rows at 15/25/35 kN × `load_scale`, forces in N."""
    rng = np.random.default_rng(1)
    k = rng.uniform(-0.5, 0.5, n)
    fz = rng.choice([15e3, 25e3, 35e3], n) * load_scale
    b, c, d, e = 9.0, 1.6, 0.85, 0.2
    mu = d * np.sin(c * np.arctan(b * k - e * (b * k - np.arctan(b * k))))
    return pd.DataFrame({"slip_ratio": k, "fx": mu * fz, "fz": fz})


def one_line_error(argv, capsys) -> str:
    code, out, err = run_cli(argv, capsys)
    assert code == 2 and not out, (code, out, err)
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(scale=st.floats(0.05, 10.0))
def test_newtons_read_as_kilonewtons_are_refused_and_newtons_offered(tmp_path_factory, capsys, scale):
    """Every load from 750 N to 350 kN, in N, read with --force-unit kN is ×1000 too heavy: refused, and N named."""
    df = table(scale)
    assert df["fz"].median() * 1e3 > HEAVIEST_PLAUSIBLE  # the premise: read in kN, no wheel carries that
    p = tmp_path_factory.mktemp("kn") / "t.csv"
    df.to_csv(p, index=False)
    tir = p.with_name("fit.tir")
    err = one_line_error(["fit-tire", str(p), "--force-unit", "kN", "-o", str(tir)], capsys)
    assert "heavier than any tyre test" in err and "--force-unit N" in err, err
    assert not tir.exists()
    # read in N (what they are) the same loads pass the check
    check_units(df["slip_ratio"].to_numpy(), (df["fx"] / df["fz"]).to_numpy(), df["fz"].to_numpy(), None, "t")


def test_the_shipped_table_with_force_unit_kn_is_refused(capsys):
    err = one_line_error(["fit-tire", "sample_logs/tyre_test.csv", "--force-unit", "kN"], capsys)
    assert "median 9e+06 N" in err and "--force-unit kN" in err and "give --force-unit N" in err, err


@pytest.mark.parametrize("fz_scale", [1.0, 1 / 30])
def test_a_kn_header_over_newtons_blames_fz_not_fx(tmp_path, capsys, fz_scale):
    """'fz [kN]' over loads in N, fx [N]: fz is 1000× too heavy (μ 1000× too small). The hint was the reverse,
    "fx in kN while fz is in N?". At 1/30 scale the loads stay under the bound and only μ shows it."""
    df = table()
    df["fz"] *= fz_scale
    df["fx"] *= fz_scale
    df.columns = ["slip_ratio", "fx [N]", "fz [kN]"]
    assert df["fz [kN]"].median() * 1e3 * (1 / fz_scale) > HEAVIEST_PLAUSIBLE
    p = tmp_path / "mixed.csv"
    df.to_csv(p, index=False)
    err = one_line_error(["fit-tire", str(p)], capsys)
    assert "fz in N although header 'fz [kN]' says kN?" in err, err
    assert "fx in kN" not in err


def test_heavy_loads_in_a_unit_nothing_makes_plausible(tmp_path, capsys):
    df = table()
    df["fz"] *= 1e3  # fz in mN, fx in N
    p = tmp_path / "mn.csv"
    df.to_csv(p, index=False)
    err = one_line_error(["fit-tire", str(p)], capsys)
    assert "heavier than any tyre test" in err and "fz in a smaller unit than fx" in err, err


def test_force_unit_on_a_mu_table_and_a_heavy_fnomin_are_refused(tmp_path, capsys):
    df = table()
    p = tmp_path / "mu.csv"
    pd.DataFrame({"slip_ratio": df["slip_ratio"], "mu": df["fx"] / df["fz"]}).to_csv(p, index=False)
    err = one_line_error(["fit-tire", str(p), "--force-unit", "kN"], capsys)
    assert "the table gives μ (column 'mu'), not forces" in err, err
    err = one_line_error(["fit-tire", str(p), "--fnomin", "9e6"], capsys)  # 9 MN: kN written as N × 1000
    assert "heavier than any tyre test's wheel load" in err, err


@pytest.mark.parametrize(("header", "argv"), [
    ("slip [%]", ["--slip-unit", "ratio"]), ("slip [-]", ["--slip-unit", "%"]),
])
def test_a_slip_unit_against_the_header_is_refused(tmp_path, capsys, header, argv):
    df = table().rename(columns={"slip_ratio": header})
    p = tmp_path / "s.csv"
    df.to_csv(p, index=False)
    err = one_line_error(["fit-tire", str(p), *argv], capsys)
    assert f"says its unit is {header.split('[')[1][:-1]!r} but --slip-unit says" in err, err


def test_the_column_help_does_not_fix_the_unit_to_newtons(capsys):
    code, out, _ = run_cli(["fit-tire", "--help"], capsys)
    assert code == 0
    flat = "".join(out.split())  # click wraps, even inside "--force-unit"
    assert "Longitudinalforcecolumn,N." not in flat and "Wheelloadcolumn,N." not in flat
    assert "Longitudinalforcecolumn(unit:--force-unit" in flat and "Wheelloadcolumn(unit:--force-unit" in flat
