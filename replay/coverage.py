"""Do replay's 95 % intervals cover the truth? Synthetic pushes on perturbed machines, replayed with the nominal file.

Each case draws a surface (κ* uniform in 0.15–0.6, C in 1.4–1.8, μ* in 0.35–0.8) and a *true* machine whose
uncertain parameters (the machine file's [uncertainty]: dynamic radius, relaxation length, mass, wheel inertia,
brake gain, drive-torque scale) are the nominal ones times (1 + δ), δ ~ N(0, σ) clipped to ±2σ. The push is
simulated on the true machine, written through the DBC like `tcal synth` (sensor noise, quantisation, message
rates; the drive-torque signal is the true torque / (1 + δ_torque)), and replayed with the *nominal* machine.
A case is covered when the truth lies inside the replay's interval. Used by tests/replay/test_coverage.py
(a seeded subset) and benchmarks/bench_coverage.py (the full study, figures in docs/replay.md).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tcal.toolkit.params import MachineParams
from tcal.toolkit.tire import MagicFormula

from .pipeline import UNCERTAIN_PARAMS

KAPPA_RANGE = (0.15, 0.6)


@dataclass(frozen=True)
class CoverageCase:
    """One synthetic push: its seed, surface, relative parameter errors and the true machine."""

    seed: int
    surface: MagicFormula
    deltas: dict[str, float]
    machine_true: MachineParams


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
    from tcal.toolkit.synth.runs import LOG_START_EPOCH, SAMPLE_RATE_HZ, add_sensor_noise, simulate_push

    scenario = Scenario(f"coverage-{case.seed}", (case.surface,) * 4)
    cfg = SimConfig(record_dt=1.0 / SAMPLE_RATE_HZ)
    table, truth, _, _ = simulate_push(case.machine_true, scenario, cfg, seed=case.seed)  # F_v on the axles
    table = add_sensor_noise(table, case.seed + 1)
    table["drive_torque"] = table["drive_torque"] / (1.0 + case.deltas["drive_torque_scale"])
    path = Path(folder) / f"coverage_{case.seed}.blf"
    write_log(table, path, seed=case.seed + 1, start_time=LOG_START_EPOCH)
    return path, {"kappa_peak": case.surface.kappa_peak, "traction_gain": truth["traction_gain_true"]}


def run_case(case: CoverageCase, folder: str | os.PathLike[str], nominal: MachineParams | None = None,
             **replay_options: Any) -> dict[str, Any]:
    """Replay one case with the nominal machine; truth, estimates, intervals and whether they cover."""
    from .pipeline import replay_log

    log, truth = case_log(case, folder)
    r = replay_log(log, machine=nominal or MachineParams(), **replay_options)
    k_lo, k_hi = r.surface.ci95["kappa_peak"]
    g_lo, g_hi = r.traction_gain_ci95
    return {"seed": case.seed, **{f"delta_{k}": v for k, v in case.deltas.items()},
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
