"""`tcal validate`: argument parsing and printing only (logic in tcal.fit.validate)."""

from __future__ import annotations

from typing import Any

import click

from . import common
from .common import config_defaults, emit, info, json_option, log_options, progress


def _fmt(v: Any, spec: str) -> str:
    return "—" if v is None or v != v else format(v, spec)


def _table(channels: dict[str, dict[str, Any]]) -> list[str]:
    lines = [f"{'channel':<16}{'unit':<7}{'RMSE':>10} {'NRMSE':>9} {'fit %':>9} {'max err':>10} {'at t (s)':>9}"]
    for c, m in channels.items():
        nrmse = None if m["nrmse"] is None or m["nrmse"] != m["nrmse"] else 100 * m["nrmse"]
        lines.append(f"{c:<16}{m['unit']:<7}{_fmt(m['rmse'], '10.4f')} {_fmt(nrmse, '8.2f')}% "
                     f"{_fmt(m['fit_pct'], '9.2f')} {_fmt(m['max_error'], '10.4f')} {_fmt(m['t_max_error_s'], '9.3f')}")
    return lines


def _human(d: dict[str, Any]) -> str:
    o = d["overall"]
    lines = [
        f"log      {d['log']}  ({d['duration_s']:.2f} s from t = {d['t0_s']:.3f} s, dt = {d['dt_s'] * 1e3:g} ms, "
        f"{d['interpolation']} inputs)",
        f"machine  {d['machine']}",
        f"tyre     {d['tire_source']}",
        f"inputs   torque: {d['inputs']['torque']}"
        + (f" (shifted {1e3 * d['inputs']['torque_lag_s']:+.0f} ms)" if d['inputs'].get('torque_lag_s') else "")
        + f"; brake: {d['inputs']['brake']}",
        "",
        *_table(d["channels"]),
        f"overall  fit % mean {_fmt(o['fit_pct_mean'], '.2f')}, min {_fmt(o['fit_pct_min'], '.2f')} "
        f"({o['worst_channel']})",
    ]
    f = d["fit"]
    if f is not None:
        lines += ["", f"calibration ({f['nfev']} evaluations: {f['message']})",
                  f"{'parameter':<28}{'start':>12}{'fitted':>12}{'± std err':>12}"]
        for k, p in f["params"].items():
            lines.append(f"{k:<28}{p['initial']:>12.6g}{p['value']:>12.6g}{p['stderr']:>12.3g}")
        lines.append("fit % before → after: " + ", ".join(
            f"{c} {_fmt(f['fit_pct_before'][c], '.2f')} → {_fmt(f['fit_pct_after'][c], '.2f')}"
            for c in f["fit_pct_after"]))
        lines.append("(standard errors assume independent residuals: read them as lower bounds)")
    return "\n".join(lines)  # notes and warnings go to stderr (`validate`, docs/cli.md)


@click.command("validate")
@click.argument("log", type=click.Path(dir_okay=False))
@log_options
@common.validate_tire_option
@click.option("--surface", default=None, help="With a --tire FIT.json of several surfaces: the one to use.")
@click.option("--fit-params", "fit_params", default=None, metavar="P1,P2,…",
              help="Calibrate these machine parameters (e.g. mass,rolling_resistance) by least squares.")
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False), default=None,
              help="Write the calibrated machine TOML here (with --fit-params).")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
              help="Write measured vs simulated speeds and the inputs to this PNG.")
@click.option("--torque-lag", "torque_lag", type=common.FiniteFloat(), default=0.0, show_default=True,
              metavar="SECONDS", help="The drive torque was logged this late (s): shift it back before the run "
              "(validate reports the lag that fits best).")
@common.interp_option
@common.controller_option
@json_option
@config_defaults("log")
def validate(log: str, dbc: str | None, mapping: str | None, machine: str | None, tire: str | None,
             surface: str | None, fit_params: str | None, output: str | None, plot_path: str | None,
             torque_lag: float, interp: str, controller: str | None, as_json: bool) -> None:
    """Drive the vehicle model open loop with a log's torque and brake pressure and compare speeds.

    The logged drive torque and brake pressures drive the simulator (no traction control, no pile) from the
    log's initial speeds; simulated vehicle and wheel speeds are compared with the measured ones (the paper's
    fig. 9): RMSE, NRMSE, fit % and the worst error per channel. --fit-params calibrates machine parameters
    against the speeds by least squares and -o writes the calibrated machine file.

    \b
    Example:
      tcal validate sample_logs/drive_cycle.blf
      tcal validate run.blf --machine m.toml --tire FIT.json --plot fig9.png --json
      tcal validate run.blf --tire fit.json --surface gravel
      tcal validate run.blf --machine m.toml --fit-params mass,rolling_resistance -o m_cal.toml
      tcal validate run.blf --torque-lag 0.12   # the torque channel is logged 120 ms late
    """
    from tcal.fit.validate import validate_log
    from tcal.toolkit.controller_file import load_controller
    from tcal.toolkit.outputs import check_outputs, commit_pending

    check_outputs([(output, (".toml",), "machine file"), (plot_path, (".png",), "plot")],
                  inputs=[log, machine, tire, dbc, mapping, controller])
    load_controller(controller)  # checked like everywhere (a bad file is exit 2) before the long run
    names = [p for p in fit_params.split(",")] if fit_params is not None else None
    with progress("calibrating", None, enabled=bool(names)) as advance:
        result = validate_log(log, machine=machine, tire=tire, dbc=dbc, mapping=mapping, fit_params=names,
                              output=output, plot_path=plot_path, interp=interp, callback=lambda _n: advance(1),
                              surface=surface, torque_lag=torque_lag)
    d = result.to_dict()
    if controller is not None:
        d["controller"] = controller
        d.setdefault("notes", []).append("validate drives the model open loop with the logged brake pressures: "
                                         "the controller file was checked but its PID/ES do not act")
    if tire is None:
        info("no --tire: using the high-μ reference surface HIGH_MU")
    commit_pending()  # every output is on disk (or none, and this is the one error) before anything is reported
    for w in d["written"]:
        info(f"wrote {w}")
    for n in d["notes"]:
        info(f"note: {n}")
    for w in d["warnings"]:
        info(f"warning: {w}")
    emit(d, as_json, _human)
