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


__all__ = ["Case", "Score", "TuneResult", "best_fixed", "choose", "evaluate", "family_cases",
           "run_cases", "scaled_machine", "surface_family", "surface_from_peak", "tune_es"]
