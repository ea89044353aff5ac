"""Session 10 (s10b): braking-only tyre data (the G275 MSA files were measured braking only, slip −0.8…0).

The .tir side is checked against an independent MF 5.2 Fx0 written here from Pacejka (2006) 4.E9–4.E18 with
the coefficients read by a regex, not by tcal's parser."""

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers import run_cli
from scipy.optimize import minimize_scalar

from tcal.fit.tire_io import load_tire

REPO = Path(__file__).resolve().parents[2]
G275 = REPO / ".." / "shared" / "realdata" / "tir" / "chrono__335_65R22_5_G275MSA_95psi.tir"
needs_g275 = pytest.mark.skipif(not G275.exists(), reason="shared real data not mounted")


def _coeffs(path: Path) -> dict[str, float]:
    out = {}
    for line in path.read_text().splitlines():
        m = re.match(r"^\s*([A-Z][A-Z0-9_]*)\s*=\s*([-+0-9.eEdD]+)\s*(\$.*)?$", line)
        if m:
            out[m.group(1)] = float(m.group(2).replace("D", "E").replace("d", "e"))
    return out


def fx0_mf52(c: dict[str, float], kappa: np.ndarray | float, fz: float) -> np.ndarray:
    """Pure longitudinal force, MF 5.2, camber 0, all scaling factors 1 (as in the G275 files)."""
    dfz = (fz - c["FNOMIN"]) / c["FNOMIN"]
    cx, mux = c["PCX1"], c["PDX1"] + c["PDX2"] * dfz
    kx = fz * (c["PKX1"] + c["PKX2"] * dfz) * np.exp(c["PKX3"] * dfz)
    bx = kx / (cx * mux * fz)
    k = np.asarray(kappa, dtype=float) + c["PHX1"] + c["PHX2"] * dfz
    ex = (c["PEX1"] + c["PEX2"] * dfz + c["PEX3"] * dfz ** 2) * (1 - c["PEX4"] * np.sign(k))
    return mux * fz * np.sin(cx * np.arctan(bx * k - ex * (bx * k - np.arctan(bx * k)))) + fz * (
        c["PVX1"] + c["PVX2"] * dfz)


@needs_g275
@pytest.mark.parametrize("scale", [0.3, 0.6, 1.0, 1.4])
def test_g275_braking_peak_matches_an_independent_mf52_and_the_warning_says_so(scale):
    c = _coeffs(G275)
    fz = scale * c["FNOMIN"]
    r = minimize_scalar(lambda k: fx0_mf52(c, k, fz), bounds=(-0.8, -1e-4), method="bounded",
                        options={"xatol": 1e-12})
    curve = load_tire(G275, fz=fz)
    k = np.linspace(-0.8, 0.8, 801)
    assert np.max(np.abs(curve.force(k) - fx0_mf52(c, k, fz))) <= 1e-9 * fz
    assert curve.extras["kappa_peak_braking"] == pytest.approx(r.x, abs=1e-7)
    w = " ".join(curve.extras["warnings"])
    assert "extrapolated" in w and f"braking-side peak at κ = {r.x:.4g} is inside" in w


def _braking_table(path: Path, seed: int = 0) -> float:
    """Braking-only rows (slip −0.8…0, Fx < 0) of eq. 10 with B 10, C 1.5, D 0.9, E −1; returns the true κ*."""
    b, c, d, e = 10.0, 1.5, 0.9, -1.0
    rng = np.random.default_rng(seed)
    k = np.linspace(-0.8, 0.0, 120)
    fz = np.full(k.size, 20e3)
    mu = d * np.sin(c * np.arctan(b * k - e * (b * k - np.arctan(b * k))))
    pd.DataFrame({"slip_ratio": k, "fx": (mu + 0.005 * rng.standard_normal(k.size)) * fz, "fz": fz}).to_csv(
        path, index=False)
    x = minimize_scalar(lambda x: -np.sin(c * np.arctan(x - e * (x - np.arctan(x)))), bounds=(1e-6, 100),
                        method="bounded", options={"xatol": 1e-12}).x
    return x / b


