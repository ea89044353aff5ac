"""Built-in scenarios on the reference machine (paper section 7) and the batch runner behind `tcal simulate`."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .control import Controller, ESParams, FeedbackParams, PIDParams
from .errors import TcalError
from .params import MachineParams
from .simulate import SimConfig, SimInputs, SimResult, simulate, surfaces_array
from .tire import HIGH_MU, LOW_MU, MagicFormula


@dataclass(frozen=True)
class Scenario:
    """A pile push: surfaces per wheel (fl, fr, rl, rr), approach speed, pile position and duration."""

    name: str
    surfaces: tuple[MagicFormula, MagicFormula, MagicFormula, MagicFormula]
    v0: float = 1.0  # m/s approach speed
    pile_x: float = 0.95  # m travelled before the bucket meets the pile (contact just before t = 1 s)
    duration: float = 10.0  # s
    description: str = ""


def _uniform(surface: MagicFormula) -> tuple[MagicFormula, MagicFormula, MagicFormula, MagicFormula]:
    return (surface, surface, surface, surface)


SCENARIOS: dict[str, Scenario] = {
    "paper-high-mu": Scenario("paper-high-mu", _uniform(HIGH_MU),
                              description="uniform high-μ surface, κ* = 0.50 (paper fig. 4, 10–12)"),
    "paper-low-mu": Scenario("paper-low-mu", _uniform(LOW_MU),
                             description="uniform low-μ surface, κ* = 0.36 (paper fig. 4, 13)"),
    "split-mu": Scenario("split-mu", (LOW_MU, HIGH_MU, LOW_MU, HIGH_MU),
                         description="left wheels on low μ, right wheels on high μ"),
}


def get_scenario(name: str) -> Scenario:
    """Look up a built-in scenario by name (TcalError listing the names otherwise)."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise TcalError(f"unknown scenario {name!r} (known: {', '.join(SCENARIOS)})") from None


def run_scenarios(machine: MachineParams, scenario: Scenario, controllers: list[Controller],
                  config: SimConfig | None = None, duration: float | None = None) -> SimResult:
    """Run one scenario under several controllers in one batch call."""
    inputs = SimInputs(surfaces=surfaces_array(list(scenario.surfaces)), v0=scenario.v0, pile_x=scenario.pile_x)
    return simulate(machine, controllers, inputs, duration or scenario.duration, config)


MAX_DURATION_S = 600.0  # s: three 1 ms runs plus the setpoint sweep stay well under 1 GB


def check_duration(duration: float, minimum: float, why: str = "", maximum: float = MAX_DURATION_S) -> float:
    """TcalError unless --duration is a finite number of seconds in (minimum, maximum]."""
    import math

    if not math.isfinite(duration):
        raise TcalError(f"--duration must be a finite number of seconds, got {duration}")
    if duration <= minimum:
        raise TcalError(f"--duration must exceed {minimum:g} s{why}, got {duration:g}")
    if duration > maximum:
        raise TcalError(f"--duration {duration:g} s is more than the {maximum:g} s a run may last (memory grows "
                        "with the simulated time at the 1 ms step)")
    return float(duration)


def with_duration(scenario: Scenario, duration: float | None) -> Scenario:
    """The scenario with another duration (None keeps it)."""
    if duration is None:
        return scenario
    return replace(scenario, duration=check_duration(duration, 1.5, " (pile contact is near t = 1 s)"))


DEFAULT_PID = PIDParams()
DEFAULT_ES = ESParams()


@dataclass
class ScenarioSummary:
    """Contract §5 fields of `tcal simulate`, plus the runs behind them."""

    scenario: str
    force_no_tc_N: float
    force_fixed_N: float
    force_es_N: float
    gain_es: float
    kappa_opt: float
    kappa_final: float
    t_converge_s: float | None
    t_contact_s: float | None
    es_mode: str
    setpoint: float
    result: SimResult  # batch rows: 0 no TC, 1 fixed setpoint, 2 ES
    sweep_setpoints: np.ndarray
    sweep_forces: np.ndarray
    feedback: str = "ideal"
    feedback_model: dict[str, float] | None = None  # the pressure-based force's errors (non-ideal feedback)

    @property
    def force_opt_N(self) -> float:
        """ΣF_x at κ_opt: the best final force of the fixed-setpoint sweep (N)."""
        return float(np.max(self.sweep_forces))

    def to_dict(self) -> dict[str, object]:
        """The JSON object (contract §5 keys first)."""
        return {
            "scenario": self.scenario, "force_no_tc_N": self.force_no_tc_N, "force_fixed_N": self.force_fixed_N,
            "force_es_N": self.force_es_N, "gain_es": self.gain_es, "kappa_opt": self.kappa_opt,
            "kappa_final": self.kappa_final, "t_converge_s": self.t_converge_s, "force_opt_N": self.force_opt_N,
            "force_es_of_opt": self.force_es_N / self.force_opt_N, "feedback": self.feedback,
            "feedback_model": self.feedback_model,
            "t_contact_s": self.t_contact_s, "es_mode": self.es_mode, "setpoint": self.setpoint,
            "gain_fixed": self.force_fixed_N / self.force_no_tc_N - 1.0,
            "integrator": self.result.integrator, "dt_s": self.result.dt,
            "force_window_s": 1.0,
        }

    def plot(self, path: str) -> None:
        """Speeds, ΣF_x and the setpoint of the three runs (paper figs. 10–12) to a PNG, written atomically."""
        plot_summary(self, path)


