"""batch.parquet's column order (audit13 finding 10): the session-10 `warnings` column comes last, so every
column of session 9's table keeps its position; the decode `speed_*` columns are there only with
--speed-estimate (docs/batch.md)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest
from helpers import run_cli

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"

#: the table's columns at 6a9dc0a (session 9), which a positional reader relies on
BASE_S9 = ["log", "name", "machine", "status", "error", "duration_s", "outputs"]
HEADLINE_S9 = {
    "replay": ["n_pushes", "traction_gain", "traction_gain_ci95_low", "traction_gain_ci95_high", "kappa_peak",
               "mu_peak", "kappa_setpoint_final", "baseline_force_N", "predicted_force_N", "median_gain",
               "push_t_start_s", "push_t_end_s", "n_warnings"],
    "decode": ["frames", "decoded", "unknown_id", "errors", "log_duration_s", "rows", "n_channels"],
    "estimate-force": ["n", "push_force_max_N", "rmse_N", "sigma_coverage", "n_warnings"],
    "validate": ["log_duration_s", "fit_pct_mean", "fit_pct_min", "worst_channel", "rmse_vehicle_speed",
                 "n_warnings"],
}
SPEED = ["speed_measured_fraction", "speed_longest_gap_s", "speed_std_max_m_s"]


@pytest.mark.parametrize("command", sorted(HEADLINE_S9))
def test_session_9_columns_keep_their_positions_and_warnings_is_last(command):
    from tcal.replay.batch import table_frame

    cols = list(table_frame(command, []).columns)
    old = BASE_S9 + HEADLINE_S9[command]
    assert cols[:len(old)] == old
    assert cols[-1] == "warnings"
    assert not set(SPEED) & set(cols)


@pytest.mark.parametrize("speed", [False, True])
def test_batch_decode_columns(tmp_path, capsys, monkeypatch, speed):
    monkeypatch.setenv("TCAL_NO_CONFIG", "1")
    (tmp_path / "in").mkdir()
    shutil.copy(SAMPLES / "push_high_mu.blf", tmp_path / "in" / "a.blf")
    shutil.copy(SAMPLES / "reference_machine.toml", tmp_path / "in" / "reference_machine.toml")
    out = tmp_path / "out"
    argv = ["batch", "decode", str(tmp_path / "in"), "-o", str(out), "--rate", "50", "--workers", "1"]
    code, _, err = run_cli(argv + (["--speed-estimate"] if speed else []), capsys)
    assert code == 0, err
    df = pd.read_parquet(out / "batch.parquet")
    old = BASE_S9 + HEADLINE_S9["decode"]
    assert list(df.columns[:len(old)]) == old
    assert df.columns[-1] == "warnings" and df["warnings"].dtype == df["name"].dtype  # text
    if speed:
        assert list(df.columns[len(old):-1]) == ["n_warnings", *SPEED]
        assert 0 < df["speed_measured_fraction"].iloc[0] <= 1
    else:
        assert list(df.columns[len(old):-1]) == ["n_warnings"]
    # the rerun skips the log (up to date) and writes the same columns
    code, _, err = run_cli(argv + (["--speed-estimate"] if speed else []), capsys)
    assert code == 0, err
    again = pd.read_parquet(out / "batch.parquet")
    assert again["status"].iloc[0] == "skipped"
    assert list(again.columns) == list(df.columns)
    if speed:
        assert again["speed_measured_fraction"].iloc[0] == df["speed_measured_fraction"].iloc[0]
