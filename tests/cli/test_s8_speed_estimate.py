"""`decode --speed-estimate` honours `--absolute-time` like decode's own table, and refuses `--all-signals`."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from helpers import run_cli

LOG = Path(__file__).resolve().parents[2] / "sample_logs" / "push_no_radar.blf"


def test_speed_estimate_with_absolute_time(tmp_path, capsys):
    plain, est = tmp_path / "plain.parquet", tmp_path / "est.parquet"
    assert run_cli(["decode", str(LOG), "--absolute-time", "-o", str(plain)], capsys)[0] == 0
    code, _, err = run_cli(["decode", str(LOG), "--speed-estimate", "--absolute-time", "-o", str(est)], capsys)
    assert code == 0, err
    a, b = pd.read_parquet(plain), pd.read_parquet(est)
    assert "vehicle_speed_est" in b and "timestamp" in b
    assert (a["timestamp"] == b["timestamp"]).all()


def test_speed_estimate_refuses_all_signals(tmp_path, capsys):
    code, out, err = run_cli(["decode", str(LOG), "--speed-estimate", "--all-signals", "-o",
                              str(tmp_path / "x.parquet")], capsys)
    assert code == 2 and "--all-signals" in err and not (tmp_path / "x.parquet").exists()
