"""Tyre data in and out: test-data tables (contract §4), FIT.json / .tir curves (`load_tire`), and the
library ends of `tcal fit-tire` (`fit_tire_file`) and `tcal tire-info` (`tire_info`)."""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from tcal.toolkit.errors import TcalError, existing_file, read_json
from tcal.toolkit.tire import MagicFormula, kappa_peak, mf_mu

from .tir import LoadPoint, LongitudinalMF, at_load, fx0, load_tir

MAX_ABS_SLIP = 1.5

# --------------------------------------------------------------------------------------------- curves


class Coefficients(MagicFormula):
    """tcal.toolkit.tire.MagicFormula that also unpacks: `B, C, D, E = curve.coefficients`."""

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter((self.B, self.C, self.D, self.E))


@dataclass(frozen=True)
class TireCurve:
    """Longitudinal pure-slip friction curve μ(κ) = Fx0/Fz at one load.

    `coefficients` are eq. 10's B, C, D, E (traction side) at that load; `mu` evaluates the full curve,
    including any .tir shifts SHx, SVx and the sgn(κ)-dependent curvature (PEX4). `kappa_peak`/`mu_peak`
    are the traction-side (κ > 0) maximum; `peak_method` says how they were obtained.
    """

    coefficients: Coefficients
    kappa_peak: float
    mu_peak: float
    fz: float | None
    source: str
    mf_version: str
    peak_method: str
    _mu: Callable[[np.ndarray], np.ndarray] = field(repr=False, compare=False)
    extras: dict[str, Any] = field(default_factory=dict, compare=False)

    def mu(self, kappa: ArrayLike) -> np.ndarray:
        """μ(κ) = Fx0(κ)/Fz (eq. 10 for a fit; Pacejka 4.E9 for a .tir)."""
        return self._mu(np.asarray(kappa, dtype=float))

    def force(self, kappa: ArrayLike, fz: ArrayLike | None = None) -> np.ndarray:
        """F_x = μ(κ)·F_z (eq. 11), N; F_z defaults to the curve's load."""
        load = self.fz if fz is None else fz
        if load is None:
            raise TcalError(f"{self.source}: no load known; pass fz")
        return self.mu(kappa) * np.asarray(load, dtype=float)


def _best_traction(mu: Callable[[np.ndarray], np.ndarray], hi: float) -> tuple[float, float]:
    """Largest μ on 0 < κ ≤ hi and where it is (grid, then bounded scalar refinement)."""
    from scipy.optimize import minimize_scalar

    grid = np.linspace(hi / 4000.0, hi, 4000)
    with np.errstate(all="ignore"):
        vals = mu(grid)
    if not np.any(np.isfinite(vals)):
        return float("nan"), float("nan")
    i = int(np.nanargmax(vals))
    if i == 0:  # rising towards κ = 0: the supremum is the limit κ → 0+
        return 0.0, float(mu(np.array([0.0]))[0])
    lo_k, hi_k = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    if hi_k > lo_k:
        res = minimize_scalar(lambda k: -float(mu(np.array([k]))[0]), bounds=(lo_k, hi_k), method="bounded",
                              options={"xatol": 1e-12})
        if np.isfinite(res.fun) and -res.fun >= vals[i]:
            return float(res.x), float(-res.fun)
    return float(grid[i]), float(vals[i])


def curve_from_tir_params(p: LongitudinalMF, fz: float | None = None) -> TireCurve:
    """The curve of .tir coefficients at load `fz` (default FNOMIN).

    With SHx = SVx = 0 the peak is eq. 10's exact κ*; otherwise the full Fx0 is eq. 10 shifted, so
    κ* = κx* − SHx and μ* = D + SVx/Fz exactly (checked in the tests by bounded scalar optimisation to 1e-10).
    When the drive side (κ > 0) has no peak at this load (Bx ≤ 0, or the peak lies at κ ≤ 0), `kappa_peak`
    and `mu_peak` are NaN, `extras["traction_peak"]` is False and `extras["best_mu_traction"]` /
    `["best_mu_traction_kappa"]` give the largest μ on 0 < κ ≤ KPUMAX (1.5 without one) and where it is.
    `extras["warnings"]` lists that, a κ* outside KPUMIN..KPUMAX (extrapolated) and a load outside FZMIN..FZMAX.
    """
    load = p.fnomin if fz is None else float(fz)
    if not load > 0:
        raise TcalError(f"load must be > 0 N, got {load}", path=p.source)
    with np.errstate(all="ignore"):
        lp = at_load(p, load)
    _check_load_point(p, lp)
    kx_star = float(kappa_peak(lp.B, lp.C, lp.E)) if lp.B > 0 else float("nan")
    k_star = kx_star - lp.shx
    m_star = lp.D + lp.svx_per_fz if math.isfinite(kx_star) else lp.D * math.sin(lp.C * math.pi / 2) + lp.svx_per_fz
    shifted = lp.shx != 0.0 or lp.svx_per_fz != 0.0
    method = ("exact: eq. 10 peak of the shifted Fx0 (κ* = κx* − SHx, μ* = Dx/Fz + SVx/Fz)" if shifted
              else "exact (eq. 10, tcal.toolkit.tire.kappa_peak)")
    kb = float(kappa_peak(lp.B, lp.C, lp.E_braking)) if lp.B > 0 else float("nan")
    extras: dict[str, Any] = {"SHx": lp.shx, "SVx_per_Fz": lp.svx_per_fz, "E_braking": lp.E_braking,
                              "kappa_peak_braking": -kb - lp.shx, "mu_peak_braking": -lp.D + lp.svx_per_fz,
                              "fnomin": p.fnomin, "family": p.family, "traction_peak": True}
    warnings: list[str] = []

    def mu(k: np.ndarray) -> np.ndarray:
        return fx0(p, k, load) / load

    hi = p.kpumax if p.kpumax is not None and p.kpumax > 0 else MAX_ABS_SLIP
    if not (k_star > 0):  # NaN (B ≤ 0, E > 1) or a peak on the braking side of κ = 0
        kb_best, mb_best = _best_traction(mu, hi)
        extras.update(traction_peak=False, best_mu_traction=mb_best, best_mu_traction_kappa=kb_best,
                      kappa_peak_braking=float("nan"), mu_peak_braking=float("nan"))
        why = f"Bx = {lp.B:.4g} < 0" if lp.B <= 0 else f"its peak lies at κ = {k_star:.4g} ≤ 0"
        warnings.append(f"no traction-side peak at Fz = {load:.6g} N ({why}); the best μ on 0 < κ ≤ {hi:g} "
                        f"is {mb_best:.4g} at κ = {kb_best:.4g}"
                        + (" (κ → 0+)" if kb_best == 0 else ""))
        k_star, m_star = float("nan"), float("nan")
        method = "none: no traction-side (κ > 0) peak at this load"
    elif p.kpumin is not None and p.kpumax is not None and not (p.kpumin <= k_star <= p.kpumax):
        kb_star = extras["kappa_peak_braking"]
        braking = (f" (the braking-side peak at κ = {kb_star:.4g} is inside: the traction side is the braking "
                   "measurement's mirror" + ("" if lp.E_braking == lp.E and lp.shx == 0 else ", with PEX4/SHx")
                   + ")") if math.isfinite(kb_star) and p.kpumin <= kb_star <= p.kpumax else ""
        warnings.append(f"κ* = {k_star:.4g} lies outside the file's valid slip range KPUMIN..KPUMAX = "
                        f"{p.kpumin:g}..{p.kpumax:g}: extrapolated{braking}")
    if p.fzmin is not None and p.fzmax is not None and not (p.fzmin <= load <= p.fzmax):
        warnings.append(f"Fz = {load:.6g} N lies outside the file's FZMIN..FZMAX = {p.fzmin:g}..{p.fzmax:g} N: "
                        "extrapolated")
    warnings += peak_plausibility(k_star, m_star, load, p)
    extras["warnings"] = warnings
    return TireCurve(coefficients=Coefficients(lp.B, lp.C, lp.D, lp.E), kappa_peak=k_star, mu_peak=m_star,
                     fz=load, source=p.source, mf_version=p.mf_version, peak_method=method, _mu=mu, extras=extras)


