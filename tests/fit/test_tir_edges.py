"""The .tir reader on files written by other tools: empty values, no drive-side peak, the valid slip range;
FIT.json numbers checked on load."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from helpers import run_cli

from tcal.cli.main import cli
from tcal.fit.tir import load_tir
from tcal.fit.tire_io import load_tire, require_traction_peak, tire_info
from tcal.toolkit.errors import TcalError

DATA = Path(__file__).resolve().parents[1] / "data"
CAR = DATA / "car_mf61_matlab.tir"
REAL = Path("/work/shared/realdata/tir")
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason="shared real .tir files not present")


def plain(path: Path) -> dict[str, float]:
    """Numeric KEY = value pairs read with str.partition (independent of tcal's parser); empty values skipped."""
    out = {}
    for line in path.read_text().splitlines():
        key, eq, val = line.partition("=")
        if eq and val.strip() and not key.strip().startswith(("$", "!")):
            try:
                out[key.strip()] = float(val.split("$")[0])
            except ValueError:
                pass
    return out


def fx0_plain(v: dict[str, float], kappa: float, fz: float) -> float:
    """Pacejka (2006) 4.E9–4.E18 at camber 0, nominal pressure, all λ = 1 (so MF 6.1's λ'μx = 1 too)."""
    g = lambda k: v.get(k, 0.0)  # noqa: E731
    dfz = (fz - v["FNOMIN"]) / v["FNOMIN"]
    kx = kappa + g("PHX1") + g("PHX2") * dfz
    c = v["PCX1"]
    d = (v["PDX1"] + g("PDX2") * dfz) * fz
    e = min((g("PEX1") + g("PEX2") * dfz + g("PEX3") * dfz ** 2) * (1 - g("PEX4") * math.copysign(1, kx)), 1.0)
    k = fz * (v["PKX1"] + g("PKX2") * dfz) * math.exp(g("PKX3") * dfz)
    b = k / (c * d)
    sv = fz * (g("PVX1") + g("PVX2") * dfz)
    return d * math.sin(c * math.atan(b * kx - e * (b * kx - math.atan(b * kx)))) + sv


def test_matlab_empty_values_read_as_absent_and_the_curve_is_exact():
    v = plain(CAR)
    p = load_tir(CAR)
    assert p.kpumin == -1.5 and p.kpumax == 1.5 and p.fzmax == 10000.0
    curve = load_tire(CAR, fz=4000.0)
    for k in (-0.3, -0.05, 0.0, 0.02, 0.12, 0.5, 1.2):
        assert curve.mu(k) * 4000.0 == pytest.approx(fx0_plain(v, k, 4000.0), rel=1e-12, abs=1e-9)


def test_empty_required_value_names_its_line(tmp_path):
    text = CAR.read_text().replace("PKX1                     =21.687", "PKX1                     =")
    bad = tmp_path / "bad.tir"
    bad.write_text(text)
    line = next(i for i, s in enumerate(text.splitlines(), 1) if s.startswith("PKX1"))
    with pytest.raises(TcalError, match=f"line {line}: required key PKX1 has no value"):
        load_tir(bad)


def test_no_traction_side_peak_at_twice_fnomin_is_said_with_the_best_mu():
    v = plain(CAR)
    d = tire_info(CAR, fz=8000.0)  # 2 × FNOMIN, below FZMAX = 10 000 N
    assert d["traction_peak"] is False and d["B"] < 0
    assert math.isnan(d["kappa_peak"]) and math.isnan(d["mu_peak"])
    grid = np.linspace(1e-6, 1.5, 20001)
    ref = np.array([fx0_plain(v, k, 8000.0) for k in grid]) / 8000.0
    assert np.all(ref < 0)  # Fx0 < 0 for every κ > 0: the case of the issue
    assert d["best_mu_traction"] == pytest.approx(ref.max(), abs=1e-5)
    assert d["best_mu_traction_kappa"] == pytest.approx(grid[ref.argmax()], abs=1e-3)
    assert any("no traction-side peak at Fz = 8000 N" in w for w in d["warnings"])
    with pytest.raises(TcalError, match="no traction-side peak"):
        require_traction_peak(load_tire(CAR, fz=8000.0))
    assert require_traction_peak(load_tire(CAR, fz=4000.0)).kappa_peak > 0


def test_tire_info_cli_warns_and_prints_no_number_for_the_missing_peak():
    r = CliRunner().invoke(cli, ["tire-info", str(CAR), "--fz", "8000", "--json"])
    assert r.exit_code == 0
    d = json.loads(r.stdout)
    assert d["kappa_peak"] is None and d["mu_peak"] is None and d["traction_peak"] is False
    assert "no traction-side peak" in r.stderr


@needs_real
def test_kappa_star_outside_kpumin_kpumax_says_it_extrapolates():
    gy = load_tire(REAL / "chrono__335_65R22_5_G275MSA_95psi.tir")  # braking-only data: KPUMAX = 0
    assert gy.kappa_peak > 0 and any("extrapolated" in w and "KPUMIN..KPUMAX" in w for w in gy.extras["warnings"])
    bus = load_tire(REAL / "chrono__CityBus_Pac02Tire.tir")  # KPUMIN..KPUMAX = ±1.5 holds κ*
    assert not bus.extras["warnings"]


@pytest.mark.parametrize("field,value,msg", [
    ("B", float("nan"), "B must be finite"), ("D", -0.6, "D = -0.6 is outside"), ("E", 5.0, "E = 5 is outside"),
    ("D", 10.0, "percent, or swapped fx/fz"), ("C", "x", "C must be a number"),
])
def test_fit_json_numbers_are_checked_on_load(tmp_path, capsys, field, value, msg):
    doc = {"B": 8.0, "C": 1.6, "D": 0.8, "E": 0.2, field: value}
    p = tmp_path / "fit.json"
    p.write_text(json.dumps(doc))  # json writes NaN as a bare NaN token, which Python's reader accepts
    before = p.read_bytes()
    with pytest.raises(TcalError, match=msg):
        load_tire(p)
    code, out, err = run_cli(["tire-info", str(p)], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and msg.split(" ")[0] in err and not out
    assert p.read_bytes() == before


def test_a_surface_a_single_fit_does_not_have_is_refused(tmp_path):
    p = tmp_path / "fit.json"
    p.write_text(json.dumps({"B": 8.0, "C": 1.6, "D": 0.8, "E": 0.2}))
    with pytest.raises(TcalError, match="no surface 'ice' in a single-surface fit"):
        load_tire(p, surface="ice")
    assert load_tire(p).kappa_peak > 0