def convergence_time(time: np.ndarray, estimate: np.ndarray, target: float, t0: float,
                     tol: float = 0.03) -> float | None:
    """Time after `t0` from which `estimate` stays within `tol` of `target` (None if it never settles)."""
    ok = np.abs(estimate - target) <= tol
    after = time >= t0
    bad = np.where(~ok & after)[0]
    if not len(bad):
        first = np.argmax(after)
        return float(max(time[first] - t0, 0.0)) if after.any() else None
    if bad[-1] + 1 >= len(time):
        return None
    return float(time[bad[-1] + 1] - t0)


def sweep_setpoints(machine: MachineParams, scenario: Scenario, pid: PIDParams, config: SimConfig,
                    setpoints: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Final ΣF_x (mean over the last second) for each fixed setpoint, in one batch call."""
    ks = np.round(np.linspace(0.10, 0.90, 161), 6) if setpoints is None else np.asarray(setpoints, dtype=float)
    r = run_scenarios(machine, scenario, [Controller(True, float(k), pid) for k in ks], config)
    return ks, r.window_mean(r.total_fx(), scenario.duration - 1.0, scenario.duration)


def summarize_scenario(machine: MachineParams, scenario: Scenario, *, setpoint: float = 0.4,
                       es: ESParams = DEFAULT_ES, pid: PIDParams = DEFAULT_PID,
                       feedback: FeedbackParams | None = None,
                       config: SimConfig | None = None) -> ScenarioSummary:
    """Run no TC, the fixed setpoint and ES on `scenario`; find κ_opt by a batch sweep of fixed setpoints.

    `feedback`: what the ES sees as J (default ideal ΣF_x; `FeedbackParams(source="estimated")` for a force
    estimate with lag, bias and noise)."""
    config = config or SimConfig()
    feedback = feedback or FeedbackParams()
    if not 0.0 < setpoint < 1.5:
        raise TcalError(f"--setpoint must be in (0, 1.5), got {setpoint}")
    # ES "off": the third run is the PID at the fixed setpoint (traction control stays on; only κ̂ does not move)
    ctls = [Controller(False, setpoint, pid), Controller(True, setpoint, pid),
            Controller(True, setpoint, pid, es, feedback)]
    r = run_scenarios(machine, scenario, ctls, config)
    t1 = scenario.duration
    f = r.window_mean(r.total_fx(), t1 - 1.0, t1)
    ks, fs = sweep_setpoints(machine, scenario, pid, config)
    k_opt = float(ks[int(np.argmax(fs))])
    contact = np.nonzero(r["f_pile"][0] > 0)[0]
    t_contact = float(r.time[contact[0]]) if len(contact) else None
    k_hat = r["kappa_hat_fl"][2]
    t_conv = convergence_time(r.time, k_hat, k_opt, t_contact) if (t_contact is not None and es.mode != "off") else None
    return ScenarioSummary(
        scenario=scenario.name, force_no_tc_N=float(f[0]), force_fixed_N=float(f[1]), force_es_N=float(f[2]),
        gain_es=float(f[2] / f[0] - 1.0), kappa_opt=k_opt, kappa_final=float(k_hat[-1]),
        t_converge_s=t_conv, t_contact_s=t_contact, es_mode=es.mode, setpoint=setpoint, result=r,
        sweep_setpoints=ks, sweep_forces=fs, feedback=feedback.source,
        feedback_model=None if feedback.source == "ideal" else feedback_model(feedback),
    )


def feedback_model(fb: FeedbackParams) -> dict[str, float]:
    """The pressure-based force's error model as `simulate --json` reports it (relative to m g, s)."""
    return {"noise": fb.noise, "lag_s": fb.lag, "bias": fb.bias, "bias_tau_s": fb.bias_tau,
            "held_weight": fb.held_weight_value}


def summary_frame(summary: ScenarioSummary):
    """The three runs as one wide pandas DataFrame (time + `<run>_<channel>` columns, SI units)."""
    import pandas as pd

    from .simulate import REC_NAMES

    r = summary.result
    cols: dict[str, np.ndarray] = {"time": r.time}
    for s, run in enumerate(("no_tc", "fixed", "es")):
        for name in REC_NAMES:
            cols[f"{run}_{name}"] = r[name][s]
        cols[f"{run}_fx_total"] = r.total_fx()[s]
    return pd.DataFrame(cols)


def plot_summary(summary: ScenarioSummary, path: str) -> None:
    """Speeds, ΣF_x and the setpoint of the three runs (paper figs. 10–12) to a PNG, written atomically."""
    from .atomic import save_figure, subplots

    r = summary.result
    fig, axes = subplots(3, 1, figsize=(9, 9), sharex=True)
    labels = ("no TC", f"fixed κ_ref = {summary.setpoint:g}", f"{summary.es_mode} ES")
    for s, lab in enumerate(labels):
        axes[0].plot(r.time, r["v"][s], label=f"v ({lab})")
        axes[1].plot(r.time, r.total_fx()[s] / 1e3, label=lab)
    axes[0].set_ylabel("vehicle speed (m/s)")
    axes[1].set_ylabel("ΣF_x (kN)")
    axes[2].plot(r.time, r["kappa_hat_fl"][2], label="κ̂ (ES estimate)")
    axes[2].plot(r.time, r["kappa_ref_fl"][2], lw=0.6, label="κ_ref (with dither)")
    axes[2].plot(r.time, r.wheels("kappa")[2].mean(axis=1), lw=0.8, label="mean wheel slip κ")
    axes[2].axhline(summary.kappa_opt, color="k", ls="--", lw=0.8, label=f"κ_opt = {summary.kappa_opt:.3f}")
    axes[2].set_ylim(0, 1.0)
    axes[2].set_ylabel("slip")
    axes[2].set_xlabel("time (s)")
    fig.suptitle(f"{summary.scenario}: gain {summary.gain_es:+.1%} (ES) vs no TC")
    save_figure(fig, path, grid_and_legend=True)
