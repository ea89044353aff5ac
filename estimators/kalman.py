"""Kalman filter / RTS smoother for the pushing force, adaptive to steps (pile contact) and noise level.

filterpy (`KalmanFilter.predict/update`, `rts_smoother`) does the filtering; tcal wraps it in the typed
`PushForceFilter` and adds the step test, the re-run after a detected step and the R adaptation below.

State x = [F_p, Ḟ_p, m, b]: F_p follows a white-acceleration (constant-velocity) model with spectral
density q (N²/s³); m is the sensor chain's output, a first-order lag of F_p with time constant τ_m
(τ_m·ṁ + m = F_p: the pressure sensors are first-order lags and the map is linear in the pressures);
b is a slowly varying calibration bias, a first-order Gauss–Markov process (σ_b², τ_b). The measurement
is the calibrated static estimate z_k = m_k + b_k + v_k, v ~ N(0, R_k), R_k = R·s_k with s_k the optional
`meas_scale` (the pressure noise's gain into the estimate changes with the implement's posture). Discretised
exactly per step (Van Loan), so variable time steps are handled.

Adaptation (causal; what a controller could run):

* Step detection (pile contact: F_p jumps by c_p·v within a sample, paper eq. 5): a generalised
  likelihood-ratio test (Willsky & Jones 1976) for a jump of F_p at the start of step j = k − w + 1,
  from the innovations e_j..e_k. A unit jump leaves the signature γ_i in the innovations (propagated
  through Φ and the gains K); Ĵ = Σγe/S / Σγ²/S, and λ_k = (Σγe/S)² / Σγ²/S is χ²(1) without a jump.
  The window w = ⌈τ_m/dt⌉ + 1 covers the sensor lag, so the jump has shown ≥ 63 % before it is judged.
  If λ_k exceeds the threshold, the jump time becomes the one of largest λ in the window (ML time), the
  maximum-likelihood jump variance σ_J² = Ĵ² − var Ĵ is added to Q_j along Φ_j·e_F and the updates j..k
  are re-run (the outputs before k stay what they were: causal).
  Threshold: the (1 − α) quantile of λ on the calibration run (which has no steps), at least the
  χ²(1) quantile; the static map's short excursions give λ a heavier tail than χ²(1).
* Measurement noise: R is re-estimated by innovation covariance matching, R ← R + (e² − S)/(N_R·s_k),
  on the samples not inside a detected step, starting from the calibration run's R (which it also stays
  at when the input is decoded like the calibration run; a log resampled onto a grid by interpolation
  has less high-frequency noise). N_R = 2/ε² gives the R estimate a relative standard error ε = 10 %.
* RTS (`smooth=True`) runs over the forward pass's final Φ_k, Q_k (with the jump variances) and priors.

Noise levels come from the calibration run (`estimate_noise`): R from the residual's high-frequency
part, q by maximising the innovation likelihood, σ_b², τ_b from the slow band of the held-out error.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np
from filterpy.kalman import KalmanFilter

STEP_ALPHA = 1e-3  # false-alarm probability per sample of the step test (one per 10 s at 100 Hz)
R_REL_ERROR = 0.10  # relative standard error of the adapted R: window N_R = 2/ε² = 200 samples


@dataclass(frozen=True)
class ForceFilterParams:
    """Noise model of the push-force filter (SI units)."""

    meas_var: float  # R, N², white part of the static estimate's error
    accel_psd: float  # q, N²/s³, spectral density of F̈_p
    bias_var: float = 0.0  # σ_b², N², stationary variance of the calibration bias
    bias_tau: float = 5.0  # τ_b, s
    meas_lag: float = 0.0  # τ_m, s, first-order time constant of the sensor chain
    step_alpha: float = STEP_ALPHA  # α, false-alarm probability per sample of the step test (0: no step test)
    step_threshold: float = 0.0  # GLR threshold; 0: the χ²(1) quantile 1 − α (calibration sets the empirical one)
    adapt_r: bool = True  # re-estimate R from the innovations (covariance matching)

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict[str, float]) -> ForceFilterParams:
        kw: dict = {k: float(v) for k, v in d.items() if k != "adapt_r"}
        if "adapt_r" in d:
            kw["adapt_r"] = bool(d["adapt_r"])
        return cls(**kw)


def measurement_row(p: ForceFilterParams) -> np.ndarray:
    """H of z = m + b; without a sensor lag (τ_m = 0) z = F_p + b and m is an unused auxiliary state."""
    return np.array([0.0, 0.0, 1.0, 1.0]) if p.meas_lag > 0 else np.array([1.0, 0.0, 0.0, 1.0])


def _continuous(p: ForceFilterParams) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time A and white-noise spectral density Qc of the state [F, Ḟ, m, b]."""
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    tau = p.meas_lag if p.meas_lag > 0 else 1.0  # τ_m = 0: m is not observed (see `measurement_row`)
    A[2, 0], A[2, 2] = 1.0 / tau, -1.0 / tau
    A[3, 3] = -1.0 / p.bias_tau
    Qc = np.zeros((4, 4))
    Qc[1, 1] = p.accel_psd
    Qc[3, 3] = 2.0 * p.bias_var / p.bias_tau
    return A, Qc


