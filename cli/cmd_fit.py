"""`tcal fit-tire` and `tcal tire-info`: argument parsing and printing only (logic in tcal.fit.tire_io)."""

from __future__ import annotations

from typing import Any

import click

from .common import FiniteFloat, emit, info, json_option, progress


def _fmt_ci(ci: list[float | None] | None) -> str:
    if not ci:
        return ""
    lo, hi = ci
    f = (lambda v: "inf" if v is None or v == float("inf") else f"{v:.5g}")  # noqa: E731
    return f"  [{f(lo)}, {f(hi)}]"


def _human_fit(d: dict[str, Any]) -> str:
    lines = []
    for k in ("B", "C", "D", "E", "kappa_peak", "mu_peak"):
        if d[k] is None and d.get("peak_in_data") is False:
            lines.append(f"{k:>11}: none: {d['peak_note']}; fitted curve gives {d[k + '_extrapolated']:.6g}"
                         f"{_fmt_ci(d['ci95'].get(k))}")
            continue
        lines.append(f"{k:>11}: {d[k]:.6g}{_fmt_ci(d['ci95'].get(k))}")
    lines.append(f"{'rmse':>11}: {d['rmse']:.4g}   r2: {d['r2']:.5f}   n: {d['n']}   loss: {d['loss']}")
    lines.append(f"{'intervals':>11}: 95 %, {d['ci_method']}")
    if d["load_model"] == "mf61":
        lc = d["load_coefficients"]
        lines.append(f"{'load model':>11}: mf61 about FNOMIN = {d['fnomin']:.6g} N: "
                     + ", ".join(f"{k} = {v:.6g}" for k, v in lc.items()))
    if d.get("at_bound"):
        lines.append(f"{'at bound':>11}: {', '.join(d['at_bound'])} (intervals are not reliable there)")
    return "\n".join(lines)


def _human(result: dict[str, Any]) -> str:
    if "fits" in result:
        text = "\n".join(f"surface {name}:\n{_human_fit(d)}" for name, d in result["fits"].items())
    else:
        text = _human_fit(result)
    return f"{text}\ndropped: {_dropped(result)}"


def _dropped(result: dict[str, Any]) -> str:
    from tcal.fit.tire_io import dropped_counts

    return f"{result['n_dropped']} rows ({dropped_counts(result['dropped'])})"


@click.command("fit-tire")
@click.argument("data", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "outputs", multiple=True, type=click.Path(dir_okay=False),
              help="Write FIT.json and/or FIT.tir (repeatable). Several surfaces: FIT_<surface>.tir each.")
@click.option("--plot", "plot", type=click.Path(dir_okay=False), help="Plot data, fit, band, κ*, residuals.")
@click.option("--loss", type=click.Choice(["linear", "soft_l1", "huber"]), default="linear", show_default=True,
              help="Least-squares loss; soft_l1/huber resist outliers.")
@click.option("--bootstrap", type=click.IntRange(min=0, max=100_000), default=0, show_default=True,
              help="Bootstrap resamples for the intervals (0: Jacobian covariance + delta method).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Bootstrap random seed.")
@click.option("--load-model", type=click.Choice(["none", "mf61"]), default="none", show_default=True,
              help="mf61: D and slip stiffness depend on Fz about FNOMIN.")
@click.option("--fnomin", type=FiniteFloat(min=0, min_open=True), help="Nominal load, N (default median fz).")
@click.option("--slip-col", default="slip_ratio", show_default=True, help="Slip-ratio column.")
@click.option("--fx-col", default=None, help="Longitudinal force column (unit: --force-unit, else its header's "
              "[unit], else N).  [default: fx]")
@click.option("--fz-col", default=None, help="Wheel load column (unit: --force-unit, else its header's [unit], "
              "else N).  [default: fz]")
@click.option("--slip-unit", default=None, metavar="ratio|%",
              help="Unit of the slip column (default: its header's [unit], else ratio).")
@click.option("--force-unit", default=None, metavar="UNIT",
              help="Unit of fx and fz: N, kN, lbf, kgf … (default: the headers' [unit], else N).")
@click.option("--mu-col", default=None, help="Friction column μ = Fx/Fz.  [default: mu, used without fx/fz; "
              "given explicitly it is used even when fx/fz exist]")
