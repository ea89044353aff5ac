"""Wheel slip, eq. 12 with the low-speed guard."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tcal.estimators.slip import estimate_slip, wheel_slip
from tcal.toolkit.errors import TcalError


def test_eq12_values():
    # r_d ω = 0.394·5 = 1.97 m/s at v = 1 m/s → κ = 0.97; locked wheel → −1
    assert wheel_slip(5.0, 1.0, 0.394) == pytest.approx(0.97)
    assert wheel_slip(0.0, 2.0, 0.394) == pytest.approx(-1.0)
    assert wheel_slip(1.0 / 0.394, 1.0, 0.394) == pytest.approx(0.0)


def test_low_speed_guard_bounds_slip_at_standstill():
    k = wheel_slip(np.array([1.0, 1.0]), np.array([0.0, 0.05]), 0.4, v_min=0.1)
    assert k == pytest.approx([0.4 / 0.1, (0.4 - 0.05) / 0.1])
    assert np.all(np.isfinite(wheel_slip(np.zeros(3), np.zeros(3), 0.4)))


@given(st.floats(-50, 50), st.floats(-10, 10), st.floats(0.2, 1.0), st.floats(0.01, 1.0))
def test_matches_eq12_above_v_min_and_is_continuous(w, v, r, vmin):
    k = wheel_slip(w, v, r, vmin)
    denom = max(abs(v), vmin)
    assert k == pytest.approx((r * w - v) / denom, rel=1e-12, abs=1e-12)


def test_vectorised_broadcast_and_bad_args():
    w = np.ones((3, 4))
    assert wheel_slip(w, np.array([1.0, 2.0, 3.0, 4.0]), 0.5).shape == (3, 4)
    with pytest.raises(TcalError, match="r_d"):
        wheel_slip(1.0, 1.0, 0.0)
    with pytest.raises(TcalError, match="v_min"):
        wheel_slip(1.0, 1.0, 0.4, v_min=0.0)


def test_estimate_slip_on_a_signals_table():
    df = pd.DataFrame({"time": [0.0, 0.1], "vehicle_speed": [1.0, 1.0], "wheel_speed_fl": [3.0, 4.0],
                       "wheel_speed_rr": [2.5, 2.5]})
    s = estimate_slip(df, 0.4)
    assert set(s.kappa) == {"fl", "rr"}
    assert s.kappa["fl"] == pytest.approx([0.2, 0.6])
    with pytest.raises(TcalError, match="vehicle_speed"):
        estimate_slip(df.drop(columns="vehicle_speed"), 0.4)
