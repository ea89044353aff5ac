"""`tcal fit-tire` and `tcal tire-info` through the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from tcal.cli.main import cli

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "tir"


def mf(k, B, C, D, E):
    bk = B * k
    return D * np.sin(C * np.arctan(bk - E * (bk - np.arctan(bk))))


@pytest.fixture
def csv(tmp_path):
    rng = np.random.default_rng(1)
    k = rng.uniform(-0.2, 1.0, 300)
    fz = np.full(300, 9000.0)
    df = pd.DataFrame({"slip_ratio": k, "fx": (mf(k, 8.0, 1.6, 0.8, 0.2) + rng.normal(0, 0.01, 300)) * fz, "fz": fz})
    df.loc[0, "fx"] = np.nan
    f = tmp_path / "tyre.csv"
    df.to_csv(f, index=False)
    return f


def run_tcal(*args):
    return subprocess.run([sys.executable, "-m", "tcal.cli.main", *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def test_fit_tire_json_and_outputs(csv, tmp_path):
    out_json, out_tir, png = tmp_path / "fit.json", tmp_path / "fit.tir", tmp_path / "fit.png"
    r = CliRunner().invoke(cli, ["fit-tire", str(csv), "-o", str(out_json), "-o", str(out_tir), "--plot", str(png),
                                 "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    grid = np.linspace(0.0, 1.0, 1_000_001)
    k_true = grid[np.argmax(mf(grid, 8.0, 1.6, 0.8, 0.2))]
    assert abs(doc["kappa_peak"] - k_true) < 0.005 and abs(doc["mu_peak"] - 0.8) < 0.01
    assert doc["n"] == 299 and doc["dropped"]["nan"] == 1
    assert json.loads(out_json.read_text())["B"] == doc["B"]
    assert "[LONGITUDINAL_COEFFICIENTS]" in out_tir.read_text() and png.stat().st_size > 1000
    r2 = CliRunner().invoke(cli, ["tire-info", str(out_tir), "--json"])
    info = json.loads(r2.stdout)
    assert info["kappa_peak"] == pytest.approx(doc["kappa_peak"], rel=1e-9)
    assert info["mf_version"] == "61"


def test_fit_tire_bootstrap_is_reproducible(csv):
    args = ["fit-tire", str(csv), "--bootstrap", "30", "--seed", "4", "--loss", "huber", "--json"]
    a, b = (json.loads(CliRunner().invoke(cli, args).stdout) for _ in range(2))
    assert a["ci95"] == b["ci95"] and a["bootstrap"] == 30 and a["loss"] == "huber"


def test_human_output(csv):
    r = CliRunner().invoke(cli, ["fit-tire", str(csv)])
    assert r.exit_code == 0 and "kappa_peak" in r.stdout and "dropped: 1 rows" in r.stdout


@pytest.mark.skipif(not REAL.is_dir(), reason="shared real .tir files not present")
def test_tire_info_on_real_files():
    for f in sorted(REAL.glob("*.tir")):
        r = CliRunner().invoke(cli, ["tire-info", str(f), "--fz", "20000", "--json"])
        assert r.exit_code == 0, r.output
        d = json.loads(r.stdout)
        assert d["fz"] == 20000.0 and 0 < d["kappa_peak"] < 0.5 and 0.5 < d["mu_peak"] < 1.2
        assert {"B", "C", "D", "E", "mf_version"} <= set(d)


@pytest.mark.parametrize(("content", "pattern"), [
    ("slip,fx,fz\n0.1,1,1\n", "missing column 'slip_ratio'"),
    ("slip_ratio,mu\n,\n,\nnan,nan\n", "no usable rows"),
    ("slip_ratio,mu\n0.1,0.5\n0.2,0.7\n", "only 2 usable rows"),
])
def test_bad_data_exit_2_one_line(tmp_path, content, pattern):
    f = tmp_path / "bad.csv"
    f.write_text(content)
    r = run_tcal("fit-tire", f)
    assert r.returncode == 2
    assert pattern in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_malformed_tir_exit_2_names_line(tmp_path):
    f = tmp_path / "bad.tir"
    f.write_text("[VERTICAL]\nFNOMIN = 4000\n[LONGITUDINAL_COEFFICIENTS]\nPCX1 = 1.6\nPDX1 == 1\nPKX1 = 3\n")
    r = run_tcal("tire-info", f)
    assert r.returncode == 2 and "line 5" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_help_has_examples():
    for cmd in ("fit-tire", "tire-info"):
        r = CliRunner().invoke(cli, [cmd, "--help"])
        assert r.exit_code == 0 and "Example:" in r.output


def test_tire_info_surface_option(tmp_path):
    rng = np.random.default_rng(2)
    k = rng.uniform(-0.2, 1.0, 200)
    mu = mf(k, 8.0, 1.6, 0.8, 0.2) * np.where(np.arange(200) % 2, 1.0, 0.5) + rng.normal(0, 0.005, 200)
    f = tmp_path / "s.csv"
    pd.DataFrame({"slip_ratio": k, "mu": mu, "surface": np.where(np.arange(200) % 2, "dry", "wet")}).to_csv(f)
    out = tmp_path / "fit.json"
    r = CliRunner().invoke(cli, ["fit-tire", str(f), "-o", str(out), "--json"])
    assert set(json.loads(r.stdout)["fits"]) == {"dry", "wet"}
    wet = json.loads(CliRunner().invoke(cli, ["tire-info", str(out), "--surface", "wet", "--json"]).stdout)
    assert wet["mu_peak"] == pytest.approx(0.4, rel=0.02) and wet["surface"] == "wet"
    r = run_tcal("tire-info", out)
    assert r.returncode == 2 and "several surfaces" in r.stderr
