"""Magic Formula tyre model (paper eqs. 10–11) and its exact peak.

All functions broadcast over numpy arrays, so one call serves every wheel and every scenario; `mf_mu` (eq. 10,
written only here) also compiles with numba and is what the simulator's step loop runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class MagicFormula:
    """Longitudinal pure-slip Magic Formula coefficients (eq. 10), dimensionless.

    mu(kappa) = D sin(C atan(B kappa - E (B kappa - atan(B kappa))))
    """

    B: float
    C: float
    D: float
    E: float = 0.0

    def mu(self, kappa: ArrayLike) -> np.ndarray:
        """Friction coefficient at slip `kappa` (eq. 10)."""
        return mf_mu(kappa, self.B, self.C, self.D, self.E)

    @property
    def kappa_peak(self) -> float:
        """Slip of peak friction κ* (exact; inf when the curve has no interior maximum)."""
        return float(kappa_peak(self.B, self.C, self.E))

    @property
    def mu_peak(self) -> float:
        """Peak friction μ* = μ(κ*) (the supremum D·sin(Cπ/2) when there is no interior peak)."""
        return float(mu_peak(self.B, self.C, self.D, self.E))

    def to_dict(self) -> dict[str, float]:
        """B, C, D, E as plain floats."""
        return {"B": float(self.B), "C": float(self.C), "D": float(self.D), "E": float(self.E)}


def mf_mu(kappa: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike, E: ArrayLike = 0.0) -> np.ndarray:
    """Eq. 10: μ(κ) = D·sin(C·atan(Bκ − E(Bκ − atan Bκ))). Odd in κ; broadcasts; F_x = μ·F_z is eq. 11."""
    bk = np.multiply(B, kappa)
    # E = 0 skips the curvature term's arctan (the same value: bk − 0·(…) = bk); half the cost in the step loop
    phi = bk - np.multiply(E, bk - np.arctan(bk)) if np.any(E) else bk
    return np.multiply(D, np.sin(np.multiply(C, np.arctan(phi))))


def mf_dmu_dkappa(kappa: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike,
                  E: ArrayLike = 0.0) -> np.ndarray:
    """Analytic dμ/dκ of eq. 10."""
    kappa = np.asarray(kappa, dtype=float)
    bk = np.multiply(B, kappa)
    phi = bk - np.multiply(E, bk - np.arctan(bk))
    dphi = np.multiply(B, (1.0 - np.asarray(E)) + np.divide(E, 1.0 + bk * bk))
    return np.multiply(D, np.cos(np.multiply(C, np.arctan(phi)))) * np.multiply(C, dphi / (1.0 + phi * phi))


def _solve_phi(target: np.ndarray, E: np.ndarray) -> np.ndarray:
    """Solve (1 − E)x + E·atan(x) = target for x ≥ 0 (monotone for E ≤ 1) by safeguarded Newton."""
    lo = np.zeros_like(target)
    # An upper bracket: for E < 1 the left side ≥ (1 − E)x; for E ≤ 0 it is ≥ x.
    hi = np.where(E < 1.0, (target + np.abs(E) * np.pi / 2) / np.maximum(1.0 - E, 1e-300), np.inf)
    hi = np.where(np.isfinite(hi), hi, np.tan(np.minimum(target, np.pi / 2 - 1e-15)))
    x = np.clip(target, lo, hi)
    for _ in range(100):
        f = (1.0 - E) * x + E * np.arctan(x) - target
        lo = np.where(f < 0, x, lo)
        hi = np.where(f > 0, x, hi)
        df = (1.0 - E) + E / (1.0 + x * x)
        step = f / np.where(df > 0, df, np.inf)
        xn = x - step
        bad = ~((xn > lo) & (xn < hi)) | ~np.isfinite(xn)
        xn = np.where(bad, 0.5 * (lo + hi), xn)
        if np.all(np.abs(xn - x) <= 1e-15 * np.maximum(1.0, np.abs(x))):
            x = xn
            break
        x = xn
    return x


def kappa_peak(B: ArrayLike, C: ArrayLike, E: ArrayLike = 0.0) -> np.ndarray:
    """Exact slip of peak friction κ* > 0 of eq. 10 (not from a grid).

    The maximum is where C·atan(φ) = π/2, i.e. φ* = tan(π/(2C)), which exists for C > 1.
    Then (1 − E)·Bκ + E·atan(Bκ) = φ* is solved for Bκ (monotone for E ≤ 1).
    Returns inf where there is no interior maximum (C ≤ 1, or E = 1 with φ* ≥ π/2), NaN for E > 1
    (the curve is then not single-peaked in a way tcal reports).
    """
    B, C, E = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (B, C, E)))
    out = np.full(B.shape, np.inf)
    has_peak = C > 1.0
    phi_star = np.where(has_peak, np.tan(np.pi / (2.0 * np.where(has_peak, C, 2.0))), 0.0)
    reachable = has_peak & ((E < 1.0) | ((E == 1.0) & (phi_star < np.pi / 2)))
    x = _solve_phi(np.where(reachable, phi_star, 0.0), np.where(reachable, E, 0.0))
    out = np.where(reachable, x / B, out)
    out = np.where(E > 1.0, np.nan, out)
    return out if out.ndim else out[()]


def mu_peak(B: ArrayLike, C: ArrayLike, D: ArrayLike, E: ArrayLike = 0.0) -> np.ndarray:
    """Peak friction: D where an interior peak exists, else the supremum D·sin(C·π/2)."""
    k = kappa_peak(B, C, E)
    sup = np.multiply(D, np.sin(np.multiply(C, np.pi / 2)))
    out = np.where(np.isfinite(k), np.multiply(D, 1.0), np.where(np.isnan(k), np.nan, sup))
    return out if np.ndim(out) else out[()]


# Reconstructed surfaces of the paper's fig. 4 (κ* = 0.5 and 0.36; μ(∞)/μ* = 0.644 = 14.1/21.9).
HIGH_MU = MagicFormula(B=3.18, C=1.5546, D=0.62, E=0.0)
LOW_MU = MagicFormula(B=4.42, C=1.5546, D=0.35, E=0.0)
