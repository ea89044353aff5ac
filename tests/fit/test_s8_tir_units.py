"""Session 8 (audit 9, findings 2, 8, 17, 21, 29): a .tir's [UNITS] are converted to SI, broken coefficients are
named, implausible peaks warn, a FIT.json warns outside its measured ranges like the .tir written from it, and
files that are not tyre files say what they look like."""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tcal.fit.tir import LongitudinalMF, format_tir, load_tir
from tcal.fit.tire_io import load_tire, tire_info
from tcal.toolkit.errors import TcalError

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "tir"
CITYBUS = REAL / "chrono__CityBus_Pac02Tire.tir"
FILES = sorted(REAL.glob("*.tir")) if REAL.is_dir() else []
needs_real = pytest.mark.skipif(not CITYBUS.is_file(), reason="shared real .tir files not present")

#: a load-dependent tyre (MF 6.1 layout) with a load range, written by tcal's own writer in SI
P = LongitudinalMF(fnomin=20000.0, pcx1=1.6, pdx1=0.9, pdx2=-0.2, pkx1=22.0, pkx2=6.0, pkx3=0.05, pex1=0.2,
                   fzmin=4000.0, fzmax=30000.0)
SI_TEXT = format_tir(P, unloaded_radius=0.8, fzmin=4000.0, fzmax=30000.0)


def _set(text: str, key: str, value: str) -> str:
    """`text` with the value of KEY replaced (the first `KEY = …` line), asserting that it was there."""
    new, n = re.subn(rf"(?m)^({key}\s*=\s*)\S+", lambda m: m.group(1) + value, text, count=1)
    assert n == 1, key
    return new


def _scaled(text: str, force: str, f_div: float, length: str, l_mul: float) -> str:
    """A copy in other units: forces ÷ f_div under FORCE = force, lengths × l_mul under LENGTH = length."""
    vals = {k: float(re.search(rf"(?m)^{k}\s*=\s*(\S+)", text).group(1))
            for k in ("FNOMIN", "FZMIN", "FZMAX", "UNLOADED_RADIUS")}
    out = _set(_set(text, "FORCE", f"'{force}'"), "LENGTH", f"'{length}'")
    for k in ("FNOMIN", "FZMIN", "FZMAX"):
        out = _set(out, k, repr(vals[k] / f_div))
    return _set(out, "UNLOADED_RADIUS", repr(vals["UNLOADED_RADIUS"] * l_mul))


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# ----------------------------------------------------------------------------------------------- [UNITS]

@pytest.mark.parametrize("force,length", [("kN", "mm"), ("KILONEWTON", "Millimeter"), ("kn", "MM")])
def test_kn_mm_copy_gives_the_si_curve(tmp_path, force, length):
    si = _write(tmp_path, "si.tir", SI_TEXT)
    kn = _write(tmp_path, "kn.tir", _scaled(SI_TEXT, force, 1000.0, length, 1000.0))
    b = load_tir(kn)
    assert b.fnomin == pytest.approx(20000.0, rel=1e-12) and b.fzmax == pytest.approx(30000.0, rel=1e-12)
    k = np.linspace(-0.6, 0.6, 25)
    for fz in (6000.0, 9000.0, 20000.0):
        ca, cb = load_tire(si, fz=fz), load_tire(kn, fz=fz)
        np.testing.assert_allclose(cb.mu(k), ca.mu(k), rtol=1e-12, atol=1e-15)
        assert cb.kappa_peak == pytest.approx(ca.kappa_peak, rel=1e-12)
        assert cb.extras["warnings"] == ca.extras["warnings"] == []
    # read as if in N (the old behaviour) the load would be 20 N, far outside FZMIN..FZMAX: no warning now
    assert load_tire(kn).fz == pytest.approx(20000.0)


