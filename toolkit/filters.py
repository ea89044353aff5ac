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
    v = np.array(values, dtype=np.float64, copy=True)
    flat = v.reshape(v.shape[0], -1)
    for j in range(flat.shape[1]):
        col = flat[:, j]
        ok = np.isfinite(col)
        if not ok.any():
            col[:] = fill
            continue
        idx = np.where(ok, np.arange(col.size), 0)
        np.maximum.accumulate(idx, out=idx)
        idx[: int(np.argmax(ok))] = int(np.argmax(ok))
        col[:] = col[idx]
    return v
