"""`tcal simulate` from the command line: JSON contract keys, errors → one line and exit 2."""

import json
import subprocess
import sys

import pytest

CONTRACT_KEYS = {"scenario", "force_no_tc_N", "force_fixed_N", "force_es_N", "gain_es", "kappa_opt", "kappa_final",
                 "t_converge_s"}


def run(*args):
    return subprocess.run([sys.executable, "-m", "tcal.cli.main", *args], capture_output=True, text=True,
                          timeout=300)


def test_json_output_and_csv(tmp_path):
    out = tmp_path / "run.csv"
    p = run("simulate", "--scenario", "paper-low-mu", "--duration", "4", "--json", "--csv", str(out))
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert CONTRACT_KEYS <= d.keys()
    assert d["gain_es"] == pytest.approx(d["force_es_N"] / d["force_no_tc_N"] - 1)
    import pandas as pd

    df = pd.read_csv(out)
    assert {"time", "es_v", "no_tc_fx_total", "es_kappa_hat_fl"} <= set(df.columns)


@pytest.mark.parametrize("args, needle", [
    (["simulate", "--scenario", "moon"], "unknown scenario"),
    (["simulate", "--scenario", "paper-high-mu", "--setpoint", "2"], "--setpoint"),
    (["simulate", "--scenario", "paper-high-mu", "--machine", "/no/such.toml"], "machine file not found"),
    (["simulate", "--scenario", "paper-high-mu", "--es", "weird"], "--es"),
    (["simulate"], "--scenario"),
])
def test_bad_input_one_line_exit_2(args, needle):
    p = run(*args)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in p.stderr


def test_bad_machine_file(tmp_path):
    m = tmp_path / "m.toml"
    m.write_text("[chassis]\nmass = 0\n")
    p = run("simulate", "--scenario", "paper-high-mu", "--machine", str(m))
    assert p.returncode == 2 and "[chassis] mass must be > 0" in p.stderr


def test_help_lists_commands_fast():
    p = run("--help")
    assert p.returncode == 0
    for name in ("simulate", "decode", "fit-tire", "replay"):
        assert name in p.stdout


def test_cal_sets_the_pressure_based_force_errors_from_the_calibration():
    """--cal: the estimated feedback's noise, lag and bias are the calibration's filter noise model relative to the
    machine's weight (read here from the JSON and the machine TOML, not through tcal)."""
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "sample_logs"
    filt = json.loads((root / "reference_force_cal.json").read_text())["filter"]
    mass = tomllib.loads((root / "reference_machine.toml").read_text())["chassis"]["mass"]
    p = run("simulate", "--scenario", "paper-low-mu", "--duration", "3", "--feedback", "estimated", "--machine",
            str(root / "reference_machine.toml"), "--cal", str(root / "reference_force_cal.json"), "--json")
    assert p.returncode == 0, p.stderr
    fm = json.loads(p.stdout)["feedback_model"]
    w = mass * 9.81
    assert fm["noise"] == pytest.approx(filt["meas_var"] ** 0.5 / w, rel=1e-9)
    assert fm["bias"] == pytest.approx(filt["bias_var"] ** 0.5 / w, rel=1e-9)
    assert fm["lag_s"] == pytest.approx(filt["meas_lag"]) and fm["bias_tau_s"] == pytest.approx(filt["bias_tau"])
    assert fm["held_weight"] == pytest.approx(1.0 / (1.0 + (fm["noise"] / 0.02) ** 2))


def test_cal_of_another_machine_one_line_exit_2():
    from pathlib import Path

    here = Path(__file__).resolve().parents[1]
    p = run("simulate", "--scenario", "paper-high-mu", "--machine", str(here / "toolkit/data/machine_3.2t.toml"),
            "--cal", str(here.parent / "sample_logs/reference_force_cal.json"))
    assert p.returncode == 2 and "calibrated for machine 'reference'" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
