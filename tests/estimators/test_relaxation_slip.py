"""`relaxation_slip` (eq. 13 along measured speeds) in closed form equals the simulator's step-by-step scheme."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tcal.estimators.traction import relaxation_slip
from tcal.toolkit import vehicle as v


def _stepwise(t, omega, v_x, r_d, relax_len, v_floor, k0):
    out = np.empty_like(omega)
    k = np.full(omega.shape[1], k0)
    out[0] = k
    for i in range(1, len(t)):
        k = v.slip_step(k, omega[i], v_x[i], r_d, relax_len, v_floor, t[i] - t[i - 1])
        out[i] = k
    return out


@settings(max_examples=60, deadline=None)
@given(n=st.integers(2, 3000), dt=st.floats(1e-4, 2.0), relax_len=st.floats(0.01, 2.0),
       seed=st.integers(0, 2**32 - 1), k0=st.floats(-1.0, 1.0))
def test_closed_form_equals_the_step_loop(n, dt, relax_len, seed, k0):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.2, 1.8, n) * dt)
    omega = rng.uniform(-5.0, 40.0, (n, 4))
    v_x = rng.uniform(-2.0, 4.0, n)
    got = relaxation_slip(t, omega, v_x, 0.6, relax_len, 0.1, k0)
    want = _stepwise(t, omega, v_x, 0.6, relax_len, 0.1, k0)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * (1.0 + np.abs(want).max()))


def test_steady_slip_is_the_algebraic_one():
    """Constant speeds: κ settles at (r ω − v) / |v| (eq. 12), from any start."""
    n = 4000
    t = np.arange(n) * 0.005
    omega = np.tile([2.0, 2.5, 3.0, 4.0], (n, 1))
    v_x = np.full(n, 1.0)
    k = relaxation_slip(t, omega, v_x, 0.6, 0.25, 0.0, 0.7)
    np.testing.assert_allclose(k[-1], (0.6 * omega[0] - 1.0) / 1.0, rtol=1e-9)
