"""Physics checks of the model equations (paper eqs. 1–13) that fail on a wrong sign or factor.

The simulator's compiled step loop (tcal.toolkit._kernel) runs these very functions, compiled by numba;
`test_kernel_runs_these_functions` checks that the compiled forms it calls give the same numbers.
"""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tcal.toolkit import vehicle as v
from tcal.toolkit.params import G, MachineParams
from tcal.toolkit.tire import mf_mu

M = MachineParams()
c = M.chassis


@given(st.floats(-5, 5), st.floats(0, 40e3))
def test_load_transfer_sums_to_weight(a_x, f_p):
    front, rear = v.wheel_loads(c.mass, G, c.cg_to_front, c.cg_to_rear, c.cg_height, M.pile.force_height, a_x, f_p)
    assert 2 * front + 2 * rear == pytest.approx(c.mass * G, rel=1e-12)


def test_load_transfer_moment_balance_and_direction():
    # Static: front axle carries m g l2 / l (moment about the rear contact).
    front, rear = v.wheel_loads(c.mass, G, c.cg_to_front, c.cg_to_rear, c.cg_height, 0.5, 0.0, 0.0)
    assert 2 * front == pytest.approx(c.mass * G * c.cg_to_rear / c.wheelbase)
    # Accelerating forward and pushing the pile both move load to the rear axle.
    f1, r1 = v.wheel_loads(c.mass, G, c.cg_to_front, c.cg_to_rear, c.cg_height, 0.5, 1.0, 0.0)
    f2, r2 = v.wheel_loads(c.mass, G, c.cg_to_front, c.cg_to_rear, c.cg_height, 0.5, 0.0, 10e3)
    assert f1 < front and r1 > rear and f2 < front and r2 > rear
    # Moment about the rear contact point, written out: 2 Fz_front l = m g l2 − m a h − F_p h_p.
    a, fp, hp = 0.7, 12e3, 0.5
    f3, _ = v.wheel_loads(c.mass, G, c.cg_to_front, c.cg_to_rear, c.cg_height, hp, a, fp)
    assert 2 * f3 * c.wheelbase == pytest.approx(c.mass * G * c.cg_to_rear - c.mass * a * c.cg_height - fp * hp)


@given(st.floats(-2000, 2000), st.floats(-0.1, 0.1), st.floats(-50, 50))
def test_driveshaft_torques_sum_to_input(t_e, twist, rate):
    tf, tr = v.driveshaft_torques(t_e, twist, rate, 1e4, 100.0)
    assert tf + tr == pytest.approx(t_e, abs=1e-9)


def test_driveshaft_spring_direction():
    # Front section ahead of the rear (positive twist): the spring unloads the front and loads the rear.
    tf, tr = v.driveshaft_torques(0.0, 0.01, 0.0, 1e4, 0.0)
    assert tf == pytest.approx(-50.0) and tr == pytest.approx(50.0)


def test_eq7_kinematics_and_eq6_power():
    r_diff, wl, wr, t_ds = 15.0, 2.0, 3.0, 100.0
    shaft = v.axle_shaft_speed(r_diff, wl, wr)
    assert shaft == pytest.approx(15.0 * 2.5)
    # The open differential conserves power: T_DS θ̇_DS = T_wheel (ω_L + ω_R).
    assert t_ds * shaft == pytest.approx(v.wheel_drive_torque(r_diff, t_ds) * (wl + wr))


def test_pile_force_unilateral():
    assert v.pile_force(-0.1, 1.0, 1e5, 1e4) == 0.0
    assert v.pile_force(0.1, 0.0, 1e5, 1e4) == pytest.approx(1e4)
    assert v.pile_force(0.1, -0.5, 1e5, 1e4) == pytest.approx(5e3)  # rebounding: damped, still pushing
    assert v.pile_force(0.01, -1.0, 1e5, 1e4) == 0.0  # never pulls


