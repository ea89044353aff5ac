"""Normal loads with the implement's vertical force (eqs. 3–4 + F_v at the cutting edge)."""

import numpy as np
import pandas as pd
import pytest

from tcal.estimators.traction import implement_vertical_load, normal_loads
from tcal.toolkit.params import G, MachineParams
from tcal.toolkit.synth.implement import push_trajectory, synthesize_implement
from tcal.toolkit.vehicle import implement_axle_loads

M = MachineParams()


def test_vertical_force_statics_sum_and_moment():
    l1, l2, d, fv = 0.95, 0.79, 1.4, 5000.0
    front, rear = implement_axle_loads(fv, d, l1, l2)
    assert 2 * front + 2 * rear == pytest.approx(fv)
    # moment about the front contact (x forward from the front axle): the axle loads balance F_v at x = d
    assert -2 * rear * (l1 + l2) == pytest.approx(fv * d)


def test_normal_loads_carry_the_payload():
    a = np.array([0.0, 0.5])
    fp = np.array([0.0, 20e3])
    fv = np.array([6000.0, -3000.0])
    fz = normal_loads(M, a, fp, fv, 1.4)
    assert fz.sum(axis=1) == pytest.approx(M.chassis.mass * G + fv)
    base = normal_loads(M, a, fp)
    assert base.sum(axis=1) == pytest.approx(np.full(2, M.chassis.mass * G))
    assert fz[0, 0] > base[0, 0] and fz[0, 2] < base[0, 2]  # a payload loads the front axle, unloads the rear


def test_vertical_load_from_pressures_recovers_truth():
    t = np.arange(0.0, 6.0, 0.01)
    traj = push_trajectory(t, rng=np.random.default_rng(1), contact_s=1.0, payload_kg=900.0)
    sig = synthesize_implement(t, traj["push_force"], traj["vertical_load"], traj["boom_angle"],
                               traj["bucket_angle"], rng=np.random.default_rng(2), params=M.implement,
                               friction=None, noise=None, lag_s=0.0)
    fv, lever = implement_vertical_load(t, pd.DataFrame(sig), M)
    inner = slice(50, -50)  # away from the filter's ends
    assert np.abs(fv[inner] - traj["vertical_load"][inner]).max() < 400.0  # the truth's 1 Hz noise, low-passed
    assert fv[-60] == pytest.approx(900.0 * G, rel=0.05)
    assert 1.2 < lever.min() and lever.max() < 1.7
