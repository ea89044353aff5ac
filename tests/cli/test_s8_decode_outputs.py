"""Audit 9, findings 13 and 16: a table output and its CSV metadata sidecar are checked before any work and
written together or not at all (decode and estimate-force alike); a failed command prints no `wrote` line and,
under --json, exactly one JSON object."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers import run_cli

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.writer import write_log
from tcal.toolkit.outputs import Transaction, all_or_nothing, commit_pending

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_logs"


@pytest.fixture(scope="module")
def blf(tmp_path_factory) -> Path:
    t = np.arange(0.0, 0.5, 0.01)
    df = pd.DataFrame({"time": t, "wheel_speed_fl": 4.0 + 0 * t, "boom_head_pressure": 1.0e7 + 0 * t})
    p = tmp_path_factory.mktemp("logs") / "run.blf"
    write_log(df, p, start_time=1.7e9)
    return p


def _files(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


def _one_json_error(out: str) -> dict:
    d = json.loads(out)  # raises on two concatenated objects
    assert set(d) == {"error", "exit_code"} and d["exit_code"] == 2
    return d


def test_decode_refuses_a_sidecar_that_cannot_be_written_before_any_work(blf: Path, tmp_path: Path, capsys,
                                                                         monkeypatch) -> None:
    (tmp_path / "v.csv-metadata.json").mkdir()
    import tcal.toolkit.io.decode as dec

    monkeypatch.setattr(dec, "decode_log", lambda *a, **k: pytest.fail("decoded although an output is bad"))
    code, out, err = run_cli(["decode", str(blf), "-o", str(tmp_path / "v.csv"), "--json"], capsys)
    assert code == 2
    assert "v.csv-metadata.json" in _one_json_error(out)["error"]
    assert "wrote" not in err and len(err.strip().splitlines()) == 1
    assert _files(tmp_path) == {"v.csv-metadata.json"}  # no v.csv


def test_decode_rename_failure_leaves_neither_file_and_one_json_object(blf: Path, tmp_path: Path, capsys,
                                                                       monkeypatch) -> None:
    """The sidecar's target turns into a folder after the up-front check (a race): the rename fails, the
    already renamed CSV is taken back, and the failure is the command's only report."""
    import tcal.toolkit.io.decode as dec

    real = dec.decode_to_file

    def racing(log, out, *a, **k):
        r = real(log, out, *a, **k)
        Path(str(out) + "-metadata.json").mkdir()
        return r

    monkeypatch.setattr(dec, "decode_to_file", racing)
    code, out, err = run_cli(["decode", str(blf), "-o", str(tmp_path / "v.csv"), "--json"], capsys)
    assert code == 2, err
    _one_json_error(out)
    assert "wrote" not in err
    assert _files(tmp_path) == {"v.csv-metadata.json"}  # the CSV was not left behind, no temp file either


def test_decode_csv_success_reports_both_files(blf: Path, tmp_path: Path, capsys) -> None:
    code, out, err = run_cli(["decode", str(blf), "-o", str(tmp_path / "v.csv"), "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["rows"] > 0
    assert f"wrote {tmp_path / 'v.csv'} and {tmp_path / 'v.csv-metadata.json'}" in err
    meta = json.loads((tmp_path / "v.csv-metadata.json").read_text())
    assert meta["units"]["boom_head_pressure"] == "Pa"
    lag = (pd.Timestamp(meta["start_time"]) - pd.Timestamp(1.7e9, unit="s", tz="UTC")).total_seconds()
    assert 0 <= lag < 0.01  # the first frame: the writer staggers the messages by 0.5 ms


def test_commit_is_all_or_nothing_and_restores_replaced_targets(tmp_path: Path) -> None:
    from tcal.toolkit.atomic import write_text_atomic

    old = tmp_path / "a.txt"
    old.write_text("before")
    with pytest.raises(TcalError, match="b.txt"), all_or_nothing():
        write_text_atomic(old, "after")
        write_text_atomic(tmp_path / "new.txt", "new")
        write_text_atomic(tmp_path / "b.txt", "b")
        (tmp_path / "b.txt").mkdir()  # its rename must fail
        commit_pending()
    assert old.read_text() == "before"
    assert _files(tmp_path) == {"a.txt", "b.txt"}  # new.txt taken back, no temp or backup file left


def test_commit_pending_leaves_nothing_for_the_end(tmp_path: Path) -> None:
    from tcal.toolkit.atomic import write_text_atomic

    with all_or_nothing() as tx:
        write_text_atomic(tmp_path / "a.txt", "x")
        commit_pending()
        assert (tmp_path / "a.txt").read_text() == "x" and tx.staged == []
    assert isinstance(tx, Transaction)


# ----------------------------------------------------------------------------------------- estimate-force


@pytest.fixture(scope="module")
def short_table(tmp_path_factory) -> Path:
    """The first 3 s of push_high_mu as a tcal Parquet table (units and start time in its metadata)."""
    from tcal.toolkit.io.decode import write_signals
    from tcal.toolkit.io.load import load_log

    sig = load_log(SAMPLE / "push_high_mu.blf").signals
    sig = sig[sig["time"] <= 3.0].reset_index(drop=True)
    p = tmp_path_factory.mktemp("tab") / "short.parquet"
    units = {"time": "s", **{c: "Pa" for c in sig.columns if "pressure" in c}}
    write_signals(sig, p, units=units, start_time_utc="2024-05-06T07:08:09.500000+00:00")
    return p


def test_estimate_force_writes_the_sidecar_of_decode(short_table: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "force.csv"
    code, js, err = run_cli(["estimate-force", str(short_table), "--cal", str(SAMPLE / "reference_force_cal.json"),
                             "-o", str(out), "--json"], capsys)
    assert code == 0, err
    assert json.loads(js)["n"] > 0
    meta = json.loads((tmp_path / "force.csv-metadata.json").read_text())
    assert meta["units"] == {"time": "s", "push_force": "N", "push_force_std": "N"}
    assert meta["start_time"] == "2024-05-06T07:08:09.500000+00:00"
    assert meta["url"] == "force.csv"
    assert list(pd.read_csv(out).columns) == list(meta["units"])


def test_estimate_force_checks_the_sidecar_up_front(short_table: Path, tmp_path: Path, capsys) -> None:
    (tmp_path / "force.csv-metadata.json").mkdir()
    code, js, err = run_cli(["estimate-force", str(short_table), "--cal", str(SAMPLE / "reference_force_cal.json"),
                             "-o", str(tmp_path / "force.csv"), "--json"], capsys)
    assert code == 2
    assert "force.csv-metadata.json" in _one_json_error(js)["error"]
    assert "wrote" not in err and _files(tmp_path) == {"force.csv-metadata.json"}
