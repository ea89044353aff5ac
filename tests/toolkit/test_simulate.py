"""Simulator and scenarios: the paper's results (issue 2 acceptance 1–4)."""

import numpy as np
import pytest

from tcal.toolkit.control import Controller, ESParams, PIDParams
from tcal.toolkit.params import G, MachineParams
from tcal.toolkit.scenarios import get_scenario, summarize_scenario
from tcal.toolkit.simulate import SimConfig, SimInputs, simulate, surfaces_array
from tcal.toolkit.tire import HIGH_MU

M = MachineParams()
OFF = ESParams(mode="off")


@pytest.fixture(scope="module")
def high():
    return summarize_scenario(M, get_scenario("paper-high-mu"), setpoint=0.4)


@pytest.fixture(scope="module")
def high_standard():
    return summarize_scenario(M, get_scenario("paper-high-mu"), setpoint=0.4, es=ESParams(mode="standard"))


@pytest.fixture(scope="module")
def low():
    return summarize_scenario(M, get_scenario("paper-low-mu"), setpoint=0.4)


def test_high_mu_gain_and_convergence(high):
    assert 0.40 <= high.gain_es <= 0.70
    assert abs(high.kappa_final - high.kappa_opt) <= 0.03
    assert high.t_converge_s is not None and high.t_converge_s <= 5.0
    # κ_opt of the closed loop lands on the surface's κ* (0.50).
    assert high.kappa_opt == pytest.approx(HIGH_MU.kappa_peak, abs=0.03)
    # Pile contact just before t = 1 s, as in the paper.
    assert 0.85 <= high.t_contact_s <= 1.0


def test_low_mu_moves_down(low):
    k_hat = low.result["kappa_hat_fl"][2]
    assert low.kappa_final < 0.4
    assert abs(low.kappa_final - low.kappa_opt) <= 0.03
    late = low.result.time >= low.result.time[-1] - 5.0
    assert np.all(k_hat[late] < 0.4)  # it moved down and stayed down


def test_augmented_frozen_while_not_braked(high):
    r = high.result
    k_hat = r["kappa_hat_fl"][2]
    braked = r.wheels("braked")[2].max(axis=1) > 0
    # Whenever no wheel was braked between two samples, κ̂ did not change at all.
    both_free = ~braked[1:] & ~braked[:-1]
    assert both_free.sum() > 50  # the approach, before the pile
    assert np.all(np.diff(k_hat)[both_free] == 0.0)


def test_augmented_beats_standard(high, high_standard):
    assert abs(high.kappa_final - high.kappa_opt) < abs(high_standard.kappa_final - high_standard.kappa_opt)
    # Standard ES moves the estimate before any wheel is braked (fig. 12); augmented does not.
    pre = high.result.time < high.t_contact_s
    assert np.ptp(high_standard.result["kappa_hat_fl"][2][pre]) > 0
    assert np.ptp(high.result["kappa_hat_fl"][2][pre]) == 0


def test_load_transfer_in_simulation_sums_to_weight(high):
    fz = high.result.wheels("fz")
    assert np.allclose(fz.sum(axis=2), M.chassis.mass * G, rtol=1e-9)
    # With the pile pushing, the rear axle carries more than statically.
    assert fz[0, -1, 2] > 0.5 * M.chassis.mass * G * M.chassis.cg_to_front / M.chassis.wheelbase


def test_eq7_twist_kinematics(high):
    r = high.result
    th = r.wheels("theta")
    R = M.driveline.diff_ratio
    twist_from_wheels = 0.5 * R * (th[..., 0] + th[..., 1]) - 0.5 * R * (th[..., 2] + th[..., 3])
    assert np.allclose(r["twist"], twist_from_wheels, atol=1e-9)


