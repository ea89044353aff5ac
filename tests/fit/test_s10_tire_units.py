"""Session 10 (s10b): tyre tables in the units rigs write — headers 'Fx [kN]', 'slip (%)', --force-unit lbf.

Conversion factors are the exact definitions (NIST SP 811), not pint's: 1 lbf = 4.4482216152605 N,
1 kgf = 9.80665 N, 1 kN = 1000 N, 1 % = 0.01. The data are an independent eq. 10 curve written here."""

import json
import re

import numpy as np
import pandas as pd
import pytest
from helpers import run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcal.fit.tire_io import fit_tire_file, read_tire_data, split_unit

FORCE = {"N": 1.0, "n": 1.0, "newton": 1.0, "kN": 1000.0, "kn": 1000.0, "lbf": 4.4482216152605,
         "kgf": 9.80665, "daN": 10.0}
SLIP = {"%": 0.01, "percent": 0.01, "-": 1.0, "ratio": 1.0}


def curve(seed: int = 0, n: int = 150) -> pd.DataFrame:
    """Braking and traction rows at three loads: eq. 10 (B 9, C 1.6, D 0.85, E 0.2) + 1 % noise, SI."""
    rng = np.random.default_rng(seed)
    k = rng.uniform(-0.6, 0.6, n)
    fz = rng.choice([15e3, 25e3, 35e3], n)
    b, c, d, e = 9.0, 1.6, 0.85, 0.2
    mu = d * np.sin(c * np.arctan(b * k - e * (b * k - np.arctan(b * k)))) + 0.01 * rng.standard_normal(n)
    return pd.DataFrame({"slip_ratio": k, "fx": mu * fz, "fz": fz})


SI = curve()


@pytest.fixture(scope="module")
def si_fit(tmp_path_factory):
    p = tmp_path_factory.mktemp("si") / "si.csv"
    SI.to_csv(p, index=False)
    return fit_tire_file(p)


def _header(base: str, unit: str, brackets: str, space: str) -> str:
    return f"{base}{space}{brackets[0]}{unit}{brackets[1]}"


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(slip_base=st.sampled_from(["slip", "Slip", "slip_ratio", "kappa", "KAPPA"]),
       slip_unit=st.sampled_from(sorted(SLIP)), fx_unit=st.sampled_from(sorted(FORCE)),
       fz_unit=st.sampled_from(sorted(FORCE)), brackets=st.sampled_from(["[]", "()"]),
       space=st.sampled_from(["", " ", "  "]), fx_base=st.sampled_from(["fx", "Fx", "FX"]))
def test_units_in_the_headers_give_the_si_fit(tmp_path, si_fit, slip_base, slip_unit, fx_unit, fz_unit, brackets,
                                              space, fx_base):
    df = pd.DataFrame({
        _header(slip_base, slip_unit, brackets, space): SI["slip_ratio"] / SLIP[slip_unit],
        _header(fx_base, fx_unit, brackets, space): SI["fx"] / FORCE[fx_unit],
        _header("Fz", fz_unit, brackets, space): SI["fz"] / FORCE[fz_unit],
    })
    p = tmp_path / "rig.csv"
    df.to_csv(p, index=False)
    res = fit_tire_file(p)
    for k in ("kappa_peak", "mu_peak", "B", "C", "D", "E"):
        assert res[k] == pytest.approx(si_fit[k], rel=1e-6), k
    assert res["fnomin"] == pytest.approx(float(np.median(SI["fz"])), rel=1e-9)  # N, whatever the table's unit
    assert res["fz_range"] == pytest.approx([SI["fz"].min(), SI["fz"].max()], rel=1e-9)
    assert res["units"] == {"slip": slip_unit, "fx": fx_unit, "fz": fz_unit}


@pytest.mark.parametrize("unit", ["kN", "lbf", "kgf"])
def test_force_unit_option_converts_loads_and_the_written_tir(tmp_path, capsys, si_fit, unit):
    """A US rig's lbf table once went through with FNOMIN 4.45× low in the .tir (μ is unit-free, loads are not)."""
    df = SI.copy()
    df["fx"] /= FORCE[unit]
    df["fz"] /= FORCE[unit]
    df["slip_ratio"] *= 100.0
    df = df.rename(columns={"slip_ratio": "slip_pct"})
    p = tmp_path / "rig.csv"
    df.to_csv(p, index=False)
    tir = tmp_path / "fit.tir"
    code, out, err = run_cli(["fit-tire", str(p), "--slip-col", "slip_pct", "--slip-unit", "%", "--force-unit",
                              unit, "-o", str(tir), "--json"], capsys)
    assert code == 0, err
    d = json.loads(out)
    assert d["kappa_peak"] == pytest.approx(si_fit["kappa_peak"], rel=1e-6)
    fnomin = float(re.search(r"^FNOMIN\s*=\s*(\S+)", tir.read_text(), re.M).group(1))
    assert fnomin == pytest.approx(float(np.median(SI["fz"])), rel=1e-9)
    fzmax = float(re.search(r"^FZMAX\s*=\s*(\S+)", tir.read_text(), re.M).group(1))
    assert fzmax == pytest.approx(35e3, rel=1e-9)


@pytest.mark.parametrize(("columns", "argv", "match"), [
    (["slip [%]", "fx [kN]", "fz [kN]"], ["--force-unit", "N"], "says its unit is 'kN' but --force-unit says 'N'"),
    (["slip_ratio", "fx", "fz"], ["--force-unit", "furlong"], "'furlong' is not a force unit"),
    (["slip [%]", "fx [kN]", "fz [parsec]"], [], "'parsec' is not a force unit"),
    (["slip [deg]", "fx", "fz"], [], "slip unit 'deg'"),
    (["slip [%]", "Slip [%]", "fx", "fz"], [], "could each be 'slip_ratio'"),
])
def test_unit_mistakes_are_one_line_errors(tmp_path, capsys, columns, argv, match):
    p = tmp_path / "t.csv"
    p.write_text(",".join(columns) + "\n" + "\n".join(",".join(["0.1"] + ["1000"] * (len(columns) - 1))
                                                      for _ in range(10)) + "\n")
    code, out, err = run_cli(["fit-tire", str(p), *argv], capsys)
    assert code == 2 and not out and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert match in err, err


def test_brackets_that_are_no_unit_give_way_to_the_option(tmp_path):
    df = SI.rename(columns={"fx": "fx (measured)", "fz": "fz (measured)"})
    p = tmp_path / "t.csv"
    (df.assign(**{"fx (measured)": df["fx (measured)"] / 1e3, "fz (measured)": df["fz (measured)"] / 1e3})
     .to_csv(p, index=False))
    data = read_tire_data(p, fx_col="fx (measured)", fz_col="fz (measured)", force_unit="kN")
    assert np.median(data.fz) == pytest.approx(float(np.median(SI["fz"])), rel=1e-9)


@given(st.text(alphabet=st.characters(blacklist_characters="[]()\n\r", blacklist_categories=("Cs",)),
               min_size=1, max_size=12).filter(lambda s: s.strip()),
       st.text(alphabet=st.characters(blacklist_characters="[]()\n\r", blacklist_categories=("Cs",)), max_size=6),
       st.sampled_from(["[]", "()"]))
def test_split_unit_takes_the_bracketed_tail(base, unit, brackets):
    name, got = split_unit(f"{base} {brackets[0]}{unit}{brackets[1]}")
    assert name == base.strip() and got == unit.strip()
    assert split_unit(base) == (base, None)
