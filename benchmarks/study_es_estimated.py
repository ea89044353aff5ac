"""Issue 11, `--feedback estimated`: is the shortfall the ES's tuning or the force signal? (a study, not a timing)

For each variant of the default controller (one ES or feedback parameter changed) it counts, on the simulator:
  - family: of the 200 seeded (machine, surface, κ0) cases of `family_cases(200, seed=S)`, those reaching ≥ 97 %
    of the best fixed setpoint's force in the last second of the push — with ideal feedback, and with the
    estimated feedback on three noise seed sets (the criterion needs 194). S = 1 is the test suite's family;
    `--held-out` adds S = 2, 3, 4, which no default was chosen on;
  - paper: of the twelve paper runs (paper-high-mu / paper-low-mu × κ0 0.15 / 0.75 × the reference, 3.2 t and
    4.5 t machines), those ending within 0.05 of κ_opt and settled (within 0.03) by 6 s after contact, with the
    estimated feedback on noise seed 1 (the criterion needs 12).
The numbers are in docs/model.md ("Why the gains cannot trade it away").

Run: python benchmarks/study_es_estimated.py [--held-out] [--json]   (2 cores: ≈ 1 min, ≈ 2 min with --held-out,
after the kernel's compile; most of it is the fixed-setpoint sweep that gives each case its best force)
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from tcal.toolkit.control import Controller, FeedbackParams, PIDParams
from tcal.toolkit.controller_file import ControllerConfig
from tcal.toolkit.es_tune import FORCE_SHARE, best_fixed, evaluate, family_cases
from tcal.toolkit.params import MachineParams, load_machine
from tcal.toolkit.scenarios import convergence_time, get_scenario, run_scenarios, sweep_setpoints

DATA = Path(__file__).resolve().parents[1] / "tests" / "toolkit" / "data"
NOISE_SEEDS = (0, 1000, 2000)  # offsets added to each case's feedback seed


@dataclass(frozen=True)
class Variant:
    """The default controller with some ES and feedback parameters changed."""

    label: str
    es: dict[str, float] = field(default_factory=dict)
    feedback: dict[str, float | str] = field(default_factory=dict)

    def config(self) -> ControllerConfig:
        base = ControllerConfig()
        return replace(base, es=replace(base.es, **self.es), feedback=replace(base.feedback, **self.feedback))


def quieter(factor: float) -> dict[str, float]:
    """The pressure-based force's errors (white noise and bias) × `factor`."""
    fb = FeedbackParams()
    return {"noise": fb.noise * factor, "bias": fb.bias * factor}


VARIANTS = [
    Variant("defaults"),
    Variant("step gain 1.5 /s", es={"step_gain": 1.5}),
    Variant("step gain 3 /s", es={"step_gain": 3.0}),
    Variant("relative amplitude 0.12", es={"relative_amplitude": 0.12}),
    Variant("relative amplitude 0.16", es={"relative_amplitude": 0.16}),
    Variant("gradient memory 0.8 s", es={"average_tau": 0.8}),
    Variant("anchor above 0.1", es={"anchor_above": 0.1}),
    Variant("held weight 1 (no down-weighting)", feedback={"held_weight": 1.0}),
    Variant("crossover 3 s", feedback={"crossover_tau": 3.0}),
    Variant("force errors x 0.1 (reference)", feedback=quieter(0.1)),
]


def family_counts(cfg: ControllerConfig, cases: list, best: np.ndarray) -> dict[str, object]:
    (ideal,) = evaluate(cases, [cfg], best, feedbacks=("ideal",))
    est = []
    for off in NOISE_SEEDS:
        cs = [replace(c, feedback_seed=c.feedback_seed + off) for c in cases]
        (s,) = evaluate(cs, [cfg], best, feedbacks=("estimated",))
        est.append(int(np.sum(np.asarray(s.ratio) >= FORCE_SHARE)))
    return {"ideal": int(np.sum(np.asarray(ideal.ratio) >= FORCE_SHARE)), "estimated": est}


def paper_count(cfg: ControllerConfig, machines: dict[str, MachineParams], kopt: dict, seed: int = 1) -> int:
    ok = 0
    for name, m in machines.items():
        for scen in ("paper-high-mu", "paper-low-mu"):
            sc = get_scenario(scen)
            if (name, scen) not in kopt:
                ks, fs = sweep_setpoints(m, sc, PIDParams(), None)
                kopt[name, scen] = float(ks[np.argmax(fs)])
            k_opt = kopt[name, scen]
            fb = replace(cfg.feedback, source="estimated", seed=seed)
            r = run_scenarios(m, sc, [Controller(True, k0, cfg.pid, cfg.es, fb) for k0 in (0.15, 0.75)])
            contact = r.time[np.nonzero(r["f_pile"][0] > 0)[0][0]]
            for i in range(2):
                kh = r["kappa_hat_fl"][i]
                tc = convergence_time(r.time, kh, k_opt, contact)
                ok += int(abs(kh[-1] - k_opt) <= 0.05 and tc is not None and tc <= 6.0)
    return ok


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--held-out", action="store_true", help="also the families of seeds 2, 3, 4")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    machines = {"reference": MachineParams(), "3.2 t": load_machine(DATA / "machine_3.2t.toml"),
                "4.5 t": load_machine(DATA / "machine_4.5t.toml")}
    families = {}
    for seed in (1, 2, 3, 4) if a.held_out else (1,):
        cases = family_cases(200, seed=seed)
        best, _ = best_fixed([(c.machine, c.surface) for c in cases])
        families[seed] = (cases, best)
    kopt: dict = {}
    rows = []
    for v in VARIANTS:
        cfg = v.config()
        row = {"variant": v.label, "es": v.es, "feedback": v.feedback,
               "family": {s: family_counts(cfg, cs, b) for s, (cs, b) in families.items()},
               "paper_estimated": paper_count(cfg, machines, kopt)}
        rows.append(row)
        if not a.json:
            fam = "  ".join(f"S{s}: {d['ideal']:3d} | {' / '.join(f'{x:3d}' for x in d['estimated'])}"
                            for s, d in row["family"].items())
            print(f"{v.label:36s} {fam}  paper {row['paper_estimated']:2d}/12", flush=True)
    if a.json:
        print(json.dumps({"needs": {"family": 194, "paper": 12}, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
