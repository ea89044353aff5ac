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
from tcal.toolkit.io.mapping import CANONICAL, load_mapping
from tcal.toolkit.io.reference import reference_dbc, reference_map
from tcal.toolkit.io.writer import write_log

_CHILD = r"""
import json, resource, sys, time
t0 = time.perf_counter()
from tcal.toolkit.io.decode import resolve_inputs, decode_frames, decode_log
from tcal.toolkit.io.readers import read_log
t1 = time.perf_counter()
plan, mapping = resolve_inputs(None, None)      # DBC → plan, mapping → SI factors (cantools, pint or cache)
t2 = time.perf_counter()
frames = read_log(sys.argv[1])                   # the readers' BLF parser (numba)
t3 = time.perf_counter()
r = decode_frames(frames, plan, mapping)         # match, vectorised decode, SI series
t4 = time.perf_counter()
table = r.signals                                # wide table
t5 = time.perf_counter()
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
n = r.stats["frames"]
del table, r, frames
warm = []
for _ in range(3):
    a = time.perf_counter()
    r = decode_log(sys.argv[1])
    warm.append(time.perf_counter() - a)
print(json.dumps({"import_s": t1 - t0, "inputs_s": t2 - t1, "read_s": t3 - t2, "decode_s": t4 - t3,
                  "table_s": t5 - t4, "warm_s": min(warm), "frames": n, "rows": len(r.signals),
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
    """python-can + cantools on the first `n` frames: reading alone, then reading + decoding + SI lists."""
    import can
    import cantools

    db = cantools.database.load_file(str(reference_dbc()))
    plan = load_plan(reference_dbc())
    mapping = load_mapping(reference_map(), plan)
    by_msg: dict[str, list] = {}
    for c in mapping:
        by_msg.setdefault(c.message, []).append(c)
    t0 = time.perf_counter()
    k = sum(1 for _ in itertools.islice(can.BLFReader(str(path)), n))
    t_read = time.perf_counter() - t0
    out: dict[str, list] = {c.channel: [] for c in mapping}
    times: dict[str, list] = {c.channel: [] for c in mapping}
    t0 = time.perf_counter()
    for msg in itertools.islice(can.BLFReader(str(path)), n):
        try:
            m = db.get_message_by_frame_id(msg.arbitration_id)
            values = m.decode(msg.data, decode_choices=False)
        except (KeyError, cantools.database.DecodeError):
            continue
        for c in by_msg.get(m.name, ()):
            out[c.channel].append(c.to_si(values[c.signal]))
            times[c.channel].append(msg.timestamp)
    return {"frames": k, "read_s": t_read, "seconds": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2_000_000)
    ap.add_argument("--peer-frames", type=int, default=200_000)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each side; the best is reported")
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
        peer = min((run_peer(path, args.peer_frames) for _ in range(args.repeat)), key=lambda r: r["seconds"])
        pfps = peer["frames"] / peer["seconds"]
        print(f"peer python-can BLFReader + cantools decode_message + SI lists, first {peer['frames']} frames "
              f"(subset; best of {args.repeat}): {peer['seconds']:.2f} s = {pfps:,.0f} frames/s "
              f"(reading alone {peer['frames'] / peer['read_s']:,.0f} frames/s)")
        for cache in (False, True):
            ours = min((run_tcal(path, cache) for _ in range(args.repeat)), key=lambda r: r["warm_s"])
            nf = ours["frames"]
            fresh = ours["inputs_s"] + ours["read_s"] + ours["decode_s"]
            label = "plan cache hit" if cache else "no plan cache: cantools parse + pint in the timing"
            print(f"tcal, fresh process, {label} (best of {args.repeat}):")
            print(f"  DBC+map {ours['inputs_s']:.2f} s, read_log {ours['read_s']:.2f} s, decode+map "
                  f"{ours['decode_s']:.2f} s → {nf / fresh:,.0f} frames/s = {nf / fresh / pfps:.1f}x peer "
                  f"(decode+map alone {nf / ours['decode_s']:,.0f} frames/s; imports {ours['import_s']:.2f} s)")
            print(f"  wide table (.signals, {ours['rows']} x {ours['cols']}) {ours['table_s']:.2f} s → with it "
                  f"{nf / (fresh + ours['table_s']):,.0f} frames/s = {nf / (fresh + ours['table_s']) / pfps:.1f}x "
                  f"peer; peak RSS {ours['maxrss_mb']:.0f} MB")
            print(f"  decode_log again in the same process: {ours['warm_s']:.2f} s = {nf / ours['warm_s']:,.0f} "
                  f"frames/s = {nf / ours['warm_s'] / pfps:.1f}x peer")


if __name__ == "__main__":
    main()
