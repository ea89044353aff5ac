"""`tcal synth`: write a simulated machine log through the reference DBC."""

from __future__ import annotations

import click

from .common import emit, info, json_option, machine_option


@click.command("synth")
@click.argument("run_name", metavar="RUN")
@click.option("-o", "--output", "out_path", required=True, type=click.Path(dir_okay=False),
              help="Log to write: .blf or .asc.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the sensor noise.")
@click.option("--duration", type=float, default=None, help="Length in s (push runs default 10, calibration 60).")
@machine_option
@json_option
def synth(run_name: str, out_path: str, seed: int, duration: float | None, machine: str | None,
          as_json: bool) -> None:
    """Simulate a run and write it as a CAN log (BLF or ASC) through the reference DBC.

    RUN is push-high-mu, push-low-mu (pile pushes without traction control), force-calibration (a load-cell
    run with push_force_ref) or drive-cycle (accelerations and foot-brake stops, no pile, for `tcal validate`).
    Sensor noise, DBC quantisation and message rates are realistic; the output is deterministic for a given
    RUN, --seed and --duration.

    \b
    Example:
      tcal synth push-high-mu -o push_high_mu.blf
      tcal synth force-calibration -o cal.blf --seed 3 --json
    """
    from tcal.toolkit.params import load_machine
    from tcal.toolkit.synth import synth_log

    res = synth_log(run_name, out_path, seed=seed, duration=duration, machine=load_machine(machine))
    info(f"wrote {res.path}: {res.frames} frames, {res.duration_s:g} s")
    emit(res.to_dict(), as_json)