@json_option
def fit_tire(data: str, outputs: tuple[str, ...], plot: str | None, loss: str, bootstrap: int, seed: int,
             load_model: str, fnomin: float | None, slip_col: str, fx_col: str | None, fz_col: str | None,
             mu_col: str | None, slip_unit: str | None, force_unit: str | None, as_json: bool) -> None:
    """Fit Magic Formula (eq. 10) coefficients B, C, D, E with 95 % intervals and the peak κ*, μ*.

    DATA is a CSV or parquet table with slip_ratio, fx, fz (N) or slip_ratio, mu; an optional
    surface column gives one fit per surface. Units in the headers are read ('slip [%]', 'Fx [kN]',
    'Fz (lbf)') or given by --slip-unit / --force-unit. A CSV may be separated by , ; tab or | (a decimal comma
    with ; or tab, as spreadsheets write it in Europe).

    \b
    Example:
      tcal fit-tire tyre_test.csv -o fit.json -o fit.tir --plot fit.png
      tcal fit-tire tyre_test.csv --loss soft_l1 --bootstrap 200 --seed 1 --json
      tcal fit-tire tyre_test.csv --load-model mf61 --fnomin 9000
      tcal fit-tire rig.csv --slip-col slip_pct --slip-unit % --force-unit kN
    """
    from tcal.fit.tire_io import fit_tire_file
    from tcal.toolkit.outputs import commit_pending

    with progress("bootstrap", total=None if not bootstrap else bootstrap, enabled=bootstrap > 0) as advance:
        result = fit_tire_file(data, outputs=outputs, plot=plot, loss=loss, bootstrap=bootstrap, seed=seed,
                               load_model=load_model, fnomin=fnomin, slip_col=slip_col, fx_col=fx_col,
                               fz_col=fz_col, mu_col=mu_col, slip_unit=slip_unit, force_unit=force_unit,
                               progress=advance)
    for w in result["warnings"]:
        info(f"tcal fit-tire: warning: {w}")
    commit_pending()  # every output is on disk (or none, and this is the one error) before anything is reported
    for w in result["written"]:
        info(f"wrote {w}")
    emit(result, as_json, human=_human)


_INFO_UNITS = {"fz": " N", "B": " (-)", "C": " (-)", "D": " (-, peak μ)", "E": " (-)", "kappa_peak": " (-, slip ratio)",
               "mu_peak": " (-, Fx/Fz)"}


def _human_info(d: dict[str, Any]) -> str:
    lines = [f"{k:>11}: {d[k]}" if isinstance(d[k], str) else f"{k:>11}: {d[k]:.10g}{_INFO_UNITS[k]}"
             for k in ("fz", "B", "C", "D", "E", "kappa_peak", "mu_peak") if d.get(k) is not None
             and d[k] == d[k]]
    if d.get("traction_peak") is False:
        lines.append(f"{'traction':>11}: no traction-side peak; best μ on κ > 0 is {d['best_mu_traction']:.6g} "
                     f"at κ = {d['best_mu_traction_kappa']:.6g}")
    lines.append(f"{'mf_version':>11}: {d['mf_version']}")
    lines.append(f"{'peak':>11}: {d['peak_method']}")
    return "\n".join(lines)


@click.command("tire-info")
@click.argument("tire", type=click.Path(dir_okay=False))
@click.option("--fz", type=FiniteFloat(min=0, min_open=True), help="Wheel load, N (default FNOMIN).")
@click.option("--surface", help="Surface to use from a FIT.json with several fits.")
@json_option
def tire_info(tire: str, fz: float | None, surface: str | None, as_json: bool) -> None:
    """Print B, C, D, E, κ*, μ* of a .tir (MF 5.2/6.1/PAC2002) or a FIT.json at a load.

    Longitudinal pure slip at camber 0 (nominal pressure for MF 6.1).

    \b
    Example:
      tcal tire-info tyre.tir --fz 30000
      tcal tire-info fit.json --surface gravel --json
    """
    from tcal.fit.tire_io import tire_info as run

    result = run(tire, fz=fz, surface=surface)
    for w in result.get("warnings", []):
        info(f"tcal tire-info: warning: {w}")
    emit(result, as_json, human=_human_info)
