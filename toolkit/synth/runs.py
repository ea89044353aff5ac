"""Sample machine logs from the model (`tcal synth`): a simulated run written through the reference DBC.

The vehicle channels come from the same simulator as `tcal simulate` (no traction control, as a field log before
TC is fitted), the implement channels from the implement model's inverse statics (`.implement`: cylinder
friction, sensor lag and noise), and everything is quantised by the DBC and sent at the DBC's message rates
(tcal.toolkit.io.writer).
Deterministic for a given name, seed and duration.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from ..control import NO_TC
from ..errors import TcalError
from ..params import MachineParams
from ..scenarios import check_duration, get_scenario, with_duration
from ..simulate import SimConfig, SimInputs, simulate, surfaces_array
from ..tire import HIGH_MU, MagicFormula
from ..vehicle import WHEELS
from .implement import CylinderFriction, calibration_trajectory, push_trajectory, smoothstep, synthesize_implement

LOG_START_EPOCH = 1_767_225_600.0  # 2026-01-01T00:00:00Z, fixed so the logs are reproducible
SAMPLE_RATE_HZ = 200.0  # simulator output rate fed to the DBC scheduler (faster than any message)

# Sensor noise (1σ, SI) of the vehicle channels; the implement's are in .implement.SensorNoise.
VEHICLE_NOISE: dict[str, float] = {
    "drive_torque": 2.0, "engine_speed": 0.5, "vehicle_speed": 0.003, "accel_x": 0.02,
    "wheel_speed_fl": 0.004, "wheel_speed_fr": 0.004, "wheel_speed_rl": 0.004, "wheel_speed_rr": 0.004,
    "brake_pressure_fl": 2e3, "brake_pressure_fr": 2e3, "brake_pressure_rl": 2e3, "brake_pressure_rr": 2e3,
    "foot_brake_pressure": 2e3, "push_force_ref": 50.0,
}

SYNTH_RUNS = {
    "push-high-mu": ("paper-high-mu", "pile push without traction control on the high-μ surface"),
    "push-low-mu": ("paper-low-mu", "pile push without traction control on the low-μ surface"),
    "force-calibration": (None, "load-cell calibration run: repeated pushes at several payloads and postures"),
    "drive-cycle": (None, "accelerations and foot-brake stops without a pile (the paper's fig. 9 validation run)"),
    "loading-cycle": (None, "three pile pushes on three surfaces (κ* 0.50, 0.36, 0.26), backing off between them"),
}


@dataclass(frozen=True)
class RunScale:
    """How a synthetic run's absolute inputs scale from the reference machine (`MachineParams()`) to `machine`.

    load: m / m_ref, the weight ratio: pile and load-cell forces, payloads, the implement's ground reaction and
    load noise (a push's force is friction-limited, ∝ μ m g); torque: the transfer-case torque giving the same
    tractive force per weight R T_E / (r_d m g); foot: the foot-valve pressure giving the same braking force per
    weight 4 k_b p / (r_d m g), i.e. the same deceleration in g. Each is exactly 1 for the reference machine.
    """

    load: float = 1.0
    torque: float = 1.0
    foot: float = 1.0

    @classmethod
    def of(cls, machine: MachineParams) -> RunScale:
        ref = MachineParams()
        c, w, d, b = machine.chassis, machine.wheel, machine.driveline, machine.brake
        rc, rw, rd, rb = ref.chassis, ref.wheel, ref.driveline, ref.brake
        # written as (machine's product) / (reference's same product): x / x is exactly 1.0 for the reference
        return cls(load=c.mass / rc.mass,
                   torque=(c.mass * w.dynamic_radius / d.diff_ratio) / (rc.mass * rw.dynamic_radius / rd.diff_ratio),
                   foot=(c.mass * w.dynamic_radius / b.torque_per_pressure)
                   / (rc.mass * rw.dynamic_radius / rb.torque_per_pressure))


def drive_cycle_inputs(duration: float, dt: float, scale: RunScale = RunScale(),
                       max_pressure: float = math.inf, max_torque: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """Transfer-case torque T_E (N·m) and foot-valve pressure (Pa) per step of a validation drive cycle.

    Repeating 10 s pattern: idle, accelerate (80–140 N·m × scale.torque: 0.09–0.15 of the weight as tractive
    force, eq. 2 summed over the wheels; at most `max_torque`, the converter's stall torque: it cannot deliver
    more), coast, foot-brake stop (2–4 MPa × scale.foot, at most `max_pressure`:
    0.14–0.29 g), smoothed so the torque has no steps faster than 0.2 s. `RunScale()`: the reference machine's.
    """
    t = np.arange(int(round(duration / dt))) * dt
    phase = t % 10.0
    cycle = (t // 10.0).astype(int)
    level = np.minimum(np.array([110.0, 80.0, 140.0])[cycle % 3] * scale.torque, max_torque)
    press = np.minimum(np.array([3.0e6, 2.0e6, 4.0e6])[cycle % 3] * scale.foot, max_pressure)
    torque = np.where((phase >= 1.0) & (phase < 5.0), level, 0.0)
    foot = np.where((phase >= 6.0) & (phase < 8.5), press, 0.0)
    kernel = np.ones(int(0.2 / dt)) / int(0.2 / dt)
    return np.convolve(torque, kernel, mode="same"), np.convolve(foot, kernel, mode="same")


def drive_cycle_signals(machine: MachineParams, *, seed: int, duration: float | None = None):
    """Truth table of a drive cycle on the high-μ surface (no pile, no TC): logged torque and foot brake, scaled
    to the machine (`RunScale`: the reference's accelerations and decelerations in g)."""
    import pandas as pd

    duration = 30.0 if duration is None else check_duration(duration, 0.0)
    if duration < 5.0:
        raise TcalError(f"a drive cycle needs at least 5 s, got --duration {duration}")
    cfg = SimConfig(record_dt=1.0 / SAMPLE_RATE_HZ)
    torque, foot = drive_cycle_inputs(duration + 0.1, cfg.dt, RunScale.of(machine), machine.brake.max_pressure,
                                      machine.drive.stall_torque)
    r = simulate(machine, NO_TC, SimInputs(surfaces=surfaces_array(HIGH_MU), torque=torque, foot=foot), duration, cfg)
    t = np.concatenate([[0.0], r.time])

    grid = np.arange(len(torque)) * cfg.dt  # the inputs as applied, on their own step times
    cols: dict[str, np.ndarray] = {"time": t, "drive_torque": np.interp(t, grid, torque)}
    cols["engine_speed"] = _engine_speed(cols["drive_torque"], machine.drive.stall_torque)
    cols["vehicle_speed"] = _col(r["v"][0])
    cols["accel_x"] = _col(r["a_x"][0])
    for i, w in enumerate(WHEELS):
        cols[f"wheel_speed_{w}"] = _col(r.wheels("omega")[0, :, i])
        cols[f"brake_pressure_{w}"] = np.interp(t, grid, foot)  # no TC: the caliper sees the foot valve
    cols["foot_brake_pressure"] = np.interp(t, grid, foot)
    return pd.DataFrame(cols), {"max_speed_m_s": float(r["v"][0].max())}, [HIGH_MU] * 4, duration


@dataclass
class SynthResult:
    """What was written and the truth behind it (SI)."""

    name: str
    path: str
    frames: int
    duration_s: float
    surfaces: list[MagicFormula] | None = None
    truth: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)  # what is unusual about the run's truth (drive-limited)

    def to_dict(self) -> dict[str, object]:
        """JSON summary."""
        d: dict[str, object] = {"name": self.name, "path": self.path, "frames": self.frames,
                                "duration_s": self.duration_s}
        if self.surfaces:
            d["surface"] = self.surfaces[0].to_dict()
        d.update({k: v for k, v in self.truth.items() if not isinstance(v, tuple)})
        return d


def _col(values: np.ndarray, initial: float = 0.0) -> np.ndarray:
    """A recorded series with its initial value in front (the record starts one step after t = 0)."""
    return np.concatenate([[initial], values])


def _engine_speed(t_e: np.ndarray, stall_torque: float) -> np.ndarray:
    """A plausible engine speed (rad/s): high idle 230 rad/s pulled down 15 % at converter stall (cosmetic)."""
    return 230.0 * (1.0 - 0.15 * np.clip(t_e / stall_torque, 0.0, 1.0))


ENGINE_HIGH_IDLE = 230.0  # rad/s (2200 rpm): governed engine speed at full pedal
ENGINE_LOW_IDLE = 85.0  # rad/s (810 rpm): at zero pedal


_UNDEFINED_TIP = ("undefined: the cutting edge is not ahead of the front axle at the push posture (check [chassis] "
                  "boom_pivot_x and the [implement] lengths)")


def _tipping_text(tipping: float) -> str:
    """A static tipping load (`params.tipping_load`, kg) for a message: never "inf kg"."""
    return f"{tipping:.0f} kg" if math.isfinite(tipping) else _UNDEFINED_TIP


@dataclass(frozen=True)
class PushOptions:
    """What makes a synthetic push differ from the plain one (`tcal synth` options).

    throttle_end: the accelerator pedal falls linearly from 1 to this over the last `throttle_lift_s` of the
    push (None: full pedal throughout); payload_kg: material already in the bucket when the push starts (on top
    of what the fill adds), carried on the axles; radar: False writes the log without the GroundSpeed message
    (the accelerometer then goes out in ACCS).
    """

    throttle_end: float | None = None
    throttle_lift_s: float = 3.0
    payload_kg: float = 0.0
    radar: bool = True

    def __post_init__(self) -> None:
        if self.throttle_end is not None and not 0.0 <= self.throttle_end <= 1.0:
            raise TcalError(f"--throttle-lift must be a pedal fraction in [0, 1], got {self.throttle_end}")
        if not (math.isfinite(self.throttle_lift_s) and self.throttle_lift_s > 0):
            raise TcalError(f"the throttle lift must last a finite time > 0 s, got {self.throttle_lift_s}")
        if not (math.isfinite(self.payload_kg) and self.payload_kg >= 0):
            raise TcalError(f"--payload must be a finite mass >= 0 kg, got {self.payload_kg}")

    def check_for(self, machine: MachineParams, duration: float) -> None:
        """TcalError unless the options fit this machine and a push of `duration` s: the payload below the
        machine's static tipping load at the push posture (`params.tipping_load`: beyond it the rear axle lifts,
        the machine stands on its bucket, and the quasi-static push model would write a "truth" for a state the
        machine cannot be in) and at most its own mass; the throttle lift no longer than the push."""
        from ..params import tipping_load

        mass = machine.chassis.mass
        tipping = tipping_load(machine)
        if self.payload_kg >= tipping:
            ch = machine.chassis
            more = (f"; it is also more than the machine's own mass ({mass:g} kg)" if self.payload_kg > mass else "")
            raise TcalError(f"--payload {self.payload_kg:g} kg is at or above the machine's static tipping load "
                            f"{tipping:.0f} kg at the push posture (mass {mass:g} kg × cg_to_front "
                            f"{ch.cg_to_front:g} m / the cutting edge's {mass * ch.cg_to_front / tipping:.3g} m "
                            "ahead of the front axle, the front axle's moment balance): the machine would stand on "
                            f"its bucket, which the push model cannot simulate{more}")
        if self.payload_kg > mass:
            why = ("a loader tips forward long before that (its static tipping load is below its mass)"
                   if math.isfinite(tipping) else
                   f"a loader tips forward long before that (this machine's static tipping load is {_UNDEFINED_TIP})")
            raise TcalError(f"--payload {self.payload_kg:g} kg is more than the machine's own mass ({mass:g} kg): "
                            + why)
        if self.throttle_end is not None and self.throttle_lift_s > duration:
            raise TcalError(f"--throttle-lift-s {self.throttle_lift_s:g} s is longer than the {duration:g} s push "
                            "(--duration)")

    def warnings_for(self, machine: MachineParams) -> list[str]:
        """What is legal but unusual for this machine: a payload above its `[chassis] rated_load` (the load it is
        rated to carry, ISO 14397-1: half the static tipping load)."""
        from ..params import tipping_load

        rated = machine.chassis.rated_load
        if self.payload_kg > rated > 0.0:
            return [f"--payload {self.payload_kg:g} kg is above the machine's [chassis] rated_load {rated:g} kg "
                    f"({self.payload_kg / rated:.2f} ×; its static tipping load at the push posture is "
                    f"{_tipping_text(tipping_load(machine))}): the log is of an overloaded machine"]
        return []


# sample_logs/ beyond the plain runs: file stem → (run, options); `tcal synth RUN --… -o sample_logs/STEM.blf`
SAMPLE_VARIANTS: dict[str, tuple[str, PushOptions]] = {
    "push_throttle_lift": ("push-high-mu", PushOptions(throttle_end=0.8)),  # pedal 100 → 80 % over the last 3 s
    "push_heavy_payload": ("push-high-mu", PushOptions(payload_kg=600.0)),  # 50 % of the 1200 kg rated load
    "push_no_radar": ("push-low-mu", PushOptions(radar=False)),
}


def governed_engine_speed(pedal: np.ndarray) -> np.ndarray:
    """Engine speed (rad/s) of an isochronous all-speed governor: set by the pedal between low and high idle.

    With the converter's capacity factor constant over a push's low speed ratios the pump's load does not pull
    the engine down further (docs/replay.md), so the engine speed is the operator's throttle.
    """
    return ENGINE_LOW_IDLE + np.clip(pedal, 0.0, 1.0) * (ENGINE_HIGH_IDLE - ENGINE_LOW_IDLE)


def pedal_series(t: np.ndarray, duration: float, opts: PushOptions) -> np.ndarray:
    """Accelerator pedal (fraction) over time: 1, then a linear lift to `throttle_end` at the end."""
    if opts.throttle_end is None:
        return np.ones_like(t)
    t0 = duration - opts.throttle_lift_s
    return 1.0 - (1.0 - opts.throttle_end) * np.clip((t - t0) / opts.throttle_lift_s, 0.0, 1.0)


def _simulate_push(machine: MachineParams, scenario, cfg: SimConfig, pedal=None, fz_extra=None, tc_setpoint=None):
    """The scenario without TC (or TC at a fixed `tc_setpoint`), with the pedal's engine speed and F_v loads."""
    from ..control import Controller

    n = int(round(scenario.duration / cfg.dt)) + 1
    steps = np.arange(n) * cfg.dt
    ratio = None if pedal is None else governed_engine_speed(pedal(steps)) / ENGINE_HIGH_IDLE
    inputs = SimInputs(surfaces=surfaces_array(list(scenario.surfaces)), v0=scenario.v0, pile_x=scenario.pile_x,
                       engine_ratio=ratio, fz_extra=None if fz_extra is None else fz_extra(steps))
    ctl = NO_TC if tc_setpoint is None else Controller(tc_on=True, setpoint=tc_setpoint)
    return simulate(machine, ctl, inputs, scenario.duration, cfg)


def push_signals(scenario_name: str, machine: MachineParams, *, seed: int, duration: float | None = None,
                 options: PushOptions | None = None):
    """Truth table (pandas, `time` + canonical SI channels) of a simulated push without TC, and its facts."""
    scenario = with_duration(get_scenario(scenario_name), duration)
    return simulate_push(machine, scenario, SimConfig(record_dt=1.0 / SAMPLE_RATE_HZ), seed=seed, options=options)


def simulate_push(machine: MachineParams, scenario, cfg: SimConfig, *, seed: int, options: PushOptions | None = None):
    """`scenario` simulated without TC with the implement's vertical force F_v on the axles
    (`vehicle.implement_axle_loads`, the same F_v the cylinder pressures are synthesised from) and the pedal's
    engine speed; then `push_table`.

    Pass 1 finds pile contact, which the implement's trajectory (and so F_v) starts from; pass 2 carries F_v.
    """
    from ..implement import edge_ahead_of_axle
    from ..params import G
    from ..vehicle import implement_axle_loads

    opts = options or PushOptions()
    opts.check_for(machine, scenario.duration)
    pedal = None if opts.throttle_end is None else (lambda tt: pedal_series(tt, scenario.duration, opts))
    r = _simulate_push(machine, scenario, cfg, pedal)
    t = np.concatenate([[0.0], r.time])
    f_pile = np.concatenate([[0.0], r["f_pile"][0]])
    t_contact = _contact(t, f_pile)
    traj = push_trajectory(t, rng=np.random.default_rng(seed), contact_s=t_contact, peak_force=float(f_pile.max()),
                           load_scale=RunScale.of(machine).load)
    f_v = traj["vertical_load"] + opts.payload_kg * G
    ch = machine.chassis
    lever = edge_ahead_of_axle(machine.implement, traj["boom_angle"], traj["bucket_angle"], ch.boom_pivot_x)
    dfz_f, dfz_r = implement_axle_loads(f_v, lever, ch.cg_to_front, ch.cg_to_rear)

    def fz_extra(steps: np.ndarray) -> np.ndarray:  # the record grid's loads at the step times (zero-order)
        k = np.clip(np.searchsorted(t, steps, side="right") - 1, 0, len(t) - 1)
        return np.stack([dfz_f[k], dfz_r[k]], axis=1)

    r = _simulate_push(machine, scenario, cfg, pedal, fz_extra)
    _check_rear_axle(machine, r, t_contact, opts)
    table, truth, surfaces, dur = push_table(machine, scenario, r, cfg, seed=seed, options=opts, t_contact=t_contact)
    stall = stall_tractive_force(machine)
    # the friction optimum near (or beyond) what the converter can push with: TC (brakes only, no drive torque)
    # may not reach Σ μ* F_z; with the pedal lifted, neither. The truth is then TC holding κ* under the same drive
    near_stall = truth["force_at_peak_friction_N"] >= DRIVE_LIMITED_SHARE * stall
    if opts.throttle_end is not None or near_stall:
        tc = _simulate_push(machine, scenario, cfg, pedal, fz_extra, tc_setpoint=truth["kappa_peak_true"])
        last = tc.time >= tc.time[-1] - 1.0
        truth["force_tc_at_kappa_peak_N"] = float(tc.total_fx()[0][last].mean())
        truth["traction_gain_true"] = float(min(truth["force_at_peak_friction_N"], truth["force_tc_at_kappa_peak_N"])
                                            / truth["baseline_force_true_N"] - 1.0)
    base, best = truth["baseline_force_true_N"], truth["force_at_peak_friction_N"]
    if near_stall and base >= DRIVE_LIMITED_SHARE * stall:  # drive-limited: the baseline is at the stall force
        truth["stall_tractive_force_N"] = stall
        truth["warnings"] = [
            f"the push is drive-limited: its baseline force {base:.0f} N is {base / stall:.0%} and the friction "
            f"optimum Σ μ* F_z {best:.0f} N {best / stall:.0%} of the drive's stall tractive force {stall:.0f} N "
            "([drive] stall_torque × [driveline] diff_ratio / [wheel] dynamic_radius); TC (brakes only) adds at "
            f"most what holding κ* reaches under that drive ({truth['force_tc_at_kappa_peak_N']:.0f} N), so "
            f"traction_gain_true is {truth['traction_gain_true']:+.1%}"
            + (f", not Σ μ* F_z / baseline − 1 ({best / base - 1.0:+.1%})"
               if abs(truth["traction_gain_true"] - (best / base - 1.0)) >= 0.0005 else "")]
    return table, truth, surfaces, dur


#: a push whose friction optimum Σ μ* F_z reaches this share of the drive's stall tractive force may be
#: drive-limited (its truth is then bounded by TC holding κ* under the drive); with its baseline there, it is
DRIVE_LIMITED_SHARE = 0.9


def stall_tractive_force(machine: MachineParams) -> float:
    """The drive's stall tractive force (N), R T_stall / r_d: the most the converter can push with (eq. 2 summed
    over the wheels at zero wheel acceleration and no brake)."""
    return machine.drive.stall_torque * machine.driveline.diff_ratio / machine.wheel.dynamic_radius


def _check_rear_axle(machine: MachineParams, r, t_contact: float, opts: PushOptions) -> None:
    """TcalError if the simulated push (`r`, carrying the implement's F_v) lifts the rear axle: a rear wheel
    load of 0 (the kernel's lifted state) anywhere in the run. The static tipping load (`PushOptions.check_for`)
    counts the payload only; during the push the pile's vertical reaction at the cutting edge adds to it, so
    payloads from ≈ 85 % of it already stand the machine on its bucket, for which no "truth" can be written."""
    from ..params import tipping_load

    rear = r.wheels("fz")[0][:, 2:].min(axis=1)  # WHEELS: fl, fr, rl, rr
    lifted = rear <= 0.0
    if not lifted.any():
        return
    pushing = r.time >= t_contact
    if lifted[pushing].any():
        where = f"{lifted[pushing].mean():.1%} of the push after pile contact"
    else:
        where = f"{lifted.mean():.1%} of the run, before pile contact"
    static = _tipping_text(tipping_load(machine))
    if opts.payload_kg > 0.0:
        what, fix = f"--payload {opts.payload_kg:g} kg", "use a smaller payload"
    else:
        what, fix = "the implement's own load (no --payload)", "the [chassis] is too light for its [implement]"
    raise TcalError(f"{what} lifts the rear axle in the simulated push: rear wheels off the ground in {where} "
                    f"(the pile's vertical edge reaction adds to the bucket load; the static tipping load, {static}, "
                    f"counts the payload only): the machine would stand on its bucket; {fix}")


def _contact(t: np.ndarray, f_pile: np.ndarray) -> float:
    contact = np.nonzero(f_pile > 0)[0]
    return float(t[contact[0]]) if len(contact) else float(t[-1])


def push_table(machine: MachineParams, scenario, r, cfg: SimConfig, *, seed: int, options: PushOptions | None = None,
               t_contact: float | None = None):
    """Truth table, facts, surfaces and duration of a simulated push `r` (SimResult, one row) of `scenario`.

    The implement channels carry F_v = the trajectory's vertical load + the options' payload; `r` should have
    carried the same F_v on its axles (`simulate_push`), or the log's loads and its dynamics disagree.
    """
    import pandas as pd

    from ..params import G

    opts = options or PushOptions()
    t = np.concatenate([[0.0], r.time])
    first = {name: r[name][0] for name in ("t_e", "v", "a_x", "f_pile")}

    v0 = scenario.v0
    cols: dict[str, np.ndarray] = {"time": t}
    # T_E recorded at the end of step k was applied during step k: stamp it at the step's start.
    cols["drive_torque"] = np.interp(t, r.time - cfg.dt, first["t_e"])
    pedal_t = pedal_series(t, scenario.duration, opts)
    cols["engine_speed"] = governed_engine_speed(pedal_t)
    cols["vehicle_speed"] = _col(first["v"], v0)
    cols["accel_x"] = _col(first["a_x"], 0.0)
    for i, w in enumerate(WHEELS):
        cols[f"wheel_speed_{w}"] = _col(r.wheels("omega")[0, :, i], v0 / machine.wheel.dynamic_radius)
        cols[f"brake_pressure_{w}"] = _col(r.wheels("p_brake")[0, :, i], 0.0)
        cols[f"tc_valve_command_{w}"] = _col(r.wheels("p_cmd")[0, :, i], 0.0)
    cols["foot_brake_pressure"] = np.zeros_like(t)
    if opts.throttle_end is not None:
        cols["accelerator_pedal"] = pedal_t
    f_pile = _col(first["f_pile"], 0.0)
    t_contact = _contact(t, f_pile) if t_contact is None else t_contact
    rng = np.random.default_rng(seed)
    scale = RunScale.of(machine)
    traj = push_trajectory(t, rng=rng, contact_s=t_contact, peak_force=float(f_pile.max()), load_scale=scale.load)
    f_v = traj["vertical_load"] + opts.payload_kg * G
    impl = synthesize_implement(t, f_pile, f_v, traj["boom_angle"], traj["bucket_angle"],
                                rng=rng, params=machine.implement, friction=CylinderFriction().scaled(scale.load))
    cols.update(impl)
    if not opts.radar:
        del cols["vehicle_speed"]
    fx = r.total_fx()[0]
    last = r.time >= r.time[-1] - 1.0
    truth = {
        "push_force_series_N": (t, f_pile),  # the simulated pile force (not in the log: no load cell on a push)
        "vehicle_speed_series_m_s": (t, _col(first["v"], v0)),  # the true ground speed (also without a radar)
        "t_contact_s": t_contact,
        "baseline_force_true_N": float(fx[last].mean()),
        "push_force_true_peak_N": float(f_pile.max()),
        "vertical_load_end_N": float(np.mean(f_v[t >= t[-1] - 1.0])),
    }
    surfaces = list(scenario.surfaces)
    fz = r.wheels("fz")[0][last].mean(axis=0)
    best = sum(s.mu_peak * fz[i] for i, s in enumerate(surfaces))
    truth["force_at_peak_friction_N"] = float(best)
    truth["traction_gain_true"] = float(best / truth["baseline_force_true_N"] - 1.0)
    truth["kappa_peak_true"] = float(surfaces[0].kappa_peak)
    truth["mu_peak_true"] = float(surfaces[0].mu_peak)
    return pd.DataFrame(cols), truth, surfaces, scenario.duration


def calibration_signals(machine: MachineParams, *, seed: int, duration: float | None = None):
    """Truth table of a load-cell calibration run: machine at rest against a load cell, implement working; the
    forces and payloads those of the reference's run × the weight ratio (`RunScale.load`), so the run covers the
    forces of the machine's own pushes."""
    import pandas as pd

    duration = 60.0 if duration is None else check_duration(duration, 0.0)
    if duration < 10.0:
        raise TcalError(f"a calibration run needs at least 10 s, got --duration {duration}")
    t = np.arange(0.0, duration + 1e-9, 1.0 / SAMPLE_RATE_HZ)
    rng = np.random.default_rng(seed)
    scale = RunScale.of(machine)
    traj = calibration_trajectory(t, rng=rng, load_scale=scale.load)
    impl = synthesize_implement(t, traj["push_force"], traj["vertical_load"], traj["boom_angle"],
                                traj["bucket_angle"], rng=rng, params=machine.implement,
                                friction=CylinderFriction().scaled(scale.load))
    zeros = np.zeros_like(t)
    cols: dict[str, np.ndarray] = {"time": t, "push_force_ref": traj["push_force"],
                                   "drive_torque": zeros + 0.0, "vehicle_speed": zeros, "accel_x": zeros}
    for w in WHEELS:
        cols[f"wheel_speed_{w}"] = zeros
        cols[f"brake_pressure_{w}"] = zeros
    cols["foot_brake_pressure"] = zeros
    cols.update(impl)
    return pd.DataFrame(cols), {"push_force_true_peak_N": float(traj["push_force"].max())}, None, duration


def add_sensor_noise(table, seed: int, scale: RunScale | None = None):
    """Gaussian sensor noise (VEHICLE_NOISE, 1σ SI) added to the vehicle channels, seeded, in a fixed order.

    With `scale` (`RunScale.of(machine)`), the two signals whose range grows with the machine scale with it: the
    drive-torque signal's noise × scale.torque and the load cell's × scale.load (the same share of their range);
    speeds, accelerations and pressures are the same sensors on every machine. None: the reference's noise.
    """
    rng = np.random.default_rng(seed)
    scale = scale or RunScale()
    gain = {"drive_torque": scale.torque, "push_force_ref": scale.load}
    out = table.copy()
    for name, sigma in VEHICLE_NOISE.items():
        if name in out.columns:
            out[name] = out[name].to_numpy(float) + rng.normal(0.0, sigma * gain.get(name, 1.0), len(out))
    return out


def synth_table(name: str, *, seed: int = 0, duration: float | None = None, machine: MachineParams | None = None,
                options: PushOptions | None = None):
    """The table that `synth_log` encodes (time + canonical SI channels, sensor noise included), its truth
    (dict), the surfaces (or None) and the duration."""
    if name not in SYNTH_RUNS:
        raise TcalError(f"unknown synth run {name!r} (known: {', '.join(SYNTH_RUNS)})")
    machine = machine or MachineParams()
    scenario_name, _ = SYNTH_RUNS[name]
    if name == "drive-cycle":
        table, truth, surfaces, dur = drive_cycle_signals(machine, seed=seed, duration=duration)
    elif name == "loading-cycle":
        table, truth, surfaces, dur = loading_cycle_signals(machine, seed=seed, duration=duration)
    elif scenario_name is None:
        table, truth, surfaces, dur = calibration_signals(machine, seed=seed, duration=duration)
    else:
        table, truth, surfaces, dur = push_signals(scenario_name, machine, seed=seed, duration=duration,
                                                   options=options)
    if options is not None and options != PushOptions() and scenario_name is None:
        if options.throttle_end is not None or options.payload_kg:
            raise TcalError(f"--throttle-lift and --payload apply to pushes, not to {name}")
        if not options.radar and "vehicle_speed" in table:
            table = table.drop(columns=["vehicle_speed"])
    return add_sensor_noise(table, seed + 1, RunScale.of(machine)), truth, surfaces, dur


def synth_log(name: str, out_path: str | os.PathLike[str], *, seed: int = 0, duration: float | None = None,
              machine: MachineParams | None = None, options: PushOptions | None = None) -> SynthResult:
    """Simulate run `name` (see SYNTH_RUNS) and write it as a BLF or ASC log through the reference DBC."""
    from ..io.writer import write_log

    suffix = os.fspath(out_path).lower().rsplit(".", 1)[-1]
    if suffix not in ("blf", "asc"):
        raise TcalError("output must end in .blf or .asc", path=out_path)
    table, truth, surfaces, dur = synth_table(name, seed=seed, duration=duration, machine=machine, options=options)
    warnings = list(truth.pop("warnings", []))
    omit = () if options is None or options.radar else ("GroundSpeed",)
    frames = write_log(table, out_path, seed=seed + 1, start_time=LOG_START_EPOCH, omit_messages=omit)
    return SynthResult(name=name, path=os.fspath(out_path), frames=frames, duration_s=float(dur),
                       surfaces=surfaces, truth=truth, warnings=warnings)


# --- a loading cycle: several pushes, backing off between them -------------------------------------------

LOADING_CYCLE = (  # surfaces of the pushes, in order
    HIGH_MU,  # κ* 0.50
    MagicFormula(B=4.42, C=1.5546, D=0.35, E=0.0),  # the low-μ surface, κ* 0.36
    MagicFormula(B=6.2, C=1.5546, D=0.48, E=0.0),  # κ* 0.26
)
LOADING_CYCLE_OPTIONS = (  # how the operator drives each push: push 2 lifts the pedal 100 → 80 % over its last 3 s
    PushOptions(),
    PushOptions(throttle_end=0.8),
    PushOptions(),
)
CYCLE_PUSH_S = 8.0  # each push (approach from 0.95 m before the pile at 1 m/s, then pushing)
CYCLE_BACKOFF_S = 6.0  # between pushes: wheels stop, reverse 2 m, stop, creep up to the approach speed


def _backoff(machine: MachineParams, t: np.ndarray, end: dict[str, float], v_next: float,
             reverse: bool = True) -> dict[str, np.ndarray]:
    """Vehicle channels of a back-off between pushes (no pile): the operator leaves the pedal and brakes the
    spinning wheels to rest within 0.6 s, reverses 2 m (`reverse`; else stays), stops, then creeps forward to the
    next approach speed.

    Kinematic, but consistent with eqs. 1–2 summed over the wheels: the drive torque and the foot brake are
    what make R_diff T_E − I_w Σω̇ − ΣT_B = r_d (m a_x + F_roll), so no tractive force appears that the
    chassis does not show (replay would take it for a pile).
    """
    from ..params import G
    from ..vehicle import rolling_resistance

    ch, wh = machine.chassis, machine.wheel
    tau = t - t[0]
    T = t[-1] - t[0]
    v = np.zeros_like(t)
    rev = (tau > 0.8) & (tau < 3.8)
    if reverse:
        v[rev] = -1.33 * np.sin(np.pi * (tau[rev] - 0.8) / 3.0) ** 2  # 2 m back
    fwd = tau >= T - 1.5
    v[fwd] = v_next * smoothstep((tau[fwd] - (T - 1.5)) / 1.5)
    a = np.gradient(v, t)
    fade = 1.0 - smoothstep(tau / 0.6)
    omega = np.stack([end[f"wheel_speed_{w}"] * fade + v / wh.dynamic_radius * (1.0 - fade) for w in WHEELS], axis=1)
    need = wh.dynamic_radius * (ch.mass * a + rolling_resistance(ch.rolling_resistance, ch.mass, G, v, 0.01)) \
        + wh.inertia * np.gradient(omega, t, axis=0).sum(axis=1)  # net wheel torque the motion takes
    r_diff = machine.driveline.diff_ratio
    torque = fade * end["drive_torque"] + (1.0 - fade) * need / r_diff
    foot = np.maximum(r_diff * torque - need, 0.0) / (4.0 * machine.brake.torque_per_pressure)
    cols: dict[str, np.ndarray] = {"vehicle_speed": v, "accel_x": a, "drive_torque": torque,
                                   "engine_speed": _engine_speed(torque, machine.drive.stall_torque),
                                   "foot_brake_pressure": foot}
    for i, w in enumerate(WHEELS):
        cols[f"wheel_speed_{w}"] = omega[:, i]
        cols[f"brake_pressure_{w}"] = foot  # no TC: the calipers see the foot valve
        cols[f"tc_valve_command_{w}"] = np.zeros_like(t)
    return cols


@dataclass(frozen=True)
class CyclePush:
    """One push of a synthetic loading cycle (`cycle_signals`) and the back-off after it.

    push_s: the push run from its approach (the machine `pile_x` m before the pile at `v0` m/s) to its end;
    backoff_s: what follows it (ignored after the last push): brake to rest, reverse 2 m (`reverse`), stand, creep
    to the next approach — a longer back-off is idle time at standstill; `dump`: the fill stays in the bucket while
    reversing, the boom lifts to dump height and the bucket empties, as in a V- or Y-cycle (else the bucket is
    emptied as the back-off starts).
    """

    surface: MagicFormula
    push_s: float = CYCLE_PUSH_S
    options: PushOptions = PushOptions()
    v0: float = 1.0
    pile_x: float = 0.95
    backoff_s: float = CYCLE_BACKOFF_S
    reverse: bool = True
    dump: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.push_s) and self.push_s > 0):
            raise TcalError(f"a cycle push must last a finite time > 0 s, got {self.push_s}")
        if self.dump and self.backoff_s < 6.0:
            raise TcalError(f"a back-off that dumps the bucket needs at least 6 s, got {self.backoff_s}")
        if not self.backoff_s >= 1.6:
            raise TcalError(f"a back-off needs at least 1.6 s (braking to rest, creeping up), got {self.backoff_s}")


