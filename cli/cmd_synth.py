"""`tcal synth`: write a simulated machine log (or a fleet of them) through the reference DBC."""

from __future__ import annotations

import click

from .common import FiniteFloat, emit, info, json_option, machine_option, progress, warn


@click.command("synth")
@click.argument("run_name", metavar="RUN|DIR")
@click.option("-o", "--output", "out_path", type=click.Path(dir_okay=False), default=None,
              help="Log to write: .blf or .asc.")
@click.option("--fleet", type=click.IntRange(min=2), default=None, metavar="N",
              help="Write N varied push logs (surfaces, formats, one corrupt; 6 logs per machine, so N <= 6 is "
                   "one machine) into the new or empty folder DIR.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the sensor noise.")
@click.option("--duration", type=FiniteFloat(), default=None,
              help="Length in s (push runs default 10, calibration 60; fleet pushes 7–12 s).")
@machine_option
@click.option("--throttle-lift", "throttle_end", type=FiniteFloat(min=0, max=1), default=None, metavar="PEDAL",
              help="Pushes: the operator lifts the accelerator pedal to this fraction (e.g. 0.8) at the end.")
@click.option("--throttle-lift-s", type=FiniteFloat(min=0, min_open=True), default=3.0, show_default=True,
              help="Duration of the throttle lift, ending with the push (at most the run's duration).")
@click.option("--payload", "payload_kg", type=FiniteFloat(min=0), default=0.0, show_default=True,
              help="Pushes: kg already in the bucket (carried on the axles) when the push starts; below the "
                   "machine's static tipping load at the push posture (mass × cg_to_front / the cutting edge's "
                   "distance ahead of the front axle) and refused if the simulated push lifts the rear axle "
                   "(the pile's vertical reaction at the edge adds to it), a warning above its [chassis] rated_load.")
