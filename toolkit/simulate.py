"""Fixed-step simulator of the wheel loader with PID traction control and extremum seeking.

Integrator: semi-implicit (symplectic) Euler at dt = 1 ms by default — wheel speeds first (with the brake as a
friction element that can stop a wheel exactly within a step), then chassis speed/position, shaft twist, and
eq. 13's slip implicitly in its decay term. The longitudinal acceleration of eqs. 3–4 is solved exactly each
step (the a_x ↔ F_z loop is linear), so there is no algebraic-loop lag. The controller (PID + ES) samples at
its own period (10 ms by default) with zero-order hold. Deterministic: no randomness inside.

All scenarios of a batch are integrated in one compiled loop (numba; parallel over scenarios from
PARALLEL_MIN_BATCH of them, else the sequential kernel built ahead of time at install); the leading
dimension of every input/output array is the scenario.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from . import simulate_layout as L
from .control import WHEEL_FREQ_FACTORS, Controller
from .errors import TcalError
from .params import G, MachineParams
from .simulate_layout import NREC, REC, REC_NAMES
from .tire import MagicFormula
from .vehicle import WHEELS, pile_mode, twist_mode, wheel_tyre_mode

__all__ = ["NREC", "REC", "REC_NAMES", "SimConfig", "SimInputs", "SimResult", "simulate", "surfaces_array"]


@dataclass(frozen=True)
class SimConfig:
    """Numerical settings. `v_floor`: eq. 13's low-speed floor (m/s); `v_stick`: rolling-resistance sign band."""

    dt: float = 1.0e-3
    record_dt: float = 0.01
    v_floor: float = 0.02
    v_stick: float = 0.01

    def __post_init__(self) -> None:
        if not 0 < self.dt <= 0.005:
            raise TcalError(f"simulation step dt must be in (0, 5 ms], got {self.dt}")
        if self.record_dt < self.dt:
            raise TcalError("record_dt must be >= dt")


@dataclass
class SimInputs:
    """Per-scenario inputs of one batch; each has a leading scenario dimension S or is shared by all scenarios.

    surfaces: (S, 4, 4) or (4, 4) Magic Formula B, C, D, E per wheel (`surfaces_array`).
    v0: (S,) or scalar initial speed (m/s). pile_x: (S,) or scalar position (m) where pile contact starts
    (inf = no pile). torque: (S, n) or (n,) drive torque T_E (N·m) per step, or None (the machine's converter
    curve). foot: (S, n) or (n,) foot-valve pressure (Pa) per step, or None (0).
    omega0: (S, 4) or (4,) initial wheel speeds (rad/s), or None (rolling at v0). kappa0: initial slip, or None (0).
    engine_ratio: (S, n) or (n,) engine speed over the reference, ω_e/ω_ref, per step: the converter curve then
    follows the affinity law (`vehicle.converter_torque_engine`); None: 1.
    fz_extra: (S, n, 2) or (n, 2) extra normal load (N) per front / rear wheel per step from the implement's
    vertical force (`vehicle.implement_axle_loads`), or None.
    """

    surfaces: np.ndarray
    v0: np.ndarray | float = 0.0
    pile_x: np.ndarray | float = np.inf
    torque: np.ndarray | None = None
    foot: np.ndarray | None = None
    omega0: np.ndarray | None = None
    kappa0: np.ndarray | None = None
    engine_ratio: np.ndarray | None = None
    fz_extra: np.ndarray | None = None


@dataclass
class SimResult:
    """Recorded time series: `time` (n,), `rec` (S, n, NREC) in SI units; columns named by REC_NAMES."""

    time: np.ndarray
    rec: np.ndarray
    dt: float
    integrator: str = "semi-implicit Euler"
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        """Channel `name` as (S, n)."""
        return self.rec[:, :, REC[name]]

    def wheels(self, prefix: str) -> np.ndarray:
        """(S, n, 4) of a per-wheel channel, e.g. ``"kappa"``."""
        return self.rec[:, :, [REC[f"{prefix}_{w}"] for w in WHEELS]]

    def total_fx(self) -> np.ndarray:
        """ΣF_x (eq. 14), (S, n)."""
        return self.wheels("fx").sum(axis=2)

    def window_mean(self, values: np.ndarray, t0: float, t1: float) -> np.ndarray:
        """Mean of (S, n) values over t0 ≤ t ≤ t1."""
        sel = (self.time >= t0 - 1e-9) & (self.time <= t1 + 1e-9)
        return values[:, sel].mean(axis=1)


