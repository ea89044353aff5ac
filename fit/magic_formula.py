"""Fit the Magic Formula (paper eq. 10) to slip/friction data, with 95 % intervals for B, C, D, E, κ*, μ*.

Two models:
- "none": μ(κ) = D·sin(C·atan(Bκ − E(Bκ − atan Bκ))) with constant coefficients (eq. 10; F_x = μ·F_z, eq. 11).
- "mf61": the MF 6.1 load dependence about FNOMIN, dfz = (Fz − FNOMIN)/FNOMIN:
  D(Fz) = pDx1 + pDx2·dfz, Kx = Fz·(pKx1 + pKx2·dfz)·exp(pKx3·dfz), B = Kx/(C·D·Fz), E = min(pEx1 + pEx2·dfz, 1)
  (Pacejka 2006, 4.E13–4.E16; pEx2 since s10: real tyres' curvature moves with load, G275 MSA pEx2 ≈ −3).

Bounded robust nonlinear least squares (scipy.optimize.least_squares, trf) from several data-driven
starts; constraints B > 0, C > 0, D > 0, E ≤ 1. Intervals from the Jacobian covariance (t quantile, delta
method for κ*, μ*) or from a seeded pairs bootstrap (BCa: bias-corrected and accelerated). κ*, μ* use
tcal.toolkit.tire (exact).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tcal.toolkit.errors import TcalError
from tcal.toolkit.tire import kappa_peak, mf_mu, mu_peak

LOSSES = ("linear", "soft_l1", "huber")
LOAD_MODELS = ("none", "mf61")
DERIVED = ("B", "C", "D", "E", "kappa_peak", "mu_peak")

_E_MIN, _E_MAX = -50.0, 1.0
_C_MAX = 2.0  # C > 2 would make μ change sign at large slip (μ(∞) = D·sin(Cπ/2) < 0): not a tyre
_TINY = 1e-9
_START_ROWS = 1000  # rows used for the multi-start stage on large data sets


# ------------------------------------------------------------------------------------------------ models


@dataclass(frozen=True)
class Model:
    """A parametrised μ(κ, dfz) with analytic Jacobian, box bounds and the map to (B, C, D, E) at dfz = 0."""

    name: str
    names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]

    @property
    def p(self) -> int:
        return len(self.names)


CONSTANT = Model("none", ("B", "C", "D", "E"), (_TINY, _TINY, _TINY, _E_MIN), (1e3, _C_MAX, 10.0, _E_MAX))
MF61 = Model("mf61", ("C", "E", "PDX1", "PDX2", "PKX1", "PKX2", "PKX3", "PEX2"),
             (_TINY, _E_MIN, _TINY, -10.0, _TINY, -1e3, -20.0, -50.0),
             (_C_MAX, _E_MAX, 10.0, 10.0, 1e4, 1e3, 20.0, 50.0))


def _bcde(model: Model, theta: np.ndarray, dfz: np.ndarray | float) -> tuple[Any, Any, Any, Any]:
    """B, C, D, E of eq. 10 at relative load dfz (arrays broadcast over the last axis of theta)."""
    if model is CONSTANT:
        return theta[0], theta[1], theta[2], theta[3]
    c, e, pd1, pd2, pk1, pk2, pk3, pe2 = theta
    d = pd1 + pd2 * dfz
    b = (pk1 + pk2 * dfz) * np.exp(pk3 * dfz) / (c * d)
    return b, c, d, np.minimum(e + pe2 * dfz, _E_MAX)  # Ex ≤ 1 as a .tir is evaluated (Pacejka 4.E14)


def predict(model: Model, theta: np.ndarray, kappa: np.ndarray, dfz: np.ndarray | float = 0.0) -> np.ndarray:
    """μ(κ) of the model (eq. 10 with the model's B, C, D, E)."""
    b, c, d, e = _bcde(model, theta, dfz)
    return mf_mu(kappa, b, c, d, e)


def _eq10_partials(b: Any, c: Any, d: Any, e: Any, kappa: np.ndarray) -> tuple[Any, tuple[Any, Any, Any, Any]]:
    """μ of eq. 10 and its analytic partial derivatives (∂μ/∂B, ∂μ/∂C, ∂μ/∂D, ∂μ/∂E), broadcast."""
    bk = b * kappa
    atbk = np.arctan(bk)
    phi = bk - e * (bk - atbk)
    at = np.arctan(phi)
    s, co = np.sin(c * at), np.cos(c * at)
    g = d * co * c / (1.0 + phi * phi)
    return d * s, (g * kappa * ((1.0 - e) + e / (1.0 + bk * bk)), d * co * at, s, -g * (bk - atbk))


def jacobian(model: Model, theta: np.ndarray, kappa: np.ndarray, dfz: np.ndarray | float = 0.0) -> np.ndarray:
    """Analytic ∂μ/∂θ of eq. 10 (n × p), chain rule through B(θ), D(θ) for the mf61 model."""
    b, c, d, e = _bcde(model, theta, dfz)
    _, (dmu_db, dmu_dc, dmu_dd, dmu_de) = _eq10_partials(b, c, d, e, kappa)
    if model is CONSTANT:
        return np.column_stack([dmu_db, dmu_dc, dmu_dd, dmu_de])
    _, e0, _, _, pk1, pk2, pk3, pe2 = theta
    dfz = np.broadcast_to(dfz, np.shape(kappa))
    ex = np.exp(pk3 * dfz)
    db_dpk1 = ex / (c * d)
    dpd = dmu_dd - dmu_db * b / d  # ∂μ/∂D with B's 1/D dependence
    dmu_de = np.where(e0 + pe2 * dfz < _E_MAX, dmu_de, 0.0)  # clipped at Ex = 1: flat
    cols = [dmu_dc - dmu_db * b / c, dmu_de, dpd, dpd * dfz, dmu_db * db_dpk1, dmu_db * db_dpk1 * dfz,
            dmu_db * b * dfz, dmu_de * dfz]
    return np.column_stack(cols)


def derived(model: Model, theta: np.ndarray) -> np.ndarray:
    """(B, C, D, E, κ*, μ*) at the nominal load (dfz = 0); κ*, μ* exact (tcal.toolkit.tire)."""
    b, c, d, e = (float(v) for v in _bcde(model, np.asarray(theta, dtype=float), 0.0))
    return np.array([b, c, d, e, float(kappa_peak(b, c, e)), float(mu_peak(b, c, d, e))])


# ------------------------------------------------------------------------------------------- fitting core


def _psi_prime(loss: str, r: np.ndarray, f_scale: float) -> np.ndarray:
    """dψ/dr of the estimating function ψ(r) = ρ'(z)·r, z = (r/f_scale)², for scipy's losses.

    soft_l1: ψ = r/√(1 + z) → ψ' = (1 + z)^(−3/2); huber: ψ = r (|r| ≤ f), f·sign r beyond → ψ' = 1 or 0.
    """
    z = (r / f_scale) ** 2
    if loss == "soft_l1":
        return (1.0 + z) ** -1.5
    if loss == "huber":
        return np.where(z <= 1.0, 1.0, 0.0)
    return np.ones_like(r)


def _psi(loss: str, r: np.ndarray, f_scale: float) -> np.ndarray:
    """ψ(r) = ρ'(z)·r: the residual as the robust loss sees it."""
    z = (r / f_scale) ** 2
    if loss == "soft_l1":
        return r / np.sqrt(1.0 + z)
    if loss == "huber":
        return np.where(z <= 1.0, r, f_scale * np.sign(r))
    return r


def _solve(model: Model, theta0: np.ndarray, kappa: np.ndarray, mu: np.ndarray, dfz: np.ndarray | float,
           loss: str, f_scale: float, tol: float = 1e-12) -> tuple[np.ndarray, float]:
    """One bounded least-squares run; returns (θ, cost)."""
    from scipy.optimize import least_squares

    lo, hi = np.array(model.lower), np.array(model.upper)
    x0 = np.clip(np.asarray(theta0, dtype=float), lo + 1e-12 * (1 + np.abs(lo)), hi - 1e-12 * (1 + np.abs(hi)))

    def fun(th: np.ndarray) -> np.ndarray:
        return predict(model, th, kappa, dfz) - mu

    def jac(th: np.ndarray) -> np.ndarray:
        return jacobian(model, th, kappa, dfz)

    with np.errstate(all="ignore"):
        res = least_squares(fun, x0, jac=jac, bounds=(lo, hi), loss=loss, f_scale=f_scale, method="trf",
                            x_scale="jac", xtol=tol, ftol=tol, gtol=tol, max_nfev=400)
    cost = float(res.cost) if np.isfinite(res.cost) else np.inf
    return res.x, cost


def refit_mu(kappa: np.ndarray, mu: np.ndarray, theta0: np.ndarray, *, tol: float = 1e-8) -> tuple[np.ndarray, float]:
    """Eq. 10 refitted from `theta0` by one bounded least-squares run (no multi-start): (θ, Σ residual²).

    For many fits of slightly changed data, e.g. replay's search of the dynamic radius.
    """
    th, cost = _solve(CONSTANT, theta0, np.asarray(kappa, float), np.asarray(mu, float), 0.0, "linear", 1.0, tol=tol)
    return th, 2.0 * cost


def starting_values(kappa: np.ndarray, mu: np.ndarray) -> list[np.ndarray]:
    """Several (B, C, D, E) starts from the data: peak height and position, initial slope.

    The data are folded with the odd symmetry of eq. 10 (|κ|, sign(κ)·μ), so braking-side slips count too.
    """
    ka = np.abs(kappa)
    ma = np.sign(kappa) * mu
    order = np.argsort(ka)
    ka, ma = ka[order], ma[order]
    nb = int(np.clip(len(ka) // 8, 3, 25))
    edges = np.unique(np.quantile(ka, np.linspace(0, 1, nb + 1)))
    centers, meds = [], []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (ka >= lo) & (ka <= hi)
        if sel.any():
            centers.append(float(np.median(ka[sel])))
            meds.append(float(np.median(ma[sel])))
    meds_a, centers_a = np.array(meds), np.array(centers)
    i = int(np.argmax(meds_a))
    d0 = float(meds_a[i])
    if not d0 > 0:
        raise TcalError("no positive friction in the data: μ·sign(κ) ≤ 0 everywhere (check the sign of fx "
                        "against slip_ratio)")
    kp0 = max(float(centers_a[i]), 1e-3)
    small = (ka > 0) & (ka <= max(kp0 / 3.0, ka[min(4, len(ka) - 1)]))
    k0 = float(np.sum(ka[small] * ma[small]) / np.sum(ka[small] ** 2)) if small.sum() >= 2 else 3.0 * d0 / kp0
    starts = []
    for c in (1.2, 1.5, 1.9):
        for e in (-1.0, 0.0, 0.6):
            x_star = float(kappa_peak(1.0, c, e))
            cands = [x_star / kp0]
            if k0 > 0:
                cands.append(k0 / (c * d0))
            for b in cands:
                if np.isfinite(b) and b > 0:
                    starts.append(np.array([b, c, d0, e]))
    return starts


@dataclass
class FitResult:
    """A fit: model, θ, its covariance, (B, C, D, E, κ*, μ*) at FNOMIN with 95 % intervals, and goodness of fit."""

    model: Model
    theta: np.ndarray
    cov: np.ndarray
    values: dict[str, float]
    ci95: dict[str, list[float]]
    rmse: float
    r2: float
    n: int
    loss: str
    f_scale: float
    fnomin: float | None
    ci_method: str
    at_bound: list[str] = field(default_factory=list)
    theta_ci95: dict[str, list[float]] = field(default_factory=dict)
    bootstrap: int = 0
    seed: int | None = None
    boot_failures: int = 0
    slip_max: float = float("inf")  # largest |κ| in the data (the fit folds braking onto traction)

    @property
    def peak_in_data(self) -> bool:
        """Whether κ* lies inside the measured slip range; if not, κ*, μ* are extrapolations with no upper bound."""
        return bool(np.isfinite(self.values["kappa_peak"]) and self.values["kappa_peak"] <= self.slip_max)

    def mu(self, kappa: np.ndarray, fz: np.ndarray | float | None = None) -> np.ndarray:
        """Fitted μ(κ) (at Fz for the mf61 model; at FNOMIN when fz is None)."""
        return predict(self.model, self.theta, np.asarray(kappa, dtype=float), self._dfz(fz))

    def _dfz(self, fz: np.ndarray | float | None) -> np.ndarray | float:
        if self.model is CONSTANT or fz is None or self.fnomin is None:
            return 0.0
        return (np.asarray(fz, dtype=float) - self.fnomin) / self.fnomin

    def band(self, kappa: np.ndarray, fz: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Pointwise 95 % confidence band of μ(κ) by the delta method."""
        from scipy.special import stdtrit  # = scipy.stats.t.ppf, without importing scipy.stats

        kappa = np.asarray(kappa, dtype=float)
        jac = jacobian(self.model, self.theta, kappa, self._dfz(fz))
        var = np.einsum("ij,jk,ik->i", jac, self.cov, jac)
        half = stdtrit(max(self.n - self.model.p, 1), 0.975) * np.sqrt(np.maximum(var, 0.0))
        m = self.mu(kappa, fz)
        return m - half, m + half

    def to_dict(self) -> dict[str, Any]:
        """The contract §5 keys (B, C, D, E, kappa_peak, mu_peak, rmse, r2, n, ci95) plus provenance extras.

        `load_coefficients` always holds the .tir names (PCX1, PDX1, PDX2, PEX1, PKX1–3) so the fit can be
        written as a .tir or evaluated at any load by tcal.fit.tire_io.load_tire.
        """
        out: dict[str, Any] = {k: self.values[k] for k in DERIVED}
        out.update(rmse=self.rmse, r2=self.r2, n=self.n, ci95=self.ci95)
        out["peak_in_data"] = self.peak_in_data
        if not self.peak_in_data:  # the headline is the absence of a peak, not an extrapolated number
            out["kappa_peak_extrapolated"], out["mu_peak_extrapolated"] = out["kappa_peak"], out["mu_peak"]
            out["kappa_peak"] = out["mu_peak"] = None
            out["peak_note"] = (f"no peak within the measured slip range (|κ| ≤ {self.slip_max:.4g}): κ* and μ* "
                                "have no upper bound")
        if self.model is CONSTANT:
            b, c, d, e = (float(v) for v in self.theta)
            coeffs = {"PCX1": c, "PDX1": d, "PDX2": 0.0, "PEX1": e, "PKX1": b * c * d, "PKX2": 0.0, "PKX3": 0.0,
                      "PEX2": 0.0}
        else:
            coeffs = dict(zip(("PCX1", "PEX1", "PDX1", "PDX2", "PKX1", "PKX2", "PKX3", "PEX2"),
                              (float(v) for v in self.theta), strict=True))
        out.update(
            rmse_unit="friction coefficient (Fx/Fz)", loss=self.loss, f_scale=self.f_scale,
            load_model=self.model.name, fnomin=self.fnomin, load_coefficients=coeffs,
            parameters=dict(zip(self.model.names, map(float, self.theta), strict=True)),
            parameters_ci95=self.theta_ci95, ci_method=self.ci_method, bootstrap=self.bootstrap, seed=self.seed,
            bootstrap_failures=self.boot_failures, at_bound=self.at_bound,
            kappa_peak_method="exact (tcal.toolkit.tire.kappa_peak of eq. 10 at FNOMIN)",
        )
        return out


def _covariance(model: Model, theta: np.ndarray, kappa: np.ndarray, mu: np.ndarray, dfz: np.ndarray | float,
                loss: str, f_scale: float) -> np.ndarray:
    """Covariance of θ: s²(JᵀJ)⁻¹ for linear loss; for robust losses the M-estimator sandwich
    A⁻¹BA⁻¹ with A = Jᵀdiag(ψ')J, B = Jᵀdiag(ψ²)J (Huber 1981), scaled by n/(n − p). Pseudo-inverse if singular."""
    jac = jacobian(model, theta, kappa, dfz)
    r = predict(model, theta, kappa, dfz) - mu
    n, p = jac.shape
    if loss == "linear":
        s2 = float(r @ r) / max(n - p, 1)
        return s2 * np.linalg.pinv(jac.T @ jac, rcond=1e-13)
    a_inv = np.linalg.pinv(jac.T @ (jac * _psi_prime(loss, r, f_scale)[:, None]), rcond=1e-13)
    psi = _psi(loss, r, f_scale)
    b = jac.T @ (jac * (psi * psi)[:, None])
    return a_inv @ b @ a_inv * n / max(n - p, 1)


def _derived_cov(model: Model, theta: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Delta-method variances of (B, C, D, E, κ*, μ*) by central differences of `derived`.

    Returns the diagonal; a quantity that is not finite at θ ± h (κ* = ∞ when C ≤ 1) gets variance ∞.
    """
    p = model.p
    g = np.zeros((len(DERIVED), p))
    lo, hi = np.array(model.lower), np.array(model.upper)
    for j in range(p):
        h = 1e-6 * max(abs(theta[j]), 1e-3)
        tp, tm = theta.copy(), theta.copy()
        tp[j] = min(theta[j] + h, hi[j])
        tm[j] = max(theta[j] - h, lo[j])
        with np.errstate(invalid="ignore"):
            g[:, j] = (derived(model, tp) - derived(model, tm)) / (tp[j] - tm[j])
    bad = ~np.all(np.isfinite(g), axis=1)
    g[bad] = 0.0
    var = np.einsum("ij,jk,ik->i", g, cov, g)
    var[bad] = np.inf
    return var


def _delta_intervals(model: Model, theta: np.ndarray, cov: np.ndarray, n: int) -> dict[str, list[float]]:
    """t-intervals of (B, C, D, E, κ*, μ*); κ* is unbounded above when the C interval reaches C ≤ 1
    (no interior peak cannot be excluded), and when κ* itself is infinite."""
    from scipy.special import stdtrit  # = scipy.stats.t.ppf, without importing scipy.stats

    tq = float(stdtrit(max(n - model.p, 1), 0.975))
    vals = derived(model, theta)
    se = np.sqrt(np.maximum(_derived_cov(model, theta, cov), 0.0))
    out = {}
    with np.errstate(invalid="ignore"):
        for i, name in enumerate(DERIVED):
            out[name] = [float(vals[i] - tq * se[i]), float(vals[i] + tq * se[i])]
    for name in ("B", "C", "D", "kappa_peak", "mu_peak"):
        out[name][0] = max(out[name][0], 0.0) if np.isfinite(out[name][0]) else 0.0
    out["E"][1] = min(out["E"][1], 1.0)
    if out["C"][0] <= 1.0 or not np.isfinite(vals[4]):
        out["kappa_peak"][1] = float("inf")
    return out


# --------------------------------------------------------------------------------- profile likelihood
PROFILED = ("B", "C", "E", "kappa_peak")
_KSTAR_SEARCH = 50.0  # the κ* profile looks up to this many times the largest measured |κ| (else: no bound)


def _profile_solver(j: int, kappa: np.ndarray, mu: np.ndarray) -> Callable[[float, np.ndarray],
                                                                           tuple[np.ndarray, float]]:
    """solve(value, free0) → (free parameters, Σr²) of eq. 10 with one quantity held at `value`: θ_j
    (j = 0..3: B, C, D, E; analytic Jacobian) or, j = 4, κ* (B = x*(C, E)/κ*, C ∈ (1, 2], free C, D, E)."""
    from scipy.optimize import least_squares

    lo_all, hi_all = np.array(CONSTANT.lower), np.array(CONSTANT.upper)
    if j < 4:
        idx = [i for i in range(4) if i != j]
        lo, hi = lo_all[idx], hi_all[idx]

        def full(x: np.ndarray, v: float) -> np.ndarray:
            th = np.empty(4)
            th[idx], th[j] = x, v
            return th

        def solve(v: float, x0: np.ndarray) -> tuple[np.ndarray, float]:
            x0 = np.clip(x0, lo + 1e-12 * (1 + np.abs(lo)), hi - 1e-12 * (1 + np.abs(hi)))
            with np.errstate(all="ignore"):
                r = least_squares(lambda x: predict(CONSTANT, full(x, v), kappa) - mu, x0,
                                  jac=lambda x: jacobian(CONSTANT, full(x, v), kappa)[:, idx], bounds=(lo, hi),
                                  method="trf", x_scale="jac", xtol=1e-8, ftol=1e-8, gtol=1e-8, max_nfev=200)
            return r.x, 2.0 * float(r.cost)
        return solve
    lo = np.array([1.0 + 1e-6, lo_all[2], lo_all[3]])
    hi = np.array([hi_all[1], hi_all[2], 1.0 - 1e-6])

    def theta_of(x: np.ndarray, ks: float) -> np.ndarray:
        return np.array([float(kappa_peak(1.0, x[0], x[2])) / ks, x[0], x[1], x[2]])

    def solve_k(ks: float, x0: np.ndarray) -> tuple[np.ndarray, float]:
        x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
        with np.errstate(all="ignore"):
            r = least_squares(lambda x: predict(CONSTANT, theta_of(x, ks), kappa) - mu, x0, bounds=(lo, hi),
                              method="trf", x_scale="jac", xtol=1e-8, ftol=1e-8, gtol=1e-8, max_nfev=300)
        return r.x, 2.0 * float(r.cost)
    return solve_k


def _profile_end(solve: Callable[[float, np.ndarray], tuple[np.ndarray, float]], x_hat: float, free: np.ndarray,
                 first: float, bound: float, side: int, ssr_min: float, s2: float, tq: float) -> float | None:
    """Where the signed-root profile deviance √((SSR(x) − SSR_min)/s²) reaches the t quantile on one side of
    the estimate: march out from the delta-method end `first` (steps × 1.8) until it is passed, then regula
    falsi (Illinois) inside the bracket to 1 % of t. The profile of eq. 10 need not be monotone (a second
    basin along the C–E ridge), so it is bracketed first. `bound` when it stays below up to the bound; None
    when a solve fails or nothing is found within 25 steps (the caller keeps the delta end)."""
    def dev(x: float, x0: np.ndarray) -> tuple[float, np.ndarray]:
        fr, ssr = solve(x, x0)
        return (float(np.sqrt(max(ssr - ssr_min, 0.0) / s2)) if np.isfinite(ssr) else float("nan")), fr

    a, ra, h = x_hat, 0.0, abs(first - x_hat)
    x = first
    for _ in range(25):
        x = max(x, bound) if side < 0 else min(x, bound)
        r, fr = dev(x, free)
        if not np.isfinite(r):
            return None
        if r >= tq:
            break
        a, ra, free = x, r, fr
        if x == bound:
            return bound
        h *= 1.8
        x = x_hat + side * h
    else:
        return None
    b, rb = x, r
    fa, fb = ra - tq, rb - tq
    c = b
    for _ in range(20):
        if abs(fb) <= 0.01 * tq:
            return b
        c = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
        rc, frc = dev(c, free)
        if not np.isfinite(rc):
            return None
        fc = rc - tq
        if abs(fc) <= 0.01 * tq:
            return c
        if fc > 0:  # outside: the new outer end; Illinois halves the kept end's weight
            b, fb, fa = c, fc, 0.5 * fa
        else:
            a, fa, free = c, fc, frc
    return c


def profile_intervals(theta: np.ndarray, kappa: np.ndarray, mu: np.ndarray, ci: dict[str, list[float]]
                      ) -> dict[str, list[float]]:
    """95 % profile-likelihood intervals of B, C, E and κ* for eq. 10 fitted by least squares (constant
    coefficients): {θ : SSR_prof(θ) ≤ SSR_min·(1 + t²/(n − p))}, t the 0.975 quantile with n − p dof.

    The C–E–B ridge of eq. 10 is curved: the delta method's ellipse covered B, C, E in 87–88 % of a family of
    surfaces (κ* 0.12–0.6, E −1…0.9, 3 % noise), and the rule "C interval reaches 1 → κ* unbounded" gave κ*
    no upper bound in 16 % of them although the data showed the peak (docs/fit.md). Starts from `ci` (the delta
    intervals) and keeps an end of it where the profile search does not settle. κ*'s upper end is ∞ when the
    profile stays below the threshold up to 50 × the largest measured |κ| (no peak can be excluded)."""
    from scipy.special import stdtrit

    theta = np.asarray(theta, dtype=float)
    n, p = kappa.size, CONSTANT.p
    ssr_min = float(np.sum((predict(CONSTANT, theta, kappa) - mu) ** 2))
    if n <= p or not ssr_min > 0:
        return ci
    s2, tq = ssr_min / (n - p), float(stdtrit(n - p, 0.975))
    lo_all, hi_all = np.array(CONSTANT.lower), np.array(CONSTANT.upper)
    ks_hat = float(kappa_peak(theta[0], theta[1], theta[3]))
    out = {k: list(v) for k, v in ci.items()}
    for name in PROFILED:
        if name == "kappa_peak":
            if not (np.isfinite(ks_hat) and theta[1] > 1.0):
                continue
            j, x_hat, free = 4, ks_hat, theta[[1, 2, 3]]
            bounds = (1e-9, _KSTAR_SEARCH * float(np.max(np.abs(kappa))))
        else:
            j = CONSTANT.names.index(name)
            x_hat, free = float(theta[j]), np.delete(theta, j)
            bounds = (float(lo_all[j]), float(hi_all[j]))
        solve = _profile_solver(j, kappa, mu)
        step = max(abs(x_hat) * 1e-3, 1e-6)
        for k, side in enumerate((-1, 1)):
            d_end = ci[name][k]
            first = d_end if np.isfinite(d_end) and (d_end - x_hat) * side > step else x_hat + side * max(
                abs(x_hat) * 0.2, 1e-3)
            end = _profile_end(solve, x_hat, free, first, bounds[k], side, ssr_min, s2, tq)
            if end is None:
                continue
            if name == "kappa_peak" and end == bounds[k]:  # no bound found: 0 below, ∞ above
                end = 0.0 if side < 0 else float("inf")
            out[name][k] = float(end)
    return out


def _theta_intervals(model: Model, theta: np.ndarray, cov: np.ndarray, n: int) -> dict[str, list[float]]:
    from scipy.special import stdtrit  # = scipy.stats.t.ppf, without importing scipy.stats

    tq = float(stdtrit(max(n - model.p, 1), 0.975))
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return {name: [float(theta[j] - tq * se[j]), float(theta[j] + tq * se[j])] for j, name in enumerate(model.names)}


def _jac_batch(theta: np.ndarray, kappa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """μ and ∂μ/∂(B, C, D, E) of eq. 10 for m parameter rows against m κ rows: (m, n) and (m, n, 4)."""
    mu, partials = _eq10_partials(*(theta[:, j:j + 1] for j in range(4)), kappa)
    return mu, np.stack(partials, axis=-1)


def solve_batch(theta0: np.ndarray, kappa: np.ndarray, mu: np.ndarray, iters: int = 100,
                tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares eq. 10 fits of m data sets at once (rows of `kappa`, `mu`), all started at `theta0`.

    Levenberg–Marquardt with a per-row damping, steps projected onto CONSTANT's box; it replaces one
    scipy.optimize.least_squares call per bootstrap resample (same minimum, checked in the tests, ~50× faster).
    Returns (θ of shape (m, 4), converged flags).
    """
    m = kappa.shape[0]
    lo, hi = np.array(CONSTANT.lower), np.array(CONSTANT.upper)
    th = np.tile(np.clip(np.asarray(theta0, dtype=float), lo, hi), (m, 1))
    lam = np.full(m, 1e-3)
    done = np.zeros(m, dtype=bool)
    with np.errstate(all="ignore"):
        pred, jac = _jac_batch(th, kappa)
        r = pred - mu
        cost = np.einsum("ij,ij->i", r, r)
        for _ in range(iters):
            jt = jac.transpose(0, 2, 1)
            jtj = jt @ jac
            grad = (jt @ r[:, :, None])[:, :, 0]
            diag = np.einsum("mii->mi", jtj)
            a = jtj + lam[:, None, None] * (np.eye(4) * np.maximum(diag, 1e-12)[:, :, None])
            try:
                step = -np.linalg.solve(a, grad[:, :, None])[:, :, 0]
            except np.linalg.LinAlgError:
                step = -np.stack([np.linalg.lstsq(ai, gi, rcond=None)[0] for ai, gi in zip(a, grad, strict=True)])
            cand = np.clip(th + step, lo + 1e-12, hi)
            p_c, j_c = _jac_batch(cand, kappa)
            r_c = p_c - mu
            c_c = np.einsum("ij,ij->i", r_c, r_c)
            ok = np.isfinite(c_c) & (c_c <= cost) & ~done
            small = ok & (((cost - c_c) <= tol * np.maximum(cost, 1e-300))
                          | np.all(np.abs(cand - th) <= 1e-10 * (1.0 + np.abs(th)), axis=1))
            th[ok], r[ok], jac[ok] = cand[ok], r_c[ok], j_c[ok]
            cost = np.where(ok, c_c, cost)
            lam = np.where(ok, np.maximum(lam / 3.0, 1e-12), np.minimum(lam * 8.0, 1e12))
            done |= small | (lam >= 1e12)
            if done.all():
                break
    return th, done & np.isfinite(cost)


def _influence(model: Model, theta: np.ndarray, kappa: np.ndarray, mu: np.ndarray, dfz: np.ndarray | float,
               loss: str, f_scale: float) -> np.ndarray:
    """Empirical influence of each row on (B, C, D, E, κ*, μ*), n × 6 (infinitesimal jackknife):
    L_i ∝ −∇g·A⁻¹ J_iᵀ ψ(r_i) with A = Jᵀdiag(ψ')J; a column with a non-finite gradient is NaN."""
    jac = jacobian(model, theta, kappa, dfz)
    r = predict(model, theta, kappa, dfz) - mu
    a_inv = np.linalg.pinv(jac.T @ (jac * _psi_prime(loss, r, f_scale)[:, None]), rcond=1e-13)
    lt = -(jac * _psi(loss, r, f_scale)[:, None]) @ a_inv.T  # n × p
    g = np.zeros((len(DERIVED), model.p))
    lo, hi = np.array(model.lower), np.array(model.upper)
    for j in range(model.p):
        h = 1e-6 * max(abs(theta[j]), 1e-3)
        tp, tm = theta.copy(), theta.copy()
        tp[j], tm[j] = min(theta[j] + h, hi[j]), max(theta[j] - h, lo[j])
        with np.errstate(invalid="ignore"):
            g[:, j] = (derived(model, tp) - derived(model, tm)) / (tp[j] - tm[j])
    out = lt @ g.T
    out[:, ~np.all(np.isfinite(g), axis=1)] = np.nan
    return out


def _bca_interval(samples: np.ndarray, estimate: float, influence: np.ndarray) -> list[float]:
    """Bias-corrected and accelerated 95 % interval (Efron 1987): z0 from the share of resamples below the
    estimate, acceleration a = ΣL³ / (6 (ΣL²)^1.5) from the influence values; percentile if a is unknown."""
    from scipy.stats import norm

    s = np.sort(samples[~np.isnan(samples)])
    if s.size == 0 or not np.isfinite(estimate):
        return _order_interval(samples)
    below = (np.sum(s < estimate) + 0.5 * np.sum(s == estimate)) / s.size
    below = min(max(below, 0.5 / s.size), 1.0 - 0.5 / s.size)
    z0 = float(norm.ppf(below))
    acc = 0.0
    if np.all(np.isfinite(influence)):
        ss = float(np.sum(influence ** 2))
        acc = float(np.sum(influence ** 3)) / (6.0 * ss ** 1.5) if ss > 0 else 0.0
    out = []
    for q in (0.025, 0.975):
        z = z0 + float(norm.ppf(q))
        alpha = float(norm.cdf(z0 + z / (1.0 - acc * z))) if 1.0 - acc * z > 0 else (0.0 if q < 0.5 else 1.0)
        pos = alpha * (s.size - 1)
        out.append(float(s[int(np.floor(pos))] if q < 0.5 else s[int(np.ceil(pos))]))
    return out


def _order_interval(samples: np.ndarray) -> list[float]:
    """Percentile 95 % interval by order statistics (safe with ±inf samples)."""
    s = np.sort(samples[~np.isnan(samples)])
    if s.size == 0:
        return [float("nan"), float("nan")]
    lo = s[int(np.floor(0.025 * (s.size - 1)))]
    hi = s[int(np.ceil(0.975 * (s.size - 1)))]
    return [float(lo), float(hi)]


def _multistart(starts: list[np.ndarray], kappa: np.ndarray, mu: np.ndarray, sub: np.ndarray | None, loss: str,
                f_scale: float) -> list[tuple[np.ndarray, float]]:
    """Fit eq. 10 loosely from every start (on rows `sub` if given), then polish the best two tightly on all
    rows; sorted by cost."""
    ks, ms = (kappa, mu) if sub is None else (kappa[sub], mu[sub])
    trials = sorted((_solve(CONSTANT, th0, ks, ms, 0.0, loss, f_scale, tol=1e-6) for th0 in starts),
                    key=lambda tc: tc[1])
    return sorted((_solve(CONSTANT, th, kappa, mu, 0.0, loss, f_scale) for th, _ in trials[:2]),
                  key=lambda tc: tc[1])


MU_MAX = 3.0  # no tyre on any surface reaches |μ| = 3; larger values are a units or column mistake


def check_friction_data(kappa: np.ndarray, mu: np.ndarray, from_forces: bool, label: str) -> None:
    """TcalError naming the likely cause when μ cannot be a friction coefficient: |μ| > 3 (fx/fz swapped,
    μ in percent) or μ against the sign of the slip on most rows (fx sign convention reversed)."""
    amax = float(np.max(np.abs(mu)))
    if amax > MU_MAX:
        q = float(np.quantile(np.abs(mu), 0.9))
        if from_forces:
            cause = ("fx and fz columns swapped?" if q > 1.5 else "forces in different units (kN vs N), "
                     "or a few fz values near 0?")
        else:
            cause = "μ in percent (divide by 100)?" if q > 5 else "a units mistake or a few wild rows?"
        i = int(np.argmax(np.abs(mu)))
        raise TcalError(f"|μ| = Fx/Fz reaches {amax:.4g} (row {i} of the usable rows; 90 % of rows up to {q:.3g}), "
                        f"more than any tyre can grip (> {MU_MAX:g}): {cause}", path=label)
    moving = np.abs(kappa) > 0.02
    if moving.sum() >= 10:
        against = float(np.mean(np.sign(mu[moving]) == -np.sign(kappa[moving])))
        if against > 0.5:
            raise TcalError(f"μ has the opposite sign of slip_ratio on {100 * against:.0f} % of the rows with "
                            "|slip| > 0.02: fx sign convention reversed (braking force positive?) or slip defined "
                            "the other way round", path=label)


def fit_mu(kappa: np.ndarray, mu: np.ndarray, fz: np.ndarray | None = None, *, loss: str = "linear",
           load_model: str = "none", fnomin: float | None = None, bootstrap: int = 0, seed: int | None = 0,
           progress: Callable[[float], None] | None = None, label: str = "data", profile: bool = True) -> FitResult:
    """Fit eq. 10 (or the mf61 load model) to μ(κ) samples; see the module docstring.

    `profile`: profile-likelihood intervals for B, C, E, κ* (constant model, linear loss, no bootstrap;
    `profile_intervals`); False keeps the delta method (callers that use only θ and its covariance).

    `label` names the data set in error messages. `progress(k)` is called as bootstrap resamples finish.
    """
    kappa = np.asarray(kappa, dtype=float)
    mu = np.asarray(mu, dtype=float)
    if loss not in LOSSES:
        raise TcalError(f"unknown loss {loss!r} (choose from {', '.join(LOSSES)})")
    if load_model not in LOAD_MODELS:
        raise TcalError(f"unknown load model {load_model!r} (choose from {', '.join(LOAD_MODELS)})")
    model = CONSTANT if load_model == "none" else MF61
    if fnomin is not None and not (np.isfinite(fnomin) and fnomin > 0):
        raise TcalError(f"fnomin must be a finite load > 0 N, got {fnomin}", path=label)
    n = int(kappa.size)
    if n <= model.p:
        raise TcalError(f"only {n} usable rows, need more than the {model.p} parameters of the "
                        f"{'eq. 10' if model is CONSTANT else 'mf61 load'} model", path=label)
    if not np.all(np.isfinite(kappa)) or not np.all(np.isfinite(mu)):
        raise TcalError("non-finite slip or friction values", path=label)
    if np.ptp(kappa) == 0:
        raise TcalError("all rows have the same slip ratio; nothing to fit", path=label)
    check_friction_data(kappa, mu, fz is not None, label)
    dfz: np.ndarray | float = 0.0
    if model is MF61:
        if fz is None:
            raise TcalError("--load-model mf61 needs an fz column", path=label)
        fz = np.asarray(fz, dtype=float)
        if fnomin is None:
            fnomin = float(np.median(fz))
        med = float(np.median(fz))
        if not 0.1 * med <= fnomin <= 10.0 * med:  # dfz = (Fz − FNOMIN)/FNOMIN would be huge: no meaningful fit
            raise TcalError(f"FNOMIN {fnomin:.6g} N is far from the data's loads (median Fz {med:.6g} N): give an "
                            "FNOMIN within 0.1–10 × the loads, or leave it out (the median is used)", path=label)
        if np.ptp(fz) < 0.05 * fnomin:
            raise TcalError(f"Fz spans only {np.min(fz):.6g}…{np.max(fz):.6g} N (< 5 % of FNOMIN): "
                            "use --load-model none", path=label)
        dfz = (fz - fnomin) / fnomin
    elif fnomin is None and fz is not None:
        fnomin = float(np.median(fz))

    # 1. Constant-coefficient multi-start, plain least squares; on large sets the starts run on an evenly
    #    spaced (in κ) subsample and the two best are polished on all rows.
    sub = np.argsort(kappa)[np.linspace(0, n - 1, _START_ROWS).astype(int)] if n > 2 * _START_ROWS else None
    ks, ms = (kappa, mu) if sub is None else (kappa[sub], mu[sub])
    starts = starting_values(ks, ms)
    trials = _multistart(starts, kappa, mu, sub, "linear", 1.0)
    best, best_cost = trials[0] if trials else (None, np.inf)
    if best is None or not np.isfinite(best_cost):
        raise TcalError("the fit did not converge from any starting value", path=label)
    # 2. Load model, started from the constant fit.
    if model is MF61:
        b, c, d, e = best
        cands = [np.array([c, e, d, pd2, b * c * d, 0.0, 0.0, 0.0]) for pd2 in (0.0, -0.1 * d, 0.1 * d)]
        best, best_cost = None, np.inf
        for th0 in cands:
            th, cost = _solve(MF61, th0, kappa, mu, dfz, "linear", 1.0)
            if cost < best_cost:
                best, best_cost = th, cost
    # 3. Robust refit with f_scale = 1.4826·MAD of the least-squares residuals.
    f_scale = 1.0
    if loss != "linear":
        r = predict(model, best, kappa, dfz) - mu
        f_scale = float(1.4826 * np.median(np.abs(r - np.median(r))))
        f_scale = max(f_scale, 1e-9 * max(float(np.max(np.abs(mu))), 1e-9))
        robust = [_solve(model, best, kappa, mu, dfz, loss, f_scale)]
        if model is CONSTANT:  # outliers can pull least squares into another basin: restart robustly too
            robust += _multistart(starts, kappa, mu, sub, loss, f_scale)[:1]
        best = min(robust, key=lambda tc: tc[1])[0]
    theta = best
    resid = predict(model, theta, kappa, dfz) - mu
    rmse = float(np.sqrt(np.mean(resid ** 2)))
    sst = float(np.sum((mu - mu.mean()) ** 2))
    r2 = float(1.0 - np.sum(resid ** 2) / sst) if sst > 0 else float("nan")
    cov = _covariance(model, theta, kappa, mu, dfz, loss, f_scale)
    lo, hi = np.array(model.lower), np.array(model.upper)
    at_bound = [nm for j, nm in enumerate(model.names)
                if theta[j] <= lo[j] + 1e-9 * (1 + abs(lo[j])) or theta[j] >= hi[j] - 1e-9 * (1 + abs(hi[j]))]
    vals = derived(model, theta)
    ci = _delta_intervals(model, theta, cov, n)
    ci_method = "delta (Jacobian covariance, t quantile)"
    theta_ci = _theta_intervals(model, theta, cov, n)
    if profile and model is CONSTANT and loss == "linear" and not bootstrap:
        ci = profile_intervals(theta, kappa, mu, ci)
        theta_ci.update({k: ci[k] for k in ("B", "C", "E")})
        ci_method = "profile likelihood (B, C, E, κ*; t quantile), delta method (D, μ*)"
    failures = 0
    if bootstrap and bootstrap > 0:
        rng = np.random.default_rng(seed)
        samples = np.full((bootstrap, len(DERIVED)), np.nan)
        batch = model is CONSTANT and loss == "linear"
        chunk = max(1, min(bootstrap, 2_000_000 // max(n, 1)))  # bound the (m, n, 4) Jacobian memory
        for k0 in range(0, bootstrap, chunk if batch else 1):
            m = min(chunk if batch else 1, bootstrap - k0)
            idx = rng.integers(0, n, (m, n))
            if batch:
                ths, ok = solve_batch(theta, kappa[idx], mu[idx])
                for j in range(m):
                    if ok[j]:
                        samples[k0 + j] = derived(model, ths[j])
                    else:  # not converged in the batch: the general solver decides
                        th, cost = _solve(model, ths[j], kappa[idx[j]], mu[idx[j]], 0.0, loss, f_scale)
                        if np.isfinite(cost):
                            samples[k0 + j] = derived(model, th)
            else:
                dk = dfz[idx[0]] if isinstance(dfz, np.ndarray) else 0.0
                th, cost = _solve(model, theta, kappa[idx[0]], mu[idx[0]], dk, loss, f_scale)
                if np.isfinite(cost):
                    samples[k0] = derived(model, th)
            if progress is not None:
                for _ in range(m):
                    progress(1)
        failures = int(np.sum(np.isnan(samples[:, 0])))
        infl = _influence(model, theta, kappa, mu, dfz, loss, f_scale)
        ci = {name: _bca_interval(samples[:, i], float(vals[i]), infl[:, i]) for i, name in enumerate(DERIVED)}
        ci_method = f"bootstrap (pairs, {bootstrap} resamples, seed {seed}, BCa)"
    slip_max = float(np.max(np.abs(kappa)))
    if not (np.isfinite(vals[4]) and vals[4] <= slip_max):  # the data stop before the peak: no upper bound
        ci["kappa_peak"] = [min(ci["kappa_peak"][0], slip_max), float("inf")]
        ci["mu_peak"] = [ci["mu_peak"][0], float("inf")]
    return FitResult(model=model, theta=theta, cov=cov, values=dict(zip(DERIVED, map(float, vals), strict=True)),
                     slip_max=slip_max, ci95=ci, rmse=rmse, r2=r2, n=n, loss=loss, f_scale=f_scale, fnomin=fnomin,
                     ci_method=ci_method, at_bound=at_bound,
                     theta_ci95=theta_ci, bootstrap=int(bootstrap or 0),
                     seed=seed if bootstrap else None, boot_failures=failures)