#: (quantity, physical range (lo, hi], the coefficients it is made of) checked at the evaluated load
_LOAD_CHECKS = (
    ("μx = (PDX1 + PDX2·dfz)·LMUX", "D", 0.0, 3.0, ("pdx1", "pdx2", "lmux")),
    ("SHx = (PHX1 + PHX2·dfz)·LHX", "shx", -0.5, 0.5, ("phx1", "phx2", "lhx")),
    ("SVx/Fz = (PVX1 + PVX2·dfz)·LVX·λ'μx", "svx_per_fz", -0.5, 0.5, ("pvx1", "pvx2", "lvx")),
    ("Ex = (PEX1 + PEX2·dfz + PEX3·dfz²)(1 − PEX4)·LEX", "E", -1e3, 1.0, ("pex1", "pex2", "pex3", "pex4", "lex")),
    ("Ex (braking) = (PEX1 + PEX2·dfz + PEX3·dfz²)(1 + PEX4)·LEX", "E_braking", -1e3, 1.0,
     ("pex1", "pex2", "pex3", "pex4", "lex")),
)


def _check_load_point(p: LongitudinalMF, lp: LoadPoint) -> None:
    """TcalError naming the coefficients (and their .tir lines) when a quantity of the curve at this load is
    outside its physical range, or Bx = Kx/(Cx·Dx) is not finite."""
    from .tir import check_coefficients, coefficient_text

    check_coefficients(p)  # Cx, FNOMIN, scales: load-independent, named with their line
    at = f"at Fz = {lp.fz:.6g} N (dfz = {(lp.fz - p.fnomin * p.lfzo) / (p.fnomin * p.lfzo):.4g})"
    for label, attr, lo, hi, names in _LOAD_CHECKS:
        v = getattr(lp, attr)
        if not (math.isfinite(v) and lo < v <= hi):
            raise TcalError(f"{label} = {v:.6g} {at} is outside the physical range ({lo:g}, {hi:g}] "
                            f"({coefficient_text(p, *names)})", path=p.source)
    if not math.isfinite(lp.B):
        raise TcalError(f"Bx = Kx/(Cx·Dx) = {lp.B:.6g} {at} is not finite "
                        f"({coefficient_text(p, 'pkx1', 'pkx2', 'pkx3', 'lkx')})", path=p.source)


#: a traction peak outside these is a warning: real tyres peak at a few to some tens of percent slip
PLAUSIBLE_KAPPA_PEAK = (0.01, 1.0)
PLAUSIBLE_MU_PEAK = (0.05, 1.5)


def peak_plausibility(k_star: float, m_star: float, load: float | None = None,
                      p: LongitudinalMF | None = None) -> list[str]:
    """Warnings for a κ* or μ* no tyre has (κ* < 1 % or > 100 % slip, μ* outside 0.05–1.5): usually a slip
    stiffness in the wrong unit (PKX1 per percent or per degree) or a friction given in percent."""
    out = []
    at = "" if load is None else f" at Fz = {load:.6g} N"
    lo, hi = PLAUSIBLE_KAPPA_PEAK
    if math.isfinite(k_star) and k_star > 0 and not lo <= k_star <= hi:
        from .tir import coefficient_text

        stiff = f" ({coefficient_text(p, 'pkx1', 'lkx')})" if p is not None else ""
        out.append(f"κ* = {k_star:.4g}{at} is implausible for a tyre (expected {lo:g}–{hi:g}): check the slip "
                   f"stiffness{stiff} and its unit (per slip ratio, not per % or per degree)")
    lo, hi = PLAUSIBLE_MU_PEAK
    if math.isfinite(m_star) and not lo <= m_star <= hi:
        out.append(f"μ* = {m_star:.4g}{at} is implausible for a tyre (expected {lo:g}–{hi:g}): check the friction "
                   "coefficients (PDX1, LMUX / D) and their scaling")
    return out


def require_traction_peak(curve: TireCurve) -> TireCurve:
    """`curve` if it has a traction-side peak that traction control can seek; TcalError otherwise."""
    if curve.extras.get("traction_peak", True) and curve.kappa_peak > 0:  # NaN fails; inf (C ≤ 1) is monotone
        return curve
    where = f" at Fz = {curve.fz:.6g} N" if curve.fz else ""
    raise TcalError(f"no traction-side peak{where} (κ* = {curve.kappa_peak:.4g}): traction control has no slip "
                    "optimum to seek on this surface", path=curve.source)


def tir_params_from_fit(fit: dict[str, Any], source: str = "<fit>") -> LongitudinalMF:
    """The LongitudinalMF equivalent of one FIT.json fit (its `load_coefficients`, FNOMIN)."""
    try:
        lc = fit["load_coefficients"]
        fnomin = fit.get("fnomin")
        vals = {k.lower(): float(lc[k]) for k in ("PCX1", "PDX1", "PDX2", "PEX1", "PKX1", "PKX2", "PKX3")}
        vals["pex2"] = float(lc.get("PEX2", 0.0))  # fits before s10 have none
    except (KeyError, TypeError, ValueError):
        vals, fnomin = _fit_without_load_coefficients(fit, source), fit.get("fnomin")
    if fnomin is None or not float(fnomin) > 0:
        fnomin = 1.0  # constant coefficients: FNOMIN does not change the curve
    return LongitudinalMF(fnomin=float(fnomin), **vals, family="MF6.1", mf_version="61", source=source)


def _fit_without_load_coefficients(fit: dict[str, Any], source: str) -> dict[str, float]:
    try:
        b, c, d, e = (float(fit[k]) for k in ("B", "C", "D", "E"))
    except (KeyError, TypeError, ValueError):
        raise TcalError("not a tcal fit: needs B, C, D, E (or load_coefficients)", path=source) from None
    return {"pcx1": c, "pdx1": d, "pdx2": 0.0, "pex1": e, "pkx1": b * c * d, "pkx2": 0.0, "pkx3": 0.0}


def _select_fit(doc: dict[str, Any], source: str, surface: str | None) -> tuple[dict[str, Any], str | None]:
    """The single fit of a FIT.json, or the one named by `surface` in its `fits`."""
    if "fits" in doc:
        fits = doc["fits"]
        if not isinstance(fits, dict) or not fits:
            raise TcalError("'fits' must be a non-empty object surface → fit", path=source)
        if surface is None:
            if len(fits) == 1:
                name = next(iter(fits))
                return fits[name], name
            raise TcalError(f"several surfaces ({', '.join(map(str, fits))}): choose one with --surface NAME",
                            path=source)
        if str(surface) not in fits:
            raise TcalError(f"no surface {surface!r} (have: {', '.join(map(str, fits))})", path=source)
        return fits[str(surface)], str(surface)
    if surface is not None and str(surface) != str(doc.get("surface")):
        have = f"its surface is {doc['surface']!r}" if doc.get("surface") is not None else "it names no surface"
        raise TcalError(f"no surface {surface!r} in a single-surface fit ({have})", path=source)
    return doc, doc.get("surface")


