"""The .tir reader and Fx0 against an independent, plainly written MF 5.2 formula on the real files."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from tcal.fit.tir import LongitudinalMF, at_load, format_tir, fx0, load_tir, parse_tir, read_tir
from tcal.fit.tire_io import curve_from_tir_params, load_tire
from tcal.toolkit.errors import TcalError

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "tir"
FILES = sorted(REAL.glob("*.tir")) if REAL.is_dir() else []
needs_real = pytest.mark.skipif(not FILES, reason="shared real .tir files not present")


def plain_values(path: Path) -> dict[str, float]:
    """Every numeric KEY = value of a .tir, read with one regex (independent of tcal's parser)."""
    out = {}
    for line in path.read_text(errors="replace").splitlines():
        m = re.match(r"^\s*([A-Z0-9_]+)\s*=\s*([-+0-9.eEdD]+)\s*(\$.*)?$", line)
        if m:
            out[m.group(1)] = float(m.group(2))
    return out


def mf52_fx0(v: dict[str, float], kappa: float, fz: float) -> float:
    """Pacejka (2006) 4.E9–4.E18, MF 5.2 longitudinal pure slip, camber 0, scalar math only."""
    g = lambda k, d=1.0: v.get(k, d)  # noqa: E731
    fz0 = g("FNOMIN") * g("LFZO")
    dfz = (fz - fz0) / fz0
    shx = (g("PHX1", 0) + g("PHX2", 0) * dfz) * g("LHX")
    kx = kappa + shx
    cx = g("PCX1") * g("LCX")
    mux = (g("PDX1") + g("PDX2", 0) * dfz) * g("LMUX")
    dx = mux * fz
    sgn = 1.0 if kx > 0 else (-1.0 if kx < 0 else 0.0)
    ex = (g("PEX1", 0) + g("PEX2", 0) * dfz + g("PEX3", 0) * dfz ** 2) * (1 - g("PEX4", 0) * sgn) * g("LEX")
    ex = min(ex, 1.0)
    kxk = fz * (g("PKX1") + g("PKX2", 0) * dfz) * math.exp(g("PKX3", 0) * dfz) * g("LKX")
    bx = kxk / (cx * dx)
    svx = fz * (g("PVX1", 0) + g("PVX2", 0) * dfz) * g("LVX") * g("LMUX")
    return dx * math.sin(cx * math.atan(bx * kx - ex * (bx * kx - math.atan(bx * kx)))) + svx


@needs_real
@pytest.mark.parametrize("path", FILES, ids=[f.name for f in FILES])
def test_real_tir_fx0_matches_independent_mf52(path, capsys):
    p = load_tir(path)
    v = plain_values(path)
    assert p.fnomin == v["FNOMIN"] and p.pdx1 == v["PDX1"]
    kappas = np.linspace(-1.0, 1.0, 81)
    loads = np.linspace(0.3, 2.0, 9) * v["FNOMIN"]
    ours = fx0(p, kappas[:, None], loads[None, :])
    ref = np.array([[mf52_fx0(v, float(k), float(fz)) for fz in loads] for k in kappas])
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-9)
    curve = curve_from_tir_params(p)
    # κ* by bounded scalar optimisation of the plain formula, to 1e-10.
    r = minimize_scalar(lambda k: -mf52_fx0(v, k, v["FNOMIN"]), bounds=(1e-6, 1.0), method="bounded",
                        options={"xatol": 1e-10})
    assert abs(curve.kappa_peak - r.x) < 1e-7  # objective is flat at the optimum: xatol is on κ
    assert abs(curve.mu_peak - (-r.fun) / v["FNOMIN"]) < 1e-12
    b, c, d, e = curve.coefficients
    with capsys.disabled():
        print(f"\n{path.name}: mf_version={curve.mf_version} B={b:.6g} C={c:.6g} D={d:.6g} E={e:.6g} "
              f"kappa_peak={curve.kappa_peak:.6g} mu_peak={curve.mu_peak:.6g}")
    assert math.isclose(c, v["PCX1"]) and math.isclose(d, v["PDX1"])


