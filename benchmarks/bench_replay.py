"""End-to-end speed of `tcal replay` (issue 6, acceptance 3).

1. A 30 s log (a pile push made by `tcal synth push-high-mu --duration 30`), decode → report → .rrd: wall time of
   the `tcal replay` command (a fresh process, imports included) and of the library call in a warm process.
   Goal: ≤ 5 s.
2. An hour-long log: 119 drive cycles of 30 s (no pile) followed by a 30 s pile push, so the replay finds the one
   push among an hour of driving. Goal: ≥ 200× real time (≤ 18 s for the library call).

Run: python benchmarks/bench_replay.py [--json] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _hour_table():
    """Signals table of an hour of driving ending in a push (time + canonical SI channels)."""
    import pandas as pd

    from tcal.toolkit.params import MachineParams
    from tcal.toolkit.synth.runs import drive_cycle_signals, push_signals

    m = MachineParams()
    push, _, _, _ = push_signals("paper-high-mu", m, seed=1, duration=30.0)
    cycle, _, _, _ = drive_cycle_signals(m, seed=1, duration=30.0)
    for col in push.columns:  # implement idle while driving: the push's values before contact
        if col not in cycle.columns:
            cycle[col] = push[col].iloc[0]
    cycle = cycle[push.columns]
    dt = float(push["time"].iloc[1] - push["time"].iloc[0])
    parts, t0 = [], 0.0
    for _ in range(119):
        c = cycle.copy()
        c["time"] = c["time"] + t0
        parts.append(c.iloc[:-1])
        t0 += float(cycle["time"].iloc[-1])
    p = push.copy()
    p["time"] = p["time"] + t0
    parts.append(p)
    table = pd.concat(parts, ignore_index=True)
    assert np.all(np.diff(table["time"].to_numpy()) > 0.5 * dt)
    return table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--keep", type=Path, default=None, help="folder to keep the generated logs in")
    args = ap.parse_args()
    from tcal.replay.pipeline import replay_log
    from tcal.replay.recording import write_recording
    from tcal.toolkit.io.writer import write_log
    from tcal.toolkit.synth.runs import synth_log

    folder = args.keep or Path(tempfile.mkdtemp(prefix="tcal_bench_replay_"))
    folder.mkdir(parents=True, exist_ok=True)
    out: dict[str, float] = {}

    log30 = folder / "push_30s.blf"
    if not log30.exists():
        synth_log("push-high-mu", log30, duration=30.0)
    replay_log(log30)  # warm: numba cache, imports
    t = time.perf_counter()
    rep = replay_log(log30)
    write_recording(folder / "push_30s.rrd", rep.recording)
    out["log30_library_s"] = time.perf_counter() - t
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "tcal.cli.main", "replay", str(log30), "--rerun",
                        str(folder / "push_30s_cli.rrd"), "--json"], capture_output=True, text=True)
    out["log30_command_s"] = time.perf_counter() - t
    if p.returncode != 0:
        raise SystemExit(p.stderr)
    out["log30_gain"] = json.loads(p.stdout)["traction_gain"]

    log_h = folder / "hour.blf"
    if not log_h.exists():
        t = time.perf_counter()
        frames = write_log(_hour_table(), log_h, seed=1)
        out["hour_generate_s"] = time.perf_counter() - t
        out["hour_frames"] = frames
    t = time.perf_counter()
    rep = replay_log(log_h)
    write_recording(folder / "hour.rrd", rep.recording)
    wall = time.perf_counter() - t
    out["hour_library_s"] = wall
    out["hour_realtime_factor"] = 3600.0 / wall
    out["hour_push_start_s"] = rep.push.t_start
    out["hour_gain"] = rep.traction_gain

    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"30 s log, `tcal replay` command (fresh process):  {out['log30_command_s']:6.2f} s   (goal ≤ 5 s)")
    print(f"30 s log, library call incl. .rrd (warm process):  {out['log30_library_s']:6.2f} s")
    print(f"1 h log, library call incl. .rrd:                  {out['hour_library_s']:6.2f} s   "
          f"= {out['hour_realtime_factor']:.0f}× real time (goal ≥ 200×)")
    print(f"   push found at t = {out['hour_push_start_s']:.1f} s, gain {out['hour_gain']:+.1%}")
    if "hour_generate_s" in out:
        print(f"   (generating the hour log: {out['hour_frames']} frames in {out['hour_generate_s']:.0f} s)")


if __name__ == "__main__":
    main()
