"""Coverage of replay's 95 % intervals (issue 12): N synthetic pushes on perturbed machines, nominal machine file.

See tcal.replay.coverage for how a case is made. Prints one row per case, the coverage of κ* and the gain with
the full uncertainty model and with the surface fit + baseline only (what replay reported before), the mean
widths and errors; `--plot FILE.png` draws the intervals against the truth (docs/replay.md).

Run: python benchmarks/bench_coverage.py [N=30] [--plot docs/coverage.png] [--json out.json]
     (about 10 s of CPU per case)
     python benchmarks/bench_coverage.py 40 --family [--json out.json]: the machine family (2–20 t, κ* 0.12–0.60,
     κ0 0.1–0.8, each nominal machine with its own force calibration; `draw_family_case`), by mass band
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import numpy as np

from tcal.replay.coverage import draw_case, draw_family_case, run_case, summarise, summarise_by_band


def plot(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, q, label in ((axes[0], "kappa", "κ*"), (axes[1], "gain", "traction gain")):
        order = np.argsort([r[f"{q}_true"] for r in rows])
        for j, i in enumerate(order):
            r = rows[i]
            ok = r[f"{q}_covered"]
            ax.plot([j, j], [r[f"{q}_lo"], r[f"{q}_hi"]], color="tab:blue" if ok else "tab:red", lw=2)
            ax.plot(j, r[q], "o", color="tab:blue" if ok else "tab:red", ms=3)
            ax.plot(j, r[f"{q}_true"], "k_", ms=9)
        ax.set_xlabel("case (sorted by the truth)")
        ax.set_ylabel(label)
        cov = np.mean([r[f"{q}_covered"] for r in rows])
        ax.set_title(f"{label}: 95 % interval (bar), estimate (dot), truth (—)\ncovered {cov:.0%}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("n", nargs="?", type=int, default=30)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--plot", default=None)
    ap.add_argument("--json", default=None)
    ap.add_argument("--replot", default=None, help="only redraw --plot from a --json file of an earlier run")
    ap.add_argument("--family", action="store_true", help="the machine family (draw_family_case), not the reference")
    args = ap.parse_args()
    if args.replot:
        with open(args.replot, encoding="utf-8") as fh:
            plot(json.load(fh)["rows"], args.plot)
        return
    if args.family:
        study(args, draw_family_case, FAMILY_HEADER, family_row, lambda rows: {"all": summarise(rows),
                                                                              "by_mass_band": summarise_by_band(rows)})
    else:
        study(args, draw_case, REFERENCE_HEADER, reference_row, summarise)


REFERENCE_HEADER = "| seed | κ* true | κ* | 95 % | gain true | gain | 95 % | largest |"
FAMILY_HEADER = "| seed | mass t | κ* true | κ0 | κ* | 95 % | gain true | gain | 95 % | κ̂ end | settled |"


def _mark(ok: bool) -> str:
    return "" if ok else " ✗"


def reference_row(seed: int, r: dict) -> str:
    """One reference-study case as a table row."""
    return (f"| {seed} | {r['kappa_true']:.3f} | {r['kappa']:.3f} | {r['kappa_lo']:.3f}–{r['kappa_hi']:.3f}"
            f"{_mark(r['kappa_covered'])} | {r['gain_true']:+.3f} | {r['gain']:+.3f} | "
            f"{r['gain_lo']:+.3f}–{r['gain_hi']:+.3f}{_mark(r['gain_covered'])} | {', '.join(r['largest'] or [])} |")


def family_row(seed: int, r: dict) -> str:
    """One family-study case as a table row."""
    return (f"| {seed} | {r['mass'] / 1e3:.1f} | {r['kappa_true']:.3f} | {r['kappa0']:.2f} | {r['kappa']:.3f} | "
            f"{r['kappa_lo']:.3f}–{r['kappa_hi']:.3f}{_mark(r['kappa_covered'])} | "
            f"{r['gain_true']:+.3f} | {r['gain']:+.3f} | {r['gain_lo']:+.3f}–{r['gain_hi']:+.3f}"
            f"{_mark(r['gain_covered'])} | {r['kappa_hat_final']:.3f} | {'yes' if r['es_settled'] else 'no'} |")


def study(args: argparse.Namespace, draw, header: str, row, summary) -> None:  # noqa: ANN001
    """Run the cases `draw(seed)` for the seeds of `args`: one row per case, then the summary (and --json/--plot)."""
    rows = []
    t0 = time.process_time()
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    for seed in range(args.first_seed, args.first_seed + args.n):
        with tempfile.TemporaryDirectory() as d:
            r = run_case(draw(seed), d)
        rows.append(r)
        print(row(seed, r), flush=True)
    s = summary(rows)
    print(json.dumps(s, indent=1))
    print(f"CPU {time.process_time() - t0:.0f} s for {len(rows)} cases")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"summary": s, "rows": rows}, fh, indent=1, default=float)
    if args.plot:
        plot(rows, args.plot)


if __name__ == "__main__":
    main()
