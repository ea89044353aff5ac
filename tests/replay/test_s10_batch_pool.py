"""The local pool when a worker process dies (session 10, finding 2): only the logs running in the dead pool fail,
the rest run on a fresh pool (before, every log not finished yet failed with BrokenProcessPool); and a log that
runs past --timeout fails alone, its worker stopped."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from tcal.replay.batch import WORKER_DIED, LogTask, _gather, _LocalPool


def _die_or_work(task: LogTask) -> dict:
    """A task function for the spawned workers: the log named `die` kills its own process (as the OOM killer
    would); the others take a moment and return their row."""
    if task.name == "die":  # killed while writing its output (the temporary file atomic_path would make)
        (Path(task.out_dir) / ".die.parquet.k2j4x.parquet").write_bytes(b"PAR1 half")
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.05)
    return {"name": task.name, "status": "ok", "error": "", "pid": os.getpid()}


def test_a_dead_worker_fails_only_the_logs_running_with_it(tmp_path):
    names = ["a", "b", "die", "c", "d", "e", "f"]
    tasks = [LogTask("decode", str(tmp_path / n), n, str(tmp_path), {}, "k") for n in names]
    pool = _LocalPool(2, fn=_die_or_work)
    try:
        rows = {t.name: _gather(t, outcome) for t, outcome in pool.run(tasks)}
    finally:
        pool.close()
    assert set(rows) == set(names)
    assert rows["die"]["status"] == "failed" and rows["die"]["error"] == WORKER_DIED
    assert not list(tmp_path.glob(".die.parquet.*"))  # its half-written temporary file was removed
    failed = [n for n, r in rows.items() if r["status"] == "failed"]
    # with 2 workers at most one other log was running when "die" killed its process
    assert len(failed) <= 2, failed
    assert all(rows[n]["status"] == "ok" for n in ("c", "d", "e", "f") if n not in failed)
    assert sum(rows[n]["status"] == "ok" for n in ("c", "d", "e", "f")) >= 3
    # the logs after the death ran on a fresh pool: other processes than the ones before it
    before = {rows[n]["pid"] for n in ("a", "b") if rows[n]["status"] == "ok"}
    after = {rows[n]["pid"] for n in ("e", "f") if rows[n]["status"] == "ok"}
    assert after and not (after & before)


def _hang_or_work(task: LogTask) -> dict:
    """The log named `hang` never returns (records its pid first); the others return at once."""
    if task.name == "hang":
        (Path(task.out_dir) / "hang.pid").write_text(str(os.getpid()))
        time.sleep(3600)
    time.sleep(0.05)
    return {"name": task.name, "status": "ok", "error": "", "pid": os.getpid()}


def test_a_log_over_the_timeout_fails_alone_and_its_worker_is_stopped(tmp_path):
    """--timeout (finding: a log that hangs held the batch for ever): the hanging log fails with the timeout, its
    process is gone, and every other log, also one running beside it then, ends ok."""
    names = ["a", "hang", "b", "c", "d"]
    tasks = [LogTask("decode", str(tmp_path / n), n, str(tmp_path), {}, "k") for n in names]
    pool = _LocalPool(2, fn=_hang_or_work, timeout=5.0)
    try:
        rows = {t.name: _gather(t, outcome) for t, outcome in pool.run(tasks)}
    finally:
        pool.close()
    assert rows["hang"]["status"] == "failed" and "took longer than --timeout 5 s" in rows["hang"]["error"]
    assert all(rows[n]["status"] == "ok" for n in names if n != "hang")
    pid = int((tmp_path / "hang.pid").read_text())
    assert not Path(f"/proc/{pid}").exists() or "Z" in Path(f"/proc/{pid}/stat").read_text().split(")")[-1][:3]


def test_timeout_is_checked_up_front(tmp_path):
    from tcal.replay.batch import TcalError, check_timeout

    for bad in (0, -1.0, float("nan"), float("inf"), True):
        with pytest.raises(TcalError, match="--timeout"):
            check_timeout(bad)
    with pytest.raises(TcalError, match="local pool"):
        check_timeout(10.0, dask="tcp://127.0.0.1:1")
    check_timeout(10.0)
