"""`tcal simulate`: run a built-in scenario with no TC, a fixed setpoint and extremum seeking."""

from __future__ import annotations

import click

from .common import (
    FiniteFloat,
    controller_option,
    emit,
    feedback_cal_option,
    feedback_option,
    info,
    json_option,
    machine_option,
    warn,
)


def _human(d: dict) -> str:
    tconv = "never" if d["t_converge_s"] is None else f"{d['t_converge_s']:.2f} s"
    fm = d.get("feedback_model")
    model = [] if not fm else [
        f"J model           pressure-based force: noise {fm['noise']:.2%} m g per sample, lag "
        f"{fm['lag_s'] * 1e3:.0f} ms, bias {fm['bias']:.2%} m g (τ {fm['bias_tau_s']:g} s); held weight "
        f"{fm['held_weight']:.2f}"]
    return "\n".join([
        f"scenario          {d['scenario']}   ({d['integrator']}, dt = {d['dt_s'] * 1e3:g} ms)",
        f"ΣF_x no TC        {d['force_no_tc_N'] / 1e3:8.2f} kN   (mean over the last second)",
        f"ΣF_x fixed κ_ref  {d['force_fixed_N'] / 1e3:8.2f} kN   (κ_ref = {d['setpoint']:g}, "
        f"gain {d['gain_fixed']:+.1%})",
        (f"ΣF_x {d['es_mode']:<9s} ES {d['force_es_N'] / 1e3:8.2f} kN   gain {d['gain_es']:+.1%}"
         if d["es_mode"] != "off" else
         f"ΣF_x ES off       {d['force_es_N'] / 1e3:8.2f} kN   (the PID at the fixed κ_ref: --es off)"),
        f"ΣF_x at κ_opt     {d['force_opt_N'] / 1e3:8.2f} kN   ({'ES' if d['es_mode'] != 'off' else 'κ_ref'} reaches "
        f"{d['force_es_of_opt']:.1%} of it; "
        f"{d['feedback']} feedback)",
        f"κ_opt (sweep)     {d['kappa_opt']:.3f}    κ̂ final {d['kappa_final']:.3f}    converged after {tconv}",
        *model,
    ])


@click.command("simulate")
@click.option("--scenario", "scenario_name", required=True, metavar="NAME",
              help="paper-high-mu, paper-low-mu or split-mu.")
@click.option("--es", "es_mode", type=click.Choice(["augmented", "standard", "off"]), default="augmented",
              show_default=True,
              help="Extremum-seeking variant for the ES run; off: that run is the PID at the fixed setpoint.")
@click.option("--setpoint", type=FiniteFloat(min=0, max=1.5, min_open=True, max_open=True), default=None,
              help="Fixed slip setpoint, and the ES starting value κ0 (default: the controller file's setpoint0, "
                   "else 0.4).")
@click.option("--duration", type=FiniteFloat(), default=None, help="Simulated time in s (default 10).")
@machine_option
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), default=None,
              help="Write the three runs' time series (SI units) to this CSV.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
              help="Write speeds, ΣF_x and the setpoint to this PNG.")
@controller_option
@feedback_option(None, "Default: the controller file's, else ideal.")
@feedback_cal_option
@json_option
def simulate(scenario_name: str, es_mode: str, setpoint: float | None, duration: float | None, machine: str | None,
             csv_path: str | None, plot_path: str | None, controller: str | None, feedback: str | None,
             cal: str | None, as_json: bool) -> None:
    """Run a built-in scenario three ways: no TC, fixed setpoint, and ES.

    Prints the final pushing force of each (mean ΣF_x over the last second), the traction gain of ES over no
    TC, the best fixed setpoint κ_opt found by a batch sweep, and when the ES estimate settled within 0.03
    of it.

    \b
    Example:
      tcal simulate --scenario paper-high-mu
      tcal simulate --scenario paper-low-mu --es standard --json --plot low.png
      tcal simulate --scenario paper-high-mu --setpoint 0.15 --feedback estimated --controller ctl.toml
      tcal simulate --scenario paper-low-mu --feedback estimated --cal sample_logs/reference_force_cal.json
    """
    from dataclasses import replace

    from tcal.toolkit.atomic import atomic_path
    from tcal.toolkit.controller_file import load_controller
    from tcal.toolkit.outputs import check_outputs, commit_pending
    from tcal.toolkit.params import load_machine, plausibility
    from tcal.toolkit.scenarios import get_scenario, summarize_scenario, summary_frame, with_duration

    check_outputs([(csv_path, (".csv",), "time series"), (plot_path, (".png",), "plot")],
                  inputs=[machine, controller, cal])
    scenario = with_duration(get_scenario(scenario_name), duration)
    m = load_machine(machine)
    ctl = load_controller(controller).with_feedback(feedback)
    if cal is not None:
        from tcal.estimators.force_cal import load_feedback

        ctl = replace(ctl, feedback=load_feedback(cal, m, ctl.feedback))
        if ctl.feedback.source == "ideal":
            info("note: --cal sets the errors of the estimated/pressure feedback; with --feedback ideal (the "
                 "default) it changes nothing")
    if es_mode == "off" and ctl.feedback.source != "ideal":
        info(f"note: --es off: no ES runs, so the {ctl.feedback.source} feedback changes nothing")
    k0 = setpoint if setpoint is not None else (ctl.setpoint0 if ctl.setpoint0 is not None else 0.4)
    summary = summarize_scenario(m, scenario, setpoint=k0, es=replace(ctl.es, mode=es_mode), pid=ctl.pid,
                                 feedback=ctl.feedback)
    result = summary.to_dict()
    result["warnings"] = plausibility(m)
    if controller is None:  # a controller file is the user's tuning: the defaults' family does not apply
        from tcal.toolkit.es_tune import es_defaults_notice

        result["warnings"] += [n for n in [es_defaults_notice(m, machine)] if n]
    if csv_path:
        with atomic_path(csv_path, suffix=".csv") as tmp:
            summary_frame(summary).to_csv(tmp, index=False)
    if plot_path:
        summary.plot(plot_path)
    commit_pending()  # every output is on disk (or none, and this is the one error) before anything is reported
    for p in (csv_path, plot_path):
        if p:
            info(f"wrote {p}")
    warn(result["warnings"])
    emit(result, as_json, _human)
