"""Behaviour check for restructurings (issue 10): every number the commands print on the shipped logs.

Runs `tcal simulate` (both paper scenarios), `replay` and `estimate-force` (both pushes; with the mean and max of
the written series) and `validate` (drive cycle) with --json in fresh processes, and saves every numeric leaf
(--save FILE) or compares them with a saved run (--against FILE, relative tolerance --rtol, default 1e-6):

    python benchmarks/before_after.py --save /tmp/before.json        # on the old checkout
    python benchmarks/before_after.py --against /tmp/before.json     # on the new one
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

LOGS = Path(__file__).resolve().parent.parent / "sample_logs"
SKIP = ("path", "written", "log", "elapsed", "wall", "output", "rrd")  # keys naming files or timings


def flatten(obj: object, prefix: str = "") -> dict[str, float]:
    """Numeric leaves of a JSON object by dotted path (file names and timings left out)."""
    if isinstance(obj, bool) or not isinstance(obj, dict | list | int | float):
        return {}
    if not isinstance(obj, dict | list):
        return {prefix: float(obj)}
    items = obj.items() if isinstance(obj, dict) else enumerate(obj)
    out: dict[str, float] = {}
    for k, v in items:
        if not any(s in str(k).lower() for s in SKIP):
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def run_all() -> dict[str, dict[str, float]]:
    """Every command's numbers."""
    import pandas as pd

    cal = str(LOGS / "reference_force_cal.json")
    with tempfile.TemporaryDirectory() as tmp:
        cmds = {f"simulate {s}": ["simulate", "--scenario", s] for s in ("paper-high-mu", "paper-low-mu")}
        for log in ("push_high_mu", "push_low_mu"):
            cmds[f"replay {log}"] = ["replay", str(LOGS / f"{log}.blf"), "--no-rerun"]
            cmds[f"estimate-force {log}"] = ["estimate-force", str(LOGS / f"{log}.blf"), "--cal", cal, "-o",
                                             f"{tmp}/{log}.csv"]
        cmds["validate drive_cycle"] = ["validate", str(LOGS / "drive_cycle.blf")]
        result = {}
        for name, args in cmds.items():
            p = subprocess.run([sys.executable, "-c", "from tcal.cli.main import main; main()", *args, "--json"],
                               capture_output=True, text=True, check=False)
            if p.returncode != 0:
                raise SystemExit(f"{name}: exit {p.returncode}\n{p.stderr}")
            result[name] = flatten(json.loads(p.stdout))
            if args[0] == "estimate-force":
                table = pd.read_csv(args[-1])
                result[name].update({f"csv.{c}.{f}": float(getattr(table[c], f)()) for c in table.columns
                                     if table[c].dtype.kind == "f" for f in ("mean", "max")})
        return result


def compare(new: dict, old: dict, rtol: float) -> int:
    """Print every number that differs by more than rtol (relative; absolute near 0); return their count."""
    bad = 0
    for name in sorted(set(old) | set(new)):
        o, n = old.get(name, {}), new.get(name, {})
        for key in sorted(set(o) | set(n)):
            a, b = o.get(key, float("nan")), n.get(key, float("nan"))
            if not (a == b or abs(a - b) <= rtol * max(abs(a), abs(b), 1e-12)):
                print(f"{name} {key}: before {a!r} after {b!r}")
                bad += 1
        print(f"{name}: {len(n)} numbers, e.g. " + ", ".join(f"{k} = {n[k]:.6g}" for k in list(n)[:3]))
    print(f"{bad} difference(s) beyond rel {rtol:g}")
    return bad


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--save", type=Path, help="write the numbers to this JSON file")
    ap.add_argument("--against", type=Path, help="compare with the numbers saved in this JSON file")
    ap.add_argument("--rtol", type=float, default=1e-6)
    args = ap.parse_args()
    numbers = run_all()
    if args.save:
        args.save.write_text(json.dumps(numbers, indent=1))
    if args.against:
        sys.exit(1 if compare(numbers, json.loads(args.against.read_text()), args.rtol) else 0)