def _transition(dt: float, p: ForceFilterParams) -> tuple[np.ndarray, np.ndarray]:
    """Discrete Φ and Q for one step of length dt (Van Loan: expm of the 8 × 8 block matrix)."""
    from scipy.linalg import expm

    A, Qc = _continuous(p)
    M = np.zeros((8, 8))
    M[:4, :4], M[:4, 4:], M[4:, 4:] = -A, Qc, A.T
    E = expm(M * dt)
    Phi = E[4:, 4:].T
    Q = Phi @ E[:4, 4:]
    return Phi, 0.5 * (Q + Q.T)


@dataclass(frozen=True)
class FilterOutput:
    """Filtered (or smoothed) F_p (N) with its 1σ (N), and the innovation log-likelihood."""

    mean: np.ndarray
    std: np.ndarray
    log_likelihood: float
    innovation: np.ndarray  # N, z_k − H x̂_k|k−1 (NaN where z is missing)
    innovation_var: np.ndarray  # N², S_k (of the final pass, i.e. with any step inflation)
    steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))  # indices of detected steps
    detected_at: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))  # sample k each was found at
    meas_var: np.ndarray = field(default_factory=lambda: np.zeros(0))  # N², R used at each sample
    step_statistic: np.ndarray = field(default_factory=lambda: np.zeros(0))  # λ_k, GLR of a jump at k − w + 1


