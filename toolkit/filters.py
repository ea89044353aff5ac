"""Small signal helpers shared by the estimators and the replay: zero-phase low-pass, sample-and-hold."""

from __future__ import annotations

import numpy as np


def zero_phase_lowpass(x: np.ndarray, fs: float, cutoff_hz: float) -> np.ndarray:
    """Offline zero-phase 2nd-order Butterworth low-pass (forward–backward, `sosfiltfilt`) at `fs` Hz.

    Returns a copy of `x` unfiltered when the cut-off is near Nyquist (≥ 0.45 fs) or `x` is too short (< 16
    samples) for the filter's edge padding.
    """
    x = np.asarray(x, dtype=float)
    if cutoff_hz >= 0.45 * fs or len(x) < 16:
        return x.copy()
    from scipy.signal import butter, sosfiltfilt

    return sosfiltfilt(butter(2, cutoff_hz, fs=fs, output="sos"), x)


def hold_last(values: np.ndarray, fill: float = 0.0) -> np.ndarray:
    """Replace non-finite samples by the last finite one before them (causal sample-and-hold along axis 0).

    Leading gaps take the first finite sample; a column with none takes `fill`.
    """
    import pandas as pd

    v = np.asarray(values, dtype=np.float64)
    flat = pd.DataFrame(np.where(np.isfinite(v), v, np.nan).reshape(v.shape[0], -1))
    return flat.ffill().bfill().fillna(fill).to_numpy().reshape(v.shape)
