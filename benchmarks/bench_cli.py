"""Benchmark: whole `tcal` processes as a user runs them, against a reference measured in the same run.

    python benchmarks/bench_cli.py [--repeat 3] [--skip-cold] [--skip-mf4] [--mf4-copies 386] [--json]

Reference: `python -c "import numpy, pandas, scipy.optimize"` (what any scientific-Python CLI pays).
Cases (each a fresh process, best of --repeat; wall and CPU = user + sys of the child):

| case | target (issue 16) |
|---|---|
| `tcal --help` | ≤ 1.0× reference |
| `tcal tire-info G275.tir` | ≤ 1.0× reference |
| `tcal fit-tire sample_logs/tyre_test.csv` (400 rows) | ≤ 1.5× reference |
| `tcal decode sample_logs/push_high_mu.blf -o OUT.parquet` | ≤ 1.5× reference |
| warm `tcal replay sample_logs/push_high_mu.blf --no-rerun` | ≤ 3× reference |
| first `tcal replay` with empty numba and tcal caches | ≤ 2× the warm replay (goal 1.2×) |

and, against asammdf on its own format: the CSS Electronics J1939 MF4 of ../shared/realdata concatenated
(`--mf4-copies` times, each copy shifted by 190 s) into one MF4 of ~700 k frames; tcal =
`tcal decode BIG.MF4 --dbc CSS.dbc --all-signals -o OUT.parquet`; asammdf = a process that runs
`MDF(BIG).extract_bus_logging({"CAN": [(dbc, 0)]}).to_dataframe()` and writes the same parquet. The ratio is
asammdf / tcal (≥ 1.0 means tcal is at least as fast).

On a shared machine the CPU figures are steadier than wall-clock ones; both are printed, the ratios use CPU
time unless `--wall`.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_logs"
REAL = Path(os.environ.get("TCAL_REALDATA", ROOT.parent / "shared" / "realdata"))
if not REAL.is_dir():
    REAL = Path("/work/shared/realdata")
CSS_MF4 = REAL / "can" / "css-electronics" / "FCBF0606_00003482_00000001-60B621D9.MF4"
CSS_DBC = REAL / "can" / "css-electronics" / "CSS-Electronics-SAE-J1939-DEMO.dbc"
TIR = REAL / "tir" / "chrono__335_65R22_5_G275MSA_95psi.tir"
TCAL = [sys.executable, "-m", "tcal.cli.main"]

_ASAMMDF = r"""
import sys
from asammdf import MDF
df = MDF(sys.argv[1]).extract_bus_logging({"CAN": [(sys.argv[2], 0)]}).to_dataframe()
df.to_parquet(sys.argv[3])
print(len(df), file=sys.stderr)
"""

_CONCAT = r"""
import datetime, sys
from asammdf import MDF
src, n, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
parts = []
for k in range(n):
    m = MDF(src)
    m.header.start_time = m.header.start_time + datetime.timedelta(seconds=190 * k)
    parts.append(m)
MDF.concatenate(parts, sync=True).save(out, overwrite=True)
"""


@dataclass
class Timing:
    name: str
    wall: float
    cpu: float
    runs: int


def run_once(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float]:
    """(wall s, CPU s of the child) of one process; raises if it fails."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr.strip()[-400:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def best(name: str, cmd: list[str], repeat: int, env: dict[str, str] | None = None, warmup: bool = True) -> Timing:
    if warmup:
        run_once(cmd, env)
    runs = [run_once(cmd, env) for _ in range(repeat)]
    return Timing(name, min(r[0] for r in runs), min(r[1] for r in runs), repeat)


