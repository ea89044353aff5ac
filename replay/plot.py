"""`ReplayReport.plot`: the log against its ES replay (matplotlib Agg, written atomically)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np


def plot_replay(path: str | os.PathLike[str], report: Any) -> None:
    """Vehicle speed, ΣF_x and slips (κ measured and replayed, κ̂ of the ES) of the log and its replay.

    `report` is a tcal.replay.pipeline.ReplayReport (with its `recording`).
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from tcal.toolkit.atomic import save_figure

    r = report.recording
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    axes[0].plot(r.time, r.vehicle_speed, lw=1.0, label="log")
    axes[0].plot(r.time, r.vehicle_speed_replay, lw=1.2, ls="--", label=f"replay ({report.es_mode} ES)")
    axes[0].set_ylabel("vehicle speed (m/s)")
    axes[1].plot(r.time, r.force_total / 1e3, lw=1.0, label="log (fused ΣF_x)")
    axes[1].plot(r.time, r.force_total_replay / 1e3, lw=1.2, ls="--", label="replay")
    axes[1].axvspan(report.push.t_start, report.push.t_end, color="0.9", zorder=0, label="push")
    axes[1].set_ylabel("ΣF_x (kN)")
    axes[2].plot(r.time, np.mean(r.kappa, axis=1), lw=1.0, label="mean wheel slip κ (log)")
    axes[2].plot(r.time, np.mean(r.kappa_replay, axis=1), lw=1.0, ls="--", label="mean wheel slip κ (replay)")
    axes[2].plot(r.time, r.kappa_hat, lw=1.4, label="κ̂ (ES estimate)")
    axes[2].set_ylim(0, 1.0)
    axes[2].set_ylabel("slip")
    axes[2].set_xlabel("time (s)")
    lo, hi = report.traction_gain_ci95
    fig.suptitle(f"{os.path.basename(report.log)}: traction gain {report.traction_gain:+.1%} "
                 f"(95 % {lo:+.1%} … {hi:+.1%})")
    save_figure(fig, path, grid_and_legend=True)
