"""Session 10 (s10b): `tcal validate` on logs nobody here made — a poor starting machine, hostile tables."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers import run_cli

from tcal.fit.validate import pile_share, prepare_log
from tcal.toolkit.io.load import load_log
from tcal.toolkit.params import load_machine, machine_to_toml

REPO = Path(__file__).resolve().parents[2]
S = REPO / "sample_logs"
TRUE_MASS = 3600.0  # the reference machine the shipped drive cycle was synthesised with


def _machine_with_mass(tmp_path: Path, factor: float) -> Path:
    m = load_machine(S / "reference_machine.toml")
    assert m.chassis.mass == TRUE_MASS
    p = tmp_path / f"m_{factor:g}.toml"
    p.write_text(machine_to_toml(m.with_values({"chassis.mass": TRUE_MASS * factor})))
    return p


def test_calibration_starts_from_a_machine_file_half_the_true_mass(tmp_path, capsys):
    """A drive cycle with a machine file at half the mass runs away open loop (fit % < 0): that once refused
    --fit-params as "a pile push"; calibration recovers the synthesis mass."""
    m = _machine_with_mass(tmp_path, 0.5)
    out = tmp_path / "cal.toml"
    code, stdout, err = run_cli(["validate", str(S / "drive_cycle.blf"), "--machine", str(m), "--fit-params",
                                 "mass", "-o", str(out), "--json"], capsys)
    assert code == 0, err
    d = json.loads(stdout)
    assert min(d["fit"]["fit_pct_before"].values()) < 0  # the start really cannot follow the log
    assert d["fit"]["params"]["chassis.mass"]["value"] == pytest.approx(TRUE_MASS, rel=0.01)
    assert min(d["fit"]["fit_pct_after"].values()) > 95
    assert load_machine(out).chassis.mass == pytest.approx(TRUE_MASS, rel=0.01)


@pytest.mark.parametrize("log", ["push_high_mu.blf", "loading_cycle.blf"])
def test_pile_pushes_are_still_refused_for_calibration(tmp_path, capsys, log):
    out = tmp_path / "m.toml"
    code, _, err = run_cli(["validate", str(S / log), "--fit-params", "mass", "-o", str(out)], capsys)
    assert code == 2 and "pile" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_pile_share_separates_drive_cycles_from_pile_pushes():
    """Measured slip while driving: a pile push spins the wheels against a stalled machine."""
    m = load_machine(S / "reference_machine.toml")
    share = {}
    for log in ("drive_cycle.blf", "push_high_mu.blf", "push_low_mu.blf"):
        inp = prepare_log(load_log(S / log, None, None).signals, m, source=log)
        share[log] = pile_share(inp, m.wheel.dynamic_radius)
    assert share["drive_cycle.blf"] < 0.2 and share["push_high_mu.blf"] > 0.8 and share["push_low_mu.blf"] > 0.8


def test_a_calibration_that_cannot_help_is_one_error_and_writes_nothing(tmp_path, capsys):
    """Torque logged with the wrong sign: no mass makes the model follow; one line, exit 2, no machine file."""
    sig = load_log(S / "drive_cycle.blf", None, None).signals
    df = pd.DataFrame(sig)
    df["drive_torque"] = -df["drive_torque"]
    log = tmp_path / "neg.parquet"
    df.to_parquet(log)
    out = tmp_path / "m.toml"
    code, _, err = run_cli(["validate", str(log), "--fit-params", "mass", "-o", str(out)], capsys)
    assert code == 2 and "still cannot follow" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_a_text_cell_in_a_decoded_table_is_one_line_naming_column_and_line(tmp_path, capsys):
    t = np.arange(0.0, 3.0, 0.01)
    cols = {"time": t, "drive_torque": np.full(t.size, 100.0), "vehicle_speed": np.zeros(t.size)}
    cols.update({f"wheel_speed_{w}": np.zeros(t.size) for w in ("fl", "fr", "rl", "rr")})
    df = pd.DataFrame(cols).astype(object)
    df.loc[7, "drive_torque"] = "ERR"
    log = tmp_path / "run.csv"
    df.to_csv(log, index=False)
    assert log.read_text().splitlines()[8].split(",")[1] == "ERR"  # file line 9 (header is line 1)
    code, _, err = run_cli(["validate", str(log)], capsys)
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "line 9" in err and "drive_torque" in err and "ERR" in err


def _lagged_log(tmp_path: Path, lag: float) -> Path:
    """The shipped drive cycle with the drive torque's samples stamped `lag` s late (a delayed CAN signal)."""
    df = pd.DataFrame(load_log(S / "drive_cycle.blf", None, None).signals)
    tq = df[["time", "drive_torque"]].dropna()
    tq = tq.assign(time=tq["time"] + lag)
    out = pd.concat([df.drop(columns=["drive_torque"]), tq]).sort_values("time", kind="stable")
    path = tmp_path / f"lag{lag:g}.parquet"
    out.reset_index(drop=True).to_parquet(path)
    return path


