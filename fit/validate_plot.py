"""`tcal validate --plot`: measured vs simulated speeds with the logged inputs below (fig. 9 style; matplotlib Agg)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np


def plot_validation(path: str | os.PathLike[str], result: Any) -> None:
    """Vehicle speed, front and rear wheel speeds (measured, simulated, calibrated if any), then T_E and brake.

    `result` is a tcal.fit.validate.ValidationResult. Written atomically.
    """
    from tcal.toolkit.atomic import save_figure, subplots

    inp = result.inputs
    cal = result.calibration
    fig, axes = subplots(4, 1, figsize=(10, 10), sharex=True, gridspec_kw={"height_ratios": [3, 3, 3, 2]})
    panels = [("vehicle speed (m/s)", ["vehicle_speed"]), ("front wheel speed (rad/s)", ["wheel_speed_fl",
              "wheel_speed_fr"]), ("rear wheel speed (rad/s)", ["wheel_speed_rl", "wheel_speed_rr"])]
    for ax, (label, chans) in zip(axes[:3], panels, strict=True):
        for j, c in enumerate(chans):
            t, y = inp.measured[c]
            tag = c.rsplit("_", 1)[-1] if c != "vehicle_speed" else ""
            m = result.metrics[c]
            ax.plot(t, y, color=f"C{2 * j}", lw=1.0, alpha=0.6, label=f"measured {tag}".strip())
            ax.plot(t, result.predicted[c], color=f"C{2 * j + 1}", lw=1.2, ls="--",
                    label=f"simulated {tag} (fit {m.fit_pct:.1f} %)".replace("  ", " "))
            if cal is not None:
                ax.plot(t, cal.predicted[c], color=f"C{4 + j}", lw=1.0, ls=":",
                        label=f"calibrated {tag} (fit {cal.metrics_after[c].fit_pct:.1f} %)".replace("  ", " "))
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    grid = inp.grid
    step = max(1, grid.size // 4000)
    ax = axes[3]
    ax.plot(grid[::step], inp.torque[::step], color="C0", lw=1.0, label="drive torque T_E (N·m)")
    ax.set_ylabel("T_E (N·m)")
    ax.set_xlabel("time (s)")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(grid[::step], np.asarray(inp.brake[::step]) / 1e6, color="C3", lw=1.0, label="brake pressure (MPa)")
    ax2.set_ylabel("brake (MPa)")
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], fontsize=7, loc="upper right")
    title = f"open-loop validation: {os.path.basename(result.log)} — tyre {result.tire_source}"
    fig.suptitle(title, fontsize=9)
    save_figure(fig, path)
