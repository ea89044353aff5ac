"""Machine files the reference values do not cover (session 8): the shaft-twist mode's step, divergence, and
plausibility warnings for values that are each valid but together unlike a wheel loader."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from helpers import run_cli

import tcal.toolkit.simulate as sim
from tcal.toolkit.control import Controller, ESParams, PIDParams
from tcal.toolkit.errors import TcalError
from tcal.toolkit.es_tune import family_cases
from tcal.toolkit.params import MachineParams, load_machine, plausibility
from tcal.toolkit.scenarios import get_scenario, run_scenarios
from tcal.toolkit.simulate import SimConfig, SimInputs, simulate, stable_step, substeps, surfaces_array
from tcal.toolkit.tire import MagicFormula

DATA = Path(__file__).parent / "data"
REF = MachineParams()


def with_(m: MachineParams, section: str, **kw: float) -> MachineParams:
    return replace(m, **{section: replace(getattr(m, section), **kw)})


def free_roll(m: MachineParams, dt: float, duration: float = 3.0) -> sim.SimResult:
    """A drive-off on high μ without a pile or TC: the driveline's twist mode is excited by the converter."""
    inputs = SimInputs(surfaces=surfaces_array(MagicFormula(B=10.0, C=1.9, D=0.9, E=0.97)), v0=0.0)
    return simulate(m, Controller(tc_on=False), inputs, duration, SimConfig(dt=dt))


def exact_bound(m: MachineParams) -> float:
    """Semi-implicit Euler on θ̈ + a θ̇ + b θ = 0 has the step matrix [[1 − a h, −b h], [h(1 − a h), 1 − b h²]]
    (velocity first, then position); Jury's conditions give stability for b h² + 2 a h < 4. Here the step at
    which the spectral radius crosses 1, found numerically from that matrix (independent of `stable_step`)."""
    r_d, iw, k, c = m.driveline.diff_ratio, m.wheel.inertia, m.driveline.shaft_stiffness, m.driveline.shaft_damping
    a, b = c * r_d**2 / (2 * iw), k * r_d**2 / (2 * iw)

    def radius(h: float) -> float:
        mat = np.array([[1 - a * h, -b * h], [h * (1 - a * h), 1 - b * h * h]])
        return float(np.max(np.abs(np.linalg.eigvals(mat))))

    lo, hi = 1e-7, 1e-1
    for _ in range(80):
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if radius(mid) < 1.0 else (lo, mid)
    return lo


def test_the_reference_and_the_family_need_no_substeps():
    """The 1 ms step integrates the reference machine, the test machines and the 2–20 t family as before (one
    step per ms, so every number measured on them is unchanged)."""
    machines = [REF] + [load_machine(p) for p in sorted(DATA.glob("machine_*.toml"))]
    machines += [c.machine for c in family_cases(200, seed=1)]
    assert substeps(machines, 1e-3) == 1
    for c in family_cases(200, seed=1):  # with the tyre mode on each case's own surface
        assert substeps([c.machine], 1e-3, surfaces_array(c.surface)) == 1
    for name in ("paper-high-mu", "paper-low-mu"):
        assert substeps([REF], 1e-3, surfaces_array(list(get_scenario(name).surfaces))) == 1
    assert stable_step(REF) < exact_bound(REF)  # the margin is on the safe side of the exact bound


def test_the_twist_mode_bound_is_where_the_kernel_diverges(monkeypatch):
    """`vehicle.twist_mode` predicts the step at which the compiled loop goes unstable: with sub-stepping
    switched off, a heavily damped shaft stays finite 10 % below the exact bound and diverges 10 % above it."""
    m = with_(REF, "driveline", shaft_damping=300.0)
    h = exact_bound(m)
    assert h < 1e-3  # the 1 ms step alone would diverge on this machine
    monkeypatch.setattr(sim, "substeps", lambda machines, dt, surfaces=None: 1)
    ok = free_roll(m, 0.9 * h)
    assert np.isfinite(ok.rec).all()
    with pytest.raises(TcalError, match="diverged"):
        free_roll(m, 1.1 * h)


@pytest.mark.parametrize("section,key,value", [("driveline", "shaft_damping", 300.0),
                                               ("driveline", "shaft_stiffness", 1.0e6),
                                               ("wheel", "inertia", 0.5)])