@needs_real
def test_kn_mm_copy_of_the_citybus_file_gives_the_same_curve(tmp_path):
    text = CITYBUS.read_text(errors="replace")
    kn = _write(tmp_path, "citybus_kn.tir", _scaled(text, "kN", 1000.0, "mm", 1000.0))
    k = np.linspace(-0.5, 0.5, 21)
    for fz in (None, 8800.0, 30000.0):
        ref, got = load_tire(CITYBUS, fz=fz), load_tire(kn, fz=fz)
        assert got.fz == pytest.approx(ref.fz, rel=1e-12)
        np.testing.assert_allclose(got.mu(k), ref.mu(k), rtol=1e-12, atol=1e-15)
        assert (got.kappa_peak, got.mu_peak) == pytest.approx((ref.kappa_peak, ref.mu_peak), rel=1e-12)


@pytest.mark.skipif(not FILES, reason="shared real .tir files not present")
@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_real_si_files_read_as_without_units(tmp_path, path):
    """The real files declare SI ('meter', 'newton', 'radian(s)', 'kg', 'second', 'pascal'): their numbers are
    those of the same file with the [UNITS] block removed (SI assumed)."""
    text = path.read_text(errors="replace")
    bare = re.sub(r"(?ms)^\[UNITS\].*?(?=^\[)", "", text)
    assert "[UNITS]" not in bare
    a, b = load_tir(path), load_tir(_write(tmp_path, "bare.tir", bare))
    assert a == replace(b, source=a.source)


@pytest.mark.parametrize("key,value", [("FORCE", "furlong"), ("FORCE", "bogus_unit"), ("LENGTH", "newton"),
                                       ("ANGLE", "meter"), ("MASS", "second"), ("TIME", "kg")])
def test_unknown_or_wrong_kind_unit_is_an_error_naming_key_and_line(tmp_path, key, value):
    text = _set(SI_TEXT, key, f"'{value}'")
    line = next(i for i, s in enumerate(text.splitlines(), 1) if s.startswith(key))
    with pytest.raises(TcalError, match=rf"line {line}: \[UNITS\] {key} = '{value}'"):
        load_tir(_write(tmp_path, "u.tir", text))


def test_other_unit_spellings_are_accepted(tmp_path):
    text = SI_TEXT
    for key, value in (("ANGLE", "'deg'"), ("TIME", "'SECOND'"), ("MASS", "'Kilogram'"), ("FORCE", "'N'")):
        text = _set(text, key, value)
    assert load_tir(_write(tmp_path, "s.tir", text)).fnomin == 20000.0
    lbf = _scaled(SI_TEXT, "lbf", 4.4482216152605, "inch", 1 / 0.0254)
    assert load_tir(_write(tmp_path, "lbf.tir", lbf)).fnomin == pytest.approx(20000.0, rel=1e-12)


# ------------------------------------------------------------------------------------- coefficient checks

@pytest.mark.parametrize("value", ["0", "-1.2", "2.5"])
def test_bad_pcx1_names_pcx1_and_its_range(tmp_path, value):
    path = _write(tmp_path, "c.tir", _set(SI_TEXT, "PCX1", value))
    with pytest.raises(TcalError, match=r"PCX1 = .*Cx = PCX1·LCX = .* must be in \(0, 2\]"):
        load_tire(path)


def test_bad_pdx1_names_the_friction_coefficients(tmp_path):
    path = _write(tmp_path, "d.tir", _set(SI_TEXT, "PDX1", "-0.9"))
    with pytest.raises(TcalError, match=r"μx = \(PDX1 \+ PDX2·dfz\)·LMUX = .*PDX1 = -0.9"):
        load_tire(path)


def test_huge_slip_stiffness_warns_of_an_implausible_peak(tmp_path):
    path = _write(tmp_path, "k.tir", _set(SI_TEXT, "PKX1", "1e300"))
    curve = load_tire(path)
    assert 0 < curve.kappa_peak < 0.01
    assert any("implausible" in w and "PKX1" in w for w in curve.extras["warnings"])
    assert not any("implausible" in w for w in load_tire(_write(tmp_path, "ok.tir", SI_TEXT)).extras["warnings"])