DUMP_BOOM_RISE = 0.9  # rad the boom lifts above its push posture to dump (a loader's dump height)
DUMP_BUCKET_TILT = -0.9  # rad the bucket tips out at dump height


def _backoff_implement(t: np.ndarray, end: dict[str, float], home: tuple[float, float], f_v_end: float,
                       dump: bool) -> dict[str, np.ndarray]:
    """True loads and angles over a back-off: back to the push posture `home` (boom, bucket) within 2 s with the
    bucket empty; or (`dump`) the fill `f_v_end` (N) carried while the boom lifts to dump height, emptied there,
    and the boom lowered back to `home` by the end."""
    tb = t - t[0]
    zero = np.zeros_like(t)
    if not dump:
        x = smoothstep(tb / 2.0)
        return {"push_force": zero, "vertical_load": zero,
                "boom_angle": end["boom_angle"] * (1 - x) + home[0] * x,
                "bucket_angle": end["bucket_angle"] * (1 - x) + home[1] * x}
    T = tb[-1]
    up = smoothstep((tb - 0.5) / 2.5)  # lift while reversing
    tip = smoothstep((tb - 3.2) / 0.8)  # dump
    down = smoothstep((tb - 4.2) / max(T - 5.8, 0.2))  # lower to the push posture before creeping in
    boom = end["boom_angle"] + (home[0] + DUMP_BOOM_RISE - end["boom_angle"]) * up - DUMP_BOOM_RISE * down
    boom = np.where(tb >= 4.2, home[0] + DUMP_BOOM_RISE * (1 - down), boom)
    bucket = end["bucket_angle"] + (DUMP_BUCKET_TILT - end["bucket_angle"]) * tip
    bucket = np.where(tb >= 4.2, DUMP_BUCKET_TILT + (home[1] - DUMP_BUCKET_TILT) * down, bucket)
    return {"push_force": zero, "vertical_load": f_v_end * (1.0 - tip), "boom_angle": boom, "bucket_angle": bucket}


