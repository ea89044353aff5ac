"""`tcal tune-es`: choose ES parameters and PID gains for a machine by batched simulation."""

from __future__ import annotations

import click

from .common import emit, feedback_cal_option, info, json_option, machine_option, progress, warn


def _human(d: dict) -> str:
    def fmt(v: float | None) -> str:
        return "—" if v is None else f"{v:.2f}"

    def row(name: str, s: dict) -> str:
        st = s["settle_s"]
        return (f"{name:<9}{s['pass_share']:>7.1%}{s['worst_force_of_best_fixed']:>9.1%}"
                f"{s['median_force_of_best_fixed']:>9.1%}{fmt(st['median']):>9}{fmt(st['p90']):>8}{fmt(st['max']):>8}")

    return "\n".join([
        f"machine   {d['machine']}   ({d['cases']} cases: surfaces × κ0 × {'/'.join(d['feedbacks'])} feedback; "
        f"{d['candidates']} candidates)",
        f"{'':<9}{'≥97 %':>7}{'worst':>9}{'median':>9}{'settle':>9}{'p90':>8}{'max':>8}   (force of the best fixed "
        "setpoint; κ̂ settling s)",
        row("default", d["default"]), row("tuned", d["tuned"]),
        f"chosen    {d['description']}",
    ])  # "wrote FILE" goes to stderr only (info), never into the result on stdout


def _versus(d: dict) -> str:
    """The defaults' figures next to the tuned controller's, one line (stderr, also with --json)."""
    def fig(s: dict) -> str:
        return (f"{100 * s['pass_share']:.1f} % of the cases reach 97 % of the best fixed setpoint's force, the "
                f"worst {100 * s['worst_force_of_best_fixed']:.1f} %")

    same = " (the defaults kept)" if d["chosen_index"] == 0 else ""
    return f"defaults: {fig(d['default'])}; tuned{same}: {fig(d['tuned'])}"


#: the size of one run: surfaces × candidates × feedbacks simulated 10 s pushes (× 3 start setpoints). Time and
#: memory grow with the product (measured on 2 cores: 128 × 12 × 2 and 32 × 48 × 2 both ≈ 1 min and ≈ 3.6 GB,
#: 16 × 12 × 2 ≈ 8 s and 0.6 GB), so the product is capped, and each factor on its own
MAX_SIZE = 128 * 12 * 2
MAX_SURFACES = 128
MAX_CANDIDATES = 64


@click.command("tune-es")
@machine_option
@click.option("-o", "--output", "out_path", type=click.Path(dir_okay=False), default=None,
              help="Write the chosen controller as a [controller] TOML here.")
@click.option("--surfaces", "surfaces_path", type=click.Path(dir_okay=False), default=None,
              help="Your surfaces: CSV with columns B, C, D, E, a fit-tire FIT.json or a .tir (load-dependent "
                   "curves at the machine's mean wheel load m g/4); default: a seeded family "
                   "(κ* 0.12–0.6, μ* 0.3–0.9, E −1…0.9).")
@click.option("--n-surfaces", type=click.IntRange(1, MAX_SURFACES), default=16, show_default=True,
              help=f"Size of the default surface family (at most {MAX_SURFACES}, as for --surfaces).")
@click.option("--candidates", "n_candidates", type=click.IntRange(1, MAX_CANDIDATES), default=12, show_default=True,
              help=f"Controllers tried (the defaults first; at most {MAX_CANDIDATES}). Surfaces × candidates × "
                   f"feedbacks may be at most {MAX_SIZE} (128 × 12 × 2: about 1 min and 3.6 GB on 2 cores).")
@click.option("--feedback", "feedbacks", type=click.Choice(["ideal", "estimated", "both"]), default="both",
              show_default=True, help="Feedback the cases use (both: every case with ideal ΣF_x and with the "
                                      "estimated force's lag, bias and noise).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the family and the candidates.")
@feedback_cal_option
@json_option
def tune_es(machine: str | None, out_path: str | None, surfaces_path: str | None, n_surfaces: int,
            n_candidates: int, feedbacks: str, seed: int, cal: str | None, as_json: bool) -> None:
    """Tune the extremum seeking (dither, HPF, step, memory, hold) and the PID gains for a machine.

    Every candidate runs on every case (surface × start setpoint 0.15/0.4/0.7 × feedback) in one batched
    simulation; a case passes when its final ΣF_x reaches 97 % of the best fixed setpoint on that surface. The
    chosen controller passes at least as many cases as the defaults, with no worse a worst case, and settles
    fastest (median κ̂ settling time); otherwise the defaults are kept.

    \b
    Example:
      tcal tune-es --machine sample_logs/reference_machine.toml -o controller.toml
      tcal simulate --scenario paper-low-mu --setpoint 0.15 --controller controller.toml
      tcal tune-es --feedback estimated --cal sample_logs/reference_force_cal.json -o ctl.toml
    """
    from tcal.fit.surfaces import load_surfaces
    from tcal.toolkit.controller_file import ControllerConfig, write_controller
    from tcal.toolkit.errors import TcalError
    from tcal.toolkit.es_tune import describe_controller, es_defaults_notice
    from tcal.toolkit.es_tune import tune_es as run
    from tcal.toolkit.outputs import check_outputs, commit_pending
    from tcal.toolkit.params import load_machine, plausibility

    check_outputs([(out_path, (".toml",), "controller file")], inputs=[machine, surfaces_path, cal])
    m = load_machine(machine)
    base = None
    if cal is not None:
        from tcal.estimators.force_cal import load_feedback

        base = ControllerConfig(feedback=load_feedback(cal, m))
    surfaces = load_surfaces(surfaces_path, machine=m) if surfaces_path else None
    if surfaces is not None and len(surfaces) > MAX_SURFACES:
        raise TcalError(f"{len(surfaces)} surfaces; tune-es takes at most {MAX_SURFACES}: pick a representative "
                        "subset", path=surfaces_path)
    fbs = ("ideal", "estimated") if feedbacks == "both" else (feedbacks,)
    n = len(surfaces) if surfaces is not None else n_surfaces
    if n * n_candidates * len(fbs) > MAX_SIZE:
        raise click.UsageError(f"{n} surfaces × {n_candidates} candidates × {len(fbs)} feedback(s) = "
                               f"{n * n_candidates * len(fbs)} is more than the {MAX_SIZE} one run takes (time and "
                               "memory grow with the product): use fewer surfaces or candidates")
    with progress("tune-es", total=n_candidates + 1, enabled=not as_json) as advance:
        res = run(m, surfaces=surfaces, n_surfaces=n_surfaces, n_candidates=n_candidates, feedbacks=fbs,
                  seed=seed, base=base, progress=advance)
    d = res.to_dict()
    d["description"] = describe_controller(res.chosen)
    d["warnings"] = plausibility(m) + [n for n in [es_defaults_notice(m, machine, tuning=True)] if n]
    if out_path:
        header = (f"tcal tune-es on machine {m.name!r} ({d['cases']} cases, seed {seed}): cases reaching 97 % "
                  f"of the best fixed setpoint {d['tuned']['pass_share']:.1%} (defaults "
                  f"{d['default']['pass_share']:.1%}), median settling {d['tuned']['settle_s']['median']} s "
                  f"(defaults {d['default']['settle_s']['median']} s)")
        write_controller(res.chosen, out_path, header=header)
        commit_pending()  # on disk (or not, and this is the one error) before it is reported
        d["output"] = out_path
        info(f"wrote {out_path}")
    warn(d["warnings"])
    info(_versus(d))
    emit(d, as_json, _human)
