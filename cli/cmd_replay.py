"""`tcal replay`: replay a field log through PID + augmented ES and predict the traction gain."""

from __future__ import annotations

import shlex
from pathlib import Path

import click

from . import common
from .common import config_defaults, emit, info, json_option, log_options, progress, to_json


def _kappa_ci(s: dict) -> str:
    """' (lo … hi)' of the surface's κ* interval when it has a finite one (a --tire .tir has none: null)."""
    ci = (s.get("ci95") or {}).get("kappa_peak")
    if not ci or any(v is None for v in ci):
        return ""
    return f" ({ci[0]:.3f} … {ci[1]:.3f})"


def _human(d: dict) -> str:
    s = d["surface"]
    lo, hi = d["traction_gain_ci95"]
    ol = d["open_loop_fit_pct"]
    rows = [
        f"log                     {d['log']}",
        f"push                    {d['push']['t_start_s']:.2f} – {d['push']['t_end_s']:.2f} s "
        f"({d['push']['duration_s']:.1f} s)",
        f"surface                 B {s['B']:.3f}  C {s['C']:.3f}  D {s['D']:.3f}  E {s['E']:.3f}"
        f"   κ* {s['kappa_peak']:.3f}" + _kappa_ci(s) + f"  μ* {s['mu_peak']:.3f}"
        f"   (from {d['tire_source']}" + (f", at the mean wheel load {s['fz_N'] / 1e3:.2f} kN; front κ* "
                                         f"{s['front']['kappa_peak']:.3f}, rear {s['rear']['kappa_peak']:.3f}"
                                         if "front" in s else "") + ")",
        f"baseline ΣF_x (log)     {d['baseline_force_N'] / 1e3:8.2f} kN   (last {d['force_window_s']:g} s of the push)",
        f"predicted ΣF_x          {d['predicted_force_N'] / 1e3:8.2f} kN   (PID + {d['es_mode']} ES)",
        f"traction gain           {d['traction_gain']:+.1%}   (95 % interval {lo:+.1%} … {hi:+.1%})",
        f"final slip setpoint     {d['kappa_setpoint_final']:.3f}   (from κ0 = {d['setpoint0']:g}; ES updating "
        f"{d['es_active_fraction']:.0%} of the push, {'settled' if d['es_settled'] else 'not settled'}; "
        f"{d['feedback']} feedback)",
        f"open-loop fit           vehicle speed {ol['vehicle_speed']:.1f} %",
    ]
    budget = d.get("uncertainty_budget", {}).get("traction_gain_1sigma", {})
    if budget:
        rows.append("gain uncertainty (1σ)    " + ", ".join(f"{k} {v:.1%}" for k, v in list(budget.items())[:3]))
    if len(d.get("pushes", [])) > 1:
        sm = d["summary"]
        rows.append(f"pushes                  {sm['n_pushes']} (median gain {sm['median_gain']:+.1%}, range "
                    f"{sm['gain_range'][0]:+.1%} … {sm['gain_range'][1]:+.1%}); above: push {sm['headline_push']}, "
                    "the largest baseline force")
        for p in d["pushes"]:
            lo_p, hi_p = p["traction_gain_ci95"]
            k = p["surface"]
            rows.append(f"  push {p['index']}: {p['t_start_s']:7.2f} – {p['t_end_s']:7.2f} s  gain "
                        f"{p['traction_gain']:+.1%} ({lo_p:+.1%} … {hi_p:+.1%})  κ* {k['kappa_peak']:.3f}  "
                        f"κ̂ final {p['kappa_setpoint_final']:.3f}" + (f"  [{len(p['warnings'])} warning(s)]"
                                                                      if p["warnings"] else ""))
    for sk in d.get("skipped_pushes", []):
        rows.append(f"  push {sk['index']}: {sk['t_start_s']:7.2f} – {sk['t_end_s']:7.2f} s  skipped (see warnings)")
    return "\n".join(rows)  # notes and warnings go to stderr (`replay`, docs/cli.md)


@click.command("replay")
@click.argument("log", type=click.Path(dir_okay=False))
@log_options
@common.cal_option
@common.replay_tire_option
@click.option("--surface", default=None, help="With a --tire FIT.json of several surfaces: the one to use.")
@click.option("--setpoint0", type=common.FiniteFloat(min=0.0, max=1.5, min_open=True, max_open=True), default=None,
              help="Initial slip setpoint κ0 of the ES (default: the controller file's setpoint0, else 0.4).")
@common.es_option
@click.option("--push", "push_index", type=click.IntRange(min=1), default=None,
              help="Replay only push N (1-based, in time order); default: every push in the log.")
@click.option("-o", "--output", "out_path", type=click.Path(dir_okay=False), default=None,
              help="Write the report JSON here.")
@click.option("--rerun", "rrd_path", type=click.Path(dir_okay=False), default=None,
              help="Rerun recording (.rrd); default LOG_STEM.<run id>.rrd next to the report (or the log).")
@click.option("--no-rerun", is_flag=True, help="Do not write a rerun recording.")
@click.option("--report", "report_path", type=click.Path(dir_okay=False), default=None,
              help="Plot report, one page per push: FILE.png, FILE.pdf or FILE.html (with the report table).")
@common.controller_option
@common.feedback_option("estimated", "Default: estimated, with the errors of the log's force calibration, its "
                        "channels and the machine file's [uncertainty].")
