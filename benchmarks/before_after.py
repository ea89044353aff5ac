"""Behaviour check for restructurings (issue 10): the headline numbers of the commands on the shipped logs.

Runs `tcal simulate` (both paper scenarios), `tcal replay` (both pushes), `tcal validate` (the drive cycle) and
`tcal estimate-force` (both pushes) with --json in fresh processes of this interpreter, flattens every numeric
leaf of their JSON, and either saves them (--save FILE) or compares them with a saved run (--against FILE) to
a relative tolerance (default 1e-6). Run it once on the old commit and once on the new one:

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


def commands(tmp: Path) -> dict[str, list[str]]:
    """Name → tcal arguments."""
    cal = str(LOGS / "reference_force_cal.json")
    out = {f"simulate {s}": ["simulate", "--scenario", s] for s in ("paper-high-mu", "paper-low-mu")}
    for log in ("push_high_mu", "push_low_mu"):
        out[f"replay {log}"] = ["replay", str(LOGS / f"{log}.blf"), "--no-rerun"]
        out[f"estimate-force {log}"] = ["estimate-force", str(LOGS / f"{log}.blf"), "--cal", cal,
                                        "-o", str(tmp / f"{log}_force.csv")]
    out["validate drive_cycle"] = ["validate", str(LOGS / "drive_cycle.blf")]
    return out


def flatten(obj: object, prefix: str = "") -> dict[str, float]:
    """Numeric leaves of a JSON object, keyed by their dotted path (file names and timings left out)."""
    if isinstance(obj, dict):
        items = [(k, v) for k, v in obj.items() if not any(s in str(k).lower() for s in SKIP)]
    elif isinstance(obj, list):
        items = list(enumerate(obj))
    elif isinstance(obj, bool) or not isinstance(obj, int | float):
        return {}
    else:
        return {prefix: float(obj)}
    out: dict[str, float] = {}
    for k, v in items:
        out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def run_all() -> dict[str, dict[str, float]]:
    """Every command's flattened numbers."""
    with tempfile.TemporaryDirectory() as d:
        result = {}
        for name, args in commands(Path(d)).items():
            p = subprocess.run([sys.executable, "-c", "from tcal.cli.main import main; main()", *args, "--json"],
                               capture_output=True, text=True, check=False)
            if p.returncode != 0:
                raise SystemExit(f"{name}: exit {p.returncode}\n{p.stderr}")
            result[name] = flatten(json.loads(p.stdout))
            if args[0] == "estimate-force":  # and the estimated series it wrote
                import pandas as pd

                table = pd.read_csv(args[-1])
                result[name].update({f"csv.{c}.{f}": float(getattr(table[c], f)()) for c in table.columns
                                     if table[c].dtype.kind == "f" for f in ("mean", "max")})
            print(f"{name}: {len(result[name])} numbers", file=sys.stderr)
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
        print(f"{name}: {len(n)} numbers, headline e.g. "
              + ", ".join(f"{k} = {n[k]:.6g}" for k in list(n)[:3]))
    print(f"{bad} difference(s) beyond rel {rtol:g}")
    return bad


def main() -> None:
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


if __name__ == "__main__":
    main()