#: physical ranges of eq. 10's coefficients in a FIT.json (the fitter's own bounds, μ up to 3)
FIT_RANGES: dict[str, tuple[float, float]] = {"B": (0.0, 1e3), "C": (0.0, 2.0), "D": (0.0, 3.0), "E": (-50.0, 1.0)}


def check_fit(fit: dict[str, Any], source: str) -> None:
    """TcalError naming the key unless the fit's numbers are finite and physical (B > 0, 0 < C ≤ 2,
    0 < D ≤ 3, E ≤ 1; load coefficients finite, FNOMIN > 0)."""
    def num(key: str, v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise TcalError(f"{key} must be a number, got {v!r}", path=source)
        if not math.isfinite(v):
            raise TcalError(f"{key} must be finite, got {v}", path=source)
        return float(v)

    for k, (lo, hi) in FIT_RANGES.items():
        if k in fit and fit[k] is not None:
            v = num(k, fit[k])
            if not (lo < v <= hi):
                raise TcalError(f"{k} = {v:g} is outside the physical range ({lo:g}, {hi:g}] of eq. 10"
                                + (" (μ > 3: percent, or swapped fx/fz?)" if k == "D" and v > hi else ""),
                                path=source)
    if fit.get("fnomin") is not None and not num("fnomin", fit["fnomin"]) > 0:
        raise TcalError(f"fnomin must be > 0, got {fit['fnomin']}", path=source)
    lc = fit.get("load_coefficients")
    if fit.get("load_model", "none") == "mf61":
        if not isinstance(lc, dict):
            raise TcalError("load_model mf61 needs a load_coefficients object", path=source)
        for k, v in lc.items():
            num(f"load_coefficients.{k}", v)
        for k, (lo, hi) in {"PCX1": (0.0, 2.0), "PDX1": (0.0, 3.0), "PEX1": (-50.0, 1.0), "PKX1": (0.0, 1e4)}.items():
            if k not in lc:
                raise TcalError(f"load_coefficients has no {k}", path=source)
            if not lo < lc[k] <= hi:
                raise TcalError(f"load_coefficients.{k} = {lc[k]:g} is outside the physical range ({lo:g}, {hi:g}]",
                                path=source)


def curve_from_fit(fit: dict[str, Any], fz: float | None = None, source: str = "<fit>") -> TireCurve:
    """The curve of one FIT.json fit; `fz` matters only for the mf61 load model (default FNOMIN).
    The numbers are checked first (`check_fit`)."""
    if not isinstance(fit, dict):
        raise TcalError("a fit must be a JSON object", path=source)
    check_fit(fit, source)
    if fit.get("load_model", "none") == "mf61":
        p = tir_params_from_fit(fit, source)
        curve = curve_from_tir_params(p, fz)
        keep = {k: v for k, v in curve.extras.items() if k in ("traction_peak", "best_mu_traction",
                                                                  "best_mu_traction_kappa", "warnings")}
        curve = replace(curve, source=source, mf_version="tcal-fit (mf61 load model)",
                        extras={**keep, "fnomin": p.fnomin, "load_model": "mf61"})
    else:
        coeffs = _fit_without_load_coefficients(fit, source)
        b = coeffs["pkx1"] / (coeffs["pcx1"] * coeffs["pdx1"]) if "B" not in fit else float(fit["B"])
        mf = Coefficients(b, coeffs["pcx1"], coeffs["pdx1"], coeffs["pex1"])
        load = float(fz) if fz is not None else (float(fit["fnomin"]) if fit.get("fnomin") else None)
        curve = TireCurve(coefficients=mf, kappa_peak=mf.kappa_peak, mu_peak=mf.mu_peak, fz=load, source=source,
                          mf_version="tcal-fit (eq. 10, constant coefficients)",
                          peak_method="exact (eq. 10, tcal.toolkit.tire.kappa_peak)",
                          _mu=lambda k: mf_mu(k, mf.B, mf.C, mf.D, mf.E),
                          extras={"load_model": "none", "warnings": peak_plausibility(mf.kappa_peak, mf.mu_peak)})
    curve.extras["warnings"] = curve.extras.get("warnings", []) + _fit_range_warnings(fit, curve)
    curve.extras["fit_ci95"] = fit.get("ci95")  # the fit's own 95 % intervals (mf61: at its FNOMIN)
    return curve


def _fit_range_warnings(fit: dict[str, Any], curve: TireCurve) -> list[str]:
    """A FIT.json's own validity: the load outside the measured `fz_range`, and κ* outside
    the measured `slip_range` — the same "extrapolated" warnings a .tir gives from FZMIN..FZMAX / KPUMIN..KPUMAX
    (fit-tire writes those from these ranges)."""
    out: list[str] = []
    fzr, sr = fit.get("fz_range"), fit.get("slip_range")
    if curve.fz is not None and _pair(fzr) and not fzr[0] <= curve.fz <= fzr[1]:
        out.append(f"Fz = {curve.fz:.6g} N lies outside the fit's measured loads fz_range = {fzr[0]:g}..{fzr[1]:g} N:"
                   " extrapolated")
    k = curve.kappa_peak
    if _pair(sr) and math.isfinite(k) and not min(sr[0], 0.0) <= k <= max(sr[1], 0.0):
        out.append(mirror_note(k, sr) or f"κ* = {k:.4g} lies outside the fit's measured slip range slip_range = "
                   f"{sr[0]:g}..{sr[1]:g}: extrapolated")
    return out


def mirror_note(k_star: float, slip_range: Any) -> str | None:
    """The caveat of a fit whose data stop short of κ* on the traction side but hold its braking mirror −κ*
    (braking-only tyre tests): the fitted curve is eq. 10, odd, so κ* is measured, on the other side."""
    lo, hi = float(slip_range[0]), float(slip_range[1])
    if not (math.isfinite(k_star) and k_star > max(hi, 0.0) and lo <= -k_star):
        return None
    return (f"κ* = {k_star:.4g} is the mirror of the braking-side peak at κ = {-k_star:.4g} inside the measured "
            f"slip range {lo:g}..{hi:g}: the traction side was not measured (eq. 10 is odd, so traction and "
            "braking are taken as one curve)")


def _pair(v: Any) -> bool:
    return (isinstance(v, list | tuple) and len(v) == 2
            and all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v))


#: suffixes of files that are not tyre files, and what they are (for a kinder message than a parse error)
_NOT_TYRE = {".blf": "a Vector BLF CAN log", ".asc": "a Vector ASC CAN log", ".trc": "a PEAK TRC CAN log",
             ".mf4": "an MDF4 CAN log", ".mdf": "an MDF CAN log", ".log": "a candump CAN log",
             ".dbc": "a DBC file", ".csv": "a table (tyre test data? fit it with tcal fit-tire)",
             ".parquet": "a table (tyre test data? fit it with tcal fit-tire)", ".toml": "a TOML file"}


