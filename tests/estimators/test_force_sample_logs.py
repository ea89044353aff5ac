"""Issue 5 acceptance 1–2 on the shipped pile pushes, against the simulated pile force behind them.

`tcal estimate-force sample_logs/push_*.blf --cal sample_logs/reference_force_cal.json` decodes the log
itself and runs on the pressure messages' own time base; the tests below do exactly that (`load_log`,
`load_calibration_for`, `estimate_force` are what `run_estimate_force` calls). The truth is the pile force
of the simulation that wrote the log (`push_signals`, same seed), whose clock the decoded time is on (the
first frame is at t = 0). A second fixture feeds the filter the replay's decoding (every channel resampled
onto a 100 Hz grid by linear interpolation), as a user running `tcal decode --rate 100` first would.
"""

from pathlib import Path

import numpy as np
import pytest

from tcal.estimators.force import estimate_force
from tcal.estimators.force_cal import estimate_lag, load_calibration_for
from tcal.replay.pipeline import replay_signals
from tcal.toolkit.io.load import load_log
from tcal.toolkit.params import MachineParams, load_machine
from tcal.toolkit.synth.runs import push_signals

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
PUSHES = [("push_high_mu", "paper-high-mu"), ("push_low_mu", "paper-low-mu")]


def _truth(scenario: str, time: np.ndarray) -> np.ndarray:
    _, truth, _, _ = push_signals(scenario, MachineParams(), seed=0)
    t_true, f_true = truth["push_force_series_N"]
    return np.interp(time, t_true, f_true)


def _cal():
    machine = load_machine(str(SAMPLES / "reference_machine.toml"))
    return load_calibration_for(SAMPLES / "reference_force_cal.json", machine.name, machine.implement)


@pytest.fixture(scope="module", params=PUSHES, ids=[p[0] for p in PUSHES])
def push(request):
    """What `tcal estimate-force` computes on a shipped push (the log decoded natively, no resampling)."""
    log, scenario = request.param
    est = estimate_force(load_log(SAMPLES / f"{log}.blf").signals, _cal(), source=log)
    return est, _truth(scenario, est.time)


@pytest.fixture(scope="module", params=PUSHES, ids=[p[0] for p in PUSHES])
def resampled_push(request):
    log, scenario = request.param
    sig = replay_signals(SAMPLES / f"{log}.blf", SAMPLES / "reference_machine.dbc", SAMPLES / "reference_map.toml")
    est = estimate_force(sig, _cal(), source=log)
    return est, _truth(scenario, est.time)


def _rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def test_log_is_on_the_simulation_clock(push):
    est, ref = push
    assert np.median(np.diff(est.time)) == pytest.approx(0.01, rel=1e-3)  # the pressure messages' 100 Hz
    assert ref.max() > 15e3 and np.count_nonzero(ref == 0) > 50  # approach, then a real pile push


def test_rmse_within_5_percent_of_peak(push):
    """Acceptance 1."""
    est, ref = push
    assert not est.warnings
    assert _rmse(est.push_force, ref) <= 0.05 * ref.max()


def test_filter_lowers_static_rmse_by_30_percent(push):
    """Acceptance 2, first part: against the raw static estimate on the same samples."""
    est, ref = push
    assert _rmse(est.push_force, ref) <= 0.7 * _rmse(est.static, ref)


def test_causal_lag_small(push):
    """Acceptance 2: the causal estimate's delay behind the truth ≤ 50 ms."""
    est, ref = push
    assert abs(estimate_lag(est.time, est.push_force, ref)) <= 0.05


def test_sigma_band_is_honest(push):
    """Acceptance 2: the 1σ band holds the truth in 55–80 % of the samples."""
    est, ref = push
    inside = np.abs(est.push_force - ref) <= est.push_force_std
    assert 0.55 <= inside.mean() <= 0.80


def test_resampled_input_still_filtered_with_small_lag_and_honest_band(resampled_push):
    """Interpolation onto a grid already low-passes the static estimate (its RMSE drops ~25 %), so the
    filter gains less there (docs/force.md); it must still beat it, without lag, with an honest band."""
    est, ref = resampled_push
    assert _rmse(est.push_force, ref) < 0.9 * _rmse(est.static, ref)
    assert abs(estimate_lag(est.time, est.push_force, ref)) <= 0.05
    inside = np.abs(est.push_force - ref) <= est.push_force_std
    assert 0.55 <= inside.mean() <= 0.80
