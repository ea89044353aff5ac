"""Throughput of `tcal batch replay` with 1, 2 and all cores, against a shell loop over `tcal replay` (issue 14).

1. A fleet of N push logs (`synth_fleet`, the corrupt one removed) is replayed by `tcal batch replay` with
   --workers 1, 2 and all cores, each in a fresh process with --force (imports and worker start-up included):
   logs per minute, the speed-up over 1 worker and the scaling efficiency (speed-up / workers; goal ≥ 0.8 on 2);
   also the median time of one log inside a worker and its ratio to 1 worker's ("steady efficiency": the
   parallel efficiency once the workers are up, without their start-up).
2. The peer, measured in the same run: a loop that starts `tcal replay LOG -o REPORT.json --no-rerun` once per
   log, as a shell script would, paying the interpreter, the imports and the numba cache load every time.
3. A fresh worker process: the time of its first and second log, and numba's cache hits / misses of the
   simulator kernel (misses 0: it loaded the on-disk cache instead of compiling).
4. Peak memory (max RSS) of one worker on an hour-long log (bench_replay's hour: 119 drive cycles and a push,
   2.8 M frames), for `batch replay` and `batch decode`. Skipped with --no-memory.

Run: python benchmarks/bench_batch.py [--logs 24] [--duration 8] [--json] [--keep DIR] [--no-memory]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_WRAP = """
import json, resource, sys, time
from tcal.cli.main import main
t = time.perf_counter()
try:
    main(sys.argv[1:])
except SystemExit:
    pass