class PushForceFilter:
    """Causal adaptive Kalman filter (and optional RTS smoother) of the static push-force estimate."""

    def __init__(self, params: ForceFilterParams) -> None:
        self.params = params

    def run(self, time: np.ndarray, z: np.ndarray, *, smooth: bool = False,
            meas_scale: np.ndarray | None = None) -> FilterOutput:
        """Filter z (N) sampled at `time` (s, increasing); NaN samples are skipped (predict only).

        `mean`/`std` without `smooth` are what the filter output at each sample in real time. A step
        detected at sample k (GLR over the window j..k, j = k − w + 1) re-runs the updates j..k with the
        jump variance added to Q_j; the RTS pass (`smooth`) runs over these final Φ_k, Q_k and priors.
        """
        p = self.params
        H = measurement_row(p)
        t = np.asarray(time, dtype=float)
        z = np.asarray(z, dtype=float)
        n = len(t)
        thr = step_threshold(p)
        dt_med = float(np.median(np.diff(t))) if n > 1 else 0.01
        w = step_window(p.meas_lag, dt_med)
        n_r = 2.0 / R_REL_ERROR**2
        R0 = float(p.meas_var)
        scl = np.ones(n) if meas_scale is None else np.asarray(meas_scale, dtype=float)
        if scl.shape != (n,) or not np.all(np.isfinite(scl) & (scl > 0)):
            raise ValueError(f"meas_scale must be {n} finite positive values")
        finite = np.isfinite(z)
        z0 = float(z[finite][0]) if finite.any() else 0.0
        scale = max(R0, 1.0)
        xp, Pp, Phis = np.zeros((n, 4)), np.zeros((n, 4, 4)), np.zeros((n, 4, 4))
        xs, Ps, Ks = np.zeros((n, 4)), np.zeros((n, 4, 4)), np.zeros((n, 4))
        innov, svar, rs, rb = np.full(n, np.nan), np.full(n, np.nan), np.zeros(n), np.zeros(n)
        out_mean, out_var, glr = np.zeros(n), np.zeros(n), np.zeros(n)
        steps: list[int] = []
        found: list[int] = []
        cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        Qs = np.zeros((n, 4, 4))
        Phis[0] = np.eye(4)
        xp[0] = np.array([z0, 0.0, z0, 0.0])
        Pp[0] = np.diag([scale + p.bias_var, 100.0 * scale, scale, max(p.bias_var, 1e-9)])

        kf = KalmanFilter(dim_x=4, dim_z=1)  # filterpy does every predict/update; tcal adds GLR and R adaptation
        kf.H = H[None, :]

        def update(k: int, R: float, adapt: bool) -> float:
            x, P = xp[k], Pp[k]
            if not finite[k]:
                xs[k], Ps[k], Ks[k] = x, P, 0.0
                innov[k], svar[k], rs[k], rb[k] = np.nan, np.nan, R * scl[k], R
                return R
            kf.x, kf.P = x.copy(), P.copy()
            kf.update(np.array([z[k]]), R=np.array([[R * scl[k]]]))
            e, s = float(kf.y[0]), float(kf.S[0, 0])
            xs[k], Ps[k], Ks[k] = kf.x, 0.5 * (kf.P + kf.P.T), kf.K[:, 0]
            innov[k], svar[k], rs[k], rb[k] = e, s, R * scl[k], R
            if adapt and p.adapt_r and k > 0:
                R = max(R + (e * e - s) / (n_r * scl[k]), 1e-3 * R0)
            return R

        def predict(k: int) -> None:
            kf.x, kf.P = xs[k - 1].copy(), Ps[k - 1].copy()
            kf.predict(F=Phis[k], Q=Qs[k])
            xp[k], Pp[k] = kf.x, kf.P

        def jump_glr(j: int, k: int) -> tuple[float, float, float]:
            """GLR of a jump of F_p at the start of step j from the innovations j..k: (stat, Ĵ, var Ĵ).

            A unit jump propagates as δ⁻_j = Φ_j e_F; each innovation sees γ_i = H δ⁻_i and the
            update removes K_i γ_i (δ⁺_i = δ⁻_i − K_i γ_i, δ⁻_{i+1} = Φ_{i+1} δ⁺_i). With white innovations
            of variance S_i, stat = (Σ γ e/S)² / Σ γ²/S ~ χ²(1) when there is no jump.
            """
            d = Phis[j][:, 0].copy()
            num = den = 0.0
            for i in range(j, k + 1):
                if finite[i]:
                    gam = float(H @ d)
                    num += gam * innov[i] / svar[i]
                    den += gam * gam / svar[i]
                    d = d - Ks[i] * gam
                if i < k:
                    d = Phis[i + 1] @ d
            if den <= 0:
                return 0.0, 0.0, np.inf
            return num * num / den, num / den, 1.0 / den

        last_step = 0
        R = update(0, R0, True)
        out_mean[0], out_var[0] = xs[0, 0], Ps[0, 0, 0]
        for k in range(1, n):
            dt = round(float(t[k] - t[k - 1]), 7)
            if dt not in cache:
                cache[dt] = _transition(dt, p)
            Phis[k], Qs[k] = cache[dt]
            predict(k)
            R = update(k, R, True)
            j = k - w + 1  # the jump time tested at k: the window j..k spans the sensor lag
            best = (*jump_glr(j, k), j) if j > last_step and j >= 1 else (0.0, 0.0, np.inf, j)
            glr[k] = best[0]
            if best[0] > thr:
                # the jump time: maximum likelihood over the window (a step detected through the lag may
                # fit a start one sample early about as well as the true one; the ML time is sharper)
                best = max(((*jump_glr(i, k), i) for i in range(j, k)), key=lambda b: b[0])
                _, jhat, var_j, j = best
                g = Phis[j][:, 0].copy()
                Qs[j] = Qs[j] + (jhat * jhat - var_j) * np.outer(g, g)  # ML jump variance (> 0: stat > 1)
                steps.append(j)
                found.append(k)
                last_step = j
                Rj = rb[j]
                Pp[j] = Phis[j] @ Ps[j - 1] @ Phis[j].T + Qs[j]
                update(j, Rj, False)
                for i in range(j + 1, k + 1):
                    predict(i)
                    update(i, Rj, False)
                R = Rj
            out_mean[k], out_var[k] = xs[k, 0], Ps[k, 0, 0]
        ok = finite & np.isfinite(svar)
        ll = float(-0.5 * np.sum(np.log(2 * np.pi * svar[ok]) + innov[ok] ** 2 / svar[ok]))
        if smooth and n > 1:
            # filterpy's RTS over the forward pass's final Φ_k, Q_k (its Fs[k], Qs[k] lead into step k).
            xsm, Psm, _, _ = kf.rts_smoother(xs.copy(), Ps.copy(), Fs=Phis, Qs=Qs)
            out_mean, out_var = xsm[:, 0].copy(), Psm[:, 0, 0].copy()
        return FilterOutput(mean=out_mean, std=np.sqrt(np.maximum(out_var, 0.0)), log_likelihood=ll,
                            innovation=innov, innovation_var=svar, steps=np.asarray(steps, dtype=int),
                            detected_at=np.asarray(found, dtype=int), meas_var=rs, step_statistic=glr)