def test_a_lagged_torque_channel_is_found_and_can_be_shifted_back(tmp_path, capsys):
    """150 ms of torque lag cost fit % silently; the scan finds the shift the log was made with, and
    --torque-lag restores the unlagged log's fit."""
    code, out, err = run_cli(["validate", str(S / "drive_cycle.blf"), "--json"], capsys)
    assert code == 0, err
    base = json.loads(out)
    assert abs(base["torque_lag_scan"]["lag_s"]) <= 0.01 and not base["torque_lag_scan"]["significant"]
    assert not any("torque" in w and "shifted" in w for w in base["warnings"])
    log = _lagged_log(tmp_path, 0.15)
    code, out, err = run_cli(["validate", str(log), "--json"], capsys)
    d = json.loads(out)
    assert d["torque_lag_scan"]["lag_s"] == pytest.approx(0.15, abs=0.006)
    assert any("shifted +150 ms" in w and "--torque-lag 0.150" in w for w in d["warnings"]), d["warnings"]
    assert "shifted +150 ms" in err  # a warning: line on stderr
    lagged_fit = d["overall"]["fit_pct_min"]
    code, out, err = run_cli(["validate", str(log), "--torque-lag", "0.15", "--json"], capsys)
    fixed = json.loads(out)
    assert fixed["inputs"]["torque_lag_s"] == 0.15
    assert fixed["overall"]["fit_pct_min"] > lagged_fit + 2
    assert fixed["overall"]["fit_pct_min"] == pytest.approx(base["overall"]["fit_pct_min"], abs=0.5)
    assert not fixed["torque_lag_scan"]["significant"]


def test_torque_lag_option_refuses_nonsense(capsys):
    code, _, err = run_cli(["validate", str(S / "drive_cycle.blf"), "--torque-lag", "nan"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1


def test_infinite_samples_are_dropped_with_a_note(tmp_path, capsys):
    df = pd.DataFrame(load_log(S / "drive_cycle.blf", None, None).signals)
    rows = df.index[df["vehicle_speed"].notna()][[10, 20, 30]]
    df.loc[rows, "vehicle_speed"] = [np.inf, -np.inf, np.inf]
    log = tmp_path / "inf.parquet"
    df.to_parquet(log)
    code, out, err = run_cli(["validate", str(log), "--json"], capsys)
    assert code == 0, err
    d = json.loads(out)
    assert "vehicle_speed: 3 samples ±inf dropped" in d["notes"]
    assert d["channels"]["vehicle_speed"]["n"] == int(df["vehicle_speed"].notna().sum()) - 3 - sum(
        df["time"][df["vehicle_speed"].notna()] < d["t0_s"]) - sum(df["time"][df["vehicle_speed"].notna()] >
                                                                    d["t0_s"] + d["duration_s"] + 1e-12)
