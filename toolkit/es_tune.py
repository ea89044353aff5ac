"""Extremum-seeking tuning by batched simulation (`tcal tune-es`), and the seeded machine/surface family that the
ES is held to (issue 11).

A *case* is one pile push: a machine, a surface, a start setpoint κ0 and the feedback the ES sees. A candidate
controller is scored over all cases in one batched `simulate` call against the best fixed setpoint of the same
(machine, surface) (a sweep, also batched): the share of cases reaching ≥ 97 % of that force, the worst ratio,
and the settling time of κ̂. See docs/model.md ("Extremum seeking", "Tuning").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from .control import Controller, PIDParams
from .controller_file import ControllerConfig
from .errors import TcalError
from .implement_params import scaled_implement
from .params import G, MachineParams
from .simulate import SimConfig, SimInputs, SimResult, simulate, surfaces_array
from .tire import MagicFormula, kappa_peak

PUSH_S = 10.0  # s simulated per case: approach ≈ 0.95 s, then the push
PILE_X = 0.95  # m from the start to the pile at V0
V0 = 1.0  # m/s approach speed
FORCE_SHARE = 0.97  # a case passes when its final ΣF_x reaches this share of the best fixed setpoint's
FIXED_SETPOINTS = np.round(np.arange(0.04, 0.81, 0.03), 4)  # sweep for the best fixed setpoint
SURFACE_RANGES = {"kappa_peak": (0.12, 0.60), "mu_peak": (0.30, 0.90), "E": (-1.0, 0.9), "C": (1.35, 1.80)}
KAPPA0_RANGE = (0.10, 0.80)
MASS_RANGE = (2000.0, 20000.0)


# ---------------------------------------------------------------------------------------------------------
# The family
# ---------------------------------------------------------------------------------------------------------
def scaled_machine(base: MachineParams, mass: float, rng: np.random.Generator) -> MachineParams:
    """A machine of `mass` kg scaled from `base` with seeded spread (geometric similarity, s = (m/m₀)^⅓).

    Lengths (CG, radius, relaxation length, pile force height) ∝ s; wheel inertia ∝ s⁵; stall tractive force
    0.8–1.15 m g through a diff ratio ×0.8–1.25; converter free speed so that the unloaded speed is 0.9–1.6 m/s;
    brake capacity 0.9–1.6 × the wheel's stall torque at the base maximum pressure; shaft stiffness and damping
    ∝ I_w/R² (the twist mode keeps the base frequency and damping rate, so dt = 1 ms stays stable); pile
    stiffness and damping ∝ s²; rolling resistance 0.015–0.035; brake lag 30–70 ms. The implement and what it
    carries scale without spread (no draws, so the family's machines are those of before): the linkage by
    `implement_params.scaled_implement` (lengths ∝ s, boom/bucket masses ∝ s³, cylinder bores ∝ s^1.5: the
    working pressures stay the base's), the boom pivot's lever ∝ s, the rated load ∝ m. None of them enters a
    family push (no implement load on the axles there), only the synthetic implement channels (`tcal synth`).
    """
    s = (mass / base.chassis.mass) ** (1.0 / 3.0)
    c, w, d, dr, b, p = base.chassis, base.wheel, base.driveline, base.drive, base.brake, base.pile
    r = w.dynamic_radius * s * rng.uniform(0.9, 1.1)
    R = d.diff_ratio * rng.uniform(0.8, 1.25)
    tstall = rng.uniform(0.8, 1.15) * mass * G * r / R
    vfree = rng.uniform(0.9, 1.6)
    iw = w.inertia * s ** 5 * rng.uniform(0.8, 1.25)
    kb = rng.uniform(0.9, 1.6) * tstall * R / 4.0 / b.max_pressure
    shaft = iw / w.inertia * (d.diff_ratio / R) ** 2
    return replace(
        base,
        chassis=replace(c, mass=mass, cg_to_front=c.cg_to_front * s, cg_to_rear=c.cg_to_rear * s,
                        cg_height=c.cg_height * s, rolling_resistance=rng.uniform(0.015, 0.035),
                        boom_pivot_x=c.boom_pivot_x * s, rated_load=c.rated_load * (mass / c.mass)),
        wheel=replace(w, dynamic_radius=r, inertia=iw,
                      relaxation_length=w.relaxation_length * s * rng.uniform(0.8, 1.25)),
        driveline=replace(d, diff_ratio=R, shaft_stiffness=d.shaft_stiffness * shaft * rng.uniform(0.7, 1.4),
                          shaft_damping=d.shaft_damping * shaft),
        drive=replace(dr, stall_torque=tstall, free_speed=vfree * R / r),
        brake=replace(b, torque_per_pressure=kb, time_constant=rng.uniform(0.03, 0.07)),
        pile=replace(p, stiffness=p.stiffness * s ** 2, damping=p.damping * s ** 2, force_height=p.force_height * s),
        implement=scaled_implement(base.implement, s),
        name=f"{base.name}-scaled-{mass:.0f}kg")


#: what `family_departures` compares, per key: (name, how it is computed, unit, format)
FAMILY_PROPERTIES: dict[str, tuple[str, str, str, str]] = {
    "mass": ("operating mass", "[chassis] mass", " kg", ".0f"),
    "unloaded_speed": ("unloaded speed", "free_speed · r_d / R", " m/s", ".2f"),
    "stall_force": ("stall tractive force per weight", "R T_stall / (r_d m g)", "", ".2f"),
    "brake_capacity": ("brake capacity", "4 k_b p_max / (R T_stall)", "", ".2f"),
    "pile_indentation": ("pile indentation", "m g / k_p", " m", ".2f"),
    "pile_damping": ("pile damping ratio", "c_p / (2 √(k_p m))", "", ".3f"),
    "brake_lag": ("brake time constant", "[brake] time_constant", " s", ".3f"),
    "wheel_inertia": ("wheel inertia ratio", "I_w / (m r_d² / 4)", "", ".3f"),
    "relaxation": ("relaxation length ratio", "B / r_d", "", ".2f"),
    "rolling_resistance": ("rolling resistance", "[chassis] rolling_resistance", "", ".3f"),
}


def family_properties(m: MachineParams) -> dict[str, float]:
    """The machine's values of `FAMILY_PROPERTIES` (SI, dimensionless where the unit is empty)."""
    c, w, d, dr, b, p = m.chassis, m.wheel, m.driveline, m.drive, m.brake, m.pile
    return {"mass": c.mass, "unloaded_speed": dr.free_speed * w.dynamic_radius / d.diff_ratio,
            "stall_force": dr.stall_torque * d.diff_ratio / (w.dynamic_radius * c.mass * G),
            "brake_capacity": 4.0 * b.torque_per_pressure * b.max_pressure / (dr.stall_torque * d.diff_ratio),
            "pile_indentation": c.mass * G / p.stiffness,
            "pile_damping": p.damping / (2.0 * math.sqrt(p.stiffness * c.mass)),
            "brake_lag": b.time_constant, "wheel_inertia": w.inertia / (c.mass * w.dynamic_radius ** 2 / 4.0),
            "relaxation": w.relaxation_length / w.dynamic_radius, "rolling_resistance": c.rolling_resistance}


def family_ranges(base: MachineParams | None = None) -> dict[str, tuple[float, float]]:
    """The ranges of `family_properties` over the machines the ES defaults were tuned on: `scaled_machine`'s
    draws from `base` (the reference) over MASS_RANGE, and `base` itself (its brake capacity, 0.89, is below the
    draws' 0.9). From scaled_machine's own spreads, s = (m/m_base)^⅓: unloaded speed 0.9–1.6 m/s, stall force
    0.8–1.15, brake capacity 0.9–1.6, brake lag 30–70 ms, rolling resistance 0.015–0.035 as drawn; pile
    indentation ∝ s and damping ratio ∝ s^−½ (k_p, c_p ∝ s², m ∝ s³); I_w/(m r_d²) × 0.8–1.25 over r_d's
    0.9–1.1 squared, B/r_d × 0.8–1.25 over 0.9–1.1. The family does not vary the CG's position ratios, the brake
    valve's maximum or the implement's shape, so those are not ranges and are not compared."""
    ref = family_properties(base or MachineParams())
    s_lo, s_hi = ((mass / (base or MachineParams()).chassis.mass) ** (1.0 / 3.0) for mass in MASS_RANGE)
    drawn = {"mass": MASS_RANGE, "unloaded_speed": (0.9, 1.6), "stall_force": (0.8, 1.15),
             "brake_capacity": (0.9, 1.6), "brake_lag": (0.03, 0.07), "rolling_resistance": (0.015, 0.035),
             "pile_indentation": (ref["pile_indentation"] * s_lo, ref["pile_indentation"] * s_hi),
             "pile_damping": (ref["pile_damping"] / math.sqrt(s_hi), ref["pile_damping"] / math.sqrt(s_lo)),
             "wheel_inertia": (ref["wheel_inertia"] * 0.8 / 1.1 ** 2, ref["wheel_inertia"] * 1.25 / 0.9 ** 2),
             "relaxation": (ref["relaxation"] * 0.8 / 1.1, ref["relaxation"] * 1.25 / 0.9)}
    return {k: (min(lo, ref[k]), max(hi, ref[k])) for k, (lo, hi) in drawn.items()}


def family_departures(m: MachineParams, rtol: float = 1e-9) -> list[tuple[str, float, float, float]]:
    """Where `m` lies outside the family the ES defaults were tuned on (`family_ranges`): (key, value, low, high)
    per property outside its range (by more than `rtol`, for the rounding of a machine file), in
    FAMILY_PROPERTIES order; [] for the reference and every `scaled_machine` draw."""
    ranges = family_ranges()
    out = []
    for k, v in family_properties(m).items():
        lo, hi = ranges[k]
        if not lo * (1.0 - rtol) <= v <= hi * (1.0 + rtol):
            out.append((k, v, lo, hi))
    return out


def es_defaults_notice(m: MachineParams, machine_file: str | None = None, *, tuning: bool = False) -> str | None:
    """One line saying where `m` lies outside the family the ES defaults were tuned on, and what to do (None when
    it lies inside): for `simulate` and `replay` without a controller file, and `tune-es` (`tuning`: the
    controller it writes is the remedy)."""
    out = family_departures(m)
    if not out:
        return None

    def span(k: str, lo: float, hi: float) -> str:
        name, how, unit, fmt = FAMILY_PROPERTIES[k]
        return f"{name} ({how}) {lo:{fmt}}–{hi:{fmt}}{unit}"

    def value(k: str, v: float) -> str:
        name, _, unit, fmt = FAMILY_PROPERTIES[k]
        return f"{name} is {v:{fmt}}{unit}"

    ranges = ", ".join(span(k, lo, hi) for k, _, lo, hi in out)
    mine = ", ".join(value(k, v) for k, v, _, _ in out)
    f = machine_file or "M.toml"
    todo = ("compare the defaults' figures with the tuned controller's, write it with -o ctl.toml and pass "
            "--controller ctl.toml to simulate and replay" if tuning else
            f"run tcal tune-es --machine {f} -o ctl.toml and pass --controller ctl.toml")
    return (f"the ES defaults were tuned on machines (2–20 t, es_tune.scaled_machine and the reference) with "
            f"{ranges}; this machine's {mine}: {todo}")


def surface_from_peak(kappa_star: float, mu_star: float, E: float, C: float) -> MagicFormula:
    """The Magic Formula with peak slip κ*, peak friction μ*, curvature E and shape C (B from κ*)."""
    return MagicFormula(B=float(kappa_peak(1.0, C, E)) / kappa_star, C=C, D=mu_star, E=E)


def surface_family(n: int, rng: np.random.Generator) -> list[MagicFormula]:
    """`n` surfaces: κ* 0.12–0.60, μ* 0.3–0.9, E −1…0.9 (peaky to flat), C 1.35–1.8, uniform."""
    lo, hi = zip(*SURFACE_RANGES.values(), strict=True)
    draws = rng.uniform(lo, hi, size=(n, 4))
    return [surface_from_peak(*map(float, row)) for row in draws]


@dataclass(frozen=True)
class Case:
    """One pile push of the family: machine, surface (all four wheels), start setpoint κ0, feedback seed."""

    machine: MachineParams
    surface: MagicFormula
    kappa0: float
    feedback_seed: int = 1


def family_cases(n: int, seed: int = 0, base: MachineParams | None = None) -> list[Case]:
    """`n` seeded cases over machines 2–20 t (log-uniform mass, scaled from `base`), surfaces and κ0 0.1–0.8."""
    rng = np.random.default_rng(seed)
    base = base or MachineParams()
    out = []
    for i in range(n):
        mass = float(np.exp(rng.uniform(math.log(MASS_RANGE[0]), math.log(MASS_RANGE[1]))))
        m = scaled_machine(base, mass, rng)
        sf = surface_family(1, rng)[0]
        out.append(Case(m, sf, float(rng.uniform(*KAPPA0_RANGE)), feedback_seed=i + 1))
    return out


# ---------------------------------------------------------------------------------------------------------
# Batched evaluation
# ---------------------------------------------------------------------------------------------------------
def run_cases(machines: Sequence[MachineParams], surfaces: Sequence[MagicFormula], controllers: Sequence[Controller],
         duration: float = PUSH_S, config: SimConfig | None = None) -> SimResult:
    inputs = SimInputs(surfaces=np.stack([surfaces_array(s) for s in surfaces]), v0=V0, pile_x=PILE_X)
    return simulate(list(machines), list(controllers), inputs, duration, config)


def final_force(r: SimResult, duration: float = PUSH_S) -> np.ndarray:
    """Mean ΣF_x over the last second (N), per scenario."""
    return r.window_mean(r.total_fx(), duration - 1.0, duration)


def best_fixed(pairs: Sequence[tuple[MachineParams, MagicFormula]], pid: PIDParams | None = None,
               setpoints: np.ndarray = FIXED_SETPOINTS) -> tuple[np.ndarray, np.ndarray]:
    """Best final ΣF_x over fixed setpoints and the setpoint giving it, per (machine, surface), in one batch."""
    pid = pid or PIDParams()
    ms, ss, cs = [], [], []
    for m, sf in pairs:
        for k in setpoints:
            ms.append(m)
            ss.append(sf)
            cs.append(Controller(True, float(k), pid))
    f = final_force(run_cases(ms, ss, cs)).reshape(len(pairs), len(setpoints))
    return f.max(axis=1), setpoints[f.argmax(axis=1)]


def settle_times(r: SimResult, tol_abs: float = 0.02, tol_rel: float = 0.1) -> np.ndarray:
    """Settling time of κ̂ per scenario (s after pile contact): from when on it stays within
    max(tol_abs, tol_rel·κ̂_final) of its final value; NaN without contact."""
    from .scenarios import convergence_time

    kh = r["kappa_hat_fl"]
    fp = r["f_pile"]
    out = np.full(kh.shape[0], np.nan)
    for i in range(kh.shape[0]):
        hit = np.nonzero(fp[i] > 0)[0]
        if not len(hit):
            continue
        t0 = r.time[hit[0]]
        tol = max(tol_abs, tol_rel * kh[i, -1])
        tc = convergence_time(r.time, kh[i], kh[i, -1], t0, tol=tol)
        out[i] = r.time[-1] - t0 if tc is None else tc
    return out


@dataclass
class Score:
    """A controller over the cases: force share of the best fixed setpoint and κ̂ settling times per case."""

    ratio: np.ndarray
    settle_s: np.ndarray
    kappa_final: np.ndarray

    @property
    def pass_share(self) -> float:
        return float(np.mean(self.ratio >= FORCE_SHARE))

    @property
    def worst_ratio(self) -> float:
        return float(np.min(self.ratio))

    def to_dict(self) -> dict[str, object]:
        st = self.settle_s[np.isfinite(self.settle_s)]
        q = (lambda p: float(np.percentile(st, p))) if len(st) else (lambda p: None)
        return {"cases": int(len(self.ratio)), "pass_share": self.pass_share, "worst_force_of_best_fixed":
                self.worst_ratio, "median_force_of_best_fixed": float(np.median(self.ratio)),
                "settle_s": {"median": q(50), "p90": q(90), "max": q(100)}}


def evaluate(cases: Sequence[Case], controllers: Sequence[ControllerConfig], best: np.ndarray,
             feedbacks: Sequence[str] = ("ideal",), progress: Callable[[float], None] | None = None) -> list[Score]:
    """Score each controller on every case × feedback, all in one batched simulation per controller."""
    out = []
    for cfg in controllers:
        ms, ss, cs = [], [], []
        for fb in feedbacks:
            for c in cases:
                ms.append(c.machine)
                ss.append(c.surface)
                feed = replace(cfg.feedback, source=fb, seed=c.feedback_seed)
                cs.append(Controller(True, c.kappa0, cfg.pid, cfg.es, feed))
        r = run_cases(ms, ss, cs)
        ratio = final_force(r) / np.tile(best, len(feedbacks))
        # kappa_final a copy: a view of the record would keep every candidate's whole simulation alive
        out.append(Score(ratio=ratio, settle_s=settle_times(r), kappa_final=r["kappa_hat_fl"][:, -1].copy()))
        if progress:
            progress(1)
    return out


# ---------------------------------------------------------------------------------------------------------
# Tuning
# ---------------------------------------------------------------------------------------------------------
TUNED_ES = ("relative_amplitude", "frequency", "hpf", "step_gain", "average_tau", "hold_after_contact",
            "significance")
ES_RANGES = {"relative_amplitude": (0.05, 0.12), "frequency": (0.4, 0.9), "hpf": (2.5, 6.0),
             "step_gain": (1.2, 3.0), "average_tau": (0.25, 0.7), "hold_after_contact": (0.1, 0.3),
             "significance": (0.0, 1.5)}
PID_SCALE = (0.6, 1.6)  # common factor on kp and ki


def candidates(base: ControllerConfig, n: int, rng: np.random.Generator) -> list[ControllerConfig]:
    """`base` first, then n − 1 seeded draws: ES parameters uniform in ES_RANGES (step and memory in the log),
    PID kp and ki scaled together by PID_SCALE (log-uniform)."""
    out = [base]
    for _ in range(max(0, n - 1)):
        es_kw = {}
        for k, (lo, hi) in ES_RANGES.items():
            es_kw[k] = float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) if lo > 0 else float(rng.uniform(lo, hi))
        f = float(np.exp(rng.uniform(*np.log(PID_SCALE))))
        pid = replace(base.pid, kp=base.pid.kp * f, ki=base.pid.ki * f)
        out.append(replace(base, es=replace(base.es, **es_kw), pid=pid))
    return out


@dataclass
class TuneResult:
    """What `tcal tune-es` prints: the chosen controller, its score and the defaults' on the same cases."""

    machine: str
    chosen: ControllerConfig
    chosen_index: int
    default_score: Score
    chosen_score: Score
    n_candidates: int
    n_cases: int
    feedbacks: tuple[str, ...]
    scores: list[Score] = field(default_factory=list)

    def to_dict(self) -> dict[str, object]:
        es = self.chosen.es
        return {
            "machine": self.machine, "cases": self.n_cases, "feedbacks": list(self.feedbacks),
            "candidates": self.n_candidates, "chosen_index": self.chosen_index,
            "chosen": {"es": {k: getattr(es, k) for k in TUNED_ES},
                       "pid": {"kp": self.chosen.pid.kp, "ki": self.chosen.pid.ki}},
            "default": self.default_score.to_dict(), "tuned": self.chosen_score.to_dict(),
            "force_share_threshold": FORCE_SHARE,
        }


def _key(s: Score) -> tuple[float, float]:
    st = np.nan_to_num(s.settle_s, nan=PUSH_S)
    return (float(np.median(st)), float(np.percentile(st, 90)))


def choose(scores: Sequence[Score]) -> int:
    """Index of the chosen candidate: among those whose pass share and worst ratio are at least the
    defaults' (index 0), the lowest median (then 90th-percentile) settling time; ties keep the defaults."""
    d = scores[0]
    ok = [i for i, s in enumerate(scores) if s.pass_share >= d.pass_share and s.worst_ratio >= d.worst_ratio - 0.005]
    best = 0
    for i in ok:
        if _key(scores[i]) < _key(scores[best]):
            best = i
    return best


def tune_es(machine: MachineParams, *, surfaces: Sequence[MagicFormula] | None = None, n_surfaces: int = 16,
            kappa0s: Sequence[float] = (0.15, 0.4, 0.7), feedbacks: Sequence[str] = ("ideal", "estimated"),
            n_candidates: int = 12, seed: int = 0, base: ControllerConfig | None = None,
            progress: Callable[[float], None] | None = None) -> TuneResult:
    """Choose ES parameters and PID gains for `machine` by batched simulation (see the module docstring)."""
    if n_candidates < 1 or n_surfaces < 1:
        raise TcalError("tune-es needs at least one candidate and one surface")
    rng = np.random.default_rng(seed)
    surfs = list(surfaces) if surfaces is not None else surface_family(n_surfaces, rng)
    base = base or ControllerConfig()
    cases = [Case(machine, sf, float(k0), feedback_seed=i + 1)
             for i, (sf, k0) in enumerate((sf, k0) for sf in surfs for k0 in kappa0s)]
    best, _ = best_fixed([(machine, sf) for sf in surfs], base.pid)
    if progress:
        progress(1)
    best_cases = np.repeat(best, len(kappa0s))
    cands = candidates(base, n_candidates, rng)
    scores = evaluate(cases, cands, best_cases, tuple(feedbacks), progress)
    i = choose(scores)
    return TuneResult(machine=machine.name, chosen=cands[i], chosen_index=i, default_score=scores[0],
                      chosen_score=scores[i], n_candidates=len(cands), n_cases=len(cases) * len(feedbacks),
                      feedbacks=tuple(feedbacks), scores=scores)


def describe_controller(cfg: ControllerConfig) -> str:
    """One line with the tuned values."""
    es = cfg.es
    return (f"dither {es.relative_amplitude:.3f}·κ at {es.frequency:.2f} Hz, HPF {es.hpf:.2f} rad/s, step "
            f"{es.step_gain:.2f}/s, memory {es.average_tau:.2f} s, hold {es.hold_after_contact:.2f} s, "
            f"significance {es.significance:.2f}; PID kp {cfg.pid.kp:.3g} Pa, ki {cfg.pid.ki:.3g} Pa/s")


__all__ = ["Case", "Score", "TuneResult", "best_fixed", "choose", "es_defaults_notice", "evaluate", "family_cases",
           "family_departures", "family_properties", "family_ranges",
           "run_cases", "scaled_machine", "surface_family", "surface_from_peak", "tune_es"]
