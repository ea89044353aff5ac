"""Issue 11: the augmented ES converges from poor start setpoints, on several machines and a seeded family.

The optimum each case is judged against comes from independent fixed-setpoint sweeps of the same simulator
(not from the ES), and κ_opt of the paper scenarios is the sweep's, as `tcal simulate` reports it.
"""

from pathlib import Path

import numpy as np
import pytest

from tcal.toolkit.control import Controller, ESParams, FeedbackParams, PIDParams
from tcal.toolkit.controller_file import ControllerConfig
from tcal.toolkit.es_tune import FORCE_SHARE, best_fixed, evaluate, family_cases
from tcal.toolkit.params import MachineParams, load_machine
from tcal.toolkit.scenarios import convergence_time, get_scenario, run_scenarios, sweep_setpoints

DATA = Path(__file__).parent / "data"
MACHINES = {"reference 3.6 t": MachineParams(), "3.2 t": load_machine(DATA / "machine_3.2t.toml"),
            "4.5 t": load_machine(DATA / "machine_4.5t.toml")}
SCENARIOS = ("paper-high-mu", "paper-low-mu")
STARTS = (0.15, 0.75)
FEEDBACKS = ("ideal", "estimated")  # estimated: pressure-based force fused with the wheels' torque balance
RUNS = [(fb, k0) for fb in FEEDBACKS for k0 in STARTS]  # rows of each batch


@pytest.fixture(scope="module")
def paper_runs():
    """Per (machine, scenario): κ_opt from the 161-point sweep, and the ES runs from κ0 = 0.15 and 0.75 with
    ideal and with estimated feedback (one batch)."""
    out = {}
    for mname, m in MACHINES.items():
        for sname in SCENARIOS:
            sc = get_scenario(sname)
            ks, fs = sweep_setpoints(m, sc, PIDParams(), None)
            r = run_scenarios(m, sc, [Controller(True, k0, PIDParams(), ESParams(), FeedbackParams(source=fb))
                                      for fb, k0 in RUNS])
            out[mname, sname] = (float(ks[np.argmax(fs)]), r)
    return out


@pytest.mark.parametrize("feedback", ["ideal", pytest.param("estimated", marks=pytest.mark.xfail(
    strict=True, reason="issue 11 criterion unmet with estimated feedback: κ̂ ends within 0.05 of κ_opt and "
    "within 0.03 from 6 s in none of the six (machine, scenario) pairs from both starts (docs/model.md)"))])
@pytest.mark.parametrize("machine", list(MACHINES))
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_paper_scenarios_converge_from_poor_starts(paper_runs, machine, scenario, feedback):
    k_opt, r = paper_runs[machine, scenario]
    contact = r.time[np.nonzero(r["f_pile"][0] > 0)[0][0]]
    for i, (fb, k0) in enumerate(RUNS):
        if fb != feedback:
            continue
        k_hat = r["kappa_hat_fl"][i]
        assert abs(k_hat[-1] - k_opt) <= 0.05, (k0, k_hat[-1], k_opt)
        t_conv = convergence_time(r.time, k_hat, k_opt, contact)
        assert t_conv is not None and t_conv <= 6.0, (k0, t_conv)


def test_augmented_property_holds_from_poor_starts(paper_runs):
    """κ̂ is exactly unchanged whenever no wheel is braked, also when the dither re-arms around the slip."""
    for (_, _), (_, r) in paper_runs.items():
        braked = r.wheels("braked").max(axis=2) > 0
        k_hat = r["kappa_hat_fl"]
        free = ~braked[:, 1:] & ~braked[:, :-1]
        assert free.sum() > 50 * len(RUNS)
        assert np.all(np.diff(k_hat, axis=1)[free] == 0.0)


@pytest.fixture(scope="module")
def family():
    cases = family_cases(200, seed=1)
    best, k_best = best_fixed([(c.machine, c.surface) for c in cases])
    return cases, best, k_best