def test_brake_holds_and_never_reverses():
    # At rest with a net torque below capacity the brake holds exactly.
    assert v.brake_torque(0.0, 300.0, 500.0, 8.0, 1e-3) == pytest.approx(300.0)
    # A spinning wheel with ample capacity is stopped exactly within the step, not reversed.
    omega, t_other, cap, inertia, dt = 0.5, 100.0, 1e5, 8.0, 1e-3
    tb = v.brake_torque(omega, t_other, cap, inertia, dt)
    assert omega + dt * (t_other - tb) / inertia == pytest.approx(0.0, abs=1e-12)
    # Saturated: the full capacity opposes rotation.
    assert v.brake_torque(5.0, 0.0, 200.0, 8.0, 1e-3) == pytest.approx(200.0)
    assert v.brake_torque(-5.0, 0.0, 200.0, 8.0, 1e-3) == pytest.approx(-200.0)


def test_slip_relaxation_steady_state_is_eq12():
    # At constant speed eq. 13 relaxes to eq. 12: κ_ss = (r ω − v)/|v|.
    r, B, vx, omega = 0.394, 0.25, 1.2, 3.5
    k = 0.0
    for _ in range(20000):
        k = v.slip_step(k, omega, vx, r, B, 0.0, 1e-3)
    assert k == pytest.approx(v.slip_algebraic(omega, vx, r, 0.1), rel=1e-9)


def test_slip_rate_matches_step_for_small_dt():
    k0, omega, vx = 0.3, 3.0, 1.0
    dt = 1e-7
    k1 = v.slip_step(k0, omega, vx, 0.394, 0.25, 0.0, dt)
    assert (k1 - k0) / dt == pytest.approx(v.slip_rate(k0, omega, vx, 0.394, 0.25, 0.0), rel=1e-5)


def test_valve_lag_exact_first_order():
    p = 0.0
    for _ in range(40):  # 40 ms = one time constant
        p = v.valve_step(p, 1e6, 0.04, 1e-3)
    assert p == pytest.approx(1e6 * (1 - np.exp(-1.0)), rel=1e-12)
    assert v.caliper_pressure(2e6, 1e6) == 2e6 and v.caliper_pressure(1e6, 3e6) == 3e6


KERNEL_CASES = [  # (name in tcal.toolkit._kernel, the numpy function, scalar arguments)
    ("pile", v.pile_force, [(-0.1, 1.0, 1e5, 1e4), (0.1, -0.5, 1e5, 1e4), (0.01, -1.0, 1e5, 1e4)]),
    ("static_loads", v.static_axle_loads, [(3600.0, G, 1.1, 0.9, 0.5, 12e3)]),
    ("load_gain", v.load_transfer_gain, [(3600.0, 1.0, 1.1, 0.9)]),
    ("shaft_speed", v.axle_shaft_speed, [(15.0, 2.0, 3.0)]),
    ("ds_torques", v.driveshaft_torques, [(300.0, 0.01, -2.0, 1e4, 100.0)]),
    ("wheel_torque", v.wheel_drive_torque, [(15.0, 150.0)]),
    ("caliper", v.caliper_pressure, [(2e6, 1e6), (1e6, 3e6)]),
    ("rolling", v.rolling_resistance, [(0.02, 3600.0, G, 0.004, 0.01), (0.02, 3600.0, G, -2.0, 0.01)]),
    ("brake", v.brake_torque, [(0.5, 100.0, 1e5, 8.0, 1e-3), (5.0, 0.0, 200.0, 8.0, 1e-3)]),
    ("conv", v.converter_torque, [(20.0, 400.0, 60.0), (90.0, 400.0, 60.0)]),
    ("slip_step_at", v.slip_step_at, [(0.3, 3.0, 1.0, 1.0002, 0.394, 0.25, 1e-3)]),
    ("mf", mf_mu, [(0.3, 3.18, 1.5546, 0.62, 0.0), (-0.7, 4.0, 1.6, 0.8, 0.3)]),
]


@pytest.mark.parametrize("name, fn, cases", KERNEL_CASES, ids=[c[0] for c in KERNEL_CASES])
def test_kernel_runs_these_functions(name, fn, cases):
    from tcal.toolkit import _kernel

    compiled = getattr(_kernel, name)
    assert compiled.py_func is fn  # the kernel compiles this very function, no copy of its equation
    for args in cases:
        assert np.allclose(compiled(*args), fn(*args), rtol=1e-14, atol=0.0)
