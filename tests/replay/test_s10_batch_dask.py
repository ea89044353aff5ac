"""Dask (session 10, finding 6): a cluster whose workers run another tcal is refused before anything is written,
and a scheduler that goes away mid-batch fails the unfinished logs with one line each, without distributed's
reconnect tracebacks on stderr."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from helpers import run_cli

from tcal.replay import batch

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
distributed = pytest.importorskip("distributed", reason="the dask extra is not installed (pip install '.[dask]')")


def _logs(folder: Path, n: int) -> Path:
    folder.mkdir()
    for i in range(n):
        shutil.copy(SAMPLES / "push_high_mu.blf", folder / f"run_{i:02d}.blf")
    return folder


def test_workers_with_another_tcal_are_refused(tmp_path, capsys, monkeypatch):
    src = _logs(tmp_path / "in", 1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as c:
        out = tmp_path / "same"
        code, _, err = run_cli(["batch", "decode", str(src), "-o", str(out), "--dask", c.scheduler_address], capsys)
        assert code == 0, err  # the same tcal: accepted
        # the client's tcal differs from the workers' (as after an upgrade of the client only)
        monkeypatch.setattr(batch, "_client_fingerprint", lambda: {"version": "0.0.1", "code": "0" * 64})
        out = tmp_path / "other"
        code, _, err = run_cli(["batch", "decode", str(src), "-o", str(out), "--dask", c.scheduler_address], capsys)
    assert code == 2
    assert "runs another tcal" in err and "version 0.0.1" in err and "1 of 1 workers differ" in err
    assert not out.exists()


def _start(cmd: list[str], log: Path):
    import subprocess

    return subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT)


def test_a_scheduler_that_goes_away_fails_the_rest_in_one_line_each(tmp_path):
    """`dask scheduler` and `dask worker` subprocesses on 127.0.0.1 and `tcal batch decode --dask` as a user runs it;
    the scheduler is killed (SIGKILL) once the first log is done. The client's reconnect attempts printed two
    tracebacks on stderr before, and the rows said `FutureCancelledError … scheduler-connection-lost`."""
    import json
    import os
    import subprocess
    import sys
    import time

    import pandas as pd

    src = _logs(tmp_path / "in", 12)
    sfile, out = tmp_path / "scheduler.json", tmp_path / "out"
    sched = _start([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                    "--dashboard-address", ":0", "--scheduler-file", str(sfile)], tmp_path / "sched.log")
    procs = [sched]
    try:
        deadline = time.monotonic() + 60
        while not sfile.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(sfile.read_text())["address"]
        procs.append(_start([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                             "--dashboard-address", ":0", "--local-directory", str(tmp_path / "dw")],
                            tmp_path / "worker.log"))
        client = distributed.Client(address, timeout="30s")
        client.wait_for_workers(1, timeout=60)
        client.close()
        env = dict(os.environ, TCAL_NO_CONFIG="1")
        run = subprocess.Popen([sys.executable, "-c", "import sys; from tcal.cli.main import main; sys.exit(main())",
                                "batch", "decode", str(src), "-o", str(out), "--dask", address],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        procs.append(run)
        manifests = out / ".tcal-batch"
        while time.monotonic() < deadline + 60 and not (manifests.is_dir() and any(manifests.iterdir())):
            time.sleep(0.02)
        sched.kill()
        _, err = run.communicate(timeout=120)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    assert run.returncode == 1, err
    rows = pd.read_parquet(out / "batch.parquet")
    lost = rows[rows["status"] == "failed"]
    assert len(lost) and lost["error"].str.contains("connection to the Dask scheduler was lost").all()
    assert (rows["status"].isin(["ok", "failed"])).all()
    assert "Traceback" not in err


def test_workers_that_do_not_see_the_files_are_refused(tmp_path, capsys, monkeypatch):
    """Tasks carry paths: a worker without the shared filesystem failed every log with `internal error:
    FileNotFoundError`. Now the batch is refused up front naming the worker and the path (the workers see what the
    client sees here, so the client is made to ask about a path nobody has), and a log that vanished says where."""
    src = _logs(tmp_path / "in", 1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as c:
        with distributed.Client(c.scheduler_address) as client:
            batch.check_dask_visibility(client, [str(src / "run_00.blf"), str(tmp_path)])  # seen: no error
            with pytest.raises(batch.TcalError, match="does not see .*nowhere.blf .*1 of 1 workers"):
                batch.check_dask_visibility(client, [str(tmp_path / "nowhere.blf")])
    task = batch.LogTask("decode", str(tmp_path / "gone.blf"), "gone.blf", str(tmp_path / "out"), {}, "k")
    row = batch.run_task(task)
    assert row["status"] == "failed" and "no such file on" in row["error"] and "internal error" not in row["error"]