def test_family_grid_reaches_97_percent_of_best_fixed(family):
    """≥ 97 % of 200 seeded (machine 2–20 t, surface, κ0 0.1–0.8) cases reach ≥ 97 % of the best fixed force."""
    cases, best, _ = family
    (score,) = evaluate(cases, [ControllerConfig()], best)
    assert len(cases) >= 200
    assert score.pass_share >= 0.97, sorted(score.ratio)[:8]
    # the paper's fig. 8 variant, tuned for the paper's start, does much worse on the same grid
    (paper,) = evaluate(cases, [ControllerConfig(es=ESParams.paper())], best)
    assert paper.pass_share < score.pass_share - 0.2


@pytest.fixture(scope="module")
def family_feedback(family):
    """The family's scores with the pressure-based force alone and with it fused with the torque balance."""
    cases, best, _ = family
    return {fb: evaluate(cases, [ControllerConfig(feedback=FeedbackParams(source=fb))], best, feedbacks=(fb,))[0]
            for fb in ("estimated", "pressure")}


@pytest.mark.xfail(strict=True, reason="issue 11 criterion unmet: with the pressure-based force fused with the "
                   "wheels' torque balance 183/200 = 91.5 % of the grid reach 97 % (pressure alone 167/200): the "
                   "brakes hold the wheels at rest most of a stalled push, where the balance says nothing "
                   "(docs/model.md)")
def test_family_grid_with_estimated_feedback(family_feedback):
    assert family_feedback["estimated"].pass_share >= FORCE_SHARE


def test_family_grid_with_a_quieter_pushing_force_estimate(family):
    """What the estimated criterion needs: with the pressure-based force's white noise and bias at a tenth of the
    shipped calibration's (every torque-balance error as by default) the grid reaches 97 % — with the held phases
    weighted by that force's noise (`held_weight` "auto"), not with the fixed 0.3 that suits the calibration's own
    noise (docs/model.md, "What the criterion needs from the force estimate")."""
    from dataclasses import replace

    cases, best, _ = family
    d = FeedbackParams()
    quiet = FeedbackParams(source="estimated", noise=0.1 * d.noise, bias=0.1 * d.bias)
    auto, fixed = evaluate(cases, [ControllerConfig(feedback=quiet),
                                   ControllerConfig(feedback=replace(quiet, held_weight=0.3))], best,
                           feedbacks=("estimated",))
    assert auto.pass_share >= FORCE_SHARE, sorted(auto.ratio)[:8]
    assert fixed.pass_share < auto.pass_share


def test_torque_balance_fusion_improves_on_the_pressure_based_force(family_feedback):
    """Fusing the wheels' torque balance into the pressure-based force (the paper's §8 objective alone) lifts the
    worst case of the family (measured 0.87 vs 0.78 of the best fixed force) and does not pass fewer cases."""
    est, pres = family_feedback["estimated"], family_feedback["pressure"]
    assert est.pass_share >= pres.pass_share
    assert est.worst_ratio > pres.worst_ratio + 0.05


def test_torque_balance_recovers_total_force_while_the_wheels_turn():
    """Eq. 2 summed over the wheels with Σ T_drive = R_diff T_E (eqs. 6, 8–9) gives ΣF_x from the simulator's drive
    torque, brake pressures and wheel speeds while every wheel turns; a wheel its brake holds at rest takes less
    than k_b·p, so there the balance underestimates (why the estimated feedback holds it)."""
    from tcal.toolkit.control import torque_balance_force
    from tcal.toolkit.simulate import SimConfig

    m = MachineParams()
    r = run_scenarios(m, get_scenario("paper-high-mu"), [Controller(True, 0.4, PIDParams(), ESParams())],
                      SimConfig(record_dt=0.001))
    w, fx = r.wheels("omega")[0], r.total_fx()[0]
    w_dot = np.gradient(w, r.time, axis=0).sum(axis=1)
    brake = m.brake.torque_per_pressure * r.wheels("p_brake")[0].sum(axis=1)
    fx_tb = torque_balance_force(r["t_e"][0], m.driveline.diff_ratio, brake, m.wheel.inertia, w_dot,
                                 m.wheel.dynamic_radius)
    pushing = (r["f_pile"][0] > 0) & (fx > 1000.0)
    turning = pushing & (w > 0.02).all(axis=1)
    held = pushing & (np.abs(w) < 1e-6).all(axis=1)
    assert turning.sum() > 1000 and held.sum() > 1000
    rel = np.abs(fx_tb[turning] - fx[turning]) / fx[turning]
    assert np.median(rel) < 0.002 and np.percentile(rel, 95) < 0.01
    assert np.all(fx_tb[held] < fx[held]) and np.median(1.0 - fx_tb[held] / fx[held]) > 0.2