@needs_real
def test_real_tir_family_and_version():
    by_name = {f.name: load_tir(f) for f in FILES}
    gy = next(p for n, p in by_name.items() if "95psi" in n)
    bus = next(p for n, p in by_name.items() if "CityBus" in n)
    assert gy.family == "MF5.2" and gy.mf_version == "5"
    assert bus.family == "PAC2002" and bus.mf_version == "PAC2002"
    assert read_tir(FILES[0]).tables["SHAPE"][0] == [1.0, 0.0]


@needs_real
def test_shifted_curve_peak_is_exact():
    """CityBus has SHx, SVx ≠ 0 and PEX4 ≠ 0: κ*, μ* of the full curve, checked numerically."""
    path = next(f for f in FILES if "CityBus" in f.name)
    for fz in (10000.0, 35000.0, 60000.0):
        c = load_tire(path, fz=fz)
        assert c.extras["SHx"] != 0.0 and "shifted" in c.peak_method
        r = minimize_scalar(lambda k, c=c: -float(c.mu(k)), bounds=(1e-6, 1.0), method="bounded",
                            options={"xatol": 1e-10})
        assert abs(c.kappa_peak - r.x) < 1e-7
        assert float(c.mu(c.kappa_peak)) == pytest.approx(c.mu_peak, abs=1e-14)
        assert float(c.mu(c.kappa_peak)) >= -r.fun - 1e-15


def test_mf61_lmux_prime_and_pressure_terms_at_nominal():
    p = LongitudinalMF(fnomin=5000.0, pcx1=1.6, pdx1=1.0, pkx1=20.0, pvx1=0.01, lmux=0.8, ppx1=0.5, ppx3=0.3,
                       family="MF6.1")
    lp = at_load(p, 5000.0)
    assert lp.D == pytest.approx(0.8)  # pressure terms vanish at nominal pressure
    assert lp.svx_per_fz == pytest.approx(0.01 * 10 * 0.8 / (1 + 9 * 0.8))  # λ'μx, Aμ = 10
    assert at_load(p, 5000.0, dpi=0.1).D == pytest.approx(0.8 * 1.03)
    q = LongitudinalMF(**{**p.__dict__, "family": "MF5.2"})
    assert at_load(q, 5000.0).svx_per_fz == pytest.approx(0.01 * 0.8)


def test_format_parse_round_trip_is_exact():
    p = LongitudinalMF(fnomin=8765.4321, pcx1=1.5546123456789, pdx1=0.62, pdx2=-0.0712345, pex1=0.123456789012,
                       pkx1=3.18 * 1.5546 * 0.62, pkx2=0.3333333333333333, pkx3=-0.1)
    q = parse_tir(format_tir(p, fzmin=1000.0, fzmax=2e4), "x.tir")
    from tcal.fit.tir import longitudinal_from_tir

    r = longitudinal_from_tir(q)
    for name in ("fnomin", "pcx1", "pdx1", "pdx2", "pex1", "pkx1", "pkx2", "pkx3"):
        assert getattr(r, name) == getattr(p, name)
    assert r.mf_version == "61" and r.family == "MF6.1"


MINIMAL = """[MODEL]
FITTYP = 61
[VERTICAL]
FNOMIN = 4000
[LONGITUDINAL_COEFFICIENTS]
PCX1 = 1.6
PDX1 = 1.0
PKX1 = 20
"""


@pytest.mark.parametrize(("text", "pattern"), [
    (MINIMAL.replace("PDX1 = 1.0", "PDX1 = 1.0.3"), r"line 7: cannot read the value of PDX1"),
    (MINIMAL.replace("PDX1 = 1.0", "PDX1 1.0"), r"line 7: expected KEY = value"),
    (MINIMAL.replace("PDX1 = 1.0", "PDX1 = 'abc'"), r"line 7: PDX1 must be a number"),
    (MINIMAL.replace("PKX1 = 20", ""), r"missing required key PKX1"),
    (MINIMAL + "PCX1 = 2\n", r"line 9: PCX1 given twice"),
    ("FNOMIN = 3\n" + MINIMAL, r"line 1: FNOMIN appears before any"),
    ("hello world\n", r"line 1"),
    (MINIMAL.replace("FNOMIN = 4000", "FNOMIN = -4000"), r"line 4: FNOMIN must be > 0"),
])
def test_malformed_tir_names_the_line(tmp_path, text, pattern):
    f = tmp_path / "bad.tir"
    f.write_text(text)
    with pytest.raises(TcalError, match=pattern) as exc:
        load_tir(f)
    assert str(f) in str(exc.value) and "\n" not in str(exc.value)


