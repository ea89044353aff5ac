"""SIGTERM to `tcal batch` mid-run (session 10, finding 1: a job's time limit, systemd, `kill`): exit 143, the table
of the logs finished so far is written, no worker process outlives the batch, no temporary file is left, and the
next run skips the finished logs. Before, the batch died without its table and its spawned workers stayed alive."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
N_LOGS = 40


def _children(pid: int) -> list[int]:
    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                kids.append(int(d.name))
    return kids


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.parametrize("how", ["sigterm-main", "sigint-group"])
def test_an_interrupt_mid_batch_writes_the_table_and_stops_the_workers(tmp_path, how):
    """SIGTERM to the batch process (a job's time limit); SIGINT to its process group (Ctrl-C in a terminal)."""
    src = tmp_path / "in"
    src.mkdir()
    for i in range(N_LOGS):
        shutil.copy(SAMPLES / "push_high_mu.blf", src / f"run_{i:02d}.blf")
    out = tmp_path / "out"
    cmd = [sys.executable, "-c", "import sys; from tcal.cli.main import main; sys.exit(main())",
           "batch", "decode", str(src), "-o", str(out), "--workers", "2"]
    env = dict(os.environ, TCAL_NO_CONFIG="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    manifests = out / ".tcal-batch"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (manifests.is_dir() and any(manifests.iterdir())):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    workers = [p for p in _children(proc.pid) if "spawn_main" in _cmdline(p)]  # not the resource tracker
    if how == "sigterm-main":
        proc.send_signal(signal.SIGTERM)
    else:
        os.killpg(proc.pid, signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=60)
        time.sleep(0.5)
        orphans = [p for p in workers if _alive(p)]
    finally:  # never leave a process behind, even when this test fails
        for p in [proc.pid, *workers]:
            if _alive(p):
                os.kill(p, signal.SIGKILL)
    assert proc.returncode == (143 if how == "sigterm-main" else 130), err
    assert "Traceback" not in err and "run the same command again" in err, err
    assert workers and not orphans, (workers, orphans)
    table = pd.read_parquet(out / "batch.parquet")
    done = sorted(p.name for p in manifests.iterdir())
    # the table has the logs whose rows reached the parent; a worker may have finished one more (its outputs and
    # manifest are complete) just before the signal: that log is skipped by the next run
    assert 0 < len(done) < N_LOGS and len(table) <= len(done) and set(table["status"]) <= {"ok"}
    assert {f"{n}.json" for n in table["name"]} <= set(done)
    left = [p for p in out.rglob(".*") if p != manifests]
    assert not left, left  # no temporary file anywhere
    for name in done:
        assert pd.read_parquet(out / f"{name.removesuffix('.json')}.parquet").shape[0] > 0
    # the next run skips the finished logs and does the rest
    rerun = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{len(done)} up to date, {N_LOGS - len(done)} to run" in rerun.stderr
    assert (pd.read_parquet(out / "batch.parquet")["status"] != "failed").all()