def surfaces_array(surfaces: list[MagicFormula] | MagicFormula) -> np.ndarray:
    """(4, 4) array of B, C, D, E per wheel from one surface (all wheels) or four."""
    if isinstance(surfaces, MagicFormula):
        surfaces = [surfaces] * 4
    if len(surfaces) != 4:
        raise TcalError("give one surface or one per wheel (fl, fr, rl, rr)")
    return np.array([[s.B, s.C, s.D, s.E] for s in surfaces], dtype=float)


def _machine_vector(m: MachineParams) -> np.ndarray:
    """MachineParams packed into the kernel's parameter vector (pile position and v0 are set per scenario)."""
    p = np.zeros(L.NPAR)
    p[:len(L.MACHINE_KEYS)] = [m.get(k) for k in L.MACHINE_KEYS]
    return p


def _controller_vector(c: Controller) -> np.ndarray:
    """Controller packed into the kernel's controller vector."""
    pid, es = c.pid, c.es
    v = np.zeros(L.NCTL)
    v[L.C_TCMODE] = L.TC_ON if c.tc_on else L.TC_OFF
    v[L.C_K0] = c.setpoint
    v[L.C_KP], v[L.C_KI], v[L.C_KD], v[L.C_TAUD], v[L.C_TAUT], v[L.C_B], v[L.C_DTC] = (
        pid.kp, pid.ki, pid.kd, pid.d_filter_tau, pid.tracking_tau, pid.setpoint_weight, pid.dt)
    v[L.C_ESMODE] = es.mode_code if c.tc_on else 0
    v[L.C_A], v[L.C_W], v[L.C_HPF], v[L.C_GAIN], v[L.C_LPF], v[L.C_PHASE] = (
        es.amplitude, 2 * np.pi * es.frequency, es.hpf, es.gain, es.lpf, es.phase)
    v[L.C_LO], v[L.C_HI], v[L.C_PERWHEEL], v[L.C_BTHR] = es.lower, es.upper, float(es.per_wheel), es.brake_threshold
    v[L.C_HOLD] = es.hold_after_contact
    v[L.C_TRACK] = es.tracking_tolerance
    v[L.C_DEMOD] = L.DEMOD_SLIP if es.uses_slip_demodulation else L.DEMOD_DITHER
    v[L.C_AREL], v[L.C_STEPK], v[L.C_TAVG], v[L.C_QFLOOR], v[L.C_AUP], v[L.C_ADN] = (
        es.relative_amplitude, es.step_gain, es.average_tau, es.excitation_floor, es.anchor_above, es.anchor_below)
    v[L.C_PREF], v[L.C_SIGNIF] = es.prefilter_tau, es.significance
    fb = c.feedback
    v[L.C_FB] = fb.source_code
    v[L.C_FBNOISE], v[L.C_FBLAG], v[L.C_FBBIAS], v[L.C_FBBTAU], v[L.C_SEED] = (
        fb.noise, fb.lag, fb.bias, fb.bias_tau, float(int(fb.seed)))
    v[L.C_FBXTAU], v[L.C_TQSCALE], v[L.C_TQOFF], v[L.C_TQNOISE], v[L.C_TQLAG], v[L.C_TQQ] = (
        fb.crossover_tau, fb.torque_scale, fb.torque_offset, fb.torque_noise, fb.torque_lag, fb.torque_quantum)
    v[L.C_BGERR], v[L.C_BPNOISE], v[L.C_BPQ], v[L.C_WSNOISE], v[L.C_WSQ], v[L.C_IWERR], v[L.C_RDERR] = (
        fb.brake_gain_error, fb.brake_pressure_noise, fb.brake_pressure_quantum, fb.wheel_speed_noise,
        fb.wheel_speed_quantum, fb.inertia_error, fb.radius_error)
    v[L.C_WSTOP], v[L.C_HTAU], v[L.C_HWEIGHT] = fb.stop_speed, fb.held_tau, fb.held_weight_value
    v[L.C_ALIGN] = fb.align_tau
    return v


