"""`tcal batch` on a synthetic fleet: local pool vs Dask, failures, resume, and the replay headline table."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import can
import numpy as np
import pandas as pd
import pytest
from helpers import run_cli

from tcal.replay.batch import collect_logs
from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.decode import decode_log
from tcal.toolkit.synth import synth_fleet

N_LOGS = 21
VARYING = ["duration_s"]  # wall time differs from run to run; everything else must be identical


@pytest.fixture(scope="module")
def fleet(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fleet")
    synth_fleet(N_LOGS, root, seed=7, duration=6.0)
    return root


def _run(argv: list[str], capsys) -> tuple[int, dict | None, str]:
    code, out, err = run_cli(argv, capsys)
    return code, (json.loads(out) if out.strip().startswith("{") else None), err


def _table(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "batch.parquet")


def test_collect_logs_finds_every_log_by_suffix_and_refuses_bad_inputs(fleet, tmp_path):
    logs = collect_logs([fleet])
    names = [r.name for r in logs]
    assert len(names) == N_LOGS and "loader-01/push_004.asc.gz" in names  # .gz included, machine files not
    asc = [r.name for r in collect_logs([str(fleet / "loader-0*" / "*.asc")])]
    assert asc == [n for n in names if n.endswith(".asc")] and len(asc) == 5
    with pytest.raises(TcalError, match="matches no file"):
        collect_logs([str(fleet / "*.mf4")])
    with pytest.raises(TcalError, match="no such file"):
        collect_logs([tmp_path / "missing"])
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    shutil.copy(fleet / "loader-01" / "push_001.blf", a / "x.blf")
    shutil.copy(fleet / "loader-01" / "push_003.blf", b / "x.blf")
    with pytest.raises(TcalError, match="share the output name"):
        collect_logs([a / "x.blf", b / "x.blf"])


def test_bad_inputs_exit_2(fleet, tmp_path, capsys):
    code, _, err = _run(["batch", "decode", str(tmp_path / "nothing*.blf"), "-o", str(tmp_path / "o")], capsys)
    assert code == 2 and "matches no file" in err and "Traceback" not in err
    code, _, err = _run(["batch", "fly", str(fleet), "-o", str(tmp_path / "o")], capsys)
    assert code == 2 and "fly" in err


def test_local_pool_and_dask_give_identical_tables_then_resume(fleet, tmp_path, capsys):
    distributed = pytest.importorskip("distributed", reason="the dask extra is not installed (pip install '.[dask]')")
    local, remote = tmp_path / "local", tmp_path / "dask"
    code, d, _ = _run(["batch", "decode", str(fleet), "-o", str(local), "--workers", "2", "--json"], capsys)
    assert code == 1 and d["failed"] == 1 and d["ok"] == N_LOGS - 1 and d["skipped"] == 0
    corrupt = json.loads((fleet / "fleet.json").read_text())
    bad = [n for n, t in corrupt["logs"].items() if t["corrupt"]]
    assert len(bad) == 1
    t_local = _table(local)
    row = t_local.set_index("name").loc[bad[0]]
    assert row["status"] == "failed" and "truncated" in row["error"]

    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as c:
        code, d, _ = _run(["batch", "decode", str(fleet), "-o", str(remote), "--dask", c.scheduler_address,
                           "--json"], capsys)
    assert code == 1 and d["failed"] == 1 and d["executor"].startswith("dask")
    t_dask = _table(remote)
    pd.testing.assert_frame_equal(t_local.drop(columns=VARYING), t_dask.drop(columns=VARYING))

    # the per-log outputs are what the single-file decode writes, and frames agree with python-can's reader
    name = "loader-01/push_001.blf"
    ref = decode_log(fleet / name).signals
    for out in (local, remote):
        pd.testing.assert_frame_equal(pd.read_parquet(out / f"{name}.parquet"), ref)
    with can.BLFReader(str(fleet / name)) as reader:
        n_frames = sum(1 for _ in reader)
    assert t_local.set_index("name").loc[name, "frames"] == n_frames

    # second run: every good log is skipped (its row kept), the corrupt one is retried and fails again
    code, d, _ = _run(["batch", "decode", str(fleet), "-o", str(local), "--workers", "1", "--json"], capsys)
    assert code == 1 and d["skipped"] == N_LOGS - 1 and d["failed"] == 1 and d["ok"] == 0
    again = _table(local)
    ok = again["status"] != "failed"
    assert (again.loc[ok, "status"] == "skipped").all()
    pd.testing.assert_frame_equal(again.loc[ok].drop(columns=VARYING + ["status"]),
                                  t_local.loc[ok].drop(columns=VARYING + ["status"]))

    # delete one output: only that log is redone
    gone = "loader-02/push_010.asc.parquet"
    (local / gone).unlink()
    code, d, _ = _run(["batch", "decode", str(fleet), "-o", str(local), "--workers", "1", "--json"], capsys)
    redo = _table(local).set_index("name")
    assert code == 1 and d["ok"] == 1 and redo.loc["loader-02/push_010.asc", "status"] == "ok"
    assert (local / gone).is_file() and d["skipped"] == N_LOGS - 2

    # a touched but unchanged log is still skipped (content hash); changed content or options redo
    log = fleet / "loader-01" / "push_003.blf"
    log.touch()
    code, d, _ = _run(["batch", "decode", str(fleet), "-o", str(local), "--workers", "1", "--json"], capsys)
    assert d["ok"] == 0 and d["skipped"] == N_LOGS - 1
    code, d, _ = _run(["batch", "decode", str(fleet / "loader-01"), "-o", str(local / "l1"), "--workers", "1",
                       "--json"], capsys)
    code, d, _ = _run(["batch", "decode", str(fleet / "loader-01"), "-o", str(local / "l1"), "--workers", "1",
                       "--rate", "50", "--json"], capsys)
    assert code == 0 and d["ok"] == 6 and d["skipped"] == 0
    assert np.allclose(np.diff(pd.read_parquet(local / "l1" / "push_001.blf.parquet")["time"]), 0.02)
    code, d, _ = _run(["batch", "decode", str(fleet / "loader-01"), "-o", str(local / "l1"), "--workers", "1",
                       "--rate", "50", "--force", "--json"], capsys)
    assert d["ok"] == 6


def test_replay_batch_rows_match_the_single_file_replay(fleet, tmp_path, capsys):
    out = tmp_path / "rep"
    logs = [str(fleet / "loader-01" / "push_001.blf"), str(fleet / "loader-01" / "push_002.asc"),
            str(fleet / "loader-04" / "push_021.blf")]  # the last one is the corrupt log
    code, d, _ = _run(["batch", "replay", *logs, "-o", str(out), "--workers", "1", "--json"], capsys)
    assert code == 1 and d["ok"] == 2 and d["failed"] == 1 and d["push_table"]
    table = _table(out).set_index("name")
    code1, single, _ = _run(["replay", logs[0], "--no-rerun", "--json"], capsys)
    assert code1 == 0
    r = table.loc["push_001.blf"]
    assert r["machine"] == "reference" and r["n_pushes"] >= 1
    assert r["traction_gain"] == pytest.approx(single["traction_gain"], rel=1e-12)
    assert [r["traction_gain_ci95_low"], r["traction_gain_ci95_high"]] == pytest.approx(single["traction_gain_ci95"])
    assert r["kappa_peak"] == pytest.approx(single["surface"]["kappa_peak"])
    assert r["kappa_setpoint_final"] == pytest.approx(single["kappa_setpoint_final"])
    assert json.loads((out / "push_001.blf.json").read_text())["traction_gain"] == pytest.approx(r["traction_gain"])
    pushes = pd.read_parquet(out / "pushes.parquet")
    assert set(pushes["name"]) == {"push_001.blf", "push_002.asc"}
    first = pushes[pushes["name"] == "push_001.blf"]
    assert len(first) == r["n_pushes"]
    # the largest push is the top-level one (contract §5)
    top = first.loc[first["baseline_force_N"].idxmax()]
    assert top["traction_gain"] == pytest.approx(r["traction_gain"])


def test_fsspec_url_inputs(fleet, tmp_path, capsys):
    fsspec = pytest.importorskip("fsspec", reason="fsspec comes with the dask extra")
    mem = fsspec.filesystem("memory")
    picks = ["loader-01/push_001.blf", "loader-01/push_004.asc.gz", "loader-04/push_021.blf"]  # last: corrupt
    for name in picks:
        mem.pipe(f"/tcal-test-fleet/{name}", (fleet / name).read_bytes())
    out = tmp_path / "mem"
    code, d, _ = _run(["batch", "decode", "memory://tcal-test-fleet", "-o", str(out), "--workers", "1", "--json"],
                      capsys)
    assert code == 1 and d["ok"] == 2 and d["failed"] == 1
    table = _table(out).set_index("name")
    assert list(table.index) == picks
    err = table.loc[picks[2], "error"]  # names the URL, not the worker's temporary copy
    assert err.startswith("memory://") and "tcal-test-fleet/loader-04/push_021.blf: truncated" in err
    for name in picks[:2]:  # the same table as decoding the local file
        pd.testing.assert_frame_equal(pd.read_parquet(out / f"{name}.parquet"), decode_log(fleet / name).signals)
    code, d, _ = _run(["batch", "decode", "memory://tcal-test-fleet/*/*.blf", "-o", str(out), "--workers", "1",
                       "--json"], capsys)
    assert d["skipped"] == 1 and d["failed"] == 1  # unchanged URL inputs are skipped too
    mem.pipe("/tcal-test-fleet/loader-01/push_001.blf", (fleet / "loader-01/push_003.blf").read_bytes())
    code, d, _ = _run(["batch", "decode", "memory://tcal-test-fleet/*/*.blf", "-o", str(out), "--workers", "1",
                       "--json"], capsys)
    assert d["ok"] == 1  # changed content behind the URL is redone
    mem.rm("/tcal-test-fleet", recursive=True)


def test_replay_headline_reads_the_pushes_list_when_the_report_has_one():
    """Contract §5's `pushes` shape (issue 12) and the single-push shape give the same table columns."""
    from tcal.replay.batch import headline, push_rows

    surface = {"kappa_peak": 0.2, "mu_peak": 0.8}
    single = {"traction_gain": 0.3, "traction_gain_ci95": [0.2, 0.4], "kappa_setpoint_final": 0.21,
              "baseline_force_N": 1e4, "predicted_force_N": 1.3e4, "surface": surface,
              "push": {"t_start_s": 1.0, "t_end_s": 6.0}, "warnings": ["w"]}
    pushes = [{"index": 0, "t_start_s": 1.0, "t_end_s": 6.0, "baseline_force_N": 1e4, "predicted_force_N": 1.3e4,
               "traction_gain": 0.3, "traction_gain_ci95": [0.2, 0.4], "kappa_setpoint_final": 0.21,
               "surface": surface},
              {"index": 1, "t_start_s": 9.0, "t_end_s": 12.0, "baseline_force_N": 8e3, "predicted_force_N": 8.8e3,
               "traction_gain": 0.1, "traction_gain_ci95": [0.0, 0.2], "kappa_setpoint_final": 0.3,
               "surface": {"kappa_peak": 0.3, "mu_peak": 0.6}}]
    multi = dict(single, pushes=pushes, summary={"n_pushes": 2, "median_gain": 0.2, "gain_range": [0.1, 0.3]})
    h1, h2 = headline("replay", single), headline("replay", multi)
    assert h1["n_pushes"] == 1 and h2["n_pushes"] == 2 and h2["median_gain"] == 0.2 and h1["median_gain"] == 0.3
    assert {k: v for k, v in h1.items() if k not in ("n_pushes", "median_gain")} == \
        {k: v for k, v in h2.items() if k not in ("n_pushes", "median_gain")}
    rows = push_rows(multi)
    assert [r["index"] for r in rows] == [0, 1] and rows[1]["kappa_peak"] == 0.3
    assert rows[1]["traction_gain_ci95_low"] == 0.0 and rows[1]["traction_gain_ci95_high"] == 0.2
    assert push_rows(single) == rows[:1]
    assert headline("replay", dict(multi, summary={}))["median_gain"] == pytest.approx(0.2)  # from the list


def test_per_log_outputs_are_guarded_and_all_or_nothing(fleet, tmp_path, monkeypatch):
    """Issue 15 for batch: a log's output that is one of its inputs is refused (the input unchanged), and a log
    that fails after writing part of its outputs leaves none of them (and no temporary files)."""
    import tcal.replay.batch as batch

    log = fleet / "loader-01" / "push_001.blf"
    out = tmp_path / "guard"
    out.mkdir()
    cal = out / "push_001.blf.json"  # where the report would go
    cal.write_text('{"kind": "force calibration"}')
    row = batch.run_task(batch.LogTask("replay", str(log), "push_001.blf", str(out), {"cal": str(cal)}, "k"))
    assert row["status"] == "failed" and "would overwrite the input" in row["error"] and str(cal) in row["error"]
    assert cal.read_text() == '{"kind": "force calibration"}'
    cal.unlink()

    def full_disk(_obj):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(batch, "to_json", full_disk)  # fails after the .rrd has been written
    row = batch.run_task(batch.LogTask("replay", str(log), "push_001.blf", str(out), {"rerun": True}, "k"))
    assert row["status"] == "failed" and "No space left" in row["error"]
    assert sorted(p.name for p in out.rglob("*")) == []