@json_option
@config_defaults("log")
def replay(log: str, dbc: str | None, mapping: str | None, machine: str | None, cal: str | None,
           tire: str | None, surface: str | None, setpoint0: float | None, es_mode: str, push_index: int | None,
           out_path: str | None, rrd_path: str | None, no_rerun: bool, report_path: str | None,
           controller: str | None, feedback: str, as_json: bool) -> None:
    """Replay a field log through PID + augmented ES and predict the traction gain.

    Decodes LOG, finds every push against the pile (a loading cycle has many; --push N picks one), estimates
    the pushing force from the cylinder pressures, the slips and the tractive force, identifies the surface
    (or uses --tire), and replays the machine model from the start of each push with traction control. The
    gain is the predicted ΣF_x over the last second of the push relative to what the log achieved. The 95 %
    intervals of κ* and the gain include the machine file's [uncertainty] (dynamic radius, relaxation length,
    mass, wheel inertia, brake gain, drive-torque scale); the JSON's uncertainty_budget lists the largest
    contributors. The top-level numbers describe the push with the largest baseline force; `pushes` and
    `summary` cover all of them.

    \b
    Example:
      tcal replay sample_logs/push_high_mu.blf
      tcal replay field.blf --dbc machine.dbc --map map.toml --cal cal.json -o report.json --json
      tcal replay sample_logs/loading_cycle.blf --push 2 --report cycle.pdf
      tcal view sample_logs/loading_cycle.*.rrd
      tcal replay sample_logs/loading_cycle.blf --push 2
      tcal replay push.blf --setpoint0 0.15 --controller ctl.toml --feedback estimated
      tcal replay push.blf --tire fit.json --surface gravel
      tcal view replay.rrd
    """
    from tcal.replay.pipeline import replay_log
    from tcal.toolkit.atomic import write_text_atomic
    from tcal.toolkit.controller_file import load_controller
    from tcal.toolkit.outputs import check_outputs, commit_pending

    if no_rerun and rrd_path:
        raise click.UsageError("--rerun FILE and --no-rerun contradict each other: give one")
    ctl = load_controller(controller)
    k0 = setpoint0 if setpoint0 is not None else (ctl.setpoint0 if ctl.setpoint0 is not None else 0.4)
    options = {"dbc": dbc, "map": mapping, "machine": machine, "cal": cal, "tire": tire,
               "setpoint0": k0, "es": es_mode, "push": push_index, "controller": controller, "feedback": feedback}
    if surface is not None:  # only then: the recording ids (and default .rrd names) of other runs stay as they were
        options["surface"] = surface
    rrd: Path | None = None
    rec_id = ""
    if not no_rerun:
        from tcal.replay.recording import recording_id_for

        if Path(log).is_file():  # a missing log is replay_log's error
            rec_id = recording_id_for(log, options)
        base = Path(out_path).parent if out_path else Path(log).parent
        rrd = Path(rrd_path) if rrd_path else (base / f"{Path(log).stem}.{rec_id[-8:]}.rrd" if rec_id else None)
    from tcal.replay.report_plot import REPORT_SUFFIXES

    check_outputs([(out_path, (".json",), "report"), (rrd, (".rrd",), "rerun recording"),
                   (report_path, REPORT_SUFFIXES, "plot report")],
                  inputs=[log, dbc, mapping, machine, cal, tire, controller])  # before the long part
    with progress("replay", total=6 + (report_path is not None)) as advance:
        report = replay_log(log, dbc=dbc, mapping=mapping, machine=machine, cal=cal, tire=tire, setpoint0=k0,
                            es_mode=es_mode, progress=advance, push_index=push_index,
                            controller=ctl if controller is not None else None,
                            feedback=feedback, surface=surface)
        result = report.to_dict()
        if rrd is not None:  # only with --no-rerun is it None here (a missing log failed in replay_log)
            from tcal.replay.recording import recording_name_for, write_recording

            write_recording(rrd, report.recording, recording_id=rec_id,
                            recording_name=recording_name_for(log, {k: v for k, v in options.items()
                                                                     if k not in ("setpoint0", "es")}
                                                              | {"κ0": setpoint0, "ES": es_mode}))
            result["rerun"] = str(rrd)
            result["recording_id"] = rec_id
        advance(1)
        if report_path is not None:
            from tcal.replay.report_plot import pages_from_report, write_report

            write_report(report_path, pages_from_report(report))
            result["report"] = str(report_path)
            advance(1)
    if out_path:
        write_text_atomic(out_path, to_json(result) + "\n")
    commit_pending()  # every output is on disk (or none, and this is the one error) before anything is reported
    if out_path:
        info(f"wrote {out_path}")
    if "rerun" in result:
        info(f"wrote {result['rerun']} (open it with: tcal view {shlex.quote(str(result['rerun']))})")
    if report_path is not None:
        info(f"wrote {report_path}")
    for n in result["notes"]:
        info(f"note: {n}")
    for w in result["warnings"]:
        info(f"warning: {w}")
    head = (result.get("push") or {}).get("index")
    for p in result.get("pushes", []) if len(result.get("pushes", [])) > 1 else []:
        if p["index"] != head:  # the headline push's are the top-level ones above
            tag = f"push {p['index']}"
            for kind, items in (("note", p.get("notes", [])), ("warning", p["warnings"])):
                for n in items:  # a line that already names its push is not prefixed twice
                    info(f"{kind}: {n}" if n.startswith(tag + " ") else f"{tag}: {kind}: {n}")
    emit(result, as_json, _human)
