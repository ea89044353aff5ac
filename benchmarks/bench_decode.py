"""Benchmark: read + decode + map a BLF of the reference machine DBC; tcal vs python-can + cantools.

    python benchmarks/bench_decode.py [--frames 2000000] [--peer-frames 200000] [--keep DIR]

The log is generated first with `write_log` (the reference machine's channels, every message at its
cycle time) into a temporary folder. tcal = `decode_log(path)` (read, J1939 match, vectorised decode,
mapping to SI, wide table), run in a fresh subprocess so its peak RSS is its own. Peer = python-can
`BLFReader` + `cantools.Database.decode_message(..., decode_choices=False)` per frame + the same unit
conversion per mapped signal into Python lists — timed on the first `--peer-frames` frames (it is
linear in frames) and reported as frames/s.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from tcal.toolkit.io.dbc import load_plan
from tcal.toolkit.io.decode import reference_dbc, reference_map
from tcal.toolkit.io.mapping import CANONICAL, load_mapping
from tcal.toolkit.io.writer import write_log

_CHILD = r"""
import json, resource, sys, time
t0 = time.perf_counter()
from tcal.toolkit.io.decode import decode_log
t1 = time.perf_counter()
r = decode_log(sys.argv[1])
t2 = time.perf_counter()
table = r.signals
t3 = time.perf_counter()
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
del table, r
t4 = time.perf_counter()
r = decode_log(sys.argv[1])
t5 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "decode_s": t2 - t1, "table_s": t3 - t2, "warm_decode_s": t5 - t4,
                  "frames": r.stats["frames"], "decoded": r.stats["decoded"], "rows": len(r.signals),
                  "cols": r.signals.shape[1], "maxrss_mb": rss}))
"""


def frames_per_second() -> float:
    plan = load_plan(reference_dbc())
    names = {c.message for c in load_mapping(reference_map(), plan)}
    return sum(1.0 / m.cycle_time_s for m in plan.messages if m.name in names)


def make_signals(n_frames: int) -> pd.DataFrame:
    seconds = n_frames / frames_per_second()
    t = np.arange(0.0, seconds + 0.02, 0.01)
    rng = np.random.default_rng(0)
    df = pd.DataFrame({"time": t})
    for i, ch in enumerate(CANONICAL):
        base = np.sin((0.05 + 0.01 * i) * t) + 0.01 * rng.standard_normal(t.size)
        scale = 5e6 if ("pressure" in ch or "command" in ch) else (0.5 if ch.endswith("angle") else 50.0)
        df[ch] = scale * (base + (1.0 if scale == 5e6 else 0.0))
    return df


def run_tcal(path: Path, cache: bool) -> dict:
    env = dict(os.environ)
    if not cache:
        env["TCAL_CACHE_DIR"] = ""  # compile the plan with cantools and resolve units with pint in the timing
    out = subprocess.run([sys.executable, "-c", _CHILD, str(path)], check=True, capture_output=True, text=True,
                         env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_peer(path: Path, n: int) -> dict:
    import can
    import cantools

    db = cantools.database.load_file(str(reference_dbc()))
    plan = load_plan(reference_dbc())
    mapping = load_mapping(reference_map(), plan)
    by_msg: dict[str, list] = {}
    for c in mapping:
        by_msg.setdefault(c.message, []).append(c)
    out: dict[str, list] = {c.channel: [] for c in mapping}
    times: dict[str, list] = {c.channel: [] for c in mapping}
    t0 = time.perf_counter()
    k = 0
    for msg in itertools.islice(can.BLFReader(str(path)), n):
        k += 1
        try:
            m = db.get_message_by_frame_id(msg.arbitration_id)
            values = m.decode(msg.data, decode_choices=False)
        except (KeyError, cantools.database.DecodeError):
            continue
        for c in by_msg.get(m.name, ()):
            out[c.channel].append(c.to_si(values[c.signal]))
            times[c.channel].append(msg.timestamp)
    dt = time.perf_counter() - t0
    return {"frames": k, "seconds": dt}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2_000_000)
    ap.add_argument("--peer-frames", type=int, default=200_000)
    ap.add_argument("--keep", type=Path, help="write the log here instead of a temp folder")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        path = folder / "bench_reference.blf"
        t0 = time.perf_counter()
        n = write_log(make_signals(args.frames), path)
        gen = time.perf_counter() - t0
        print(f"generated {n} frames ({path.stat().st_size / 1e6:.1f} MB BLF) in {gen:.1f} s "
              f"({n / gen:,.0f} frames/s with write_log)")
        peer = run_peer(path, args.peer_frames)
        pfps = peer["frames"] / peer["seconds"]
        print(f"peer python-can BLFReader + cantools decode_message + SI lists: first {peer['frames']} frames "
              f"(subset) in {peer['seconds']:.2f} s = {pfps:,.0f} frames/s")
        for cache in (False, True):
            ours = run_tcal(path, cache)
            nf = ours["frames"]
            fps = nf / ours["decode_s"]
            warm = nf / ours["warm_decode_s"]
            with_table = nf / (ours["decode_s"] + ours["table_s"])
            label = "plan cache hit" if cache else "no plan cache (cantools + pint in the timing)"
            print(f"tcal decode_log (read + decode + map to SI series), fresh process, {label}: {nf} frames in "
                  f"{ours['decode_s']:.2f} s = {fps:,.0f} frames/s = {fps / pfps:.1f}x peer "
                  f"(+{ours['import_s']:.2f} s imports)")
            print(f"  second call in the same process: {ours['warm_decode_s']:.2f} s = {warm:,.0f} frames/s "
                  f"= {warm / pfps:.1f}x peer")
            print(f"  + wide table (.signals, {ours['rows']} x {ours['cols']}): {ours['table_s']:.2f} s; "
                  f"with it {with_table:,.0f} frames/s = {with_table / pfps:.1f}x peer; "
                  f"peak RSS {ours['maxrss_mb']:.0f} MB")


if __name__ == "__main__":
    main()
