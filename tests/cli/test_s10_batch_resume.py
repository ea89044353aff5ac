"""Resuming after an upgrade (session 10): each manifest records the tcal that made the outputs (version and code
fingerprint); a rerun with another tcal still skips those logs (the documented rule) but says so and how to redo
them, instead of passing old numbers off as this version's in silence."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
from helpers import run_cli

from tcal.replay.batch import code_fingerprint

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def test_outputs_of_another_tcal_are_noted(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("TCAL_NO_CONFIG", "1")
    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(SAMPLES / "push_high_mu.blf", src / "a.blf")
    shutil.copy(SAMPLES / "push_low_mu.blf", src / "b.blf")
    out = tmp_path / "out"
    args = ["batch", "decode", str(src), "-o", str(out), "--workers", "1"]
    assert run_cli(args, capsys)[0] == 0
    manifest = out / ".tcal-batch" / "a.blf.json"
    m = json.loads(manifest.read_text())
    assert m["tcal"] == code_fingerprint()  # this process's tcal made it
    code, _, err = run_cli(args, capsys)
    assert code == 0 and "another tcal" not in err
    m["tcal"] = {"version": "0.0.1", "code": "0" * 64}  # as an older tcal would have written it
    manifest.write_text(json.dumps(m))
    code, _, err = run_cli(args, capsys)
    assert code == 0 and "1 of the up-to-date logs (e.g. a.blf) were made by another tcal" in err
    assert (pd.read_parquet(out / "batch.parquet")["status"] == "skipped").all()
    code, _, err = run_cli([*args, "--force"], capsys)
    assert code == 0 and json.loads(manifest.read_text())["tcal"] == code_fingerprint()
