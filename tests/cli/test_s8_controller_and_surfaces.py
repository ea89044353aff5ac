"""Audit 9, items 6, 10, 11, 18, 24: tune-es surfaces checked like every tyre input, `simulate --es off` is the PID
at the fixed setpoint, controller files that cannot work are refused, the rerun hint is shell-quoted."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import numpy as np
import pytest
from helpers import run_cli

from tcal.fit.surfaces import load_surfaces
from tcal.toolkit.errors import TcalError
from tcal.toolkit.params import MachineParams
from tcal.toolkit.tire import MagicFormula, kappa_peak

REALDATA = Path(__file__).resolve().parents[3] / "shared" / "realdata" / "tir"
CITYBUS = REALDATA / "chrono__CityBus_Pac02Tire.tir"


@pytest.mark.parametrize("row,phrase", [
    ("10,1.6,80,0.3", "line 2: D = 80"),  # μ in percent
    ("10,3.5,0.8,0.3", "line 2: C = 3.5"),
    ("10,1.6,0.8,nan", "line 2: E must be finite"),
    ("10,1.6,0.8,5", "line 2: E = 5"),
    ("10,1.6,0.8,0.3,9", "line 2: 5 fields under a header of 4"),
    ("10,1.6,0.8,x", "line 2: E = 'x' is not a number"),
    ("10,0.9,0.8,0.3", "no slip optimum"),  # C < 1: friction rises monotonically
])
def test_a_bad_surface_row_is_named(tmp_path, row, phrase):
    f = tmp_path / "s.csv"
    f.write_text(f"B,C,D,E\n{row}\n")
    with pytest.raises(TcalError, match=phrase.replace("(", r"\(").replace("*", r"\*")):
        load_surfaces(f)


def test_good_rows_are_the_given_curves(tmp_path):
    f = tmp_path / "s.csv"
    f.write_text(" B, C, D, E\n10,1.6,0.8,0.3\n8, 1.5, 0.6, -0.2\n\n")
    s = load_surfaces(f)
    assert s == [MagicFormula(10.0, 1.6, 0.8, 0.3), MagicFormula(8.0, 1.5, 0.6, -0.2)]


def test_other_files_are_refused_by_kind(tmp_path):
    f = tmp_path / "m.toml"
    f.write_text("[chassis]\nmass = 3600.0\n")
    with pytest.raises(TcalError, match="unknown surfaces file type '.toml'"):
        load_surfaces(f)


@pytest.mark.skipif(not CITYBUS.is_file(), reason="realdata .tir not present")
def test_a_tir_is_a_surface_at_the_machines_wheel_load():
    """A load-dependent .tir gives the curve at the machine's mean wheel load m g/4, not at its FNOMIN (35 kN for
    this bus tyre): μ* differs between the two loads, and the 3.6 t loader's curve is the one at 8.8 kN."""
    from tcal.fit.tire_io import load_tire

    m = MachineParams()
    fz = m.chassis.mass * 9.81 / 4
    (s,) = load_surfaces(CITYBUS, machine=m)
    at_load = load_tire(CITYBUS, fz=fz).coefficients
    at_nominal = load_tire(CITYBUS).coefficients
    assert np.isclose(s.D, at_load.D) and not np.isclose(s.D, at_nominal.D, rtol=0.05)
    assert 0 < kappa_peak(s.B, s.C, s.E) < 1.5


@pytest.mark.parametrize("toml,phrase", [
    ("[controller.pid]\nkp = 0.0\nki = 0.0\nkd = 0.0\n", "all 0"),
    ("[controller.pid]\ndt = 5.0\n", "PID dt = 5 s"),
    ("[controller.pid]\nsetpoint_weight = -1.0\n", "setpoint_weight must be >= 0"),
    ("[controller.es]\nfrequency = 1e4\n", "Nyquist"),
    ("[controller.es]\nfrequency = 30.0\n[controller.pid]\ndt = 0.02\n", "Nyquist"),  # 30 Hz ≥ 25 Hz
    ("[controller.es]\nrelative_amplitude = 5.0\n", "relative_amplitude must be < 1"),
])
def test_controller_files_that_cannot_work_are_refused(tmp_path, capsys, toml, phrase):
    f = tmp_path / "c.toml"
    f.write_text(toml)
    code, out, err = run_cli(["simulate", "--scenario", "paper-high-mu", "--controller", str(f)], capsys)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert phrase in err and str(f) in err


