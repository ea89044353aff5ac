"""`tcal batch decode --bus` and `tcal batch validate --torque-lag` (audit13 finding 8): each log's outputs and
row are those of the single command with the same option (`tcal decode --bus`, `tcal validate --torque-lag`);
the decoded bus is checked against python-can + cantools reading that bus alone."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import can
import cantools
import numpy as np
import pandas as pd
import pytest
from helpers import run_cli

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
DBC = '''VERSION ""
BS_:
BU_: ECU
BO_ 256 Speed: 8 ECU
 SG_ engine_speed : 0|16@1+ (0.125,0) [0|8000] "rpm" Vector__XXX
'''


@pytest.fixture()
def two_buses(tmp_path: Path) -> tuple[Path, Path]:
    """A candump log with one id on two buses: bus 0 (the busiest) near 1000 rpm, bus 1 near 2000 rpm."""
    (tmp_path / "in").mkdir()
    dbc = tmp_path / "two.dbc"
    dbc.write_text(DBC)
    msg = cantools.database.load_file(str(dbc)).get_message_by_name("Speed")
    rng = np.random.default_rng(3)
    lines = []
    for k in range(60):
        t = 1.7e9 + 0.01 * k
        lines.append(f"({t:.6f}) can0 100#{msg.encode({'engine_speed': 1000 + rng.uniform(-5, 5)}).hex()}")
        if k % 3:
            lines.append(f"({t + 0.002:.6f}) can1 100#{msg.encode({'engine_speed': 2000 + rng.uniform(-5, 5)}).hex()}")
    log = tmp_path / "in" / "two.log"
    log.write_text("\n".join(lines) + "\n")
    return log, dbc


def test_batch_decode_bus_equals_tcal_decode_bus(two_buses, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("TCAL_NO_CONFIG", "1")
    log, dbc = two_buses
    out = tmp_path / "out"
    code, _, err = run_cli(["batch", "decode", str(log.parent), "-o", str(out), "--dbc", str(dbc), "--bus", "1",
                            "--workers", "1"], capsys)
    assert code == 0, err
    batch_df = pd.read_parquet(out / "two.log.parquet")
    code, _, err = run_cli(["decode", str(log), "--dbc", str(dbc), "--bus", "1", "-o", str(tmp_path / "one.parquet")],
                           capsys)
    assert code == 0, err
    pd.testing.assert_frame_equal(batch_df, pd.read_parquet(tmp_path / "one.parquet"))
    # independent reference: bus 1's frames alone, decoded by cantools (time from the log's first frame)
    db = cantools.database.load_file(str(dbc))
    msgs = list(can.CanutilsLogReader(str(log)))
    t0 = min(m.timestamp for m in msgs)
    own = [m for m in msgs if m.channel == "can1"]
    got = batch_df.dropna(subset=["engine_speed"])
    np.testing.assert_allclose(got["time"], [m.timestamp - t0 for m in own], atol=1e-6)
    np.testing.assert_allclose(got["engine_speed"], [db.decode_message(m.arbitration_id, m.data)["engine_speed"]
                                                     * 2 * math.pi / 60 for m in own], rtol=1e-12)
    row = pd.read_parquet(out / "batch.parquet").iloc[0]
    assert row["status"] == "ok" and row["decoded"] == len(own)


def test_batch_decode_bus_the_log_lacks_fails_that_log_as_tcal_decode_does(two_buses, tmp_path, capsys,
                                                                          monkeypatch):
    monkeypatch.setenv("TCAL_NO_CONFIG", "1")
    log, dbc = two_buses
    code, _, err = run_cli(["decode", str(log), "--dbc", str(dbc), "--bus", "3", "-o", str(tmp_path / "x.parquet")],
                           capsys)
    assert code == 2
    out = tmp_path / "out"
    code, _, _ = run_cli(["batch", "decode", str(log.parent), "-o", str(out), "--dbc", str(dbc), "--bus", "3",
                          "--workers", "1"], capsys)
    assert code == 1
    row = pd.read_parquet(out / "batch.parquet").iloc[0]
    assert row["status"] == "failed" and "--bus 3: no frame on that bus (the log's buses: 0, 1" in row["error"]
    assert row["error"].split(": ", 1)[-1] in err


@pytest.mark.parametrize("bad", ["-1", "1.5", "x"])
def test_batch_decode_bad_bus_is_refused_before_out_dir(two_buses, tmp_path, capsys, bad):
    log, dbc = two_buses
    code, _, err = run_cli(["batch", "decode", str(log.parent), "-o", str(tmp_path / "out"), "--bus", bad], capsys)
    assert code == 2 and "--bus" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_batch_validate_torque_lag_equals_tcal_validate(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("TCAL_NO_CONFIG", "1")
    (tmp_path / "in").mkdir()
    shutil.copy(SAMPLES / "drive_cycle.blf", tmp_path / "in" / "drive.blf")
    out = tmp_path / "out"
    rows = {}
    for lag in ("0", "0.12"):
        code, _, err = run_cli(["batch", "validate", str(tmp_path / "in"), "-o", str(out / lag), "--torque-lag", lag,
                                "--workers", "1"], capsys)
        assert code == 0, err
        rows[lag] = pd.read_parquet(out / lag / "batch.parquet").iloc[0]
        code, stdout, err = run_cli(["validate", str(tmp_path / "in" / "drive.blf"), "--torque-lag", lag, "--json"],
                                    capsys)
        assert code == 0, err
        single = json.loads(stdout)
        report = json.loads((out / lag / "drive.blf.json").read_text())
        assert report["inputs"]["torque_lag_s"] == float(lag) == single["inputs"]["torque_lag_s"]
        assert report["overall"] == single["overall"] and report["torque_lag_scan"] == single["torque_lag_scan"]
        row = rows[lag]
        assert row["fit_pct_mean"] == single["overall"]["fit_pct_mean"]
        assert row["warnings"].splitlines() == single["warnings"]
    # the option acts: the shifted torque fits differently, and the lag advice moves with it
    assert rows["0"]["fit_pct_mean"] != rows["0.12"]["fit_pct_mean"]
    assert rows["0"]["warnings"] != rows["0.12"]["warnings"]


@pytest.mark.parametrize("bad", ["11", "-10.5", "nan", "inf"])
def test_batch_validate_bad_torque_lag_is_refused_before_out_dir(tmp_path, capsys, bad):
    (tmp_path / "in").mkdir()
    code, _, err = run_cli(["batch", "validate", str(tmp_path / "in"), "-o", str(tmp_path / "out"), "--torque-lag",
                            bad], capsys)
    assert code == 2 and "--torque-lag" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()
