"""`tcal validate` from the command line: the shipped drive cycle, wrong mass + --fit-params, plot, bad input."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from tcal.cli.main import cli
from tcal.toolkit.params import MachineParams, load_machine, machine_to_toml

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_logs" / "drive_cycle.blf"
CHANNELS = {"vehicle_speed", "wheel_speed_fl", "wheel_speed_fr", "wheel_speed_rl", "wheel_speed_rr"}
METRIC_KEYS = {"rmse", "nrmse", "fit_pct", "max_error", "t_max_error_s", "unit", "n"}

pytestmark = pytest.mark.skipif(not SAMPLE.is_file(), reason="sample log absent")


def invoke(*args):
    res = CliRunner().invoke(cli, list(map(str, args)), catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return res


def run(*args):
    return subprocess.run([sys.executable, "-m", "tcal.cli.main", *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def test_sample_log_and_wrong_mass_recovered(tmp_path):
    ref = json.loads(invoke("validate", SAMPLE, "--json").stdout)
    assert set(ref["channels"]) == CHANNELS and all(METRIC_KEYS <= set(m) for m in ref["channels"].values())
    assert ref["channels"]["vehicle_speed"]["fit_pct"] >= 90.0
    assert "HIGH_MU" in ref["tire_source"] and ref["fit"] is None
    assert ref["warnings"] == []  # every fit % of the drive cycle is far above 0
    assert ref["surface"]["front"]["D"] == pytest.approx(0.62)
    assert ref["duration_s"] > 29.0 and ref["overall"]["fit_pct_min"] >= 90.0

    heavy = tmp_path / "heavy.toml"
    heavy.write_text(machine_to_toml(MachineParams().with_values({"mass": 4500.0})))
    cal, png = tmp_path / "cal.toml", tmp_path / "fig9.png"
    d = json.loads(invoke("validate", SAMPLE, "--machine", heavy, "--fit-params", "mass", "-o", cal, "--plot", png,
                          "--json").stdout)
    before = d["channels"]["vehicle_speed"]["fit_pct"]
    assert ref["channels"]["vehicle_speed"]["fit_pct"] - before >= 10.0  # measured: 99.7 → 66.7 %
    assert d["fit"]["fit_pct_before"]["vehicle_speed"] == pytest.approx(before)
    p = d["fit"]["params"]["chassis.mass"]
    assert p["initial"] == 4500.0 and p["value"] == pytest.approx(3600.0, rel=0.05) and p["stderr"] > 0
    assert d["fit"]["fit_pct_after"]["vehicle_speed"] >= 90.0
    assert load_machine(cal).chassis.mass == pytest.approx(p["value"])
    assert load_machine(cal).chassis.cg_height == MachineParams().chassis.cg_height
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(d["written"]) == sorted([str(cal), str(png)])


def test_human_table():
    out = invoke("validate", SAMPLE).stdout
    assert "vehicle_speed" in out and "fit %" in out and "HIGH_MU" in out and "wheel_speed_rr" in out


def test_tire_file_is_used_and_its_dropped_shifts_noted():
    tir = REPO / ".." / "shared" / "realdata" / "tir" / "chrono__CityBus_Pac02Tire.tir"
    if not tir.is_file():
        pytest.skip("realdata absent")
    from tcal.fit.tire_io import load_tire

    d = json.loads(invoke("validate", SAMPLE, "--tire", tir, "--json").stdout)
    assert d["tire_source"] == str(tir) and set(d["surface"]) == {"front", "rear"}
    front = load_tire(tir, fz=d["surface"]["front"]["fz_N"]).coefficients
    assert d["surface"]["front"]["B"] == pytest.approx(front.B)
    assert any("SHx/SVx" in n for n in d["notes"])
    # the log was made on the reference high-μ surface (slip stiffness BCD ≈ 3); the bus tyre's BCD ≈ 20 gives
    # far less slip, so the wheel speeds miss by several times the reference-tyre error (0.04 rad/s)
    ref = json.loads(invoke("validate", SAMPLE, "--json").stdout)
    assert d["channels"]["wheel_speed_fl"]["rmse"] > 3 * ref["channels"]["wheel_speed_fl"]["rmse"]


@pytest.fixture(scope="module")
def bad_logs(tmp_path_factory):
    from tcal.toolkit.io.writer import write_log

    d = tmp_path_factory.mktemp("logs")
    t = np.arange(0.0, 3.0, 0.01)
    z = np.zeros_like(t)
    base = {"time": t, "drive_torque": z, "vehicle_speed": z,
            **{f"wheel_speed_{w}": z for w in ("fl", "fr", "rl", "rr")}}
    no_torque = {k: v for k, v in base.items() if k not in ("drive_torque", "vehicle_speed")}
    write_log(pd.DataFrame(no_torque), d / "no_torque.blf")
    short = {k: v[t < 0.6] for k, v in base.items()}
    write_log(pd.DataFrame(short), d / "short.blf")
    return d


@pytest.mark.parametrize("args, needle", [
    (["{d}/no_torque.blf"], "no samples of drive_torque, vehicle_speed"),
    (["{d}/short.blf"], "at least 1 s"),
    ([str(SAMPLE), "-o", "{d}/x.toml"], "give --fit-params"),
    ([str(SAMPLE), "--fit-params", "stall_torque"], "does not act on the open-loop"),
    ([str(SAMPLE), "--plot", "{d}/nowhere/x.png"], "output folder does not exist"),
    ([str(SAMPLE), "--tire", "{d}/missing.tir"], "no such file"),
    (["{d}/nothing.blf"], "nothing.blf"),
])
def test_bad_input_one_line_exit_2(bad_logs, args, needle):
    p = run("validate", *[a.format(d=bad_logs) for a in args])
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in p.stderr
