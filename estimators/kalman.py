"""Kalman filter / RTS smoother for the pushing force (filterpy behind a typed class).

State x = [F_p, Ḟ_p, b]: F_p follows a white-acceleration (constant-velocity) model with spectral
density q (N²/s³); b is a slowly varying calibration bias, a first-order Gauss–Markov process with
stationary variance σ_b² and correlation time τ_b. The measurement is the calibrated static estimate,
which the sensor chain delays by τ_m: z_k = F_p(t_k − τ_m) + b + v ≈ F_p − τ_m·Ḟ_p + b + v,
v ~ N(0, R). b cannot be told apart from F_p, so it mainly puts the calibration's model error into
the reported 1σ; the delay term lets the causal filter undo the sensor lag.

Noise levels come from the calibration run (`estimate_noise`): R from the residual's high-frequency
part, q by maximising the innovation likelihood, σ_b², τ_b from the filtered error on held-out data.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class ForceFilterParams:
    """Noise model of the push-force filter (SI units)."""

    meas_var: float  # R, N², white part of the static estimate's error
    accel_psd: float  # q, N²/s³, spectral density of F̈_p
    bias_var: float = 0.0  # σ_b², N², stationary variance of the calibration bias
    bias_tau: float = 5.0  # τ_b, s
    meas_lag: float = 0.0  # τ_m, s, delay of the measurement behind the true force

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def _transition(dt: float, p: ForceFilterParams) -> tuple[np.ndarray, np.ndarray]:
    """Discrete F and Q for one step of length dt."""
    F = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, np.exp(-dt / p.bias_tau)]])
    q = p.accel_psd
    Q = np.zeros((3, 3))
    Q[:2, :2] = q * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
    Q[2, 2] = p.bias_var * (1.0 - np.exp(-2.0 * dt / p.bias_tau))
    return F, Q


@dataclass(frozen=True)
class FilterOutput:
    """Filtered (or smoothed) F_p (N) with its 1σ (N), and the innovation log-likelihood."""

    mean: np.ndarray
    std: np.ndarray
    log_likelihood: float
    innovation: np.ndarray  # N, z_k − H x̂_k|k−1 (NaN where z is missing)
    innovation_var: np.ndarray  # N², S_k


class PushForceFilter:
    """Causal Kalman filter (and optional RTS smoother) of the static push-force estimate."""

    def __init__(self, params: ForceFilterParams) -> None:
        self.params = params

    def run(self, time: np.ndarray, z: np.ndarray, *, smooth: bool = False) -> FilterOutput:
        """Filter z (N) sampled at `time` (s, increasing); NaN samples are skipped (predict only)."""
        from filterpy.kalman import KalmanFilter

        p = self.params
        t = np.asarray(time, dtype=float)
        z = np.asarray(z, dtype=float)
        n = len(t)
        dts = np.diff(t, prepend=t[0] - (t[1] - t[0] if n > 1 else 0.01))
        mats = [_transition(float(d), p) for d in dts]
        Fs = [m[0] for m in mats]
        Qs = [m[1] for m in mats]
        kf = KalmanFilter(dim_x=3, dim_z=1)
        kf.H = np.array([[1.0, -p.meas_lag, 1.0]])
        kf.R = np.array([[p.meas_var]])
        finite = np.isfinite(z)
        z0 = float(z[finite][0]) if finite.any() else 0.0
        kf.x = np.array([[z0], [0.0], [0.0]])
        scale = max(p.meas_var, 1.0)
        kf.P = np.diag([scale + p.bias_var, 100.0 * scale, max(p.bias_var, 1e-9)])
        zs = [np.array([[v]]) if np.isfinite(v) else None for v in z]
        means, covs, means_p, covs_p = kf.batch_filter(zs, Fs=Fs, Qs=Qs)
        H = kf.H[0]
        innov = z - means_p[:, :, 0] @ H
        s = np.einsum("i,nij,j->n", H, covs_p, H) + p.meas_var
        ll = float(-0.5 * np.sum((np.log(2 * np.pi * s) + innov**2 / s)[finite]))
        if smooth:
            means, covs, _, _ = kf.rts_smoother(means, covs, Fs=Fs, Qs=Qs)
        return FilterOutput(mean=means[:, 0, 0], std=np.sqrt(np.maximum(covs[:, 0, 0], 0.0)), log_likelihood=ll,
                            innovation=innov, innovation_var=s)


def _steady_prior_covariance(F: np.ndarray, Q: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Steady-state prior covariance: the discrete Riccati equation (scipy), or its iteration if ill-posed."""
    from scipy.linalg import solve_discrete_are

    try:
        P = solve_discrete_are(F.T, H.T, Q, R)
        if np.all(np.isfinite(P)):
            return P
    except (ValueError, np.linalg.LinAlgError):
        pass
    P = Q + np.eye(len(F)) * float(R[0, 0])
    for _ in range(200000):
        S = float((H @ P @ H.T + R)[0, 0])
        Pn = F @ (P - P @ H.T @ H @ P / S) @ F.T + Q
        if np.max(np.abs(Pn - P)) <= 1e-12 * max(1.0, float(np.max(np.abs(P)))):
            return Pn
        P = Pn
    return P


