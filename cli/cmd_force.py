"""`tcal calibrate-force` and `tcal estimate-force`: pushing force from the implement cylinder pressures."""

from __future__ import annotations

from typing import Any

import click

from .common import config_defaults, emit, info, json_option, log_options, progress


def _human_cal(r: dict[str, Any]) -> str:
    return (f"machine {r['machine']} (id {r['machine_id']}), {r['n']} samples "
            f"({r['n_train']} fit, {r['n_val']} held out)\n"
            f"held-out RMSE: filtered {r['rmse_N']:.0f} N ({100 * r['rmse_N'] / r['peak_N']:.1f} % of the "
            f"{r['peak_N']:.0f} N peak), static map {r['rmse_val_N']:.0f} N, uncalibrated linkage model "
            f"{r['rmse_physics_val_N']:.0f} N; sensor lag {1000 * r['lag_s']:.0f} ms\n"
            + _human_es(r["es_objective"]))


def _human_es(e: dict[str, Any]) -> str:
    verdict = ("the ES settles within a push on it" if e["settles"] else
               f"above the {e['settling_noise']:.2%} at which the ES settles within a push (docs/model.md)")
    return (f"as the ES's objective: white noise {e['noise']:.2%} of the machine's weight per sample, bias "
            f"{e['bias']:.2%} (τ {e['bias_tau_s']:g} s): {verdict}")


def _human_est(r: dict[str, Any]) -> str:
    lines = [f"{r['n']} samples, peak push force {r['push_force_max_N']:.0f} N"
             + (" (RTS-smoothed)" if r["smooth"] else "")]
    if r.get("rmse_N") is not None:
        lines.append(f"RMSE against push_force_ref: {r['rmse_N']:.0f} N (static estimate {r['rmse_static_N']:.0f} N); "
                     f"1σ band holds it in {100 * r['sigma_coverage']:.0f} % of samples"
                     + (f", delay {1000 * r['lag_s']:.0f} ms" if r.get("lag_s") is not None else ""))
    return "\n".join(lines)


@click.command("calibrate-force")
@click.argument("cal_log", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="Calibration file CAL.json.")
@log_options
@json_option
@config_defaults("cal_log")
def calibrate_force(cal_log: str, output: str, dbc: str | None, mapping: str | None, machine: str | None,
                    as_json: bool) -> None:
    """Calibrate the pushing-force map on a load-cell run.

    CAL_LOG must carry push_force_ref (load cell) besides the boom/bucket cylinder pressures and angles.
    The map (linkage statics + regularised correction terms) is fitted on the first 75 % of the run and
    validated on the last 25 %; the Kalman noise levels are estimated from the same run.

    \b
    Example:
      tcal calibrate-force sample_logs/force_calibration.blf -o cal.json
      tcal calibrate-force cal_run.parquet -o cal.json --machine my_loader.toml --json
    """
    from tcal.estimators.force import run_calibrate_force
    from tcal.toolkit.outputs import check_outputs, commit_pending

    check_outputs([(output, (".json",), "calibration file")], inputs=[cal_log, dbc, mapping, machine])
    with progress("calibrating push force", None, enabled=not as_json):
        result = run_calibrate_force(cal_log, output, dbc=dbc, mapping=mapping, machine=machine)
    commit_pending()  # the calibration is on disk (or not, and this is the one error) before it is reported
    info(f"wrote {result['output']}")
    emit(result, as_json, _human_cal)


@click.command("estimate-force")
@click.argument("log", type=click.Path(dir_okay=False))
@click.option("--cal", "cal", type=click.Path(dir_okay=False),
              help="CAL.json from calibrate-force (required here or as `cal` in tcal.toml).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="OUT.csv: time, push_force, push_force_std (s, N, N); units and start time in "
                   "OUT.csv-metadata.json.")
@click.option("--smooth", is_flag=True, help="Offline: Rauch–Tung–Striebel smoothing instead of the causal filter.")
@log_options
@json_option
@config_defaults("log")
def estimate_force(log: str, cal: str, output: str, smooth: bool, dbc: str | None, mapping: str | None,
                   machine: str | None, as_json: bool) -> None:
    """Estimate pushing force from cylinder pressures.

    push_force is the horizontal force of the pile on the bucket (N, positive against the machine's
    motion), from the calibrated linkage statics and a Kalman filter; push_force_std is its 1σ.
    The calibration must be for this machine (--machine); leaving its calibrated range is a warning.

    \b
    Example:
      tcal estimate-force sample_logs/push_high_mu.blf --cal cal.json -o force.csv
      tcal estimate-force run.parquet --cal cal.json --smooth -o force.csv --json
    """
    from tcal.estimators.force import run_estimate_force
    from tcal.toolkit.io.decode import table_outputs
    from tcal.toolkit.outputs import check_outputs, commit_pending

    if cal is None:
        raise click.UsageError("missing --cal CAL.json (or `cal` in the log's tcal.toml)")

    written = check_outputs(table_outputs(output, "force table", (".csv",)), inputs=[log, cal, dbc, mapping, machine])
    with progress("estimating push force", None, enabled=not as_json):
        result = run_estimate_force(log, cal, output, smooth=smooth, dbc=dbc, mapping=mapping, machine=machine)
    commit_pending()  # the table and its sidecar are on disk (or neither, and this is the one error)
    for w in result.get("warnings", []):
        info(f"warning: {w}")
    info("wrote " + " and ".join(str(p) for p in written))
    for n in result.get("notes", []):
        info(f"note: {n}")
    emit(result, as_json, _human_est)
