import numpy as np

from tcal.toolkit.filters import hold_last, zero_phase_lowpass


def test_hold_last_fills_gaps_with_the_previous_sample() -> None:
    x = np.array([np.nan, 1.0, np.nan, np.inf, 4.0, np.nan])
    assert hold_last(x).tolist() == [1.0, 1.0, 1.0, 1.0, 4.0, 4.0]
    assert hold_last(np.full(3, np.nan), fill=-0.5).tolist() == [-0.5] * 3
    two = hold_last(np.array([[1.0, np.nan], [np.nan, 2.0]]))
    assert two.tolist() == [[1.0, 2.0], [1.0, 2.0]]


def test_zero_phase_lowpass_keeps_a_slow_sine_in_phase_and_removes_a_fast_one() -> None:
    fs = 100.0
    t = np.arange(2000) / fs
    slow, fast = np.sin(2 * np.pi * 0.2 * t), 0.5 * np.sin(2 * np.pi * 20.0 * t)
    y = zero_phase_lowpass(slow + fast, fs, 2.0)
    inner = slice(200, -200)  # away from the edges
    np.testing.assert_allclose(y[inner], slow[inner], atol=0.01)  # no lag: a causal filter would be off by ~0.1
    assert np.array_equal(zero_phase_lowpass(fast, fs, 46.0), fast)  # at Nyquist: unfiltered
    assert np.array_equal(zero_phase_lowpass(fast[:10], fs, 2.0), fast[:10])  # too short to pad
