"""Coverage of fit-tire's 95 % intervals over a family of surfaces (session 10, s10b).

Each set: κ* ~ U(0.12, 0.6), E ~ U(−1, 0.9), C ~ U(1.2, 1.9), D ~ U(0.3, 1.0) (B from κ*: the peak of eq. 10
is found here by bounded scalar search, not by tcal), n rows uniform on 0…min(1, kmax·κ*), Gaussian noise of
σ = noise·D. Each set is fitted twice, with the delta method (`profile=False`, what fit-tire gave before) and
with the default profile-likelihood intervals (B, C, E, κ*), and the truth is counted inside or not.
Prints one row per noise level: coverage % per quantity, the share of κ* intervals without an upper bound and
the median relative κ* width; `--plot` draws coverage against the nominal 95 % with its binomial band.

Run: python benchmarks/bench_fit_coverage.py [N=100] [--noise 0.01 0.03 0.08] [--plot docs/fit_coverage.png]
     (about 0.5 s per set and noise level on one core)
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from scipy.optimize import minimize_scalar

from tcal.fit.magic_formula import fit_mu

NAMES = ("B", "C", "D", "E", "kappa_peak", "mu_peak")


def mf(k: np.ndarray, b: float, c: float, d: float, e: float) -> np.ndarray:
    return d * np.sin(c * np.arctan(b * k - e * (b * k - np.arctan(b * k))))


def x_star(c: float, e: float) -> float:
    """Peak position of eq. 10 with B = 1 (so κ* = x*/B), by bounded search."""
    return float(minimize_scalar(lambda x: -mf(x, 1.0, c, 1.0, e), bounds=(1e-6, 1e4), method="bounded",
                                 options={"xatol": 1e-12}).x)


def draw(rng: np.random.Generator, noise: float, n: int = 120, kmax: float = 2.5
         ) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """One seeded data set of the family and its truth."""
    ks, e, c, d = rng.uniform(0.12, 0.6), rng.uniform(-1.0, 0.9), rng.uniform(1.2, 1.9), rng.uniform(0.3, 1.0)
    b = x_star(c, e) / ks
    k = rng.uniform(0.0, min(1.0, kmax * ks), n)
    mu = mf(k, b, c, d, e) + noise * d * rng.standard_normal(n)
    return k, mu, {"B": b, "C": c, "D": d, "E": e, "kappa_peak": ks, "mu_peak": d}


def study(n_sets: int, noise: float, seed: int = 7) -> dict[str, dict]:
    rng = np.random.default_rng(seed)
    out = {m: {"hits": dict.fromkeys(NAMES, 0), "unbounded": 0, "width": []} for m in ("delta", "profile")}
    for _ in range(n_sets):
        k, mu, truth = draw(rng, noise)
        for method, profile in (("delta", False), ("profile", True)):
            res = fit_mu(k, mu, profile=profile)
            o = out[method]
            for q in NAMES:
                lo, hi = res.ci95[q]
                o["hits"][q] += int(lo <= truth[q] <= hi)
            lo, hi = res.ci95["kappa_peak"]
            o["unbounded"] += int(not np.isfinite(hi))
            if np.isfinite(hi):
                o["width"].append((hi - lo) / truth["kappa_peak"])
    for o in out.values():
        o["coverage"] = {q: 100.0 * h / n_sets for q, h in o["hits"].items()}
        o["unbounded_pct"] = 100.0 * o["unbounded"] / n_sets
        o["median_rel_width_kappa"] = float(np.median(o["width"])) if o["width"] else float("nan")
        del o["width"], o["hits"], o["unbounded"]
    return out


def plot(rows: dict[float, dict], n_sets: int, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(rows), figsize=(4.2 * len(rows), 3.6), sharey=True, squeeze=False)
    band = 1.96 * np.sqrt(0.95 * 0.05 / n_sets) * 100
    x = np.arange(len(NAMES))
    for ax, (noise, r) in zip(axes[0], rows.items(), strict=True):
        ax.axhspan(95 - band, 95 + band, color="0.9", label="95 % ± binomial 95 % band")
        ax.axhline(95, color="0.5", lw=0.8)
        for off, m, col in ((-0.18, "delta", "tab:orange"), (0.18, "profile", "tab:blue")):
            ax.bar(x + off, [r[m]["coverage"][q] for q in NAMES], 0.34, color=col,
                   label=f"{m} (κ* unbounded {r[m]['unbounded_pct']:.0f} %)")
        ax.set_xticks(x, ["B", "C", "D", "E", "κ*", "μ*"])
        ax.set_ylim(75, 101)
        ax.set_title(f"noise σ = {100 * noise:g} % of D, {n_sets} sets")
        ax.legend(fontsize=7, loc="lower left")
    axes[0][0].set_ylabel("coverage of the 95 % interval (%)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", nargs="?", type=int, default=100)
    ap.add_argument("--noise", type=float, nargs="+", default=[0.01, 0.03, 0.08])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--plot")
    ap.add_argument("--json")
    a = ap.parse_args()
    rows = {}
    for noise in a.noise:
        rows[noise] = r = study(a.n, noise, a.seed)
        for m in ("delta", "profile"):
            cov = "  ".join(f"{q} {v:5.1f}" for q, v in r[m]["coverage"].items())
            print(f"noise {noise:5.3f} {m:>7}: {cov}  κ* unbounded {r[m]['unbounded_pct']:4.1f} %  "
                  f"median κ* width {r[m]['median_rel_width_kappa']:.3f}·κ*", flush=True)
    if a.plot:
        plot(rows, a.n, a.plot)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({str(k): v for k, v in rows.items()}, fh, indent=1)


if __name__ == "__main__":
    main()