def steady_state_log_likelihood(time: np.ndarray, z: np.ndarray, params: ForceFilterParams) -> float:
    """Innovation log-likelihood of z under the steady-state filter (median dt; fast, for noise fitting).

    The steady-state prior covariance P solves the discrete Riccati equation; the innovation sequence
    e_k = z_k − H·F·x̂_{k−1} is then a fixed linear filter of z (run with `scipy.signal.lfilter`), and
    ℓ = −½ Σ (log 2πS + e²/S) with S = H P Hᵀ + R. Equals the time-varying filter's ℓ once converged.
    """
    from scipy.signal import lfilter, ss2tf

    t = np.asarray(time, dtype=float)
    z = np.asarray(z, dtype=float)
    dt = float(np.median(np.diff(t)))
    F, Q = _transition(dt, params)
    H = np.array([[1.0, -params.meas_lag, 1.0]])
    R = np.array([[params.meas_var]])
    P = _steady_prior_covariance(F, Q, H, R)
    S = float((H @ P @ H.T + R)[0, 0])
    K = P @ H.T / S
    A = (np.eye(3) - K @ H) @ F
    # with s_k = x̂_{k−1}: s_{k+1} = A s_k + K z_k and the prediction of z_k is H F s_k, so the
    # predictions are the output of the state-space system (A, K, H F, 0) driven by z
    num, den = ss2tf(A, K, H @ F, np.zeros((1, 1)))
    e = z - (lfilter(num[0], den, z - z[0]) + z[0])  # DC gain of the predictor is 1
    burn = min(len(z) // 10, int(5.0 / dt))
    e = e[burn:]
    return float(-0.5 * np.sum(np.log(2 * np.pi * S) + e**2 / S))


def fit_accel_psd(time: np.ndarray, z: np.ndarray, base: ForceFilterParams, *, q_guess: float,
                  decades: float = 3.0) -> float:
    """q (N²/s³) maximising the innovation log-likelihood of z, searched in log10 q ± `decades`."""
    from dataclasses import replace

    from scipy.optimize import minimize_scalar

    def nll(log_q: float) -> float:
        return -steady_state_log_likelihood(time, z, replace(base, accel_psd=10.0**log_q))

    c = np.log10(max(q_guess, 1e-6))
    res = minimize_scalar(nll, bounds=(c - decades, c + decades), method="bounded", options={"xatol": 0.02})
    return float(10.0**res.x)


def hf_variance(residual: np.ndarray) -> float:
    """Variance of the white part of a residual: E[(Δ²r)²]/6 (second differences cancel slow parts)."""
    d = np.diff(np.asarray(residual, dtype=float), 2)
    d = d[np.isfinite(d)]
    return float(np.mean(d**2) / 6.0)


def correlation_time(x: np.ndarray, dt: float, lo: float = 0.5, hi: float = 30.0) -> float:
    """1/e crossing of the autocorrelation of x (s), clipped to [lo, hi]."""
    x = np.asarray(x, dtype=float) - np.mean(x)
    n = len(x)
    if n < 4 or not np.any(x):
        return lo
    f = np.fft.rfft(x, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[:n]
    ac /= ac[0]
    below = np.nonzero(ac < np.exp(-1.0))[0]
    tau = below[0] * dt if below.size else hi
    return float(np.clip(tau, lo, hi))


def estimate_noise(time: np.ndarray, z: np.ndarray, reference: np.ndarray, *, meas_lag: float,
                   validation: slice | None = None) -> ForceFilterParams:
    """Filter noise levels from a calibration run (no hand tuning).

    R: white part of z − reference (`hf_variance`). q: maximum innovation likelihood of z, searched
    around the reference's own second-difference statistics. σ_b², τ_b: on the held-out `validation`
    part, run the filter (without bias) and take the mean square of its error in excess of its own
    variance P_FF, and the correlation time of that error: the slow model error the filter cannot see.
    """
    from dataclasses import replace

    t = np.asarray(time, dtype=float)
    z = np.asarray(z, dtype=float)
    ref = np.asarray(reference, dtype=float)
    dt = float(np.median(np.diff(t)))
    R = max(hf_variance(z - ref), 1e-6)
    acc = np.diff(ref, 2) / dt**2
    q_guess = max(float(np.var(acc)) * dt, 1e-3)
    base = ForceFilterParams(meas_var=R, accel_psd=q_guess, bias_var=0.0, bias_tau=5.0, meas_lag=meas_lag)
    q = fit_accel_psd(t, z, base, q_guess=q_guess)
    base = replace(base, accel_psd=q)
    val = validation if validation is not None else slice(0, len(t))
    out = PushForceFilter(base).run(t[val], z[val])
    err = out.mean - ref[val]
    skip = min(len(err) // 10, int(1.0 / dt))  # initial transient of the filter
    err, var = err[skip:], out.std[skip:] ** 2
    # robust (median-based) mean square: a few badly fitted stretches should not inflate every 1σ
    bias_var = max(float(np.median(err**2) / 0.4549 - np.mean(var)), 0.0)
    return replace(base, bias_var=bias_var, bias_tau=correlation_time(err, dt))