def tire_model(path: str | os.PathLike[str], surface: str | None = None) -> Callable[[float | None], TireCurve]:
    """Read a .tir (MF 5.2 / 6.1 / PAC2002) or a tcal FIT.json once; the result gives its curve at a load
    (`None`: FNOMIN for a .tir). A FIT.json with several surfaces needs `surface`."""
    p = existing_file(path)
    suffix = p.suffix.lower()
    if suffix in _NOT_TYRE:
        raise TcalError(f"this looks like {_NOT_TYRE[suffix]}, not a tyre file: give a .tir or a FIT.json", path=p)
    if suffix == ".tir":
        if surface is not None:
            raise TcalError(f"--surface {surface!r} picks a fit of a FIT.json with several surfaces; a .tir holds one "
                            "tyre: leave --surface out", path=p)
        try:
            params = load_tir(p)
        except TcalError as exc:
            head = p.read_bytes()[:256].lstrip()
            if head[:1] == b"{":
                raise TcalError("this looks like a FIT.json (JSON), not a .tir: give it a .json name", path=p) from None
            raise exc
        return lambda fz: curve_from_tir_params(params, fz)
    doc = read_json(p)
    if not isinstance(doc, dict):
        raise TcalError("a FIT.json must hold a JSON object", path=p)
    fit, name = _select_fit(doc, str(p), surface)

    def at(fz: float | None) -> TireCurve:
        curve = curve_from_fit(fit, fz, source=str(p))
        if name is not None:
            curve.extras["surface"] = name
        return curve
    return at


def load_tire(path: str | os.PathLike[str], fz: float | None = None, surface: str | None = None) -> TireCurve:
    """Load a tyre curve from a .tir (MF 5.2 / 6.1 / PAC2002) or a tcal FIT.json, at load `fz`.

    A FIT.json with several surfaces needs `surface`; a .tir is evaluated at FNOMIN when `fz` is None.
    """
    return tire_model(path, surface)(fz)


@dataclass(frozen=True)
class MachineTire:
    """A --tire evaluated where a machine puts it: each axle's static wheel load (eqs. 3–4 at a = 0, no pile:
    m g l2 / 2l front, m g l1 / 2l rear) and the mean wheel load m g / 4 (the headline curve)."""

    front: TireCurve
    rear: TireCurve
    mean: TireCurve
    loads: dict[str, float]  # "front", "rear", "mean" → N per wheel

    @property
    def wheels(self) -> list[MagicFormula]:
        """eq. 10's B, C, D, E per wheel (fl, fr, rl, rr) for the simulator; SHx/SVx are not in them."""
        f, r = (MagicFormula(*map(float, c.coefficients)) for c in (self.front, self.rear))
        return [f, f, r, r]

    @property
    def shifted(self) -> bool:
        """True when a .tir's SHx/SVx shifts are non-zero (the simulator drops them)."""
        return any("shifted" in c.peak_method for c in (self.front, self.rear, self.mean))

    @property
    def warnings(self) -> list[str]:
        """The axles' curves' own warnings (no peak, extrapolated, implausible), each once (the mean wheel load lies
        between the axles', so its curve adds nothing)."""
        return list(dict.fromkeys(w for c in (self.front, self.rear) for w in c.extras.get("warnings", [])))

    def shift_note(self) -> str | None:
        """What dropping SHx/SVx does to κ*, μ* at the mean load (None without shifts)."""
        if not self.shifted:
            return None
        mf = self.wheels_mean
        return (f"the .tir's SHx/SVx shifts are dropped: the simulator uses eq. 10's B, C, D, E only (at the mean "
                f"wheel load κ* {mf.kappa_peak:.4g}, μ* {mf.mu_peak:.4g} without them, {self.mean.kappa_peak:.4g}, "
                f"{self.mean.mu_peak:.4g} with them)")

    @property
    def wheels_mean(self) -> MagicFormula:
        """eq. 10's B, C, D, E at the mean wheel load."""
        return MagicFormula(*map(float, self.mean.coefficients))


def machine_wheel_loads(machine: Any) -> dict[str, float]:
    """Static wheel loads of a MachineParams, N: front and rear (eqs. 3–4 at a = 0, no pile) and the mean m g / 4."""
    from tcal.toolkit.params import G
    from tcal.toolkit.vehicle import static_axle_loads

    c = machine.chassis
    front, rear = static_axle_loads(c.mass, G, c.cg_to_front, c.cg_to_rear, 0.0, 0.0)
    return {"front": float(front), "rear": float(rear), "mean": float(c.mass * G / 4.0)}


def tire_at_machine(tire: str | os.PathLike[str] | Callable[[float | None], TireCurve], machine: Any,
                    surface: str | None = None) -> MachineTire:
    """A --tire (path, or a `tire_model`) at a machine's static wheel loads (`machine_wheel_loads`): the one
    place `validate` and `replay` turn a tyre file into the simulator's per-wheel surfaces."""
    model = tire if callable(tire) else tire_model(tire, surface)
    loads = machine_wheel_loads(machine)
    curves = {axle: model(fz) for axle, fz in loads.items()}
    return MachineTire(front=curves["front"], rear=curves["rear"], mean=curves["mean"], loads=loads)


# ----------------------------------------------------------------------------------------------- data

#: Wheel loads below this are not a tyre test in newtons: a loaded bicycle wheel carries about 300–600 N, the
#: 2–20 t machines tcal is made for 5–50 kN per wheel (static). The same loads written in kN read as 5–120 "N".
MIN_WHEEL_LOAD = 200.0
#: Wheel loads above this are not a tyre test in the unit given: 10 times the heaviest static wheel load of the
#: machines tcal is made for (50 kN), about 3 times a loaded 100 t dump truck's (~170 kN). The same 5–50 kN
#: loads in N read with --force-unit kN are 5–50 MN.
MAX_WHEEL_LOAD = 500.0e3
#: units offered when the loads are implausible in the unit they were read in, first plausible one wins
_FORCE_SUGGEST = (("N", 1.0), ("daN", 10.0), ("kN", 1.0e3), ("lbf", 4.4482216152605))
#: The slipperiest tyre-road pair measured, wet glare ice near 0 °C, still grips with a peak μ of about 0.05–0.1,
#: reached by |slip| ≈ 0.05. Data that go past |slip| = `MU_MIN_SLIP` with |μ| never above `MU_MIN` never
#: gripped: fx in kN over fz in N (μ 1000 times too small) in every case seen.
MU_MIN = 0.03
MU_MIN_SLIP = 0.05
#: Slip in percent: 1.5 < |slip| ≤ 100 on most rows. Eq. 12's slip ratio is −1 at a locked wheel and 1 when the
#: wheel turns twice as fast as it rolls; tyre tests stay well inside |slip| ≤ 1.5, their percent figures do not.
PERCENT_SLIP_MAX = 100.0

#: candidate CSV separators, most common first (a tie goes to the earlier one)
_SEPARATORS = {",": "','", ";": "';'", "\t": "tab", "|": "'|'"}