def test_a_stiff_driveline_is_substepped_and_matches_a_fine_step(section, key, value):
    """A driveline the 1 ms step cannot integrate runs on sub-steps, and its pile push agrees with the same run
    at a 10 times finer configured step (the twist mode is internal: the push's force hardly depends on it)."""
    m = with_(REF, section, **{key: value})
    assert substeps([m], 1e-3) > 1
    sc = get_scenario("paper-high-mu")
    ctl = [Controller(True, 0.4, PIDParams(), ESParams())]
    coarse = run_scenarios(m, sc, ctl)
    fine = run_scenarios(m, sc, ctl, SimConfig(dt=1e-4))
    assert max(coarse.meta["substeps"]) > 1 and coarse.dt < 1e-3
    assert np.isfinite(coarse.rec).all()
    f_c, f_f = coarse.total_fx()[0][-100:].mean(), fine.total_fx()[0][-100:].mean()
    assert abs(f_c - f_f) < 0.01 * f_f
    assert abs(coarse["kappa_hat_fl"][0][-1] - fine["kappa_hat_fl"][0][-1]) < 0.03


def test_a_scenario_does_not_depend_on_its_batch():
    """Sub-steps are per scenario: the reference machine's push is bit-identical alone and in a batch beside a
    machine that needs sub-steps."""
    stiff = with_(REF, "driveline", shaft_damping=300.0)
    sc = get_scenario("paper-high-mu")
    ctl = Controller(True, 0.4, PIDParams(), ESParams())
    alone = run_scenarios(REF, sc, [ctl])
    inputs = SimInputs(surfaces=surfaces_array(list(sc.surfaces)), v0=sc.v0, pile_x=sc.pile_x)
    both = simulate([REF, stiff], [ctl, ctl], inputs, sc.duration)
    assert both.meta["substeps"][0] == 1 and both.meta["substeps"][1] > 1
    assert np.array_equal(both.rec[0], alone.rec[0])


def test_a_stiff_pile_damping_is_substepped():
    """c_p dt / m > 1 reverses the chassis speed every explicit step (a rebound off the pile, wrong forces: audit 10
    item 3); sub-stepped, the push matches a 0.25 ms run and the machine never moves backwards."""
    m = with_(REF, "pile", damping=8.0e6)
    sc = get_scenario("paper-high-mu")
    ctls = [Controller(False, 0.4), Controller(True, 0.4, PIDParams())]
    coarse, fine = run_scenarios(m, sc, ctls, duration=4.0), run_scenarios(m, sc, ctls, SimConfig(dt=2.5e-4), 4.0)
    assert min(coarse.meta["substeps"]) > 1
    assert np.allclose(coarse.total_fx()[:, -100:].mean(axis=1), fine.total_fx()[:, -100:].mean(axis=1), rtol=2e-3)
    assert coarse["v"].min() > -0.05


def test_a_light_wheel_on_a_steep_tyre_is_substepped():
    """The wheel–tyre mode ω_n² = r² F_z μ'(0)/(I_w B) beyond 2/h chattered at the step's Nyquist rate (audit 10
    item 5); sub-stepped, the wheel speed is smooth at 1 ms resolution and the push matches a 0.25 ms run."""
    from tcal.toolkit.es_tune import surface_from_peak

    m = with_(with_(REF, "wheel", inertia=1.0, relaxation_length=0.03), "driveline", shaft_damping=12.0)
    steep = surface_from_peak(0.12, 0.9, 0.9, 1.35)
    inputs = SimInputs(surfaces=surfaces_array(steep), v0=1.0, pile_x=0.95)
    ctl = Controller(True, 0.12, PIDParams())
    coarse = simulate(m, ctl, inputs, 4.0, SimConfig(record_dt=1e-3))
    fine = simulate(m, ctl, inputs, 4.0, SimConfig(dt=2.5e-4, record_dt=1e-3))
    assert coarse.meta["substeps"][0] > 1
    rough = np.sqrt(np.mean(np.diff(coarse.wheels("omega")[0, 1000:], 2, axis=0) ** 2))
    assert rough < 0.05  # rad/s (it was 5.4 rad/s at one step per ms)
    assert abs(coarse.total_fx()[0, -200:].mean() / fine.total_fx()[0, -200:].mean() - 1) < 0.01


@pytest.mark.parametrize("v0,fv", [(12.0, 0.0), (1.0, -30.0e3)])
def test_a_lifted_axle_keeps_the_vertical_balance(v0, fv):
    """When an axle leaves the ground (a 12 m/s pile impact; the bucket carrying 30 kN of the weight on the
    ground), Σ F_z = m g + F_v still holds at every step and the lifted axle carries nothing (audit 10 item 4: the
    wheels carried up to 1.6 m g)."""
    sc = get_scenario("paper-high-mu")
    n = int(round(3.0 / 1e-3))
    extra = np.zeros((n, 2))
    extra[:, 0] = 0.5 * fv  # per front wheel: the implement's vertical force on the front axle
    inputs = SimInputs(surfaces=surfaces_array(list(sc.surfaces)), v0=v0, pile_x=0.95,
                       fz_extra=extra if fv else None)
    r = simulate(REF, Controller(False, 0.4), inputs, 3.0, SimConfig(record_dt=1e-3))
    fz = r.wheels("fz")[0]
    weight = REF.chassis.mass * 9.81 + fv
    assert (fz.min(axis=1) == 0.0).any()  # an axle was lifted at some step
    assert np.allclose(fz.sum(axis=1), weight, rtol=1e-9)
    assert fz.min() >= 0.0


