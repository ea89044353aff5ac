"""Where does replay's low bias of κ* come from? (issue 12) — swap measured quantities for the simulator's truth.

For each case (machine, surface) a push without TC is simulated and written through the DBC (sensor noise,
quantisation, message rates) like `tcal synth`; replay's identification runs on the log. The surface fit is
then repeated with one measured quantity replaced by the simulator's own (same time base):
  slip      κ̄ = Σκ_i F_z,i / ΣF_z   measured (eq. 13 on logged ω, v)  ↔ simulator state
  force     ΣF_x                     fused estimate                    ↔ simulator Σ F_x,i
  loads     F_z,i                    eqs. 3–4 with the F_p estimate    ↔ simulator
and the fit on the simulator's own aggregate (all true) shows what aggregating four wheels costs.

Run: python benchmarks/bench_kappa_bias.py   (about 1 min per case on one core)
"""

from __future__ import annotations

import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from tcal.estimators.traction import measure_traction
from tcal.fit.magic_formula import fit_mu
from tcal.replay.identify import find_push
from tcal.toolkit.params import MachineParams
from tcal.toolkit.tire import MagicFormula


def surface(kappa_peak: float, mu_peak: float, C: float = 1.5546) -> MagicFormula:
    """E = 0 Magic Formula with the given peak: κ* = tan(π/(2C))/B."""
    return MagicFormula(B=float(np.tan(np.pi / (2 * C)) / kappa_peak), C=C, D=mu_peak, E=0.0)


def run_case(machine: MachineParams, surf: MagicFormula, seed: int = 0) -> dict[str, float]:
    from tcal.replay import pipeline as P
    from tcal.toolkit.io.writer import write_log
    from tcal.toolkit.scenarios import Scenario
    from tcal.toolkit.simulate import SimConfig
    from tcal.toolkit.synth import runs as S

    scenario = Scenario("bias", (surf,) * 4)
    cfg = SimConfig(record_dt=1.0 / S.SAMPLE_RATE_HZ)
    table, truth, _, _ = S.simulate_push(machine, scenario, cfg, seed=seed)
    table = S.add_sensor_noise(table, seed + 1)
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "p.blf"
        write_log(table, log, seed=seed + 1)
        mtoml = Path(d) / "m.toml"
        from tcal.toolkit.params import machine_to_toml

        mtoml.write_text(machine_to_toml(machine))
        sig = P.replay_signals(log, None, None)
    from tcal.estimators.force import estimate_force
    from tcal.estimators.force_cal import load_calibration
    from tcal.toolkit.io.reference import reference_file

    cal = load_calibration(reference_file("cal", None, None))
    t = sig["time"].to_numpy(float)
    omega = np.stack([sig[f"wheel_speed_{w}"].to_numpy(float) for w in ("fl", "fr", "rl", "rr")], axis=1)
    v_x = sig["vehicle_speed"].to_numpy(float)
    est = estimate_force(sig, cal, smooth=True, source="bias")
    bp = np.stack([sig[f"brake_pressure_{w}"].to_numpy(float) for w in ("fl", "fr", "rl", "rr")], axis=1)
    meas = measure_traction(t, omega, v_x, sig["drive_torque"].to_numpy(float), est.push_force, machine,
                            accel=sig["accel_x"].to_numpy(float), brake_pressure=bp)
    f_roll = meas.fx_chassis - machine.chassis.mass * meas.accel - est.push_force
    push = find_push(t, meas.fx_total - machine.chassis.mass * meas.accel - f_roll)
    sl = slice(push.i_start, push.i_end + 1)
    # the simulator's truth on the log's time base (the table's time is the simulator's)
    sim = _simulate(machine, surf)
    tt = sim.time
    tk = t[sl]

    def on(x):
        return np.interp(tk, tt, x)

    k_true = np.stack([on(sim.wheels("kappa")[0, :, i]) for i in range(4)], axis=1)
    fz_true = np.stack([on(sim.wheels("fz")[0, :, i]) for i in range(4)], axis=1)
    fx_true = on(sim.total_fx()[0])
    k_meas, fz_meas, fx_meas = meas.kappa[sl], meas.fz[sl], meas.fx_total[sl]

    def kstar(k, fz, fx):
        kb = (k * fz).sum(axis=1) / fz.sum(axis=1)
        res = fit_mu(kb, fx / fz.sum(axis=1), label="bias")
        B, C, D, E = res.theta
        return MagicFormula(B, C, D, E).kappa_peak

    out = {"true": surf.kappa_peak,
           "all measured": kstar(k_meas, fz_meas, fx_meas),
           "true slip": kstar(k_true, fz_meas, fx_meas),
           "true force": kstar(k_meas, fz_meas, fx_true),
           "true loads": kstar(k_meas, fz_true, fx_meas),
           "all true": kstar(k_true, fz_true, fx_true)}
    return out


def _simulate(machine, surf):
    from tcal.toolkit.control import NO_TC
    from tcal.toolkit.scenarios import Scenario, run_scenarios
    from tcal.toolkit.simulate import SimConfig

    return run_scenarios(machine, Scenario("_bias", (surf,) * 4), [NO_TC], SimConfig())


CASES = [
    ("reference, κ* 0.25", MachineParams(), surface(0.25, 0.45)),
    ("reference, κ* 0.50", MachineParams(), surface(0.50, 0.62)),
    ("B = 0.5 m, κ* 0.50", "relax", surface(0.50, 0.62)),
    ("+40 % mass, κ* 0.50", "heavy", surface(0.50, 0.62)),
]


def main() -> None:
    ref = MachineParams()
    machines = {"relax": replace(ref, wheel=replace(ref.wheel, relaxation_length=0.5)),
                "heavy": replace(ref, chassis=replace(ref.chassis, mass=1.4 * ref.chassis.mass))}
    sel = sys.argv[1:] or [c[0] for c in CASES]
    cols = None
    for name, m, s in CASES:
        if name not in sel:
            continue
        r = run_case(machines.get(m, m) if isinstance(m, str) else m, s)
        if cols is None:
            cols = list(r)
            print("| case | " + " | ".join(cols) + " |")
            print("|---" * (len(cols) + 1) + "|")
        print(f"| {name} | " + " | ".join(f"{r[c]:.3f}" for c in cols) + " |", flush=True)


if __name__ == "__main__":
    main()
