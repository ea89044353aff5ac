"""`tcal replay --report FILE.png|FILE.pdf|FILE.html`: one page per push, as the paper's figs. 10–12.

Each page has four panels on the log's time axis, the push shaded light and the baseline window (the last
second of the push, where the forces are compared) darker:

1. speeds: wheel speeds × r_d (measured thin, replayed thick) and the vehicle speed v (fig. 10);
2. slips: κ per wheel measured and replayed, the PID setpoint κ_ref, the ES estimate κ̂ and the surface's κ*
   (fig. 12);
3. brake pressures: measured and replayed (Pa shown as bar);
4. ΣF_x (eq. 14): estimated from the log against the replay's prediction with its 95 % band from the surface
   draws (fig. 11).

PNG: the pages side by side in one image (its text chunk `tcal:panels` lists the panels); PDF: one page per
push; HTML: each page's figure (inline PNG) above the report table, then warnings and notes. matplotlib is
imported inside the functions (Agg backend), so importing this module stays cheap.
"""

from __future__ import annotations

import base64
import html
import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tcal.toolkit.errors import TcalError

from .recording import WHEELS, RecordingData

REPORT_SUFFIXES = (".png", ".pdf", ".html")
PANELS = ("speeds", "slips", "brakes", "forces")
PANEL_TITLES = {
    "speeds": "Speeds: ω·r_d per wheel and v (m/s)",
    "slips": "Slip κ, setpoint κ_ref and ES estimate κ̂",
    "brakes": "Brake pressures (bar)",
    "forces": "Total tractive force ΣF_x (kN)",
}
_RGB = {"fl": "#1f77b4", "fr": "#ff7f0e", "rl": "#2ca02c", "rr": "#d62728"}


@dataclass
class ReportPage:
    """One push: the recording arrays and that push's summary (the keys of `tcal replay --json`)."""

    data: RecordingData
    summary: dict[str, Any]

    @property
    def window(self) -> tuple[float, float]:
        """(start, end) of the baseline window, s."""
        end = float(self.summary["push"]["t_end_s"])
        return end - float(self.summary.get("force_window_s", 1.0)), end


def pages_from_report(report: Any) -> list[ReportPage]:
    """Pages of a `ReplayReport`: one per entry of its `pushes` when it has them, else the one push."""
    pushes = getattr(report, "pushes", None)
    if pushes:
        return [ReportPage(p.recording, p.to_dict()) for p in pushes]
    return [ReportPage(report.recording, report.to_dict())]


def _shade(ax: Any, page: ReportPage) -> None:
    s = page.summary["push"]
    ax.axvspan(s["t_start_s"], s["t_end_s"], color="0.5", alpha=0.08, lw=0)
    lo, hi = page.window
    ax.axvspan(lo, hi, color="tab:orange", alpha=0.18, lw=0)
    ax.axvline(s["t_start_s"], color="0.3", lw=0.8, ls=":")


def _per_wheel(ax: Any, t: np.ndarray, arr: np.ndarray | None, scale: float, replayed: bool, label: str) -> None:
    if arr is None:
        return
    a = np.asarray(arr, float)
    for i, w in enumerate(WHEELS):  # legend: replayed lines by wheel, the thin measured ones once
        name = f"{label} {w}" if replayed else (f"{label} (thin, wheel colours)" if i == 0 else None)
        ax.plot(t, a[:, i] * scale, color=_RGB[w], lw=1.6 if replayed else 0.8, alpha=1.0 if replayed else 0.55,
                label=name)