def loading_cycle_signals(machine: MachineParams, *, seed: int, duration: float | None = None):
    """Truth table of a loading cycle (LOADING_CYCLE): each push simulated from its approach like
    `push-high-mu`, on its own surface and with its own pedal (LOADING_CYCLE_OPTIONS); backing off between pushes.

    The truth has `pushes`: per push its start and contact time in the log, surface, κ*, baseline force and
    true gain (Σ μ* F_z over the last second / baseline − 1, as for the single pushes).
    """
    if duration is not None:
        raise TcalError("loading-cycle has a fixed length (3 pushes); leave out --duration")
    return cycle_signals(machine, [CyclePush(s, options=o) for s, o in zip(LOADING_CYCLE, LOADING_CYCLE_OPTIONS,
                                                                          strict=True)], seed=seed)


def cycle_signals(machine: MachineParams, pushes: list[CyclePush], *, seed: int):
    """Truth table of a loading cycle of the given pushes (`CyclePush`: surface, length, pedal, approach,
    back-off), as `loading_cycle_signals`; the truth's `pushes` as there."""
    import pandas as pd

    from ..params import G
    from ..scenarios import Scenario

    if not pushes:
        raise TcalError("a loading cycle needs at least one push")
    cfg = SimConfig(record_dt=1.0 / SAMPLE_RATE_HZ)
    parts = []
    truths = []
    cycle_warnings: list[str] = []
    offset = 0.0
    rng = np.random.default_rng(seed)
    for k, cp in enumerate(pushes):
        sc = Scenario(f"cycle-{k + 1}", (cp.surface,) * 4, v0=cp.v0, pile_x=cp.pile_x, duration=cp.push_s)
        table, truth, _, _ = simulate_push(machine, sc, cfg, seed=seed + 10 * k, options=cp.options)
        table["time"] = table["time"] + offset
        parts.append(table)
        truths.append({"index": k + 1, "t_start_s": offset, "t_contact_s": offset + truth["t_contact_s"],
                       "t_end_s": offset + cp.push_s, "kappa_peak_true": cp.surface.kappa_peak,
                       "mu_peak_true": cp.surface.mu_peak, "baseline_force_true_N": truth["baseline_force_true_N"],
                       "traction_gain_true": truth["traction_gain_true"], "throttle_end": cp.options.throttle_end})
        cycle_warnings += [f"push {k + 1}: {w}" for w in truth.get("warnings", [])]
        offset += cp.push_s
        if k < len(pushes) - 1:
            tb = offset + np.arange(1, int(round(cp.backoff_s * SAMPLE_RATE_HZ)) + 1) / SAMPLE_RATE_HZ
            end = table.iloc[-1]
            cols = _backoff(machine, tb, end, pushes[k + 1].v0, reverse=cp.reverse)
            home = (float(parts[0]["boom_angle"].iloc[0]), float(parts[0]["bucket_angle"].iloc[0]))
            f_v_end = truth["vertical_load_end_N"] - cp.options.payload_kg * G
            traj = _backoff_implement(tb, end, home, f_v_end, cp.dump)
            cols.update(synthesize_implement(tb, traj["push_force"], traj["vertical_load"], traj["boom_angle"],
                                             traj["bucket_angle"], rng=rng, params=machine.implement,
                                             friction=CylinderFriction().scaled(RunScale.of(machine).load)))
            parts.append(pd.DataFrame({"time": tb, **cols}))
            offset = float(tb[-1]) + 1.0 / SAMPLE_RATE_HZ
    table = pd.concat(parts, ignore_index=True)
    # the pedal goes out all the time (as on a real bus), not only in the push that lifts it: where a part does
    # not set it, it is the pedal the governor's engine speed stands for
    governed = (table["engine_speed"] - ENGINE_LOW_IDLE) / (ENGINE_HIGH_IDLE - ENGINE_LOW_IDLE)
    if "accelerator_pedal" not in table:
        table["accelerator_pedal"] = np.nan
    table["accelerator_pedal"] = table["accelerator_pedal"].fillna(governed.clip(0.0, 1.0))
    truth = {"pushes": truths, "n_pushes": len(truths)}
    if cycle_warnings:
        truth["warnings"] = cycle_warnings
    return table, truth, [cp.surface for cp in pushes], float(table["time"].iloc[-1])