def test_a_fit_of_braking_only_data_says_kappa_star_is_the_mirror_and_its_json_agrees(tmp_path, capsys):
    """fit-tire said κ* was inside the data (|κ| folded) while loading its FIT.json said 'outside the fit's
    measured slip range: extrapolated' at every load; now both say the same: measured, on the braking side."""
    data = tmp_path / "brake.csv"
    k_true = _braking_table(data)
    fit = tmp_path / "fit.json"
    code, out, err = run_cli(["fit-tire", str(data), "-o", str(fit), "--json"], capsys)
    assert code == 0, err
    d = json.loads(out)
    assert d["peak_in_data"] is True
    assert d["kappa_peak"] == pytest.approx(k_true, abs=0.003)  # the traction-side value, from braking data
    assert any("mirror of the braking-side peak" in w for w in d["warnings"])
    code, out, err = run_cli(["tire-info", str(fit), "--fz", "20000", "--json"], capsys)
    info = json.loads(out)
    assert not any("outside the fit's measured slip range" in w for w in info["warnings"]), info["warnings"]
    assert any("mirror of the braking-side peak" in w for w in info["warnings"])


def test_traction_data_stopping_before_the_peak_still_have_no_peak(tmp_path, capsys):
    """The mirror note needs the braking side measured past −κ*: traction data up to 0.05 are unchanged."""
    b, c, d, e = 10.0, 1.5, 0.9, -1.0
    k = np.linspace(-0.05, 0.05, 60)
    mu = d * np.sin(c * np.arctan(b * k - e * (b * k - np.arctan(b * k))))
    p = tmp_path / "short.csv"
    pd.DataFrame({"slip_ratio": k, "mu": mu + 0.002 * np.random.default_rng(1).standard_normal(k.size)}).to_csv(
        p, index=False)
    code, out, err = run_cli(["fit-tire", str(p), "--json"], capsys)
    d = json.loads(out)
    assert d["peak_in_data"] is False and not any("mirror" in w for w in d["warnings"])


@needs_g275
def test_mf61_fit_of_the_g275_braking_tests_follows_its_load_dependent_curvature(tmp_path, capsys):
    """Braking data of the real tyre (independent MF 5.2, 1 % noise) at 0.5, 1 and 1.4 FNOMIN: the tyre's
    curvature moves with load (PEX2 = −3.1); without PEX2 the mf61 fit put κ* 0.0077 low at half load and
    0.0069 high at 1.4 FNOMIN. Checked against the independent braking peak at each load."""
    c = _coeffs(G275)
    fn = c["FNOMIN"]
    rng = np.random.default_rng(3)
    rows = []
    for s in (0.5, 1.0, 1.4):
        k = np.linspace(-0.8, 0.0, 80)
        fx = fx0_mf52(c, k, s * fn) + 0.01 * s * fn * rng.standard_normal(k.size)
        rows.append(pd.DataFrame({"slip_ratio": k, "fx": fx, "fz": s * fn}))
    data = tmp_path / "g275.csv"
    pd.concat(rows).to_csv(data, index=False)
    fit = tmp_path / "fit.json"
    code, out, err = run_cli(["fit-tire", str(data), "--load-model", "mf61", "--fnomin", repr(fn), "-o", str(fit),
                              "--json"], capsys)
    assert code == 0, err
    lc = json.loads(out)["load_coefficients"]
    assert -4.5 < lc["PEX2"] < -1.5, lc  # the file's −3.1, not 0
    for s in (0.5, 1.0, 1.4):
        fz = s * fn
        peak = minimize_scalar(lambda k, fz=fz: fx0_mf52(c, k, fz), bounds=(-0.8, -1e-4), method="bounded",
                               options={"xatol": 1e-12}).x
        curve = load_tire(fit, fz=fz)
        assert curve.kappa_peak == pytest.approx(-peak, abs=0.004), (s, curve.kappa_peak, -peak)
        k = np.linspace(-0.8, 0.0, 200)
        assert np.max(np.abs(curve.mu(k) - fx0_mf52(c, k, fz) / fz)) < 0.008


def test_the_plot_of_braking_data_says_where_kappa_star_is_marked(tmp_path, monkeypatch):
    """The marker sits at (−κ*, −μ*) on braking-only data while the legend gave +κ*: it now says so."""
    import tcal.toolkit.atomic as atomic
    from tcal.fit.tire_io import fit_tire_file

    seen = {}

    def capture(fig, path, *a, **kw):
        ax = fig.axes[0]
        seen["labels"] = [t.get_text() for t in ax.get_legend().get_texts()]
        seen["markers"] = [line.get_xydata()[0].tolist() for line in ax.get_lines() if line.get_marker() == "o"]

    monkeypatch.setattr(atomic, "save_figure", capture)
    data = tmp_path / "brake.csv"
    k_true = _braking_table(data)
    fit_tire_file(data, plot=str(tmp_path / "fit.png"))
    (x, y), = seen["markers"]
    assert x == pytest.approx(-k_true, abs=0.003) and y < 0
    assert any("marked at −κ*, −μ*: braking data" in t for t in seen["labels"]), seen["labels"]