print(json.dumps({"wall_s": time.perf_counter() - t,
                  "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}), file=sys.stderr)
"""


def _tcal(args: list[str]) -> tuple[float, subprocess.CompletedProcess]:
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "tcal.cli.main", *args], capture_output=True, text=True)
    return time.perf_counter() - t, p


def _rss(args: list[str]) -> dict[str, float]:
    """Run a tcal command in a child interpreter; its wall time and peak RSS (MB)."""
    p = subprocess.run([sys.executable, "-c", _WRAP, *args], capture_output=True, text=True)
    return json.loads(p.stderr.strip().splitlines()[-1])


def _probe(paths: list[str], out_dir: str) -> dict[str, float]:
    """In a fresh worker: run two logs, report their times and the kernel's numba cache statistics."""
    from tcal.replay.batch import LogTask, options_key, run_task

    key = options_key("replay", {})
    times = []
    for p in paths:
        t = time.perf_counter()
        run_task(LogTask("replay", p, Path(p).name, out_dir, {}, key))
        times.append(time.perf_counter() - t)
    from tcal.toolkit import _kernel

    st = _kernel.kernel.stats
    return {"first_s": times[0], "second_s": times[1], "cache_hits": float(sum(st.cache_hits.values())),
            "cache_misses": float(sum(st.cache_misses.values()))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=24, help="logs in the fleet (default 24)")
    ap.add_argument("--duration", type=float, default=8.0, help="push length in s (default 8)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--keep", type=Path, default=None, help="folder to keep the generated logs in")
    ap.add_argument("--no-memory", action="store_true", help="skip the hour-log memory figures")
    args = ap.parse_args()
    from tcal.replay.batch import collect_logs, default_workers
    from tcal.replay.pipeline import replay_log
    from tcal.toolkit.synth import synth_fleet

    folder = args.keep or Path(tempfile.mkdtemp(prefix="tcal_bench_batch_"))
    fleet = folder / "fleet"
    if not fleet.exists():
        res = synth_fleet(args.logs + 1, fleet, seed=3, duration=args.duration)
        (fleet / res.corrupt).unlink()
    logs = [r.path for r in collect_logs([fleet])]
    replay_log(logs[0])  # warm the numba cache (not timed)
    out: dict[str, object] = {"logs": len(logs), "push_s": args.duration, "cores": default_workers(),
                              "load_before": os.getloadavg()[0]}

    runs: dict[str, dict[str, float]] = {}
    for w in sorted({1, 2, default_workers()}):
        wall, p = _tcal(["batch", "replay", str(fleet), "-o", str(folder / f"out_{w}"), "--workers", str(w),
                         "--force", "--json"])
        if p.returncode != 0:
            raise SystemExit(p.stderr)
        import pandas as pd

        per_log = pd.read_parquet(folder / f"out_{w}" / "batch.parquet")["duration_s"].median()
        runs[str(w)] = {"wall_s": wall, "logs_per_min": 60.0 * len(logs) / wall, "median_log_s": float(per_log)}
    t = time.perf_counter()
    (folder / "loop").mkdir(exist_ok=True)
    for log in logs:
        _, p = _tcal(["replay", log, "-o", str(folder / "loop" / (Path(log).name + ".json")), "--no-rerun"])
        if p.returncode != 0:
            raise SystemExit(p.stderr)
    loop = time.perf_counter() - t
    one = runs["1"]["wall_s"]
    for w, r in runs.items():
        r["speedup"] = one / r["wall_s"]
        r["efficiency"] = r["speedup"] / int(w)
        r["vs_shell_loop"] = loop / r["wall_s"]
        r["steady_efficiency"] = runs["1"]["median_log_s"] / r["median_log_s"]
    out["batch"] = runs
    out["shell_loop"] = {"wall_s": loop, "logs_per_min": 60.0 * len(logs) / loop}

    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        out["fresh_worker"] = pool.submit(_probe, logs[:2], str(folder / "probe")).result()
    out["load_after"] = os.getloadavg()[0]

    if not args.no_memory:
        sys.path.insert(0, str(Path(__file__).parent))
        from bench_replay import _hour_table

        from tcal.toolkit.io.writer import write_log

        hour = folder / "hour" / "hour.blf"
        if not hour.exists():
            hour.parent.mkdir(exist_ok=True)
            write_log(_hour_table(), hour, seed=1)
        mem = {}
        for cmd in ("replay", "decode"):
            mem[cmd] = _rss(["batch", cmd, str(hour), "-o", str(folder / f"hour_{cmd}"), "--workers", "1",
                             "--force"])
        mem["log_mb"] = hour.stat().st_size / 1e6
        out["hour_memory"] = mem

    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"{len(logs)} push logs of {args.duration:g} s, {out['cores']} cores, load {out['load_before']:.1f} → "
          f"{out['load_after']:.1f}")
    print(f"{'':24}{'wall s':>9}{'logs/min':>10}{'speed-up':>10}{'efficiency':>12}{'vs loop':>9}"
          f"{'median log s':>14}{'steady eff.':>13}")
    for w, r in runs.items():
        print(f"{'batch --workers ' + w:24}{r['wall_s']:9.2f}{r['logs_per_min']:10.1f}{r['speedup']:10.2f}"
              f"{r['efficiency']:12.2f}{r['vs_shell_loop']:9.2f}{r['median_log_s']:14.2f}{r['steady_efficiency']:13.2f}")
    s = out["shell_loop"]
    print(f"{'shell loop tcal replay':24}{s['wall_s']:9.2f}{s['logs_per_min']:10.1f}")
    f = out["fresh_worker"]
    print(f"fresh worker: first log {f['first_s']:.2f} s, second {f['second_s']:.2f} s; kernel numba cache "
          f"hits {f['cache_hits']:.0f}, misses {f['cache_misses']:.0f}")
    if "hour_memory" in out:
        m = out["hour_memory"]
        print(f"1 h log ({m['log_mb']:.0f} MB BLF), one worker: replay peak RSS {m['replay']['maxrss_mb']:.0f} MB "
              f"({m['replay']['wall_s']:.1f} s), decode {m['decode']['maxrss_mb']:.0f} MB "
              f"({m['decode']['wall_s']:.1f} s)")


if __name__ == "__main__":
    main()