@click.option("--no-radar", is_flag=True, help="Write the log without the radar (GroundSpeed) message.")
@json_option
def synth(run_name: str, out_path: str | None, fleet: int | None, seed: int, duration: float | None,
          machine: str | None, throttle_end: float | None, throttle_lift_s: float, payload_kg: float,
          no_radar: bool, as_json: bool) -> None:
    """Simulate a run and write it as a CAN log (BLF or ASC) through the reference DBC.

    RUN is push-high-mu, push-low-mu (pile pushes without traction control), force-calibration (a load-cell
    run with push_force_ref), drive-cycle (accelerations and foot-brake stops, no pile, for `tcal validate`) or
    loading-cycle (three pushes on three surfaces, backing off between them).
    Sensor noise, DBC quantisation and message rates are realistic; the output is deterministic for a given
    RUN, --seed and --duration. With --fleet N the argument is a new or empty folder DIR that receives N push
    logs, six per machine (one sub-folder loader-NN per unit, its mass ±15 %; N <= 6 is one machine), a
    fleet.json with each log's truth, and one corrupt log, to try `tcal batch` on. --machine M.toml makes the
    fleet's units of that machine; if the shipped force calibration is not for it, each unit also gets its own
    force_cal.json (fitted on a synthetic load-cell run), machine.toml and a tcal.toml naming both, so
    `tcal batch replay DIR` uses them.

    \b
    A push can carry what field logs show: --throttle-lift (the operator lifts the pedal over the last
    --throttle-lift-s), --payload (material in the bucket from the start), --no-radar (no ground-speed message;
    the accelerometer goes out in the standard ACCS message).

    \b
    Example:
      tcal synth push-high-mu -o push_high_mu.blf
      tcal synth push-high-mu --throttle-lift 0.8 -o push_throttle_lift.blf
      tcal synth push-low-mu --no-radar -o push_no_radar.blf --json
      tcal synth force-calibration -o cal.blf --seed 3 --json
      tcal synth --fleet 20 fleet/ && tcal batch replay fleet/ -o out/
      tcal synth --fleet 12 fleet19/ --machine my_19t.toml
    """
    from tcal.toolkit.outputs import check_output_folder, check_outputs, commit_pending
    from tcal.toolkit.params import load_machine, plausibility
    from tcal.toolkit.synth import PushOptions, synth_fleet, synth_log

    ctx = click.get_current_context()
    given = {name for name in ("throttle_end", "throttle_lift_s", "payload_kg", "no_radar")
             if ctx.get_parameter_source(name) is click.core.ParameterSource.COMMANDLINE}
    if fleet is not None:
        if out_path is not None:
            raise click.UsageError("--fleet writes into the folder DIR; -o is for a single log")
        if given:
            raise click.UsageError("--throttle-lift, --throttle-lift-s, --payload and --no-radar shape a single "
                                   "push; --fleet varies its logs itself")
        check_output_folder(run_name, "fleet folder", inputs=[machine])
        m = load_machine(machine)
        calibrate = fleet_calibrator(m)
        with progress(f"simulating a fleet of {fleet} logs", None, enabled=not as_json):
            res = synth_fleet(fleet, run_name, seed=seed, duration=duration, machine=m, calibrate=calibrate,
                              machine_file=machine)
        commit_pending()
        info(f"wrote {len(res.logs)} logs under {res.folder} (corrupt on purpose: {res.corrupt})")
        if res.calibrations:
            info(f"machine {m.name!r} is not the shipped calibration's: each unit has its own force calibration "
                 "(a synthetic load-cell run, tcal calibrate-force) and a tcal.toml naming it and its machine.toml")
        warnings = plausibility(m) + res.warnings
        warn(warnings)
        emit(dict(res.to_dict(), warnings=warnings), as_json)
        return
    if out_path is None:
        raise click.UsageError("missing -o OUT.blf|OUT.asc (or --fleet N DIR)")
    if "throttle_lift_s" in given and throttle_end is None:
        raise click.UsageError("--throttle-lift-s is the duration of the --throttle-lift; give --throttle-lift PEDAL")
    check_outputs([(out_path, (".blf", ".asc"), "log")], inputs=[machine])
    opts = PushOptions(throttle_end=throttle_end, throttle_lift_s=throttle_lift_s, payload_kg=payload_kg,
                       radar=not no_radar)
    m = load_machine(machine)
    with progress(f"simulating and encoding {run_name}", None, enabled=not as_json):
        res = synth_log(run_name, out_path, seed=seed, duration=duration, machine=m, options=opts)
    commit_pending()  # the log is on disk (or not, and this is the one error) before it is reported
    info(f"wrote {res.path}: {res.frames} frames, {res.duration_s:g} s")
    warnings = plausibility(m) + opts.warnings_for(m) + res.warnings
    warn(warnings)
    emit(dict(res.to_dict(), warnings=warnings), as_json)


def fleet_calibrator(machine):
    """None when the shipped force calibration is for `machine` (same machine id: name + [implement]), else the
    `tcal calibrate-force` path for a fleet unit's synthetic load-cell run (`synth_fleet(calibrate=…)`)."""
    import json

    from tcal.estimators.force import calibrate_force, es_objective
    from tcal.estimators.force_cal import load_calibration, machine_identity
    from tcal.toolkit.atomic import write_text_atomic
    from tcal.toolkit.io.load import load_log
    from tcal.toolkit.io.reference import builtin_file

    if load_calibration(builtin_file("cal")).machine_id == machine_identity(machine.name, machine.implement):
        return None

    def calibrate(log, unit, out, source):
        cal = calibrate_force(load_log(log).signals, unit.implement, machine_name=unit.name, source=source)
        write_text_atomic(out, json.dumps(cal.to_dict(), indent=2))
        return {"machine_id": cal.machine_id, "rmse_N": cal.validation["rmse_filtered_N"],
                "peak_N": cal.validation["peak_N"], "es_objective": es_objective(cal, unit)}

    return calibrate