def test_a_driveline_beyond_any_reasonable_step_is_refused():
    m = with_(REF, "wheel", inertia=1e-4)
    with pytest.raises(TcalError, match=r"shaft-twist mode .*\[wheel\] inertia"):
        free_roll(m, 1e-3, duration=0.1)


# ------------------------------------------------------------------------------------------- plausibility
def test_plausible_machines_give_no_warning():
    machines = [REF] + [load_machine(p) for p in sorted(DATA.glob("machine_*.toml"))]
    machines += [c.machine for c in family_cases(200, seed=2)]
    assert [w for m in machines for w in plausibility(m)] == []


#: (section, key, value, a phrase the warning must contain): one implausible value at a time on the reference
IMPLAUSIBLE = [
    ("pile", "stiffness", 1.0, "[pile] stiffness"),  # the pile would yield 35 km under the machine's weight
    ("pile", "stiffness", 1.0e9, "[pile] stiffness"),  # 35 µm
    ("pile", "damping", 1.0e7, "[pile] damping"),  # kN·s/m typed as N·s/m
    ("brake", "torque_per_pressure", 1.0e-7, "brakes cannot hold a wheel"),  # k_b in N·m/bar read as N·m/Pa
    ("brake", "torque_per_pressure", 2.5e-2, "far too strong"),
    ("drive", "stall_torque", 9.0, "could not spin the wheels"),
    ("drive", "free_speed", 40000.0, "unloaded speed"),  # rpm·1000 or a wrong unit
    ("wheel", "inertia", 8000.0, "[wheel] inertia"),
    ("wheel", "relaxation_length", 250.0, "relaxation_length"),  # mm
    ("brake", "time_constant", 40.0, "[brake] time_constant"),  # ms
    ("chassis", "cg_to_front", 0.0, "cg_to_front"),
    ("chassis", "rated_load", 12000.0, "rated_load"),
]


@pytest.mark.parametrize("section,key,value,phrase", IMPLAUSIBLE)
def test_each_implausible_value_is_named(section, key, value, phrase):
    warns = plausibility(with_(REF, section, **{key: value}))
    assert len(warns) >= 1 and any(phrase in w for w in warns), warns
    assert all(w.startswith("machine file: ") for w in warns)


def simulate_json(tmp_path, capsys, machine_toml: str) -> tuple[int, dict, str]:  # noqa: ANN001
    """`tcal simulate` (3 s of paper-high-mu, --json) on a machine file of that text: (exit code, JSON, stderr)."""
    f = tmp_path / "m.toml"
    f.write_text(machine_toml)
    code, out, err = run_cli(["simulate", "--scenario", "paper-high-mu", "--duration", "3", "--machine", str(f),
                              "--json"], capsys)
    return code, json.loads(out), err


def test_simulate_passes_the_warning_on_and_still_computes(tmp_path, capsys):
    code, d, err = simulate_json(tmp_path, capsys, "[pile]\nstiffness = 1.0\n")
    assert code == 0
    assert any("[pile] stiffness" in w for w in d["warnings"])
    assert "warning: machine file: " in err


def test_simulate_on_a_stiff_driveline_reports_its_step(tmp_path, capsys):
    code, d, _ = simulate_json(tmp_path, capsys, "[driveline]\nshaft_damping = 300.0\n")
    assert code == 0
    assert d["dt_s"] < 1e-3 and np.isfinite(d["force_es_N"]) and d["force_es_N"] > 0


def test_simulate_refuses_a_driveline_it_cannot_integrate(tmp_path, capsys):
    f = tmp_path / "m.toml"
    f.write_text("[wheel]\ninertia = 0.0001\n")
    code, out, err = run_cli(["simulate", "--scenario", "paper-high-mu", "--machine", str(f)], capsys)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "shaft-twist mode" in err


def test_an_es_start_outside_its_bounds_is_refused():
    """κ0 outside [lower, upper] was used unclipped until the first braking (audit 10 item 8)."""
    with pytest.raises(TcalError, match=r"outside the ES bounds \[lower, upper\] = \[0.2, 0.3\]"):
        Controller(True, 0.4, PIDParams(), ESParams(lower=0.2, upper=0.3))
    Controller(True, 0.25, PIDParams(), ESParams(lower=0.2, upper=0.3))
    Controller(True, 1.2, PIDParams())  # without ES the fixed setpoint has no such bounds