def test_sensor_reading_lag_gain_offset_noise_and_resolution():
    from tcal.toolkit.control import sensor_reading

    a = 1.0 - np.exp(-0.01 / 0.05)
    lag = 0.0
    for _ in range(10):  # a unit step through the first-order lag: 1 − (1 − α)^n after n samples
        y, lag = sensor_reading(1.0, lag, a, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert y == pytest.approx(1.0 - (1.0 - a) ** 10, rel=1e-12)
    y, _ = sensor_reading(100.0, 0.0, 1.0, 0.05, 2.0, 4.0, 0.5, 0.0)  # (1 + gain)·x + offset + σ z
    assert y == pytest.approx(105.0 + 2.0 + 2.0, rel=1e-12)
    assert sensor_reading(1.26, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.1)[0] == pytest.approx(1.3)
    assert sensor_reading(-1.24, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.1)[0] == pytest.approx(-1.2)


def test_complementary_fusion_level_from_low_dither_band_from_high():
    """J = J_high + LPF(J_low − J_high): the level of the unbiased but noisy J_low, the dither-band motion of the
    scaled and offset but quiet J_high (its scale error only scales the gradient): `fusion_step` while every
    wheel turns."""
    from tcal.toolkit.control import fusion_step

    dt, tau = 0.01, 3.0
    alpha = 1.0 - np.exp(-dt / tau)
    t = np.arange(0.0, 40.0, dt)
    dither = np.sin(2 * np.pi * 0.6 * t)
    truth = 0.5 + 0.01 * dither
    low = truth + 0.03 * np.random.default_rng(3).standard_normal(len(t))
    high = 1.5 * truth - 0.08
    out = np.empty(len(t))
    d = low[0] - high[0]
    for k in range(len(t)):
        out[k], d = fusion_step(low[k], high[k], True, True, 0.0, d, alpha, 1.0)
    late = t > 15.0
    assert abs(out[late].mean() - 0.5) < 0.003  # J_high alone: 0.67
    amp = np.dot(out[late] - out[late].mean(), dither[late]) / np.dot(dither[late], dither[late])
    assert amp == pytest.approx(0.015, abs=0.0015)  # J_low alone: 0.010


EXACT_BALANCE = dict(noise=0.0, bias=0.0, lag=0.0, torque_scale=0.0, torque_offset=0.0, torque_noise=0.0,
                     torque_lag=0.0, torque_quantum=0.0, brake_gain_error=0.0, brake_pressure_noise=0.0,
                     brake_pressure_quantum=0.0, wheel_speed_noise=0.0, wheel_speed_quantum=0.0, inertia_error=0.0,
                     radius_error=0.0, held_weight=0.3)  # the weight of the calibration's noise ("auto" would be 1)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_aligning_the_balance_removes_the_drive_torque_lag_bias(scenario):
    """With every other error zero, a 10 ms lag of the drive-torque signal alone biases κ̂ low (the converter's
    torque swings with each spin-up, and ΣF_x is the small difference of the lagged T_E and the unlagged brake
    torques); filtering the pressure and wheel-speed readings with the same lag (`align_tau`) makes every term of
    the balance equally late, and κ̂ ends where it ends with no error at all. (A filter without the lag biases
    it the other way: the alignment must match the signal chain's lag.)"""
    fbs = [FeedbackParams(source="estimated", **EXACT_BALANCE, align_tau=0.0),
           FeedbackParams(source="estimated", **{**EXACT_BALANCE, "torque_lag": 0.01}, align_tau=0.01),
           FeedbackParams(source="estimated", **{**EXACT_BALANCE, "torque_lag": 0.01}, align_tau=0.0)]
    r = run_scenarios(MachineParams(), get_scenario(scenario), [Controller(True, 0.4, PIDParams(), ESParams(), f)
                                                                for f in fbs])
    exact, aligned, unaligned = r["kappa_hat_fl"][:, -1]
    assert abs(aligned - exact) <= 0.01, (aligned, exact)
    assert unaligned < exact - 0.03, (unaligned, exact)
