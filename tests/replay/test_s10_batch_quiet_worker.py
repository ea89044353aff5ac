"""A local batch worker whose task queue delivers an empty message (what a worker reads when the parent closes
the pool's queues while stopping a batch, before the worker's SIGTERM handler runs) exits with 143 and prints
nothing. Before, multiprocessing printed `Process SpawnProcess-2: Traceback … EOFError: Ran out of input` on the
batch's stderr after SIGTERM (seen once in a full suite under load)."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor


def test_a_worker_whose_task_queue_breaks_exits_quietly(capfd):
    from tcal.replay.batch import _QuietSpawnContext, _worker_init

    pool = ProcessPoolExecutor(max_workers=1, mp_context=_QuietSpawnContext(), initializer=_worker_init)
    try:
        assert pool.submit(abs, -3).result(timeout=120) == 3  # the worker is up and waits on its queue
        (proc,) = pool._processes.values()
        queue = pool._call_queue
        queue._sem.acquire()  # as Queue.put does (the reader releases it)
        queue._writer.send_bytes(b"")  # a message cut to nothing: the worker's pickle.loads(b"") raises EOFError
        proc.join(timeout=60)
        assert proc.exitcode == 143
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
    err = capfd.readouterr().err
    assert "Traceback" not in err and "EOFError" not in err, err