#: slip units a column header or --slip-unit may give → factor to the slip ratio
SLIP_UNITS: dict[str, float] = {"ratio": 1.0, "-": 1.0, "1": 1.0, "": 1.0, "%": 0.01, "percent": 0.01, "pct": 0.01}
#: header names (case-insensitive, without a unit) found when the default column names are absent
_ALIASES: dict[str, tuple[str, ...]] = {"slip_ratio": ("slip_ratio", "slip", "kappa", "longitudinal_slip"),
                                        "fx": ("fx",), "fz": ("fz",), "mu": ("mu",)}


def split_unit(name: str) -> tuple[str, str | None]:
    """A header 'Fx [kN]' or 'slip (%)' → ('Fx', 'kN') / ('slip', '%'); a name without brackets → (name, None)."""
    import re

    m = re.fullmatch(r"\s*(.*?)\s*[\[(]\s*([^\[\]()]*?)\s*[\])]\s*", name)
    return (m.group(1), m.group(2)) if m and m.group(1) else (name, None)


def slip_factor(unit: str, what: str, path: Path) -> float:
    """Factor from `unit` (ratio, %, percent) to the slip ratio; anything else is a TcalError."""
    f = SLIP_UNITS.get(unit.strip().lower())
    if f is None:
        raise TcalError(f"{what}: slip unit {unit!r} is not one tcal knows (ratio or %)", path=path)
    return f


def force_factor(unit: str, what: str, path: Path) -> float:
    """Factor from the force unit `unit` (N, kN, lbf, kgf, daN … any pint force) to newtons."""
    from tcal.toolkit.units import si_factor

    from .tir import UNIT_SPELLINGS

    raw = unit.strip()
    name = UNIT_SPELLINGS.get(raw.lower(), raw)
    if name == "newton":
        return 1.0
    try:
        scale, offset, _ = si_factor(name, "newton")
    except TcalError:
        raise TcalError(f"{what}: {raw!r} is not a force unit tcal knows (N, kN, lbf, kgf …)", path=path) from None
    if offset != 0.0 or not (math.isfinite(scale) and scale > 0):
        raise TcalError(f"{what}: {raw!r} is not a plain scale of newtons", path=path)
    return scale


@dataclass
class TireData:
    """Usable rows of a tyre test table, SI: slip κ, μ = Fx/Fz (or given μ), Fz (N) if known, surface labels.

    `rows` is the table's row count; `csv_format` the separator and decimal mark a CSV was read with."""

    kappa: np.ndarray
    mu: np.ndarray
    fz: np.ndarray | None
    surface: np.ndarray | None
    dropped: dict[str, int]
    source: str
    columns: dict[str, str]
    rows: int = 0
    csv_format: dict[str, str] | None = None
    units: dict[str, str] = field(default_factory=dict)  # role → the unit the table gave (converted to SI)


def sniff_csv(head: str) -> tuple[str, str]:
    """(separator, decimal mark) of a CSV from its first lines: the separator is the commonest of `, ; tab |` in
    the header (whitespace when none occurs and the header has several words); a decimal comma when the
    separator is not a comma and a data line holds digit,digit (a European spreadsheet export)."""
    import re

    lines = [ln for ln in head.splitlines() if ln.strip()]
    if not lines:
        return ",", "."
    header = lines[0]
    counts = {s: header.count(s) for s in _SEPARATORS}
    sep = max(counts, key=lambda s: counts[s])
    if counts[sep] == 0:
        return (r"\s+" if len(header.split()) > 1 else ","), "."
    decimal = "," if sep != "," and any(re.search(r"\d,\d", ln) for ln in lines[1:]) else "."
    return sep, decimal