def step_threshold(p: ForceFilterParams) -> float:
    """Threshold of the GLR step statistic: `step_threshold`, or the χ²(1) (1 − α) quantile; ∞ if α = 0."""
    from scipy.special import chdtri  # chdtri(k, a) = scipy.stats.chi2.isf(a, k), without scipy.stats

    if p.step_alpha <= 0:
        return float("inf")
    return float(p.step_threshold) if p.step_threshold > 0 else float(chdtri(1, p.step_alpha))


def step_window(meas_lag: float, dt: float) -> int:
    """Samples w of the step test's window: the step's signature through the sensor lag, ≥ 2 (one τ_m + 1)."""
    return int(max(2, np.ceil(meas_lag / dt) + 1)) if dt > 0 else 2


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
    ℓ = −½ Σ (log 2πS + e²/S) with S = H P Hᵀ + R. Equals the time-varying filter's ℓ once converged
    (without R adaptation and step detection, which this fixed model leaves out: it is for fitting q).
    """
    from scipy.signal import lfilter, ss2tf

    t = np.asarray(time, dtype=float)
    z = np.asarray(z, dtype=float)
    dt = float(np.median(np.diff(t)))
    F, Q = _transition(dt, params)
    Hm = measurement_row(params)[None, :]
    R = np.array([[params.meas_var]])
    P = _steady_prior_covariance(F, Q, Hm, R)
    S = float((Hm @ P @ Hm.T + R)[0, 0])
    K = P @ Hm.T / S
    A = (np.eye(4) - K @ Hm) @ F
    # with s_k = x̂_{k−1}: s_{k+1} = A s_k + K z_k and the prediction of z_k is H F s_k, so the
    # predictions are the output of the state-space system (A, K, H F, 0) driven by z
    num, den = ss2tf(A, K, Hm @ F, np.zeros((1, 1)))
    e = z - (lfilter(num[0], den, z - z[0]) + z[0])  # DC gain of the predictor is 1
    burn = min(len(z) // 10, int(5.0 / dt))
    e = e[burn:]
    return float(-0.5 * np.sum(np.log(2 * np.pi * S) + e**2 / S))


def fit_accel_psd(time: np.ndarray, z: np.ndarray, base: ForceFilterParams, *, q_guess: float,
                  decades: float = 3.0) -> float:
    """q (N²/s³) maximising the innovation log-likelihood of z, searched in log10 q ± `decades`."""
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


def empirical_step_threshold(time: np.ndarray, z: np.ndarray, params: ForceFilterParams,
                             meas_scale: np.ndarray | None = None) -> float:
    """GLR step threshold from a run without steps (the calibration run: the load-cell force is smooth).

    The (1 − α) quantile of the step statistic over the run (after a 1 s burn-in), at least the χ²(1)
    quantile: the static map's own short excursions (friction switching, heavy-tailed noise) make the
    statistic's tail heavier than χ²(1), and this keeps the false-alarm rate at α on real data.
    """
    if params.step_alpha <= 0:
        return 0.0
    t = np.asarray(time, dtype=float)
    off = replace(params, step_alpha=0.0)
    stat = PushForceFilter(off).run(t, np.asarray(z, dtype=float), meas_scale=meas_scale).step_statistic
    stat = stat[t >= t[0] + 1.0]
    base = step_threshold(replace(params, step_threshold=0.0))  # the χ²(1) quantile
    return max(base, float(np.quantile(stat, 1.0 - params.step_alpha))) if stat.size else base


BIAS_CUTOFF_HZ = 0.5  # Hz, the calibration bias b is the static map's error below this frequency


def slow_error_variance(residual: np.ndarray, dt: float, white_var: np.ndarray | float,
                        cutoff_hz: float = BIAS_CUTOFF_HZ) -> tuple[float, np.ndarray]:
    """(σ_b², slow part) of a static-map residual: its variance below `cutoff_hz` beyond the white noise's share.

    Zero-phase 2nd-order Butterworth low-pass (offline); the white noise (variance `white_var`, N², per
    sample or constant) leaks Σh² of itself through it (h the low-pass's impulse response), which is
    subtracted. This is the slow model error that no filter of z can tell from F_p (geometry, payload).
    """
    from scipy.signal import butter, sosfiltfilt

    r = np.asarray(residual, dtype=float)
    fs = 1.0 / dt
    if r.size < 30 or cutoff_hz >= 0.45 * fs:
        return 0.0, np.zeros_like(r)
    sos = butter(2, cutoff_hz, fs=fs, output="sos")
    slow = sosfiltfilt(sos, r)
    m = min(len(r), int(20 * fs / cutoff_hz)) | 1  # long enough for the impulse response to decay
    imp = np.zeros(m)
    imp[m // 2] = 1.0
    leak = float(np.sum(sosfiltfilt(sos, imp) ** 2)) * float(np.mean(white_var))
    return max(float(np.mean(slow**2)) - leak, 0.0), slow


def estimate_noise(time: np.ndarray, z: np.ndarray, reference: np.ndarray, *, meas_lag: float,
                   validation: slice | None = None, meas_scale: np.ndarray | None = None) -> ForceFilterParams:
    """Filter noise levels from a calibration run (no hand tuning).

    R: white part of z − reference (`hf_variance`), of (z − reference)/√s_k with `meas_scale` s_k (then R
    is the level at s = 1, and R_k = R·s_k). q: maximum innovation likelihood of z, searched
    around the reference's own second-difference statistics. Step threshold: `empirical_step_threshold`
    (the run has no steps). σ_b², τ_b: on the held-out `validation` part, the variance of the static
    error below `BIAS_CUTOFF_HZ` in excess of the white noise's share, and its correlation time
    (`slow_error_variance`): the slow model error the filter cannot see.
    """
    t = np.asarray(time, dtype=float)
    z = np.asarray(z, dtype=float)
    ref = np.asarray(reference, dtype=float)
    dt = float(np.median(np.diff(t)))
    scale = np.ones(len(t)) if meas_scale is None else np.asarray(meas_scale, dtype=float)
    R = max(hf_variance((z - ref) / np.sqrt(scale)), 1e-6)
    acc = np.diff(ref, 2) / dt**2
    q_guess = max(float(np.var(acc)) * dt, 1e-3)
    base = ForceFilterParams(meas_var=R, accel_psd=q_guess, bias_var=0.0, bias_tau=5.0, meas_lag=meas_lag)
    q = fit_accel_psd(t, z, base, q_guess=q_guess)
    base = replace(base, accel_psd=q)
    base = replace(base, step_threshold=empirical_step_threshold(t, z, base, scale))
    val = validation if validation is not None else slice(0, len(t))
    bias_var, slow = slow_error_variance(z[val] - ref[val], dt, R * scale[val])
    return replace(base, bias_var=bias_var, bias_tau=correlation_time(slow, dt))
