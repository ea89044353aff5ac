"""`--plot`: data, fitted eq. 10 curve, 95 % confidence band, κ* marked, residuals below (matplotlib, Agg)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np


def plot_fits(path: str | os.PathLike[str], data: Any, results: dict[str | None, Any]) -> None:
    """One column per surface: top μ(κ) with data, fit, band and κ* (± its interval); bottom residuals.

    `data` is a tire_io.TireData, `results` surface (or None) → magic_formula.FitResult. Written atomically.
    """
    from tcal.toolkit.atomic import save_figure, subplots

    ncol = len(results)
    fig, axes = subplots(2, ncol, figsize=(5.5 * ncol, 6.5), sharex="col", squeeze=False,
                             gridspec_kw={"height_ratios": [3, 1]})
    for j, (name, res) in enumerate(results.items()):
        sel = np.ones(data.kappa.size, bool) if name is None else (data.surface == name)
        k, mu = data.kappa[sel], data.mu[sel]
        fz = None if data.fz is None else data.fz[sel]
        top, bot = axes[0, j], axes[1, j]
        top.scatter(k, mu, s=6, alpha=0.5, color="0.4", label=f"data (n = {res.n})")
        grid = np.linspace(min(k.min(), 0.0), max(k.max(), 0.0), 400)
        lo, hi = res.band(grid)
        top.fill_between(grid, lo, hi, color="C0", alpha=0.25, label="95 % band (delta method)")
        top.plot(grid, res.mu(grid), color="C0", lw=2, label="fit" + (" at FNOMIN" if res.model.name == "mf61" else ""))
        if res.model.name == "mf61" and fz is not None:
            for load, ls in ((fz.min(), ":"), (fz.max(), "--")):
                top.plot(grid, res.mu(grid, load), color="C0", lw=1, ls=ls, label=f"fit at Fz = {load:.0f} N")
        ks, ms = res.values["kappa_peak"], res.values["mu_peak"]
        if np.isfinite(ks):  # mark κ* on each side that has data (eq. 10 is odd: −κ*, −μ* when braking)
            kl, kh = res.ci95["kappa_peak"]
            for side in (1.0, -1.0):
                if not np.any(side * k > 0):
                    continue
                a, b = sorted((side * kl, side * min(kh, 1.5)))
                top.axvline(side * ks, color="C3", lw=1)
                top.axvspan(max(a, grid.min()), min(b, grid.max()), color="C3", alpha=0.1)
                top.plot([side * ks], [side * ms], "o", color="C3",
                         label=(f"κ* = {ks:.4f}, μ* = {ms:.4f}" if side > 0 else
                                f"κ* = {ks:.4f}, μ* = {ms:.4f} (marked at −κ*, −μ*: braking data)")
                         if side > 0 or not np.any(k > 0) else None)
        top.set_ylabel("μ = Fx/Fz")
        top.set_title(f"surface {name}" if name is not None else "Magic Formula fit (eq. 10)")
        top.grid(alpha=0.3)
        top.legend(fontsize=8, loc="best")
        bot.scatter(k, mu - res.mu(k, fz), s=5, alpha=0.5, color="0.4")
        bot.axhline(0.0, color="C0", lw=1)
        bot.set_xlabel("slip ratio κ")
        bot.set_ylabel("residual")
        bot.grid(alpha=0.3)
    save_figure(fig, path)
