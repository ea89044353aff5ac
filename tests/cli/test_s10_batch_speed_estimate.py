"""`tcal batch decode --speed-estimate` (session 10): each log's table, warnings and numbers are those of
`tcal decode LOG --speed-estimate` on the same log, with the same machine (the one next to the log)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
from helpers import run_cli

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def _fleet(tmp_path: Path) -> Path:
    """a/: the no-radar push next to a machine file whose stall torque is a tenth of the log's (the single command
    warns that the log is not that machine's); b/: the high-μ push with the reference machine file."""
    root = tmp_path / "in"
    (root / "a").mkdir(parents=True)
    (root / "b").mkdir()
    shutil.copy(SAMPLES / "push_no_radar.blf", root / "a" / "run.blf")
    text = (SAMPLES / "reference_machine.toml").read_text()
    assert "stall_torque = 900.0" in text
    (root / "a" / "reference_machine.toml").write_text(text.replace("stall_torque = 900.0", "stall_torque = 90.0"))
    shutil.copy(SAMPLES / "push_high_mu.blf", root / "b" / "run.blf")
    shutil.copy(SAMPLES / "reference_machine.toml", root / "b" / "reference_machine.toml")
    return root


def test_batch_speed_estimate_matches_single_decode(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("TCAL_NO_CONFIG", "1")
    root = _fleet(tmp_path)
    out = tmp_path / "out"
    code, stdout, err = run_cli(["batch", "decode", str(root), "-o", str(out), "--rate", "50", "--speed-estimate",
                                 "--workers", "1", "--json"], capsys)
    assert code == 0, err
    summary = json.loads(stdout)
    table = pd.read_parquet(out / "batch.parquet").set_index("name")
    for name in ("a/run.blf", "b/run.blf"):
        log = root / name
        single_out = tmp_path / f"single_{name[0]}.parquet"
        c, s_out, s_err = run_cli(["decode", str(log), "--rate", "50", "--speed-estimate", "-o", str(single_out),
                                   "--json"], capsys)
        assert c == 0, s_err
        single = json.loads(s_out)
        batch_df = pd.read_parquet(out / f"{name}.parquet")
        assert {"vehicle_speed_est", "vehicle_speed_est_std"} <= set(batch_df.columns)
        pd.testing.assert_frame_equal(batch_df, pd.read_parquet(single_out))
        row = table.loc[name]
        warnings = single["warnings"]
        assert row["warnings"].splitlines() == warnings
        assert row["n_warnings"] == len(warnings)
        assert [w["warning"] for w in summary["warnings"] if w["log"] == str(log.resolve())] == warnings
        for col, key in (("speed_measured_fraction", "measured_fraction"), ("speed_longest_gap_s", "longest_gap_s"),
                         ("speed_std_max_m_s", "speed_std_max_m_s")):
            assert row[col] == single["speed_estimate"][key]
    # the machine whose stall torque the log exceeds 10x is named in a's warning; b's machine fits its log
    assert any("stall torque" in w for w in table.loc["a/run.blf", "warnings"].splitlines())
    assert not any("stall torque" in w for w in table.loc["b/run.blf", "warnings"].splitlines())


def test_speed_estimate_is_part_of_the_options_key(tmp_path, capsys, monkeypatch):
    """A plain batch decode's outputs are not the estimate's: adding --speed-estimate redoes the logs."""
    monkeypatch.setenv("TCAL_NO_CONFIG", "1")
    root = tmp_path / "in"
    root.mkdir()
    shutil.copy(SAMPLES / "push_no_radar.blf", root / "run.blf")
    out = tmp_path / "out"
    base = ["batch", "decode", str(root), "-o", str(out), "--rate", "50", "--workers", "1"]
    assert run_cli(base, capsys)[0] == 0
    assert "vehicle_speed_est" not in pd.read_parquet(out / "run.blf.parquet")
    assert run_cli([*base, "--speed-estimate"], capsys)[0] == 0
    assert pd.read_parquet(out / "batch.parquet").iloc[0]["status"] == "ok"
    assert "vehicle_speed_est" in pd.read_parquet(out / "run.blf.parquet")
    assert run_cli([*base, "--speed-estimate"], capsys)[0] == 0
    assert pd.read_parquet(out / "batch.parquet").iloc[0]["status"] == "skipped"


def test_more_workers_than_cores_is_noted(tmp_path, capsys, monkeypatch):
    """--workers above the cores (finding 8): said on stderr (each worker is a process with its own memory)."""
    import os

    monkeypatch.setenv("TCAL_NO_CONFIG", "1")
    root = tmp_path / "in"
    root.mkdir()
    shutil.copy(SAMPLES / "push_high_mu.blf", root / "run.blf")
    cores = len(os.sched_getaffinity(0))
    code, _, err = run_cli(["batch", "decode", str(root), "-o", str(tmp_path / "out"), "--workers", str(cores + 7)],
                           capsys)
    assert code == 0, err
    assert f"--workers {cores + 7} is more than the {cores} cores" in err
    code, _, err = run_cli(["batch", "decode", str(root), "-o", str(tmp_path / "out"), "--workers", str(cores)],
                           capsys)
    assert code == 0 and "more than the" not in err