def _read_table(path: Path) -> tuple[Any, dict[str, str] | None]:
    """The table and, for a CSV, the separator/decimal mark it was read with (`sniff_csv`). Header names are
    stripped of surrounding whitespace (and a byte-order mark); two names that then clash are an error."""
    import pandas as pd

    existing_file(path)
    fmt = None
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            df = pd.read_parquet(path)
        else:
            with open(path, "rb") as fh:
                head = fh.read(1 << 16).decode("utf-8-sig", errors="replace")
            sep, decimal = sniff_csv(head)
            fmt = {"separator": "whitespace" if sep == r"\s+" else sep, "decimal": decimal}
            _unique_header(head, sep, path)  # pandas would rename a second 'fx' to 'fx.1' silently
            df = pd.read_csv(path, sep=sep, decimal=decimal, skipinitialspace=True)
    except (ValueError, OSError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise TcalError(f"cannot read the table: {msg}", path=path) from None
    names = [str(c).strip().lstrip("\ufeff").strip() for c in df.columns]
    _no_duplicate(names, path)
    df.columns = names
    return df, fmt


def _no_duplicate(names: list[str], path: Path) -> None:
    for i, name in enumerate(names):
        if name in names[:i]:
            raise TcalError(f"two columns named {name!r} (after removing the spaces around header names)", path=path)


def _unique_header(head: str, sep: str, path: Path) -> None:
    import csv

    line = next((ln for ln in head.splitlines() if ln.strip()), "")
    cells = line.split() if sep == r"\s+" else next(csv.reader([line], delimiter=sep), [])
    _no_duplicate([c.strip().lstrip("\ufeff").strip() for c in cells], path)


def _numeric(df: Any, col: str, path: Path, csv: bool) -> np.ndarray:
    import pandas as pd

    vals = pd.to_numeric(df[col], errors="coerce")
    bad = vals.isna() & df[col].notna() & (df[col].astype(str).str.strip() != "")
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        where = f"line {i + 2}" if csv else f"row {i}"
        raise TcalError(f"column {col!r} is not numeric: {df[col].iloc[i]!r}", path=path, where=where)
    return vals.to_numpy(dtype=float)


def dropped_counts(dropped: dict[str, int]) -> str:
    """The `dropped` counts of `read_tire_data` in words ("nan" counts every non-finite value, NaN or inf;
    "no_surface", present with a surface column, the rows whose label is empty)."""
    parts = [f"{dropped['nan']} non-finite (NaN or inf)"]
    if "no_surface" in dropped:
        parts.append(f"{dropped['no_surface']} without a surface label")
    parts += [f"{dropped['slip_out_of_range']} with |slip| > {MAX_ABS_SLIP:g}",
              f"{dropped['fz_nonpositive']} with fz <= 0"]
    return ", ".join(parts)


def _missing(what: str, have: list[str], hint: str) -> str:
    if len(have) == 1 and len(have[0]) > 1:
        return (f"missing {what}: the header is one column {have[0]!r}: columns separated by something other than "
                f"{', '.join(_SEPARATORS.values())} or whitespace?")
    return f"missing {what} (have: {', '.join(have) or 'none'}); {hint}"


def _find(have: list[str], name: str, path: Path) -> str:
    """The header naming column `name`: `name` itself, else (for a default name) the one header with a
    bracketed unit whose name is one of its aliases, case-insensitive ('Fx [kN]' for fx, 'slip [%]' for
    slip_ratio; a bare 'slip' is not taken); `name` unchanged when there is none."""
    if name in have or name not in _ALIASES:
        return name
    hits = [h for h in have if split_unit(h)[1] is not None and split_unit(h)[0].strip().lower() in _ALIASES[name]]
    if len(hits) > 1:
        raise TcalError(f"columns {', '.join(map(repr, hits))} could each be {name!r}: name one with "
                        f"--{'slip' if name == 'slip_ratio' else name}-col", path=path)
    return hits[0] if hits else name


def _choose_columns(have: list[str], path: Path, slip_col: str, fx_col: str | None, fz_col: str | None,
                    mu_col: str | None) -> tuple[str, dict[str, str]]:
    """("force" (fx/fz) or "mu", role → header): an explicit `mu_col` wins over fx/fz, explicit fx/fz columns
    with it are a conflict; with the default names fx/fz win when both kinds exist (contract §4). Default names
    also find a header with a unit in brackets ('Fx [kN]', `_find`)."""
    slip_col = _find(have, slip_col, path)
    if slip_col not in have:
        raise TcalError(_missing(f"column {slip_col!r}", have, "use --slip-col"), path=path)
    fx, fz = _find(have, fx_col or "fx", path), _find(have, fz_col or "fz", path)
    if mu_col is not None:
        if fx_col is not None or fz_col is not None:
            raise TcalError("--mu-col and --fx-col/--fz-col name two sources of μ: give one", path=path)
        if mu_col not in have:
            raise TcalError(_missing(f"column {mu_col!r} (--mu-col)", have, "check --mu-col"), path=path)
        return "mu", {"slip": slip_col, "mu": mu_col}
    if fx in have and fz in have:
        return "force", {"slip": slip_col, "fx": fx, "fz": fz}
    mu = _find(have, "mu", path)
    if fx_col is None and fz_col is None and mu in have:
        return "mu", {"slip": slip_col, "mu": mu}
    missing = [c for c in (fx, fz) if c not in have]
    alt = "" if fx_col is not None or fz_col is not None else " and no 'mu' column"
    raise TcalError(_missing(f"column {' and '.join(map(repr, missing))}{alt}", have,
                             "use --fx-col/--fz-col or --mu-col"), path=path)


def column_units(cols: dict[str, str], slip_unit: str | None, force_unit: str | None, path: Path
                 ) -> tuple[dict[str, str], dict[str, float]]:
    """(role → unit as given, role → factor to SI) for the chosen columns: `slip_unit` / `force_unit` (fx and
    fz) when given, else the header's bracketed unit ('Fx [kN]'), else ratio / N. An option that contradicts
    the header's unit is a TcalError (which one is right cannot be known)."""
    units: dict[str, str] = {}
    factors: dict[str, float] = {}
    if force_unit is not None and "fx" not in cols:
        raise TcalError(f"--force-unit {force_unit}: the table gives μ (column {cols['mu']!r}), not forces: "
                        "leave --force-unit out", path=path)
    for role, header in cols.items():
        given = slip_unit if role == "slip" else force_unit if role in ("fx", "fz") else None
        conv = force_factor if role in ("fx", "fz") else slip_factor
        what = f"column {header!r}"
        _, in_header = split_unit(header)
        if in_header is not None and given is not None:
            try:
                f_header = conv(in_header, what, path)
            except TcalError:  # brackets that are no unit ('fx (measured)'): the option says what it is
                f_header = None
            f_given = conv(given, "--slip-unit" if role == "slip" else "--force-unit", path)
            if f_header is not None and not math.isclose(f_header, f_given, rel_tol=1e-9):
                raise TcalError(f"{what} says its unit is {in_header!r} but --"
                                f"{'slip' if role == 'slip' else 'force'}-unit says {given!r}: give one", path=path)
            units[role], factors[role] = given, f_given
        elif given is not None:
            units[role] = given
            factors[role] = conv(given, "--slip-unit" if role == "slip" else "--force-unit", path)
        elif in_header is not None:
            units[role], factors[role] = in_header, conv(in_header, what, path)
        else:
            units[role], factors[role] = ("N" if role in ("fx", "fz") else "ratio"), 1.0
    return units, factors


def read_tire_data(path: str | os.PathLike[str], *, slip_col: str = "slip_ratio", fx_col: str | None = None,
                   fz_col: str | None = None, mu_col: str | None = None, surface_col: str = "surface",
                   slip_unit: str | None = None, force_unit: str | None = None) -> TireData:
    """Read a CSV/parquet tyre table (contract §4; a CSV's separator and decimal comma are sniffed).

    Units: `slip_unit` (ratio, %) and `force_unit` (N, kN, lbf …, for fx and fz) when given, else a unit in
    the header's brackets ('Fx [kN]', 'slip (%)'), else slip ratio and N (`column_units`); the data are SI.

    μ comes from `fx`/`fz` (default names "fx", "fz") or from `mu_col` (default "mu"): a `mu_col` given
    explicitly wins; with the defaults fx/fz win when both exist. Rows with a non-finite value (NaN or ±inf),
    an empty surface label, |slip| > 1.5 or Fz ≤ 0 are dropped and counted, each under its first reason
    (`dropped["nan"]`, `["no_surface"]` (only with a surface column), `["slip_out_of_range"]`,
    `["fz_nonpositive"]`). Slip in percent (1.5 < |slip| ≤ 100 on most rows) is an error, not a drop."""
    p = Path(path)
    df, fmt = _read_table(p)
    csv = fmt is not None
    have = list(df.columns)
    kind, cols = _choose_columns(have, p, slip_col, fx_col, fz_col, mu_col)
    units, factors = column_units(cols, slip_unit, force_unit, p)
    kappa = _numeric(df, cols["slip"], p, csv) * factors["slip"]
    if kind == "force":
        fx = _numeric(df, cols["fx"], p, csv) * factors["fx"]
        fz: np.ndarray | None = _numeric(df, cols["fz"], p, csv) * factors["fz"]
        with np.errstate(divide="ignore", invalid="ignore"):
            mu = fx / fz
        finite = np.isfinite(kappa) & np.isfinite(fx) & np.isfinite(fz)
    else:
        mu = _numeric(df, cols["mu"], p, csv) * factors["mu"]
        fz = None
        finite = np.isfinite(kappa) & np.isfinite(mu)
    nan = ~finite
    surface = None
    dropped = {"nan": int(nan.sum())}
    no_label = np.zeros_like(nan)
    if surface_col in have:
        labels = df[surface_col]
        surface = labels.astype(str).str.strip().to_numpy()
        no_label = ~nan & (labels.isna().to_numpy() | (surface == ""))
        dropped["no_surface"] = int(no_label.sum())
    considered = ~nan & ~no_label
    _refuse_percent_slip(kappa[considered], cols["slip"], p)
    out_range = considered & (np.abs(kappa) > MAX_ABS_SLIP)
    bad_fz = considered & ~out_range & (fz <= 0) if fz is not None else np.zeros_like(nan)
    keep = considered & ~out_range & ~bad_fz
    dropped.update(slip_out_of_range=int(out_range.sum()), fz_nonpositive=int(bad_fz.sum()))
    if not keep.any():
        raise TcalError(f"no usable rows: {len(kappa)} rows, {dropped_counts(dropped)}", path=p)
    return TireData(kappa=kappa[keep], mu=mu[keep], fz=None if fz is None else fz[keep],
                    surface=None if surface is None else surface[keep], dropped=dropped, source=str(p), columns=cols,
                    rows=len(kappa), csv_format=fmt, units=units)


def _refuse_percent_slip(kappa: np.ndarray, slip_col: str, path: Path) -> None:
    """TcalError when most rows have 1.5 < |slip| ≤ 100: slip in percent (dropping them would fit the rest)."""
    a = np.abs(kappa)
    pct = int(np.sum((a > MAX_ABS_SLIP) & (a <= PERCENT_SLIP_MAX)))
    if kappa.size and pct > 0.5 * kappa.size:
        raise TcalError(f"{pct} of {kappa.size} rows have {MAX_ABS_SLIP:g} < |{slip_col}| ≤ {PERCENT_SLIP_MAX:g} "
                        f"(largest {a.max():.4g}): slip in percent? divide by 100, or give --slip-unit % (or "
                        "'slip [%]' in the header; eq. 12's slip ratio is −1 at a locked wheel)", path=path)


# ------------------------------------------------------------------------------------------ commands


def _reference_wheel_load() -> float:
    """Mean static wheel load of the reference machine (mass·g/4), used as FNOMIN when nothing else is known."""
    from tcal.toolkit.params import G, MachineParams

    return MachineParams().chassis.mass * G / 4.0


def _plausible_unit(med_si: float, factor: float) -> str | None:
    """The first of `_FORCE_SUGGEST` (other than the unit of `factor`) that puts a median load read as `med_si`
    N with `factor` between `MIN_WHEEL_LOAD` and `MAX_WHEEL_LOAD`; None when none does."""
    raw = med_si / factor
    for name, f in _FORCE_SUGGEST:
        if not math.isclose(f, factor, rel_tol=1e-6) and MIN_WHEEL_LOAD <= raw * f <= MAX_WHEEL_LOAD:
            return name
    return None


def check_units(kappa: np.ndarray, mu: np.ndarray, fz: np.ndarray | None, fnomin: float | None, label: str, *,
                fz_unit: str = "N", fz_from: str | None = None, fz_factor: float = 1.0, fx_factor: float = 1.0
                ) -> None:
    """TcalError naming the likely unit mistake when the loads or μ cannot be a tyre test (see
    `MIN_WHEEL_LOAD`, `MAX_WHEEL_LOAD`, `MU_MIN`): a median wheel load below 200 N (fz in kN read as N) or above
    500 kN (fz in N read as kN), |μ| never above 0.03 past |slip| = 0.05 (fx in kN over fz in N, or fz in N
    under a kN header), an FNOMIN outside 0.1–10 × the median load (or outside 200 N–500 kN without loads).
    `fz_unit`/`fz_factor` (to N) and `fx_factor`: the units fz and fx were read in; `fz_from` where fz's unit
    came from ("--force-unit kN", "header 'fz [kN]'"; None: no unit given, N)."""
    amax = float(np.max(np.abs(mu)))
    no_grip = amax < MU_MIN and float(np.max(np.abs(kappa))) >= MU_MIN_SLIP
    read = "" if fz_from is None else f", read in {fz_unit} from {fz_from}"
    header = fz_from is not None and fz_from.startswith("header")
    if fz is not None:
        med = float(np.median(fz))
        span = f"wheel loads of {np.min(fz):.4g}–{np.max(fz):.4g} N (median {med:.4g} N{read})"
        if med < MIN_WHEEL_LOAD:
            unit = _plausible_unit(med, fz_factor) or "kN"
            cause = (f"fz in {unit} while fx is in {'N' if fx_factor == 1.0 else 'the unit given'}?" if amax > 3.0
                     else f"fx and fz in {unit}?")
            fix = (f"correct the header ({fz_from[len('header '):]})" if header
                   else f"give --force-unit {unit} (or 'fz [{unit}]' in the header)")
            raise TcalError(f"{span} are lighter than any tyre test (a loaded bicycle wheel carries about 400 N): "
                            f"{cause} {fix}", path=label)
        if med > MAX_WHEEL_LOAD:
            unit = _plausible_unit(med, fz_factor)
            if no_grip:  # fz too heavy against fx as well: fz's unit alone is wrong
                cause = (f"fz in {unit} although {fz_from} says {fz_unit}?" if fz_from is not None and unit
                         else "fz in a smaller unit than fx (or a wrong column)?")
            else:
                cause = f"fx and fz in {unit}?" if unit else "check the force unit"
            fix = (f"correct the header ({fz_from[len('header '):]})" if header
                   else f"give --force-unit {unit}" if unit and not no_grip
                   else "give each column's unit in its header ('fz [N]')")
            raise TcalError(f"{span} are heavier than any tyre test (tcal's 2–20 t machines carry 5–50 kN per "
                            f"wheel, a loaded 100 t dump truck about 170 kN): {cause} {fix}", path=label)
    if no_grip:
        if fz is None:
            cause = "μ is Fx/Fz (about 0.05 on ice to 1.2 on dry asphalt): wrong column, or a units mistake?"
        elif fz_factor > fx_factor:
            cause = f"fz in N although {fz_from or 'its unit'} says {fz_unit}?"
        else:
            cause = "fx in kN while fz is in N?"
        raise TcalError(f"|μ| never exceeds {amax:.3g} although |slip| reaches {np.max(np.abs(kappa)):.3g}: no tyre "
                        f"grips that little (wet ice at 0 °C still gives about 0.05): {cause}", path=label)
    if fnomin is None:
        return
    if fz is not None:
        med = float(np.median(fz))
        if not 0.1 * med <= fnomin <= 10.0 * med:
            raise TcalError(f"--fnomin {fnomin:.6g} N is far from the data's loads (median Fz {med:.6g} N): in kN? "
                            "give an FNOMIN in N within 0.1–10 × the loads, or leave it out (the median is used)",
                            path=label)
    elif fnomin < MIN_WHEEL_LOAD:
        raise TcalError(f"--fnomin {fnomin:.6g} N is lighter than any wheel load (a loaded bicycle wheel carries about "
                        "400 N): in kN? give it in N", path=label)
    elif fnomin > MAX_WHEEL_LOAD:
        raise TcalError(f"--fnomin {fnomin:.6g} N is heavier than any tyre test's wheel load (above "
                        f"{MAX_WHEEL_LOAD / 1e3:g} kN): give it in N", path=label)


def _output_plan(outputs: tuple[str, ...], plot: str | None, surfaces: list[str | None]
                 ) -> list[tuple[Path, str, str | None]]:
    """Every file fit-tire writes, as (path, kind "json"/"tir"/"plot", surface of a .tir): one .tir per -o FIT.tir,
    or FIT_<surface>.tir for each surface when there are several (docs/fit.md)."""
    plan: list[tuple[Path, str, str | None]] = []
    for out in outputs:
        if Path(out).suffix.lower() == ".json":
            plan.append((Path(out), "json", None))
        elif len(surfaces) == 1 or Path(out).suffix.lower() != ".tir":  # a wrong suffix is refused as given
            plan.append((Path(out), "tir", surfaces[0]))
        else:
            plan += [(Path(out).with_name(f"{Path(out).stem}_{_safe(str(s))}.tir"), "tir", s) for s in surfaces]
    if plot is not None:
        plan.append((Path(plot), "plot", None))
    return plan


def _check_plan(plan: list[tuple[Path, str, str | None]], data_path: str | os.PathLike[str]) -> None:
    from tcal.toolkit.outputs import check_outputs

    suffixes = {"json": (".json", ".tir"), "tir": (".json", ".tir"), "plot": (".png", ".pdf", ".svg")}
    check_outputs([(p, suffixes[kind], "plot" if kind == "plot" else "fit output" if s is None
                    else f"fit output of surface {s!r}") for p, kind, s in plan], inputs=[data_path])


def _fit_warnings(d: dict[str, Any]) -> list[str]:
    """A fit's caveats: parameters at a bound, a peak outside the data, else a κ*/μ* no tyre has (the same
    `peak_plausibility` warning as when the FIT.json is loaded)."""
    out = []
    if d.get("at_bound"):
        out.append(f"{', '.join(d['at_bound'])} at a bound; intervals unreliable")
    if d.get("peak_in_data") is False:
        out.append(str(d["peak_note"]))
    elif d.get("kappa_peak") is not None and d.get("mu_peak") is not None:
        note = mirror_note(float(d["kappa_peak"]), d["slip_range"]) if _pair(d.get("slip_range")) else None
        out += ([note] if note else []) + peak_plausibility(float(d["kappa_peak"]), float(d["mu_peak"]))
    return out


def fit_tire_file(path: str | os.PathLike[str], *, outputs: tuple[str, ...] = (), plot: str | None = None,
                  loss: str = "linear", bootstrap: int = 0, seed: int = 0, load_model: str = "none",
                  fnomin: float | None = None, slip_col: str = "slip_ratio", fx_col: str | None = None,
                  fz_col: str | None = None, mu_col: str | None = None, slip_unit: str | None = None,
                  force_unit: str | None = None, progress: Callable[[float], None] | None = None) -> dict[str, Any]:
    """`tcal fit-tire`: read, fit (per surface), write `-o` outputs (.json and/or .tir) and the plot.

    Every output, the per-surface FIT_<surface>.tir too, is checked (`check_outputs`) before any fit runs.
    Returns the contract §5 result (top-level fit keys, or `fits` by surface) with `dropped` counts, `warnings`
    (dropped rows, parameters at a bound, a peak outside the data; each fit also has its own) and `written`.
    The writes are atomic; inside `tcal.toolkit.outputs.all_or_nothing` they land together when it commits.
    """
    from .magic_formula import CONSTANT, MF61, fit_mu
    from .tir import write_tir

    _check_plan(_output_plan(outputs, plot, [None]), path)  # what is known before reading: refuse it at once
    data = read_tire_data(path, slip_col=slip_col, fx_col=fx_col, fz_col=fz_col, mu_col=mu_col,
                          slip_unit=slip_unit, force_unit=force_unit)
    groups: list[tuple[str | None, np.ndarray]]
    if data.surface is None:
        groups = [(None, np.ones(data.kappa.size, dtype=bool))]
    else:
        groups = [(str(s), data.surface == s) for s in dict.fromkeys(data.surface.tolist())]
    plan = _output_plan(outputs, plot, [name for name, _ in groups])
    _check_plan(plan, path)
    n_dropped = int(sum(data.dropped.values()))
    model = CONSTANT if load_model == "none" else MF61
    unit_info: dict[str, Any] = {}
    if data.fz is not None:
        fz_header = split_unit(data.columns["fz"])[1]
        unit_info = {"fz_unit": data.units["fz"], "fz_factor": force_factor(data.units["fz"], "fz", Path(path)),
                     "fx_factor": force_factor(data.units["fx"], "fx", Path(path)),
                     "fz_from": (f"--force-unit {force_unit}" if force_unit is not None
                                 else f"header {data.columns['fz']!r}" if fz_header is not None else None)}
    for name, sel in groups:
        label = data.source if name is None else f"{data.source} (surface {name})"
        n = int(sel.sum())
        if n <= model.p:
            why = (f"{n_dropped} of the file's {data.rows} rows were dropped: {dropped_counts(data.dropped)}"
                   if n_dropped else f"the file has {data.rows} rows")
            raise TcalError(f"only {n} usable rows, need more than the {model.p} parameters of the "
                            f"{'eq. 10' if model is CONSTANT else 'mf61 load'} model ({why})", path=label)
        check_units(data.kappa[sel], data.mu[sel], None if data.fz is None else data.fz[sel], fnomin, label,
                    **unit_info)
    fits: dict[str | None, dict[str, Any]] = {}
    results = {}
    for name, sel in groups:
        label = data.source if name is None else f"{data.source} (surface {name})"
        fz = None if data.fz is None else data.fz[sel]
        res = fit_mu(data.kappa[sel], data.mu[sel], fz, loss=loss, load_model=load_model, fnomin=fnomin,
                     bootstrap=bootstrap, seed=seed, progress=progress, label=label)
        if res.fnomin is None:
            res.fnomin = _reference_wheel_load()
        d = res.to_dict()
        d["fnomin"] = res.fnomin
        d["fnomin_source"] = ("--fnomin" if fnomin is not None else "median fz" if fz is not None
                              else "reference machine mass·g/4 (no fz column; curve does not depend on it)")
        d["slip_range"] = [float(data.kappa[sel].min()), float(data.kappa[sel].max())]
        if fz is not None:
            d["fz_range"] = [float(fz.min()), float(fz.max())]
        d["warnings"] = _fit_warnings(d)
        fits[name] = d
        results[name] = res
    warnings = ([f"dropped {n_dropped} of {data.rows} rows ({dropped_counts(data.dropped)})"] if n_dropped else [])
    warnings += [w if name is None else f"surface {name}: {w}" for name, d in fits.items() for w in d["warnings"]]
    extras: dict[str, Any] = {"dropped": data.dropped, "n_dropped": n_dropped, "source": data.source,
                              "columns": data.columns, "units": data.units}
    if data.csv_format is not None:
        extras["csv_format"] = data.csv_format
    if data.surface is None:
        result: dict[str, Any] = {**fits[None], **extras}
    else:
        result = {"fits": fits, "surfaces": list(fits), **extras}
    result["warnings"] = warnings
    written: list[str] = []
    for target, kind, name in plan:
        if kind == "json":
            from tcal.toolkit.atomic import to_json, write_text_atomic

            write_text_atomic(target, to_json(result) + "\n")
        elif kind == "tir":
            d = fits[name]
            p = tir_params_from_fit(d, source=str(target))
            write_tir(target, p, kpumin=min(d["slip_range"][0], 0.0), kpumax=max(d["slip_range"][1], 0.0),
                      fzmin=d.get("fz_range", [None, None])[0], fzmax=d.get("fz_range", [None, None])[1],
                      comments=[f"Fitted by tcal fit-tire from {data.source}"
                                + ("" if name is None else f", surface {name}"),
                                f"load model {d['load_model']}, loss {d['loss']}, n = {d['n']}"])
        else:
            from .plot import plot_fits

            plot_fits(target, data, results)
        written.append(str(target))
    result["written"] = written
    return result


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name) or "surface"


def tire_info(path: str | os.PathLike[str], fz: float | None = None, surface: str | None = None) -> dict[str, Any]:
    """`tcal tire-info`: fz, B, C, D, E, kappa_peak, mu_peak, mf_version (+ peak method, shifts) at a load, and
    `warnings` (a list, empty when there is nothing to say)."""
    curve = load_tire(path, fz=fz, surface=surface)
    b, c, d, e = curve.coefficients
    out: dict[str, Any] = {"fz": curve.fz, "B": b, "C": c, "D": d, "E": e, "kappa_peak": curve.kappa_peak,
                           "mu_peak": curve.mu_peak, "mf_version": curve.mf_version,
                           "peak_method": curve.peak_method, "source": curve.source}
    out.update(curve.extras)
    out["warnings"] = list(curve.extras.get("warnings", []))  # always a list (contract: every command's JSON)
    return out
