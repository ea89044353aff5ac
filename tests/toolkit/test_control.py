"""PID (brakes only) and extremum seeking, on analytic cases."""

import numpy as np
import pytest

from tcal.toolkit.control import ESParams, PIDParams, es_filter_step, es_update, pid_step
from tcal.toolkit.errors import TcalError

DEFAULT_PID = PIDParams()


def _pid(kappa, kprev, kref, integ, dterm, p=DEFAULT_PID, p_max=1.2e7):
    return pid_step(kappa, kprev, kref, integ, dterm, p.kp, p.ki, p.kd, p.d_filter_tau, p.tracking_tau,
                    p.setpoint_weight, p_max, p.dt)


def test_brakes_only_above_setpoint():
    cmd, integ, _ = _pid(0.3, 0.3, 0.5, 0.0, 0.0)
    assert cmd == 0.0
    cmd, _, _ = _pid(0.6, 0.6, 0.5, 0.0, 0.0)
    assert cmd == pytest.approx(PIDParams().kp * 0.1 + 0.0)


def test_integral_action_and_output_bounds():
    p = PIDParams(kp=0.0, ki=1e6, kd=0.0)
    integ, d = 0.0, 0.0
    for _ in range(100):  # 1 s at e = 0.1: I = ki · e · t
        cmd, integ, d = _pid(0.6, 0.6, 0.5, integ, d, p)
    assert integ == pytest.approx(1e6 * 0.1 * 1.0, rel=1e-9)
    assert 0 <= cmd <= 1.2e7


def test_back_calculation_anti_windup():
    p = PIDParams(kp=1e7, ki=1e8, tracking_tau=0.05)
    integ, d = 0.0, 0.0
    for _ in range(1000):  # 10 s saturated at p_max
        cmd, integ, d = _pid(2.0, 2.0, 0.5, integ, d, p, p_max=1e6)
    assert cmd == 1e6
    # The integrator settles where the output just saturates (plus ki e τ_t), not at ki·e·t = 1.5e9.
    assert integ < 1e6 + 1e8 * 1.5 * 0.05 + 1.0
    # Error reverses: the command drops to zero within a few samples.
    for _ in range(10):
        cmd, integ, d = _pid(0.3, 0.3, 0.5, integ, d, p, p_max=1e6)
    assert cmd == 0.0


def test_derivative_on_measurement_no_setpoint_kick():
    p = PIDParams(kp=0.0, ki=0.0, kd=1e6)
    cmd1, _, d1 = _pid(0.6, 0.6, 0.5, 0.0, 0.0, p)
    cmd2, _, d2 = _pid(0.6, 0.6, 0.3, 0.0, 0.0, p)  # setpoint jumps, measurement steady
    assert d1 == d2 == 0.0 and cmd1 == cmd2


def test_es_on_static_map_converges_to_maximiser():
    """ES of fig. 6 on J(β) = 1 − (β − 0.37)²: the estimate converges to 0.37 from either side."""
    for start in (0.2, 0.6):
        es = ESParams(mode="standard", amplitude=0.02, frequency=2.0, hpf=2.0, gain=200.0)
        dt, khat, xi, eta = 0.005, start, 0.0, None
        for k in range(int(30 / dt)):
            t = k * dt
            beta = khat + es.amplitude * np.sin(2 * np.pi * es.frequency * t)
            j = 1 - (beta - 0.37) ** 2
            eta = j if eta is None else eta
            y, eta = es_filter_step(j, eta, es.hpf, dt)
            khat, xi = es_update(khat, xi, y, np.sin(2 * np.pi * es.frequency * t), es.lpf, es.gain, es.lower,
                                 es.upper, 1.0, dt)
        assert khat == pytest.approx(0.37, abs=0.01)


def test_es_inactive_leaves_estimate_exactly():
    k, xi = es_update(0.4123, 0.7, 5.0, 1.0, 0.0, 100.0, 0.05, 1.0, 0.0, 0.01)
    assert k == 0.4123 and xi == 0.7


def test_es_bounds_and_bad_params():
    k, _ = es_update(0.99, 0.0, 10.0, 1.0, 0.0, 1e4, 0.05, 1.0, 1.0, 0.01)
    assert k == 1.0
    with pytest.raises(TcalError):
        ESParams(mode="sideways")
    with pytest.raises(TcalError):
        ESParams(lower=0.5, upper=0.4)
    with pytest.raises(TcalError):
        PIDParams(kp=-1)


def test_setpoint_weight_zero_is_bumpless():
    p = PIDParams(setpoint_weight=0.0)
    cmd1, i1, d1 = _pid(0.6, 0.6, 0.5, 2e6, 0.0, p)
    cmd2, i2, d2 = _pid(0.6, 0.6, 0.3, 2e6, 0.0, p)  # setpoint steps down by 0.2: no jump in the command
    assert cmd1 == cmd2
    assert i2 - i1 == pytest.approx(p.dt * p.ki * 0.2)  # the change enters through the integrator only
