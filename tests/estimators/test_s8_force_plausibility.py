"""Audit 9, finding 7: an impossible push force (above 1.5 m g, or far outside the calibration run's push_force
range) and cylinder pressures too small to be in Pa are warned about, not reported as plain numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tcal.estimators.force import ForceEstimate, plausibility_warnings
from tcal.estimators.force_cal import load_calibration
from tcal.toolkit.params import MachineParams

CAL = load_calibration(Path(__file__).resolve().parents[2] / "sample_logs" / "reference_force_cal.json")
M = MachineParams()
WEIGHT = M.chassis.mass * 9.81


def _est(force: float | np.ndarray) -> ForceEstimate:
    f = np.broadcast_to(np.asarray(force, float), (200,)).copy()
    t = np.arange(200) * 0.01
    return ForceEstimate(time=t, push_force=f, push_force_std=np.ones(200), static=f, smoothed=False)


def test_a_force_inside_the_calibrated_range_gives_no_warning() -> None:
    lo, hi = CAL.ranges["push_force"]
    assert plausibility_warnings(_est(np.linspace(lo, hi, 200)), CAL, M, pressure_peak=8e6) == []


def test_more_than_one_and_a_half_weights_is_impossible() -> None:
    w = plausibility_warnings(_est(1.6 * WEIGHT), CAL, M)
    assert any("physically impossible" in m and "1.6 ×" in m for m in w), w
    assert all("impossible" not in m for m in plausibility_warnings(_est(1.4 * WEIGHT), CAL, M))


def test_far_below_the_calibrated_range_warns() -> None:
    lo, hi = CAL.ranges["push_force"]
    f = lo - 1.1 * (hi - lo)
    assert abs(f) < 1.5 * WEIGHT  # not caught by the weight bound
    w = plausibility_warnings(_est(f), CAL, M)
    assert len(w) == 1 and "outside the calibrated push_force range" in w[0]


def test_pressures_in_bar_read_as_pa_warn() -> None:
    w = plausibility_warnings(_est(0.0), CAL, M, pressure_peak=250.0)
    assert len(w) == 1 and "bar" in w[0]