# ------------------------------------------------------------------------------------------------ FIT.json

def _fit61(tmp_path: Path) -> Path:
    """A FIT.json of the mf61 load model with P's coefficients, fitted on 4–20 kN."""
    doc = {"B": 14.0, "C": P.pcx1, "D": P.pdx1, "E": P.pex1, "load_model": "mf61", "fnomin": P.fnomin,
           "load_coefficients": {"PCX1": P.pcx1, "PDX1": P.pdx1, "PDX2": P.pdx2, "PEX1": P.pex1, "PKX1": P.pkx1,
                                 "PKX2": P.pkx2, "PKX3": P.pkx3},
           "fz_range": [4000.0, 20000.0], "slip_range": [0.0, 0.4]}
    return _write(tmp_path, "fit61.json", json.dumps(doc))


def test_fit_json_warns_outside_its_fz_range_like_a_tir(tmp_path):
    fit = _fit61(tmp_path)
    far = tire_info(fit, fz=60000.0)
    assert any("60000" in w and "extrapolated" in w for w in far["warnings"])
    assert tire_info(fit, fz=9000.0)["warnings"] == []


def test_tire_info_of_a_constant_fit_json_has_a_warnings_list(tmp_path):
    fit = _write(tmp_path, "c.json", json.dumps({"B": 10.0, "C": 1.6, "D": 0.8, "E": 0.3}))
    d = tire_info(fit)
    assert d["warnings"] == []
    json.dumps(d, allow_nan=False)


def test_tire_at_machine_evaluates_each_axle_at_its_static_load(tmp_path):
    """D = PDX1 + PDX2·dfz at the front and rear static wheel loads m g l2 / 2l, m g l1 / 2l (eqs. 3–4)."""
    from tcal.fit.tire_io import machine_wheel_loads, tire_at_machine
    from tcal.toolkit.params import G, MachineParams

    m = MachineParams()
    c = m.chassis
    wb = c.cg_to_front + c.cg_to_rear
    fz = {"front": c.mass * G * c.cg_to_rear / (2 * wb), "rear": c.mass * G * c.cg_to_front / (2 * wb)}
    loads = machine_wheel_loads(m)
    assert loads["front"] == pytest.approx(fz["front"]) and loads["rear"] == pytest.approx(fz["rear"])
    at = tire_at_machine(_fit61(tmp_path), m)
    for axle, mf in (("front", at.wheels[0]), ("rear", at.wheels[2])):
        dfz = (fz[axle] - P.fnomin) / P.fnomin
        assert mf.D == pytest.approx(P.pdx1 + P.pdx2 * dfz, rel=1e-9)
        kx = fz[axle] * (P.pkx1 + P.pkx2 * dfz) * math.exp(P.pkx3 * dfz)
        assert mf.B == pytest.approx(kx / (P.pcx1 * mf.D * fz[axle]), rel=1e-9)
    assert at.wheels[0] == at.wheels[1] and at.wheels[2] == at.wheels[3] and at.wheels[0] != at.wheels[2]


# ------------------------------------------------------------------------------------------------ messages

def test_json_named_tir_and_a_log_say_what_they_look_like(tmp_path, capsys):
    from helpers import run_cli

    fake = _write(tmp_path, "fake.tir", json.dumps({"B": 10.0, "C": 1.6, "D": 0.8, "E": 0.3}))
    with pytest.raises(TcalError, match="looks like a FIT.json"):
        load_tire(fake)
    blf = tmp_path / "push.blf"
    blf.write_bytes(b"LOGG\x00\x01binary")
    code, out, err = run_cli(["tire-info", str(blf)], capsys)
    assert code == 2 and "looks like a Vector BLF CAN log" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