def _rows(a: np.ndarray | float | None, ndim: int) -> int:
    """Scenarios given by an input whose per-scenario value has `ndim` dimensions (1 if shared or None)."""
    return 1 if a is None or np.ndim(a) <= ndim else int(np.shape(a)[0])


def _own(a: np.ndarray | float, shape: tuple[int, ...]) -> np.ndarray:
    """A fresh writeable C-contiguous float copy of `a` broadcast to `shape`.

    Every kernel argument is one: numba compiles a separate specialisation (≈ 80 s CPU) for each combination of
    read-only flags, and a broadcast view is read-only, so views would multiply the compile time.
    """
    return np.array(np.broadcast_to(np.asarray(a, dtype=float), shape), dtype=float, order="C")


def _series(a: np.ndarray | None, S: int, n_steps: int, what: str) -> np.ndarray:
    """(S, n) per-step input series, checked to cover the simulation ((S, 1) zeros when None)."""
    if a is None:
        return np.zeros((S, 1))
    a = np.atleast_2d(np.asarray(a, dtype=float))
    if a.shape[1] < n_steps:
        raise TcalError(f"{what} series shorter than the simulation")
    return _own(a, (S, a.shape[1]))


#: semi-implicit Euler on θ̈ + a θ̇ + b θ = 0 is stable for b h² + 2 a h < 4 (and a h < 2); the step keeps this
#: share of that bound. Up to 0.98 of it the reference push's ΣF_x and κ̂ agree with a 0.1 ms run to 0.002 % and
#: 0.0004 (measured, docs/model.md), so the margin is for the couplings each single mode leaves out
STABILITY_MARGIN = 0.9
MAX_SUBSTEPS = 256  # beyond: the machine file is refused (a 10 s push would take minutes)


def _damped_step(a: float, b: float, lim: float) -> float:
    """The positive root h of b h² + 2 a h = lim (inf for a mode with a = b = 0)."""
    if b <= 0.0:
        return lim / (2.0 * a) if a > 0.0 else float(np.inf)
    return float((-a + np.sqrt(a * a + b * lim)) / b)


def step_limits(m: MachineParams, surfaces: np.ndarray | None = None) -> dict[str, float]:
    """The largest step (s) per mode at which the semi-implicit Euler step integrates it with STABILITY_MARGIN:
    - "twist": the shaft-twist mode (`vehicle.twist_mode`), b h² + 2 a h ≤ 4·margin;
    - "pile": the chassis on the pile (`vehicle.pile_mode`): also a h ≤ margin, since beyond a h = 1 the explicit
      damping term reverses the chassis speed every step (a rebound off the pile, chatter);
    - "tyre" (with `surfaces`, (4, 4) B, C, D, E per wheel): the wheel–tyre mode (`vehicle.wheel_tyre_mode`) at
      half the machine's weight on a wheel (the most a wheel carries under full load transfer) and the steepest
      wheel's μ'(0) = B C D: ω_n h ≤ 2·margin.
    """
    w, d, c, p = m.wheel, m.driveline, m.chassis, m.pile
    lim = 4.0 * STABILITY_MARGIN
    out = {"twist": _damped_step(*twist_mode(d.diff_ratio, w.inertia, d.shaft_stiffness, d.shaft_damping), lim)}
    a, b = pile_mode(c.mass, p.stiffness, p.damping)
    out["pile"] = min(_damped_step(a, b, lim), STABILITY_MARGIN / a if a > 0 else float(np.inf))
    if surfaces is not None:
        mu0 = float(np.max(np.abs(surfaces[:, 0] * surfaces[:, 1] * surfaces[:, 2])))
        w2 = wheel_tyre_mode(w.dynamic_radius, w.inertia, w.relaxation_length, 0.5 * c.mass * G, mu0)
        out["tyre"] = 2.0 * STABILITY_MARGIN / np.sqrt(w2) if w2 > 0 else float(np.inf)
    return out