def cold_env(tmp: Path) -> dict[str, str]:
    """Environment with empty numba and tcal caches (a first run after install)."""
    env = dict(os.environ)
    for k in ("NUMBA_CACHE_DIR", "TCAL_CACHE_DIR"):
        d = tmp / f"cold-{k}-{time.monotonic_ns()}"
        d.mkdir()
        env[k] = str(d)
    return env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-cold", action="store_true", help="Skip the first-run (empty cache) replay.")
    ap.add_argument("--skip-mf4", action="store_true", help="Skip the MF4 decode against asammdf.")
    ap.add_argument("--skip-replay", action="store_true", help="Skip both replays.")
    ap.add_argument("--mf4-copies", type=int, default=386, help="Copies of the CSS MF4 (386 → 700 590 frames).")
    ap.add_argument("--wall", action="store_true", help="Ratios on wall-clock instead of CPU time.")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    key = "wall" if args.wall else "cpu"
    tmp = Path(tempfile.mkdtemp(prefix="tcal-bench-cli-"))
    out: dict[str, object] = {"basis": key, "load_avg": os.getloadavg()[0]}
    try:
        ref = best("reference: python -c 'import numpy, pandas, scipy.optimize'",
                   [sys.executable, "-c", "import numpy, pandas, scipy.optimize"], args.repeat)
        cases = [
            ("tcal --help", [*TCAL, "--help"], 1.0),
            ("tcal tire-info G275 95 psi .tir", [*TCAL, "tire-info", str(TIR)], 1.0),
            ("tcal fit-tire tyre_test.csv (400 rows)", [*TCAL, "fit-tire", str(SAMPLES / "tyre_test.csv")], 1.5),
            ("tcal decode push_high_mu.blf → parquet",
             [*TCAL, "decode", str(SAMPLES / "push_high_mu.blf"), "-o", str(tmp / "d.parquet")], 1.5),
        ]
        rows = [(ref, None, None)]
        for name, cmd, limit in cases:
            rows.append((best(name, cmd, args.repeat), limit, "reference"))
        replay = [*TCAL, "replay", str(SAMPLES / "push_high_mu.blf"), "--no-rerun"]
        warm = None
        if not args.skip_replay:
            warm = best("tcal replay push_high_mu.blf (warm caches)", replay, max(1, args.repeat - 1))
            rows.append((warm, 3.0, "reference"))
            if not args.skip_cold:
                w, c = run_once(replay, cold_env(tmp))
                rows.append((Timing("tcal replay, first run (empty numba + tcal caches)", w, c, 1), 2.0, "warm"))
        table = []
        for t, limit, against in rows:
            base = {"reference": ref, "warm": warm}.get(against or "")
            ratio = None if base is None else getattr(t, key) / getattr(base, key)
            ok = None if limit is None or ratio is None else ratio <= limit
            table.append({"case": t.name, "wall_s": t.wall, "cpu_s": t.cpu, "runs": t.runs, "ratio": ratio,
                          "against": against, "limit": limit, "ok": ok})
        out["cases"] = table
        if not args.skip_mf4 and CSS_MF4.is_file():
            big = tmp / "css_big.mf4"
            subprocess.run([sys.executable, "-c", _CONCAT, str(CSS_MF4), str(args.mf4_copies), str(big)], check=True)
            t_tcal = best("tcal decode --all-signals", [*TCAL, "decode", str(big), "--dbc", str(CSS_DBC),
                                                         "--all-signals", "-o", str(tmp / "t.parquet")], args.repeat)
            t_asam = best("asammdf extract_bus_logging + to_dataframe",
                          [sys.executable, "-c", _ASAMMDF, str(big), str(CSS_DBC), str(tmp / "a.parquet")],
                          args.repeat)
            import pandas as pd

            a = pd.read_parquet(tmp / "a.parquet")
            t = pd.read_parquet(tmp / "t.parquet")
            out["mf4"] = {"frames": _frames(big), "size_mb": big.stat().st_size / 1e6, "tcal_wall_s": t_tcal.wall,
                          "tcal_cpu_s": t_tcal.cpu, "asammdf_wall_s": t_asam.wall, "asammdf_cpu_s": t_asam.cpu,
                          "speedup": getattr(t_asam, key) / getattr(t_tcal, key),
                          "rows_tcal": len(t), "rows_asammdf": len(a)}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"basis: {key} time, load average {out['load_avg']:.1f}")
    print("| case | wall (s) | CPU (s) | ratio | target |")
    print("|---|---|---|---|---|")
    for r in out["cases"]:  # type: ignore[union-attr]
        ratio = "—" if r["ratio"] is None else f"{r['ratio']:.2f}× {r['against']}"
        target = "" if r["limit"] is None else f"≤ {r['limit']:g}× {'ok' if r['ok'] else 'NOT MET'}"
        print(f"| {r['case']} | {r['wall_s']:.2f} | {r['cpu_s']:.2f} | {ratio} | {target} |")
    if "mf4" in out:
        m = out["mf4"]
        print(f"\nMF4 {m['frames']} frames ({m['size_mb']:.1f} MB): tcal {m['tcal_wall_s']:.2f} s wall / "  # type: ignore[index]
              f"{m['tcal_cpu_s']:.2f} s CPU, asammdf {m['asammdf_wall_s']:.2f} s / {m['asammdf_cpu_s']:.2f} s "  # type: ignore[index]
              f"→ tcal {m['speedup']:.2f}× asammdf; rows {m['rows_tcal']} vs {m['rows_asammdf']}")  # type: ignore[index]


def _frames(path: Path) -> int:
    from tcal.toolkit.io.readers import read_log

    return len(read_log(path))


if __name__ == "__main__":
    main()