def _draw_page(axes: list[Any], page: ReportPage) -> None:
    d, s = page.data, page.summary
    t = np.asarray(d.time, float)
    r = d.geometry.wheel_radius
    ax = axes[0]
    _per_wheel(ax, t, d.wheel_speed, r, False, "ω·r measured")
    _per_wheel(ax, t, d.wheel_speed_replay, r, True, "ω·r replayed")
    if d.vehicle_speed is not None:
        ax.plot(t, d.vehicle_speed, color="0.45", lw=1.0, label="v measured")
    if d.vehicle_speed_replay is not None:
        ax.plot(t, d.vehicle_speed_replay, color="k", lw=1.8, label="v replayed")
    ax.set_ylabel("m/s")
    ax = axes[1]
    _per_wheel(ax, t, d.kappa, 1.0, False, "κ measured")
    _per_wheel(ax, t, d.kappa_replay, 1.0, True, "κ replayed")
    for arr, colour, label in ((d.kappa_ref, "#9467bd", "κ_ref"), (d.kappa_hat, "#17becf", "κ̂ (ES)")):
        if arr is not None:
            a = np.asarray(arr, float)
            ax.plot(t, a if a.ndim == 1 else a[:, 0], color=colour, lw=2.0, label=label)
    k_star = s.get("surface", {}).get("kappa_peak")
    if k_star is not None:
        ax.axhline(k_star, color="0.2", lw=0.9, ls="--", label=f"κ* {k_star:.2f}")
    ax.set_ylabel("κ")
    ax.set_ylim(-0.1, 1.05)
    ax = axes[2]
    _per_wheel(ax, t, d.brake_pressure, 1e-5, False, "p measured")
    _per_wheel(ax, t, d.brake_pressure_replay, 1e-5, True, "p replayed")
    ax.set_ylabel("bar")
    ax = axes[3]
    lo_band = getattr(d, "force_total_replay_lo", None)
    hi_band = getattr(d, "force_total_replay_hi", None)
    if lo_band is not None and hi_band is not None:
        ax.fill_between(t, np.asarray(lo_band) / 1e3, np.asarray(hi_band) / 1e3, color="#1f77b4", alpha=0.2,
                        lw=0, label="predicted 95 % band")
    if d.force_total is not None:
        ax.plot(t, np.asarray(d.force_total) / 1e3, color="0.45", lw=1.0, label="ΣF_x from the log")
    if d.force_total_replay is not None:
        ax.plot(t, np.asarray(d.force_total_replay) / 1e3, color="#1f77b4", lw=1.8, label="ΣF_x predicted")
    w0, w1 = page.window
    for key, colour in (("baseline_force_N", "0.3"), ("predicted_force_N", "#1f77b4")):
        if s.get(key) is not None:
            ax.hlines(s[key] / 1e3, w0, w1, color=colour, lw=2.5)
    ax.set_ylabel("kN")
    ax.set_xlabel("time from the first frame (s)")
    push = s["push"]
    margin = 0.15 * max(push["t_end_s"] - push["t_start_s"], 1.0)
    for name, ax in zip(PANELS, axes, strict=True):
        _shade(ax, page)
        ax.set_title(PANEL_TITLES[name], fontsize=9, loc="left")
        ax.set_xlim(push["t_start_s"] - margin, push["t_end_s"] + 0.5 * margin)
        ax.grid(alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        if handles:
            ax.legend(fontsize=6, ncol=3 if len(handles) > 5 else 2, loc="best", framealpha=0.8)


def _push_number(page: ReportPage, k: int, n: int) -> tuple[int, int]:
    """(the push's own number in the log, the log's pushes): what the JSON's `pushes[].index` says, not the page's
    place (pages skip the pushes `--push` left out or replay skipped)."""
    push = page.summary.get("push", {})
    return int(push.get("index") or k + 1), int(push.get("pushes_in_log") or n)


def _page_title(page: ReportPage, k: int, n: int) -> str:
    s = page.summary
    lo, hi = s.get("traction_gain_ci95") or (float("nan"), float("nan"))
    num, of = _push_number(page, k, n)
    head = f"push {num} of {of}: " if of > 1 else ""
    return (f"{head}{Path(str(s.get('log', ''))).name}  {s['push']['t_start_s']:.2f}–{s['push']['t_end_s']:.2f} s   "
            f"gain {s['traction_gain']:+.1%} (95 % {lo:+.1%} … {hi:+.1%})   κ_final {s['kappa_setpoint_final']:.3f}")


def report_figure(pages: list[ReportPage]) -> Any:
    """A matplotlib Figure: 4 panel rows × one column per page (sharing x within a column)."""
    from matplotlib.figure import Figure

    n = len(pages)
    fig = Figure(figsize=(7.5 * n, 10.5), constrained_layout=True)
    grid = fig.add_gridspec(4, n)
    for k, page in enumerate(pages):
        axes = [fig.add_subplot(grid[0, k])]
        axes += [fig.add_subplot(grid[i, k], sharex=axes[0]) for i in range(1, 4)]
        _draw_page(axes, page)
        axes[0].annotate(_page_title(page, k, n), (0, 1.18), xycoords="axes fraction", fontsize=9,
                         fontweight="bold", annotation_clip=False)
    return fig


def _png_bytes(fig: Any, dpi: int) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"tcal:panels": ",".join(PANELS)})
    return buf.getvalue()