#: what each mode's error names (the machine file's keys that set it)
MODE_KEYS = {"twist": "shaft-twist mode (eqs. 6–9: [driveline] shaft_stiffness, shaft_damping, diff_ratio, [wheel] "
                      "inertia)",
             "pile": "pile contact (eqs. 1, 5: [pile] stiffness, damping, [chassis] mass)",
             "tyre": "wheel–tyre mode (eqs. 2, 13: [wheel] inertia, relaxation_length, dynamic_radius, and the "
                     "surface's B·C·D)"}


def stable_step(m: MachineParams, surfaces: np.ndarray | None = None) -> float:
    """The largest step (s) at which every mode of `step_limits` is integrated with STABILITY_MARGIN."""
    return min(step_limits(m, surfaces).values())


def substeps(machines: Sequence[MachineParams], dt: float, surfaces: np.ndarray | None = None) -> int:
    """How many steps of dt/n the machines need so that every mode (`step_limits`; the tyre mode with `surfaces`)
    is integrated stably: 1 for the reference machine and the scaled 2–20 t family at 1 ms. TcalError naming the
    mode and its keys when n would exceed MAX_SUBSTEPS."""
    n = 1
    for m in machines:
        for mode, h in step_limits(m, surfaces).items():
            need = int(np.ceil(dt / h - 1e-9)) if np.isfinite(h) else 1
            if need > MAX_SUBSTEPS:
                raise TcalError(f"machine {m.name!r}: its {MODE_KEYS[mode]} needs a step below {h * 1e6:.2g} µs; "
                                "check those values")
            n = max(n, need)
    return n


def _repeat(a: np.ndarray, n: int) -> np.ndarray:
    """A per-step input series (S, n_steps, …) on a step n times finer (each value held for its n sub-steps);
    shared (S, 1, …) placeholders stay as they are."""
    return a if n == 1 or a.shape[1] == 1 else np.ascontiguousarray(np.repeat(a, n, axis=1))


PARALLEL_MIN_BATCH = 64  # scenarios from which the batch runs on the parallel (prange) kernel


def _kernel(batch: int = 1):
    """The compiled step loop: for small batches the sequential kernel (built ahead of time at install when it
    matches the sources, else numba's JIT), for `batch` ≥ PARALLEL_MIN_BATCH the parallel JIT kernel (see
    toolkit/_kernel_build.py)."""
    from ._kernel_build import load_kernel, load_parallel_kernel

    return load_parallel_kernel() if batch >= PARALLEL_MIN_BATCH else load_kernel()[0]
def _loads(a: np.ndarray | None, S: int, n_steps: int) -> np.ndarray:
    """(S, n, 2) per-step extra wheel loads, checked to cover the simulation ((S, 1, 2) zeros when None)."""
    if a is None:
        return np.zeros((S, 1, 2))
    a = np.asarray(a, dtype=float)
    a = a[None] if a.ndim == 2 else a
    if a.shape[1] < n_steps:
        raise TcalError("vertical-load series shorter than the simulation")
    return _own(a, (S, a.shape[1], 2))