def test_rolling_at_constant_speed_balances_resistance():
    pid = PIDParams()
    inputs = SimInputs(surfaces=surfaces_array(HIGH_MU), v0=np.array([1.0]), pile_x=np.array([np.inf]))
    r = simulate(M, [Controller(False, 0.4, pid, OFF)], inputs, 20.0)
    fx = r.total_fx()[0, -1]
    f_roll = M.chassis.rolling_resistance * M.chassis.mass * G
    assert fx == pytest.approx(f_roll, rel=1e-3)
    assert abs(r["a_x"][0, -1]) < 1e-4
    # Wheel torque balance at steady speed: R·T_E = r_d·ΣF_x.
    assert M.driveline.diff_ratio * r["t_e"][0, -1] == pytest.approx(M.wheel.dynamic_radius * fx, rel=1e-3)
    # And the speed is where the converter curve delivers exactly that torque.
    v = r["v"][0, -1]
    assert v > 0.5


def test_standstill_60s_brakes_holding():
    n = 60_000
    inputs = SimInputs(surfaces=surfaces_array(HIGH_MU), v0=np.array([0.0]), pile_x=np.array([np.inf]),
                       torque=np.full((1, n), 150.0), foot=np.full((1, n), 6e6))
    r = simulate(M, [Controller(False, 0.4, PIDParams(), OFF)], inputs, 60.0)
    assert np.isfinite(r.rec).all()
    omega = r.wheels("omega")[0]
    assert np.all(omega == 0.0)  # held exactly: no chatter
    assert abs(r["x"][0, -1]) < 1e-6 and np.abs(r["v"][0]).max() < 1e-6
    kappa = r.wheels("kappa")[0]
    assert np.abs(kappa).max() < 1e-6


def test_deterministic_and_batch_consistent():
    sc = get_scenario("paper-high-mu")
    pid, es = PIDParams(), ESParams()
    inputs = SimInputs(surfaces=surfaces_array(list(sc.surfaces)), v0=np.array([1.0]), pile_x=np.array([0.95]))
    ctl = [Controller(True, 0.4, pid, es), Controller(True, 0.5, pid, OFF),
           Controller(False, 0.4, pid, OFF)]
    batch = simulate(M, ctl, inputs, 4.0)
    again = simulate(M, ctl, inputs, 4.0)
    single = simulate(M, [ctl[1]], inputs, 4.0)
    assert np.array_equal(batch.rec, again.rec)
    assert np.array_equal(batch.rec[1], single.rec[0])


def test_step_size_convergence():
    sc = get_scenario("paper-high-mu")
    inputs = SimInputs(surfaces=surfaces_array(list(sc.surfaces)), v0=np.array([1.0]), pile_x=np.array([0.95]))
    ctl = [Controller(True, 0.5, PIDParams(), OFF)]
    coarse = simulate(M, ctl, inputs, 5.0, SimConfig(dt=1e-3))
    fine = simulate(M, ctl, inputs, 5.0, SimConfig(dt=2.5e-4))
    assert np.abs(coarse["v"] - fine["v"]).max() < 0.01
    assert coarse.total_fx()[0, -1] == pytest.approx(fine.total_fx()[0, -1], rel=0.005)


def test_per_wheel_es_has_distinct_dithers_and_estimates():
    from tcal.toolkit.control import WHEEL_FREQ_FACTORS
    from tcal.toolkit.scenarios import run_scenarios

    es = ESParams(per_wheel=True)
    r = run_scenarios(M, get_scenario("split-mu"), [Controller(True, 0.4, PIDParams(), es)], duration=40.0)
    dither = r.wheels("kappa_ref")[0] - r.wheels("kappa_hat")[0]
    sel = r.time > 2.0
    freqs = np.fft.rfftfreq(sel.sum(), r.time[1] - r.time[0])
    peaks = [freqs[np.argmax(np.abs(np.fft.rfft(dither[sel, i])))] for i in range(4)]
    expected = es.frequency * WHEEL_FREQ_FACTORS
    assert np.allclose(peaks, expected, atol=1.0 / 38.0)  # FFT bin width over 38 s
    assert np.allclose(np.abs(dither[sel]).max(axis=0), es.amplitude, rtol=1e-6)
    k_hat = r.wheels("kappa_hat")[0, -1]
    assert len(set(np.round(k_hat, 6))) == 4  # four independent estimates
