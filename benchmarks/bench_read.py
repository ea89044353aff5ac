"""Log-reader benchmark: tcal's BLF reader vs python-can's BLFReader on the same synthetic BLF, plus peak memory.

Usage: python benchmarks/bench_read.py [--frames 2000000] [--file /tmp/tcal_bench_read.blf] [--big 10000000]

Writes the BLF once with python-can's BLFWriter (kept for re-runs), then times
  * tcal.toolkit.io.readers.read_log (our numpy/numba BLF parser, chunked),
  * python-can BLFReader iterated to the end (Message objects; the peer),
and prints frames/s for both and the ratio. Peak memory of read_log is measured with tracemalloc
(numpy buffers are traced) and the process's max RSS. With --big N it also streams an N-frame file through
iter_log_chunks and reports the peak (the 10-million-frame case of the issue).
"""

from __future__ import annotations

import argparse
import os
import resource
import time
import tracemalloc
from pathlib import Path

import numpy as np
from _timing import best_of


def make_blf(path: Path, n: int, seed: int = 1) -> None:
    """n classic frames on 2 channels, 20 ids, random payloads, 1 ms apart (python-can BLFWriter)."""
    import can

    rng = np.random.default_rng(seed)
    ids = rng.integers(0, 0x7FF, 20)
    payload = rng.integers(0, 256, (4096, 8), dtype=np.uint8)
    tmp = path.with_suffix(".tmp.blf")
    with can.BLFWriter(str(tmp)) as w:
        for i in range(n):
            w.on_message_received(can.Message(timestamp=1.7e9 + i * 1e-3, arbitration_id=int(ids[i % 20]),
                                              is_extended_id=False, data=payload[i % 4096].tobytes(),
                                              channel=i % 2))
    tmp.rename(path)


def traced_peak(fn):  # noqa: ANN001, ANN201
    """(fn(), peak bytes traced by tracemalloc while it ran)."""
    tracemalloc.start()
    try:
        return fn(), tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def ensure(path: Path, n: int) -> None:
    if not path.exists():
        t0 = time.perf_counter()
        make_blf(path, n)
        print(f"wrote {path} ({n} frames) in {time.perf_counter() - t0:.1f} s")


def bench_fd(folder: Path, n: int) -> None:
    """A CAN FD BLF (CAN_FD_MESSAGE objects, 8–64 data bytes, 1 in 10 classic): the general numpy walk."""
    import can

    from tcal.toolkit.io.readers import read_log

    path = folder / f"tcal_bench_read_fd_{n}.blf"
    if not path.exists():
        rng = np.random.default_rng(3)
        lengths = [8, 12, 16, 20, 24, 32, 48, 64]
        payload = rng.integers(0, 256, (512, 64), dtype=np.uint8)
        with can.BLFWriter(str(path)) as w:
            for i in range(n):
                fd = i % 10 != 0
                k = lengths[i % 8] if fd else 8
                w.on_message_received(can.Message(timestamp=1.7e9 + i * 1e-4, arbitration_id=0x100 + i % 30,
                                                  is_fd=fd, data=payload[i % 512, :k].tobytes(), channel=i % 2))
    t_ours, _, fr = best_of(lambda: read_log(path), 1)
    t_pc, _, m = best_of(lambda: sum(1 for _ in can.BLFReader(str(path))), 1)
    assert m == len(fr)
    print(f"BLF CAN FD {n} frames ({path.stat().st_size / 1e6:.1f} MB): tcal {t_ours:.2f} s "
          f"({n / t_ours / 1e6:.2f} M frames/s), python-can {t_pc:.2f} s ({n / t_pc / 1e6:.2f} M frames/s), "
          f"ratio {t_pc / t_ours:.1f}")


