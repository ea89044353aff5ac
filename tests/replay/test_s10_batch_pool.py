"""The local pool when a worker process dies (session 10, finding 2): only the logs running in the dead pool fail,
the rest run on a fresh pool (before, every log not finished yet failed with BrokenProcessPool)."""

from __future__ import annotations

import os
import signal
import time

from tcal.replay.batch import WORKER_DIED, LogTask, _gather, _LocalPool


def _die_or_work(task: LogTask) -> dict:
    """A task function for the spawned workers: the log named `die` kills its own process (as the OOM killer
    would); the others take a moment and return their row."""
    if task.name == "die":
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
    failed = [n for n, r in rows.items() if r["status"] == "failed"]
    # with 2 workers at most one other log was running when "die" killed its process
    assert len(failed) <= 2, failed
    assert all(rows[n]["status"] == "ok" for n in ("c", "d", "e", "f") if n not in failed)
    assert sum(rows[n]["status"] == "ok" for n in ("c", "d", "e", "f")) >= 3
    # the logs after the death ran on a fresh pool: other processes than the ones before it
    before = {rows[n]["pid"] for n in ("a", "b") if rows[n]["status"] == "ok"}
    after = {rows[n]["pid"] for n in ("e", "f") if rows[n]["status"] == "ok"}
    assert after and not (after & before)