def _table_rows(s: dict[str, Any]) -> list[tuple[str, str]]:
    sf = s.get("surface", {})
    lo, hi = s.get("traction_gain_ci95") or (float("nan"), float("nan"))
    rows = [("push", f"{s['push']['t_start_s']:.2f} – {s['push']['t_end_s']:.2f} s"),
            ("surface" + (f" ({s['tire_source']})" if s.get("tire_source") else ""),
             "  ".join(f"{k} {sf[k]:.3f}" for k in ("B", "C", "D", "E", "kappa_peak", "mu_peak") if k in sf)),
            ("baseline ΣF_x (log)", f"{s['baseline_force_N'] / 1e3:.2f} kN"),
            ("predicted ΣF_x", f"{s['predicted_force_N'] / 1e3:.2f} kN"),
            ("traction gain", f"{s['traction_gain']:+.1%} (95 % interval {lo:+.1%} … {hi:+.1%})"),
            ("final slip setpoint", f"{s['kappa_setpoint_final']:.3f}")]
    if s.get("setpoint0") is not None:
        rows[-1] = ("final slip setpoint", f"{s['kappa_setpoint_final']:.3f} (from κ0 = {s['setpoint0']:g})")
    ol = s.get("open_loop_fit_pct", {})
    if "vehicle_speed" in ol:
        rows.append(("open-loop fit, vehicle speed", f"{ol['vehicle_speed']:.1f} %"))
    return rows


def _html(pages: list[ReportPage], skipped: list[dict[str, Any]] | None = None) -> str:
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>tcal replay report</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}"
             "td{padding:2px 10px;border-bottom:1px solid #ddd}img{max-width:100%}</style></head><body>",
             "<h1>tcal replay report</h1>"]
    for k, page in enumerate(pages):
        fig = report_figure([page])
        png = base64.b64encode(_png_bytes(fig, 90)).decode()
        s = page.summary
        parts.append(f"<section class='push'><h2>{html.escape(_page_title(page, k, len(pages)))}</h2>")
        parts.append(f"<img alt='push {k + 1}' src='data:image/png;base64,{png}'>")
        parts.append("<table class='report'>" + "".join(
            f"<tr><td>{html.escape(a)}</td><td>{html.escape(b)}</td></tr>" for a, b in _table_rows(s)) + "</table>")
        for kind in ("warnings", "notes"):
            if s.get(kind):
                parts.append(f"<h3>{kind}</h3><ul>" + "".join(f"<li>{html.escape(str(x))}</li>" for x in s[kind])
                             + "</ul>")
        parts.append("</section>")
    if skipped:
        parts.append("<section class='skipped'><h2>skipped pushes</h2><ul>" + "".join(
            f"<li>{html.escape(str(sk['reason']))}</li>" for sk in skipped) + "</ul></section>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(path: str | os.PathLike[str], pages: list[ReportPage], *, dpi: int = 110,
                 skipped: list[dict[str, Any]] | None = None) -> Path:
    """Write the report atomically as PNG, PDF (one page per push) or HTML, by suffix; returns the path."""
    from tcal.toolkit.atomic import atomic_path
    from tcal.toolkit.outputs import check_output

    p = check_output(path, REPORT_SUFFIXES, "report")
    if not pages:
        raise TcalError("no push to report", path=p)
    kind = p.suffix.lower()
    with atomic_path(p) as tmp:
        if kind == ".png":
            Path(tmp).write_bytes(_png_bytes(report_figure(pages), dpi))
        elif kind == ".pdf":
            from matplotlib.backends.backend_pdf import PdfPages

            with PdfPages(tmp) as pdf:
                for k, page in enumerate(pages):
                    fig = report_figure([page])
                    num, of = _push_number(page, k, len(pages))
                    fig.suptitle(f"push {num} of {of}", fontsize=8)
                    pdf.savefig(fig)
        else:
            Path(tmp).write_text(_html(pages, skipped), encoding="utf-8")
    return p