def test_a_dither_below_nyquist_is_accepted(tmp_path):
    from tcal.toolkit.controller_file import load_controller

    f = tmp_path / "c.toml"
    f.write_text("[controller.es]\nfrequency = 20.0\n[controller.pid]\ndt = 0.02\n")  # 20 Hz < 25 Hz
    assert load_controller(f).es.frequency == 20.0


def test_es_off_is_the_pid_at_the_fixed_setpoint(capsys):
    code, out, _ = run_cli(["simulate", "--scenario", "paper-high-mu", "--duration", "4", "--es", "off", "--json"],
                           capsys)
    d = json.loads(out)
    assert code == 0
    assert d["force_es_N"] == pytest.approx(d["force_fixed_N"], rel=1e-12)  # the same run, not the no-TC one
    assert d["force_es_N"] > 1.1 * d["force_no_tc_N"]
    assert d["kappa_final"] == d["setpoint"] and d["t_converge_s"] is None


def test_rerun_hint_is_shell_quoted(tmp_path, capsys):
    """The "open it with" hint pastes into a shell even for a path with spaces."""
    rrd = tmp_path / "dir with space" / "rün 1.rrd"
    rrd.parent.mkdir()
    log = Path(__file__).resolve().parents[2] / "sample_logs" / "push_high_mu.blf"
    code, _, err = run_cli(["replay", str(log), "--rerun", str(rrd)], capsys)
    assert code == 0 and rrd.is_file()
    hint = next(line for line in err.splitlines() if "open it with: " in line)
    cmd = hint.split("open it with: ", 1)[1].rstrip(")")
    assert shlex.split(cmd) == ["tcal", "view", str(rrd)]


def test_simulate_reports_nothing_written_when_a_late_rename_fails(tmp_path, capsys, monkeypatch):
    """The plot's target turns into a folder after the up-front check (a race): the CSV written before it is taken
    back, no `wrote` line is printed, and under --json the error is the one object on stdout."""
    from tcal.toolkit.scenarios import ScenarioSummary

    real = ScenarioSummary.plot

    def racing(self, path):
        real(self, path)
        (tmp_path / "p.png").mkdir()

    monkeypatch.setattr(ScenarioSummary, "plot", racing)
    code, out, err = run_cli(["simulate", "--scenario", "paper-high-mu", "--duration", "3", "--csv",
                              str(tmp_path / "r.csv"), "--plot", str(tmp_path / "p.png"), "--json"], capsys)
    assert code == 2 and "wrote" not in err
    assert json.loads(out)["exit_code"] == 2
    assert not (tmp_path / "r.csv").exists()


def test_a_european_export_of_surfaces_reads_like_the_comma_file(tmp_path):
    """The separators fit-tire reads (`;` with a decimal comma, tab) give the same surfaces as the comma file."""
    comma = tmp_path / "c.csv"
    comma.write_text("B,C,D,E\n10,1.6,0.8,0.3\n8.5,1.5,0.65,-0.2\n")
    euro = tmp_path / "e.csv"
    euro.write_text("B;C;D;E\n10;1,6;0,8;0,3\n8,5;1,5;0,65;-0,2\n")
    tab = tmp_path / "t.csv"
    tab.write_text("B\tC\tD\tE\n10\t1.6\t0.8\t0.3\n8.5\t1.5\t0.65\t-0.2\n")
    assert load_surfaces(euro) == load_surfaces(comma) == load_surfaces(tab)