def bench_text(folder: Path, n: int) -> None:
    """ASC, candump -L and TRC: our reader vs python-can's on the same file written by python-can."""
    import can

    from tcal.toolkit.io.readers import read_log

    rng = np.random.default_rng(2)
    payload = rng.integers(0, 256, (1024, 8), dtype=np.uint8)
    writers = {"asc": can.ASCWriter, "log": can.CanutilsLogWriter, "trc": can.TRCWriter}
    readers = {"asc": can.ASCReader, "log": can.CanutilsLogReader, "trc": can.TRCReader}
    tiny = folder / "tcal_bench_read_tiny.log"
    tiny.write_text("(1.000000) can0 123#01\n")
    t0 = time.perf_counter()
    read_log(tiny)
    print(f"text scanners' start-up (numba import + compile or cache load), once per process: "
          f"{time.perf_counter() - t0:.2f} s (excluded below)")
    tiny_asc = folder / "tcal_bench_read_tiny.asc"
    tiny_asc.write_text("   1.000000 1  123  Rx d 1 01\n")
    read_log(tiny_asc)
    for suffix, writer in writers.items():
        path = folder / f"tcal_bench_read_{n}.{suffix}"
        if not path.exists():
            w = writer(str(path))
            for i in range(n):
                w.on_message_received(can.Message(timestamp=1.7e9 + i * 1e-3, arbitration_id=0x100 + i % 20,
                                                  is_extended_id=False, data=payload[i % 1024].tobytes(),
                                                  channel=i % 2))
            w.stop()
        t_ours, _, k = best_of(lambda: len(read_log(path)), 1)  # noqa: B023 (called at once)
        t_pc, _, m = best_of(lambda: sum(1 for _ in readers[suffix](str(path))), 1)  # noqa: B023
        assert k == m, (suffix, k, m)
        print(f"{suffix:>4} {n} frames: tcal {t_ours:6.2f} s ({n / t_ours / 1e3:5.0f} k/s), python-can "
              f"{t_pc:6.2f} s ({n / t_pc / 1e3:5.0f} k/s), ratio {t_pc / t_ours:4.1f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=2_000_000)
    ap.add_argument("--file", type=Path, default=Path("/tmp/tcal_bench_read.blf"))
    ap.add_argument("--big", type=int, default=0, help="also stream a file of this many frames")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    ap.add_argument("--fd", type=int, default=500_000, help="frames for the CAN FD BLF case (0: skip)")
    ap.add_argument("--text", type=int, default=200_000, help="frames for the ASC / candump / TRC comparison (0: skip)")
    args = ap.parse_args()

    import can

    from tcal.toolkit.io.readers import iter_log_chunks, read_log

    ensure(args.file, args.frames)
    # warm-up (numba JIT / cache load) on a small slice of work
    next(iter(iter_log_chunks(args.file, chunk_frames=1000)))

    # best of `--repeat` runs each, interleaved (the development machine is shared; the minimum is the least
    # disturbed run)
    t_ours = t_pc = float("inf")
    n = m = 0
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        n = len(read_log(args.file))
        t_ours = min(t_ours, time.perf_counter() - t0)
        t0 = time.perf_counter()
        m = sum(1 for _ in can.BLFReader(str(args.file)))
        t_pc = min(t_pc, time.perf_counter() - t0)
    assert m == n, (m, n)

    print(f"BLF {n} frames ({args.file.stat().st_size / 1e6:.1f} MB)")
    print(f"  tcal read_log        : {t_ours:7.3f} s  {n / t_ours / 1e6:6.2f} M frames/s")
    print(f"  python-can BLFReader : {t_pc:7.3f} s  {n / t_pc / 1e6:6.2f} M frames/s")
    print(f"  speed-up             : {t_pc / t_ours:6.1f} x   (best of {args.repeat}, load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")

    fr, peak = traced_peak(lambda: read_log(args.file))
    cols = (fr.time, fr.channel, fr.arbitration_id, fr.is_extended, fr.dlc, fr.data, fr.is_fd)
    print(f"  read_log peak traced memory: {peak / 1e6:.0f} MB (result arrays "
          f"{sum(a.nbytes for a in cols) / 1e6:.0f} MB)")
    del fr

    if args.fd:
        bench_fd(args.file.parent, args.fd)
    if args.text:
        bench_text(args.file.parent, args.text)

    if args.big:
        big = args.file.with_name(f"tcal_bench_read_{args.big}.blf")
        ensure(big, args.big)
        t0 = time.perf_counter()
        k, peak = traced_peak(lambda: sum(len(chunk) for chunk in iter_log_chunks(big)))
        t_big = time.perf_counter() - t0
        print(f"BLF {k} frames streamed by iter_log_chunks: {t_big:.2f} s, peak traced {peak / 1e6:.0f} MB")
        fr, peak = traced_peak(lambda: read_log(big))
        print(f"BLF {len(fr)} frames with read_log (all in memory): peak traced {peak / 1e6:.0f} MB")
    print(f"process max RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3:.0f} MB")


if __name__ == "__main__":
    main()