def simulate(machine: MachineParams | Sequence[MachineParams], controller: Controller | Sequence[Controller],
             inputs: SimInputs, duration: float, config: SimConfig | None = None) -> SimResult:
    """Integrate a batch of S scenarios for `duration` s in one compiled call (parallel over scenarios from
    PARALLEL_MIN_BATCH of them).

    `machine` and `controller` are one (shared by every scenario) or one per scenario; so is each input of
    `inputs`. S is the largest of these counts; every other count must be 1 or S.
    """
    config = config or SimConfig()
    machines = [machine] if isinstance(machine, MachineParams) else list(machine)
    controllers = [controller] if isinstance(controller, Controller) else list(controller)
    counts = [len(machines), len(controllers), _rows(inputs.surfaces, 2), _rows(inputs.v0, 0),
              _rows(inputs.pile_x, 0), _rows(inputs.torque, 1), _rows(inputs.foot, 1), _rows(inputs.omega0, 1),
              _rows(inputs.kappa0, 1), _rows(inputs.engine_ratio, 1), _rows(inputs.fz_extra, 2)]
    S = max(counts)
    if any(n not in (1, S) for n in counts):
        raise TcalError(f"batch sizes differ: machines, controllers and inputs give {counts} scenarios")
    n_steps = int(round(duration / config.dt))
    rec_every = max(1, int(round(config.record_dt / config.dt)))
    n_rec = n_steps // rec_every
    P = _own(np.stack([_machine_vector(m) for m in machines]), (S, L.NPAR))
    CTL = _own(np.stack([_controller_vector(c) for c in controllers]), (S, L.NCTL))
    P[:, L.P_XPILE] = np.broadcast_to(inputs.pile_x, (S,))
    P[:, L.P_V0] = np.broadcast_to(inputs.v0, (S,))
    omega0 = (P[:, L.P_V0] / P[:, L.P_R])[:, None] if inputs.omega0 is None else inputs.omega0
    kappa0 = 0.0 if inputs.kappa0 is None else inputs.kappa0
    # each scenario runs on the sub-steps its own machine needs (> 1 only for a driveline the 1 ms step cannot
    # integrate), in groups, so a scenario's numbers never depend on what else is in its batch
    surf = _own(inputs.surfaces, (S, 4, 4))
    need: dict[tuple[int, bytes], int] = {}  # per distinct (machine, surfaces): a sweep shares one of each
    n_of = np.empty(S, dtype=int)
    for s in range(S):
        key = (s if len(machines) > 1 else 0, surf[s].tobytes())
        if key not in need:
            need[key] = substeps([machines[key[0]]], config.dt, surf[s])
        n_of[s] = need[key]
    full = {"P": P, "CTL": CTL, "surf": surf, "w0": _own(omega0, (S, 4)),
            "k0": _own(kappa0, (S, 4)), "torque": _series(inputs.torque, S, n_steps, "torque"),
            "foot": _series(inputs.foot, S, n_steps, "foot-brake"),
            "engine": _series(inputs.engine_ratio, S, n_steps, "engine-speed"),
            "fz": _loads(inputs.fz_extra, S, n_steps)}
    out = np.empty((S, n_rec, NREC))  # the kernel writes every entry (all NREC columns of all n_rec rows)
    for n in sorted({int(v) for v in n_of}):
        idx = np.nonzero(n_of == n)[0]
        part = full if len(idx) == S else {k: np.ascontiguousarray(v[idx]) for k, v in full.items()}
        o = out if len(idx) == S else np.empty((len(idx), n_rec, NREC))
        _kernel(len(idx))(part["P"], part["CTL"], part["surf"], part["w0"], part["k0"], _repeat(part["torque"], n),
                          _repeat(part["foot"], n), _repeat(part["engine"], n), _repeat(part["fz"], n),
                          L.TORQUE_CURVE if inputs.torque is None else L.TORQUE_SERIES, n_steps * n, config.dt / n,
                          rec_every * n, config.v_floor, config.v_stick, G, _own(WHEEL_FREQ_FACTORS, (4,)), o)
        if o is not out:
            out[idx] = o
    time = (np.arange(n_rec) + 1) * rec_every * config.dt
    _check_finite(out, time, machines)
    meta: dict = {"record_dt": rec_every * config.dt}
    if n_of.max() > 1:
        meta["substeps"] = n_of.astype(int).tolist()  # per scenario
    dt = config.dt / int(n_of.max())  # the finest step of the batch
    return SimResult(time=time, rec=out, dt=dt, meta=meta)


def _check_finite(out: np.ndarray, time: np.ndarray, machines: Sequence[MachineParams]) -> None:
    """TcalError when the integration diverged (a non-finite recorded state): never hand on NaN as numbers."""
    bad = ~np.isfinite(out)
    if not bad.any():
        return
    s, k = (int(i[0]) for i in np.nonzero(bad.any(axis=2)))
    m = machines[s if len(machines) > 1 else 0]
    col = REC_NAMES[int(np.nonzero(bad[s, k])[0][0])]
    raise TcalError(f"the simulation diverged (scenario {s + 1}, machine {m.name!r}: {col} not finite at "
                    f"t = {time[k]:.3f} s); the machine file's values may be outside what the model can integrate")