def test_comments_and_fortran_exponents():
    t = parse_tir("$ header\n[A]\nX = 1.5D+01 $ comment ! more\nS = 'a $ b' $ c\nW = YES\n{x y}\n1 2\n", "t")
    assert t.find("X").value == 15.0 and t.find("S").value == "a $ b" and t.find("W").value == "YES"
    assert t.tables["A"] == [[1.0, 2.0]]


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(values=st.dictionaries(st.from_regex(r"[A-Z][A-Z0-9_]{0,11}", fullmatch=True), finite, min_size=1,
                              max_size=12),
       pad=st.sampled_from(["", " ", "   "]), comment=st.sampled_from(["", " $ note", "  ! x"]),
       exp_style=st.sampled_from(["repr", "fortran"]))
def test_parser_reads_back_any_written_numbers(values, pad, comment, exp_style):
    lines = ["! header", "[SECTION_A]"]
    for k, v in values.items():
        text = repr(v) if exp_style == "repr" else f"{v:.16E}".replace("E", "D")
        lines.append(f"{pad}{k}{pad}={pad}{text}{comment}")
    tir = parse_tir("\n".join(lines), "h.tir")
    for i, (k, v) in enumerate(values.items()):
        entry = tir.find(k)
        assert entry.line == i + 3
        assert entry.value == (v if exp_style == "repr" else float(f"{v:.16E}"))


coef = st.floats(-5.0, 5.0, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(fnomin=st.floats(100.0, 1e5), pcx1=st.floats(1.05, 2.5), pdx1=st.floats(0.2, 1.5), pdx2=coef,
       pex1=st.floats(-5.0, 1.0), pex2=coef, pkx1=st.floats(1.0, 50.0), pkx2=coef, pkx3=coef,
       phx1=st.floats(-0.01, 0.01), pvx1=st.floats(-0.01, 0.01))
def test_written_tir_reproduces_fx0(fnomin, pcx1, pdx1, pdx2, pex1, pex2, pkx1, pkx2, pkx3, phx1, pvx1):
    from tcal.fit.tir import longitudinal_from_tir

    p = LongitudinalMF(fnomin=fnomin, pcx1=pcx1, pdx1=pdx1, pdx2=pdx2, pex1=pex1, pex2=pex2, pkx1=pkx1,
                       pkx2=pkx2, pkx3=pkx3, phx1=phx1, pvx1=pvx1)
    q = longitudinal_from_tir(parse_tir(format_tir(p), "w.tir"))
    k = np.linspace(-1.0, 1.0, 21)
    fz = fnomin * np.array([0.8, 1.0, 1.2])
    np.testing.assert_array_equal(fx0(q, k[:, None], fz[None, :]), fx0(p, k[:, None], fz[None, :]))


@needs_real
def test_fit_recovers_real_tyre_from_braking_only_data():
    """Data drawn from the measured G275 (95 psi, braking −0.8…0, load-dependent E) with 2 % noise:
    the mf61 fit finds that tyre's κ* within 0.02 and μ* within 2 % at FNOMIN (odd symmetry of eq. 10)."""
    from tcal.fit.magic_formula import fit_mu

    path = next(f for f in FILES if "95psi" in f.name)
    p = load_tir(path)
    rng = np.random.default_rng(12)
    k = rng.uniform(-0.8, 0.0, 600)
    fz = rng.uniform(0.35, 1.4, 600) * p.fnomin
    mu = fx0(p, k, fz) / fz + rng.normal(0.0, 0.02, k.size)
    ref = curve_from_tir_params(p)
    res = fit_mu(k, mu, fz, load_model="mf61", fnomin=p.fnomin)
    assert abs(res.values["kappa_peak"] - ref.kappa_peak) < 0.02
    assert abs(res.values["mu_peak"] / ref.mu_peak - 1.0) < 0.02
    assert res.values["D"] == pytest.approx(p.pdx1, rel=0.02)
