"""batch lists every file a log's command writes: estimate-force's table and its -metadata.json sidecar (the units
and start time of the CSV), so a missing sidecar redoes the log."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
from helpers import run_cli

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def test_estimate_force_rows_list_the_sidecar_and_resume_on_it(tmp_path, capsys):
    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(SAMPLES / "push_high_mu.blf", src / "a.blf")
    out = tmp_path / "out"
    args = ["batch", "estimate-force", str(src), "--cal", str(SAMPLES / "reference_force_cal.json"), "-o", str(out),
            "--json"]
    code, _, err = run_cli(args, capsys)
    assert code == 0, err
    row = pd.read_parquet(out / "batch.parquet").iloc[0]
    listed = set(row["outputs"].split(";"))
    assert listed == {"a.blf.force.csv", "a.blf.force.csv-metadata.json"}
    meta = json.loads((out / "a.blf.force.csv-metadata.json").read_text())
    assert meta["units"]["push_force"] == "N"
    code, _, _ = run_cli(args, capsys)
    assert pd.read_parquet(out / "batch.parquet").iloc[0]["status"] == "skipped"
    (out / "a.blf.force.csv-metadata.json").unlink()
    code, _, _ = run_cli(args, capsys)
    assert code == 0 and pd.read_parquet(out / "batch.parquet").iloc[0]["status"] == "ok"
    assert (out / "a.blf.force.csv-metadata.json").is_file()
