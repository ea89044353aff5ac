"""Do replay's 95 % intervals cover the truth? Synthetic pushes on perturbed machines, replayed with the nominal file.

Each case draws a surface (κ* uniform in 0.15–0.6, C in 1.4–1.8, μ* in 0.35–0.8) and a *true* machine whose
uncertain parameters (the machine file's [uncertainty]: dynamic radius, relaxation length, mass, wheel inertia,
brake gain, drive-torque scale) are the nominal ones times (1 + δ), δ ~ N(0, σ) clipped to ±2σ. The push is
simulated on the true machine, written through the DBC like `tcal synth` (sensor noise, quantisation, message
rates; the drive-torque signal is the true torque / (1 + δ_torque)), and replayed with the *nominal* machine.
A case is covered when the truth lies inside the replay's interval. Used by tests/replay/test_coverage.py
(a seeded subset) and benchmarks/bench_coverage.py (the full study, figures in docs/replay.md).

Family mode (`draw_family_case`): the nominal machine is itself drawn, 2–20 t log-uniform and scaled from the
reference (`tcal.toolkit.es_tune.scaled_machine`), the surface has κ* 0.12–0.60 and a curvature E as the ES family
(−1 … 0.9), the replay starts from a drawn setpoint κ0 0.1–0.8, and the true machine is perturbed from the nominal
one by its [uncertainty] as above. The nominal machine gets its own force calibration, made as a user would:
a load-cell run synthesised for it (`nominal_calibration`: the `tcal synth force-calibration --machine` run) and
fitted by `tcal calibrate-force`'s `run_calibrate_force`; the push is replayed with that machine file and that
calibration. A family case's true gain is bounded by what TC holding κ* on the true machine reaches (a machine
whose drive cannot reach Σ μ* F_z).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from tcal.toolkit.params import MachineParams
from tcal.toolkit.tire import MagicFormula

from .pipeline import UNCERTAIN_PARAMS

KAPPA_RANGE = (0.15, 0.6)
FAMILY_KAPPA_RANGE = (0.12, 0.60)  # the guide's surfaces
FAMILY_E_RANGE = (-1.0, 0.9)  # the ES family's (toolkit.es_tune.SURFACE_RANGES): peaky to flat
FAMILY_MASS_RANGE = (2000.0, 20000.0)  # kg, log-uniform
FAMILY_KAPPA0_RANGE = (0.1, 0.8)  # replay --setpoint0


@dataclass(frozen=True)
class CoverageCase:
    """One synthetic push: its seed, surface, relative parameter errors and the true machine; in family mode
    also the nominal machine (the machine file replay gets; None: the reference) and the start setpoint."""

    seed: int
    surface: MagicFormula
    deltas: dict[str, float]
    machine_true: MachineParams
    nominal: MachineParams | None = None
    setpoint0: float = 0.4


def surface_with_peak(kappa_peak: float, C: float, mu_peak: float, E: float = 0.0) -> MagicFormula:
    """Eq. 10 with the given κ*, shape C and peak μ* = D (κ* scales as 1/B)."""
    unit = MagicFormula(B=1.0, C=C, D=mu_peak, E=E)
    return MagicFormula(B=unit.kappa_peak / kappa_peak, C=C, D=mu_peak, E=E)


def draw_case(seed: int, nominal: MachineParams | None = None,
              kappa_range: tuple[float, float] = KAPPA_RANGE) -> CoverageCase:
    """A seeded case: surface and true machine (see the module docstring)."""
    nominal = nominal or MachineParams()
    rng = np.random.default_rng(10_000 + seed)
    surf = surface_with_peak(float(rng.uniform(*kappa_range)), float(rng.uniform(1.4, 1.8)),
                             float(rng.uniform(0.35, 0.8)))
    return _perturbed(seed, surf, nominal, rng)


def draw_family_case(seed: int, mass: float | None = None) -> CoverageCase:
    """A seeded family case (module docstring): nominal machine 2–20 t (or of `mass` kg), surface with κ*
    0.12–0.60, μ* 0.35–0.8, C 1.4–1.8, E −1 … 0.9, start setpoint 0.1–0.8, true machine perturbed from the
    nominal one by its [uncertainty]."""
    from tcal.toolkit.es_tune import scaled_machine

    rng = np.random.default_rng(20_000 + seed)
    m = float(np.exp(rng.uniform(*np.log(FAMILY_MASS_RANGE))))
    nominal = scaled_machine(MachineParams(), m if mass is None else float(mass), rng)
    surf = surface_with_peak(float(rng.uniform(*FAMILY_KAPPA_RANGE)), float(rng.uniform(1.4, 1.8)),
                             float(rng.uniform(0.35, 0.8)), float(rng.uniform(*FAMILY_E_RANGE)))
    kappa0 = float(rng.uniform(*FAMILY_KAPPA0_RANGE))
    case = _perturbed(seed, surf, nominal, rng)
    return replace(case, nominal=nominal, setpoint0=kappa0)


def _perturbed(seed: int, surf: MagicFormula, nominal: MachineParams, rng: np.random.Generator) -> CoverageCase:
    """The case whose true machine is `nominal` with each [uncertainty] parameter off by δ ~ N(0, σ), |δ| ≤ 2σ."""
    deltas: dict[str, float] = {}
    values: dict[str, float] = {}
    for key, target in UNCERTAIN_PARAMS.items():
        sigma = float(getattr(nominal.uncertainty, key))
        deltas[key] = float(np.clip(rng.normal(0.0, sigma), -2 * sigma, 2 * sigma)) if sigma > 0 else 0.0
        if target is not None:
            values[target] = nominal.get(target) * (1.0 + deltas[key])
    return CoverageCase(seed, surf, deltas, nominal.with_values(values))


def case_log(case: CoverageCase, folder: str | os.PathLike[str]) -> tuple[Path, dict[str, float]]:
    """Simulate the case's push on its true machine, write it as a BLF log; the log's path and the truth."""
    from tcal.toolkit.io.writer import write_log
    from tcal.toolkit.scenarios import Scenario
    from tcal.toolkit.simulate import SimConfig
    from tcal.toolkit.synth.runs import (
        LOG_START_EPOCH,
        SAMPLE_RATE_HZ,
        PushOptions,
        add_sensor_noise,
        simulate_push,
    )

    scenario = Scenario(f"coverage-{case.seed}", (case.surface,) * 4)
    cfg = SimConfig(record_dt=1.0 / SAMPLE_RATE_HZ)
    # a family case's truth is also bounded by what TC holding κ* on the true machine reaches: a full pedal
    # "lifted" to 1 is the same push, and simulate_push's truth then is min(Σ μ* F_z, ΣF_x with TC at κ*)
    options = PushOptions(throttle_end=1.0) if case.nominal is not None else None
    table, truth, _, _ = simulate_push(case.machine_true, scenario, cfg, seed=case.seed, options=options)
    if options is not None:
        table = table.drop(columns=["accelerator_pedal"])  # a constant full pedal: the log as without the option
    table = add_sensor_noise(table, case.seed + 1)
    table["drive_torque"] = table["drive_torque"] / (1.0 + case.deltas["drive_torque_scale"])
    path = Path(folder) / f"coverage_{case.seed}.blf"
    write_log(table, path, seed=case.seed + 1, start_time=LOG_START_EPOCH)
    out = {"kappa_peak": case.surface.kappa_peak, "traction_gain": truth["traction_gain_true"],
           "traction_gain_peak_friction": truth["force_at_peak_friction_N"] / truth["baseline_force_true_N"] - 1.0}
    return path, out


CAL_DURATION_S = 60.0  # `tcal synth force-calibration`'s default length


def nominal_calibration(nominal: MachineParams, folder: str | os.PathLike[str], seed: int) -> tuple[Path, Path]:
    """(machine file, CAL.json) for `nominal`: its TOML, the load-cell run of `tcal synth force-calibration
    --machine` (`synth_log`: forces, payloads and noise scaled to the machine) and the fit of `tcal
    calibrate-force` (`run_calibrate_force`) on that log."""
    from tcal.estimators.force import run_calibrate_force
    from tcal.toolkit.params import machine_to_toml
    from tcal.toolkit.synth.runs import synth_log

    folder = Path(folder)
    toml = folder / f"machine_{seed}.toml"
    toml.write_text(machine_to_toml(nominal), encoding="utf-8")
    log = folder / f"calibration_{seed}.blf"
    synth_log("force-calibration", log, seed=seed, duration=CAL_DURATION_S, machine=nominal)
    cal = folder / f"cal_{seed}.json"
    run_calibrate_force(log, cal, machine=str(toml))
    return toml, cal


def run_case(case: CoverageCase, folder: str | os.PathLike[str], nominal: MachineParams | None = None,
             **replay_options: Any) -> dict[str, Any]:
    """Replay one case with the nominal machine (a family case: with its own file and force calibration, from
    its start setpoint); truth, estimates, intervals and whether they cover."""
    from .pipeline import replay_log

    log, truth = case_log(case, folder)
    extra: dict[str, Any] = {}
    if case.nominal is not None:
        nominal = case.nominal
        _, cal = nominal_calibration(nominal, folder, 50_000 + case.seed)
        replay_options = {"cal": str(cal), "setpoint0": case.setpoint0, **replay_options}
        extra = {"mass": nominal.chassis.mass, "kappa0": case.setpoint0, "E": case.surface.E,
                 "mu_true": case.surface.mu_peak}
    r = replay_log(log, machine=nominal or MachineParams(), **replay_options)
    k_lo, k_hi = r.surface.ci95["kappa_peak"]
    g_lo, g_hi = r.traction_gain_ci95
    if case.nominal is not None:
        extra.update({"kappa_hat_final": r.kappa_setpoint_final, "es_settled": r.es_settled,
                      "gain_true_peak_friction": truth["traction_gain_peak_friction"],
                      "warning_texts": list(r.warnings),
                      "kappa_1sigma": r.uncertainty_budget.get("kappa_peak_1sigma"),
                      "gain_1sigma": r.uncertainty_budget.get("traction_gain_1sigma")})
    return {"seed": case.seed, **extra, **{f"delta_{k}": v for k, v in case.deltas.items()},
            "kappa_true": truth["kappa_peak"], "kappa": r.surface.nominal.kappa_peak, "kappa_lo": k_lo,
            "kappa_hi": k_hi, "kappa_covered": bool(k_lo <= truth["kappa_peak"] <= k_hi),
            "gain_true": truth["traction_gain"], "gain": r.traction_gain, "gain_lo": g_lo, "gain_hi": g_hi,
            "gain_covered": bool(g_lo <= truth["traction_gain"] <= g_hi),
            "kappa_fit_only": r.uncertainty_budget.get("kappa_peak_ci95_fit_only"),
            "gain_fit_only": r.uncertainty_budget.get("traction_gain_ci95_fit_only"),
            "largest": r.uncertainty_budget.get("largest"), "warnings": len(r.warnings)}


def summarise(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Coverage fractions and mean widths (the numbers docs/replay.md quotes)."""
    def frac(key: str) -> float:
        return float(np.mean([r[key] for r in rows]))

    def covered_fit_only(r: dict[str, Any], est: str, truth: str) -> bool:
        lo, hi = r[est] if r[est] is not None else (np.nan, np.nan)
        return bool(lo <= r[truth] <= hi)

    return {"n": len(rows), "kappa_coverage": frac("kappa_covered"), "gain_coverage": frac("gain_covered"),
            "kappa_mean_width": float(np.mean([r["kappa_hi"] - r["kappa_lo"] for r in rows])),
            "gain_mean_width": float(np.mean([r["gain_hi"] - r["gain_lo"] for r in rows])),
            "kappa_coverage_fit_only": float(np.mean([covered_fit_only(r, "kappa_fit_only", "kappa_true")
                                                      for r in rows])),
            "gain_coverage_fit_only": float(np.mean([covered_fit_only(r, "gain_fit_only", "gain_true")
                                                     for r in rows])),
            "kappa_mean_error": float(np.mean([r["kappa"] - r["kappa_true"] for r in rows])),
            "gain_mean_error": float(np.mean([r["gain"] - r["gain_true"] for r in rows]))}


MASS_BANDS = ((2000.0, 4000.0), (4000.0, 10000.0), (10000.0, 20000.0))  # kg, the family study's rows


def summarise_by_band(rows: list[dict[str, Any]], bands: tuple[tuple[float, float], ...] = MASS_BANDS
                      ) -> list[dict[str, Any]]:
    """`summarise` over the family rows of each nominal-mass band [lo, hi) (the last band includes hi)."""
    out = []
    for i, (lo, hi) in enumerate(bands):
        last = i == len(bands) - 1
        sel = [r for r in rows if lo <= r["mass"] < hi or (last and r["mass"] == hi)]
        if sel:
            out.append({"mass_kg": [lo, hi], **summarise(sel),
                        "gain_mean_abs_error": float(np.mean([abs(r["gain"] - r["gain_true"]) for r in sel])),
                        "kappa_mean_abs_error": float(np.mean([abs(r["kappa"] - r["kappa_true"]) for r in sel]))})
    return out
