"""TNO .tir property files: reading, writing, and the longitudinal pure-slip force Fx0(κ, Fz).

Only what tcal needs: the longitudinal pure-slip subset of MF-Tyre 5.2, MF 6.1 and PAC2002 at camber 0
(and, for 6.1, at nominal inflation pressure). Equations are Pacejka, *Tire and Vehicle Dynamics* (2006),
§4.3.2, eqs. 4.E1–4.E2 and 4.E9–4.E18; with SHx = SVx = 0 the curve is the paper's eq. 10 scaled by Fz (eq. 11).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from tcal.toolkit.errors import TcalError

# ---------------------------------------------------------------------------------------------- parsing


@dataclass(frozen=True)
class TirEntry:
    """One `KEY = value` line: the value (float or str; None for an empty value) and its 1-based line number."""

    value: float | str | None
    line: int


@dataclass
class TirFile:
    """A parsed .tir file: key/value sections and free-form table sections (e.g. [SHAPE])."""

    source: str
    sections: dict[str, dict[str, TirEntry]] = field(default_factory=dict)
    tables: dict[str, list[list[float]]] = field(default_factory=dict)

    def find(self, key: str, section: str | None = None, *, empty: bool = False) -> TirEntry | None:
        """The entry for `key` in `section` (if given and present), else in any section.

        An empty value (`KEY =`, as MATLAB's MF-Tyre export writes for unused keys) reads as absent unless
        `empty` is true."""
        key = key.upper()
        hit = None
        if section and key in self.sections.get(section.upper(), {}):
            hit = self.sections[section.upper()][key]
        else:
            for entries in self.sections.values():
                if key in entries:
                    hit = entries[key]
                    break
        if hit is not None and hit.value is None and not empty:
            return None
        return hit

    def number(self, key: str, section: str | None = None, default: float | None = None) -> float:
        """A numeric value; missing keys take `default` or raise a TcalError naming the key."""
        entry = self.find(key, section)
        if entry is None:
            if default is None:
                blank = self.find(key, section, empty=True)
                if blank is not None:
                    raise TcalError(f"required key {key} has no value", path=self.source, where=f"line {blank.line}")
                where = f"[{section}]" if section else None
                raise TcalError(f"missing required key {key}", path=self.source, where=where)
            return float(default)
        if not isinstance(entry.value, float):
            raise TcalError(f"{key} must be a number, got {entry.value!r}", path=self.source,
                            where=f"line {entry.line}")
        if not math.isfinite(entry.value):
            raise TcalError(f"{key} must be finite, got {entry.value}", path=self.source, where=f"line {entry.line}")
        return entry.value

    def optional(self, key: str, section: str | None = None) -> float | None:
        """A numeric value, or None when the key is absent or empty."""
        return None if self.find(key, section) is None else self.number(key, section)

    def text(self, key: str, default: str | None = None) -> str | None:
        """A value as text (numbers formatted back), or `default` when absent."""
        entry = self.find(key)
        if entry is None:
            return default
        v = entry.value
        return v if isinstance(v, str) else (str(int(v)) if float(v).is_integer() else repr(v))


_SECTION = re.compile(r"^\[\s*([A-Za-z0-9_]+)\s*\]$")
_KEY = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eEdD][+-]?\d+)?$")


def _strip_comment(line: str) -> str:
    """Drop a trailing `$ comment` (not inside a quoted string); `!`/`$` at the start make a comment line."""
    s = line.strip()
    if not s or s[0] in "!$":
        return ""
    out, quote = [], None
    for ch in s:
        if quote:
            out.append(ch)
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
            out.append(ch)
        elif ch in "$!":
            break
        else:
            out.append(ch)
    return "".join(out).strip()


_EMPTY = object()


def _parse_value(raw: str) -> float | str | object | None:
    """A .tir value: quoted string, number (Fortran D exponents allowed) or bare word; `_EMPTY` for no value
    at all; None if malformed."""
    raw = raw.strip()
    if not raw:
        return _EMPTY
    if len(raw) >= 2 and raw[0] == raw[-1] and raw[0] in "'\"":
        return raw[1:-1]
    if _NUMBER.match(raw):
        return float(raw.replace("d", "e").replace("D", "E"))
    if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.\-]*", raw):
        return raw
    return None


def parse_tir(text: str, source: str = "<tir>") -> TirFile:
    """Parse .tir text. A line that is neither comment, section, `KEY = value` nor a numeric table row
    is a TcalError naming the line."""
    tir = TirFile(source=source)
    section: str | None = None
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = _strip_comment(line)
        if not s:
            continue
        m = _SECTION.match(s)
        if m:
            section = m.group(1).upper()
            tir.sections.setdefault(section, {})
            continue
        where = f"line {lineno}"
        if "=" in s:
            key, _, raw = s.partition("=")
            key = key.strip().upper()
            if not _KEY.match(key):
                raise TcalError(f"bad key {key!r} in {line.strip()!r}", path=source, where=where)
            if section is None:
                raise TcalError(f"{key} appears before any [SECTION]", path=source, where=where)
            value = _parse_value(raw)
            if value is None:
                raise TcalError(f"cannot read the value of {key}: {raw.strip()!r}", path=source, where=where)
            if key in tir.sections[section]:
                raise TcalError(f"{key} given twice in [{section}] (first on line "
                                f"{tir.sections[section][key].line})", path=source, where=where)
            tir.sections[section][key] = TirEntry(None if value is _EMPTY else value, lineno)  # type: ignore[arg-type]
            continue
        if s.startswith("{") and s.endswith("}"):  # column header of a table, e.g. {pen fz}
            continue
        cells = s.split()
        if section is not None and all(_NUMBER.match(c) for c in cells):
            tir.tables.setdefault(section, []).append([float(c.replace("D", "E").replace("d", "e")) for c in cells])
            continue
        raise TcalError(f"expected KEY = value, [SECTION] or a numeric table row, got {line.strip()!r}",
                        path=source, where=where)
    if not tir.sections:
        raise TcalError("no [SECTION] found: not a .tir file", path=source)
    return tir


def read_tir(path: str | os.PathLike[str]) -> TirFile:
    """Read and parse a .tir file (latin-1 tolerant)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise TcalError(f"cannot read: {exc.strerror or exc}", path=p) from None
    return parse_tir(raw.decode("utf-8", errors="replace"), source=str(p))


# ---------------------------------------------------------------------------------- longitudinal model

_LONG = "LONGITUDINAL_COEFFICIENTS"
_SCALE = "SCALING_COEFFICIENTS"


@dataclass(frozen=True)
class LongitudinalMF:
    """Longitudinal pure-slip Magic Formula coefficients of a .tir (names as in the file, lower case).

    `family` selects the equation variant: "MF5.2", "MF6.1" or "PAC2002" (identical for pure Fx0 at
    camber 0 except the λ'μx of SVx in 6.1). `mf_version` is the file's FITTYP (or its PROPERTY_FILE_FORMAT).
    """

    fnomin: float
    pcx1: float
    pdx1: float
    pkx1: float
    pdx2: float = 0.0
    pdx3: float = 0.0
    pex1: float = 0.0
    pex2: float = 0.0
    pex3: float = 0.0
    pex4: float = 0.0
    pkx2: float = 0.0
    pkx3: float = 0.0
    phx1: float = 0.0
    phx2: float = 0.0
    pvx1: float = 0.0
    pvx2: float = 0.0
    ppx1: float = 0.0
    ppx2: float = 0.0
    ppx3: float = 0.0
    ppx4: float = 0.0
    lfzo: float = 1.0
    lcx: float = 1.0
    lmux: float = 1.0
    lex: float = 1.0
    lkx: float = 1.0
    lhx: float = 1.0
    lvx: float = 1.0
    family: str = "MF6.1"
    mf_version: str = "61"
    source: str = ""
    kpumin: float | None = None  # [LONG_SLIP_RANGE] validity of the fit, when the file gives it
    kpumax: float | None = None
    fzmin: float | None = None  # [VERTICAL_FORCE_RANGE]
    fzmax: float | None = None
    lines: dict[str, int] = field(default_factory=dict, compare=False, repr=False)  # coefficient → .tir line


_REQUIRED = ("pcx1", "pdx1", "pkx1")
_SCALING = ("lfzo", "lcx", "lmux", "lex", "lkx", "lhx", "lvx")
_RANGES = {"kpumin": "LONG_SLIP_RANGE", "kpumax": "LONG_SLIP_RANGE", "fzmin": "VERTICAL_FORCE_RANGE",
           "fzmax": "VERTICAL_FORCE_RANGE"}


def _family(fittyp: str | None, fmt: str | None) -> str:
    """Equation family from FITTYP / PROPERTY_FILE_FORMAT."""
    fmt_u = (fmt or "").upper().replace(" ", "")
    if "PAC2002" in fmt_u or "PAC02" in fmt_u:
        return "PAC2002"
    if fittyp in ("61", "62") or fmt_u.startswith(("MF_61", "MF_62", "MF61", "MF62", "MF_6", "MF6")):
        return "MF6.1"
    return "MF5.2"


def longitudinal_from_tir(tir: TirFile) -> LongitudinalMF:
    """Pick the longitudinal pure-slip coefficients out of a parsed .tir (scaling factors default to 1).

    FNOMIN, FZMIN, FZMAX are converted to N from the file's [UNITS] FORCE (`unit_factors`); the coefficients
    are dimensionless. Coefficients that cannot describe a tyre at any load are a TcalError naming the
    coefficient and its line (`check_coefficients`)."""
    fittyp = tir.text("FITTYP")
    fmt = tir.text("PROPERTY_FILE_FORMAT")
    factors = unit_factors(tir)
    values: dict[str, Any] = {"fnomin": tir.number("FNOMIN", "VERTICAL")}
    for f in fields(LongitudinalMF):
        name = f.name
        if name in ("fnomin", "family", "mf_version", "source", "lines"):
            continue
        if name in _RANGES:
            values[name] = tir.optional(name.upper(), _RANGES[name])
            continue
        if name in _SCALING:
            values[name] = tir.number(name.upper(), _SCALE, default=1.0)
        elif name in _REQUIRED:
            values[name] = tir.number(name.upper(), _LONG)
        else:
            values[name] = tir.number(name.upper(), _LONG, default=0.0)
    for key in ("fnomin", "fzmin", "fzmax"):
        if values[key] is not None:
            values[key] = si_value(tir, key, values[key], factors)
    lines = {}
    for name in values:
        entry = tir.find(name.upper(), _RANGES.get(name))
        if entry is not None:
            lines[name] = entry.line
    p = LongitudinalMF(**values, family=_family(fittyp, fmt), mf_version=fittyp or (fmt or "unknown"),
                       source=tir.source, lines=lines)
    check_coefficients(p, curve=False)
    return p


def _where(p: LongitudinalMF, *names: str) -> str | None:
    """'line N' of the first of `names` the file gives (None for a FIT.json or defaults)."""
    for n in names:
        if n in p.lines:
            return f"line {p.lines[n]}"
    return None


def coefficient_text(p: LongitudinalMF, *names: str) -> str:
    """'PCX1 = 0 (line 87), LCX = 1' — the named coefficients with their values and lines, for messages."""
    out = []
    for n in names:
        line = p.lines.get(n)
        out.append(f"{n.upper()} = {getattr(p, n):.6g}" + (f" (line {line})" if line else ""))
    return ", ".join(out)


def check_coefficients(p: LongitudinalMF, curve: bool = True) -> None:
    """TcalError naming the coefficient (and its line) when the load-independent part cannot be a tyre:
    FNOMIN > 0, 0 ≤ FZMIN ≤ FZMAX, KPUMIN ≤ KPUMAX (on reading); with `curve` (before the curve is evaluated)
    also Cx = PCX1·LCX in (0, 2] and LFZO, LMUX, LKX > 0. Load-dependent quantities (μx, Bx, Ex, SHx, SVx)
    are checked where the curve is evaluated, at a load (tcal.fit.tire_io)."""
    def fail(msg: str, *names: str) -> None:
        raise TcalError(msg, path=p.source, where=_where(p, *names))

    if not p.fnomin > 0:
        fail(f"FNOMIN must be > 0 N, got {p.fnomin:g}", "fnomin")
    if p.fzmin is not None and p.fzmax is not None and not 0 <= p.fzmin <= p.fzmax:
        fail(f"FZMIN..FZMAX = {p.fzmin:g}..{p.fzmax:g} N is not a load range (need 0 ≤ FZMIN ≤ FZMAX)", "fzmin")
    if p.kpumin is not None and p.kpumax is not None and not p.kpumin <= p.kpumax:
        fail(f"KPUMIN = {p.kpumin:g} > KPUMAX = {p.kpumax:g}: not a slip range", "kpumin")
    if not curve:
        return
    cx = p.pcx1 * p.lcx
    if not 0.0 < cx <= 2.0:
        fail(f"{coefficient_text(p, 'pcx1', 'lcx')}: Cx = PCX1·LCX = {cx:.6g} must be in (0, 2] (the shape factor of "
             "eq. 10: C ≤ 0 has no friction, C > 2 makes μ change sign at large slip)", "pcx1", "lcx")
    for n, what in (("lfzo", "the nominal-load scale"), ("lmux", "the friction scale"),
                    ("lkx", "the slip-stiffness scale")):
        if not getattr(p, n) > 0:
            fail(f"{coefficient_text(p, n)}: {what} {n.upper()} must be > 0", n)


# ------------------------------------------------------------------------------------------------ units

#: [UNITS] key → the SI unit tcal wants (pint name); values the file gives in other units are converted
UNIT_KINDS: dict[str, str] = {"LENGTH": "meter", "FORCE": "newton", "ANGLE": "radian", "MASS": "kilogram",
                              "TIME": "second", "PRESSURE": "pascal"}
#: ADAMS / MF-Tool spellings (lower case) → pint names; anything else is tried on pint as written
UNIT_SPELLINGS: dict[str, str] = {
    "meter": "meter", "meters": "meter", "metre": "meter", "metres": "meter", "m": "meter",
    "millimeter": "millimeter", "millimeters": "millimeter", "millimetre": "millimeter", "mm": "millimeter",
    "centimeter": "centimeter", "cm": "centimeter", "kilometer": "kilometer", "km": "kilometer",
    "inch": "inch", "inches": "inch", "in": "inch", "foot": "foot", "feet": "foot", "ft": "foot",
    "newton": "newton", "newtons": "newton", "n": "newton", "kn": "kilonewton", "kilonewton": "kilonewton",
    "kilonewtons": "kilonewton", "lbf": "pound_force", "pound_force": "pound_force", "kgf": "kilogram_force",
    "radian": "radian", "radians": "radian", "rad": "radian", "deg": "degree", "degree": "degree",
    "degrees": "degree",
    "kg": "kilogram", "kilogram": "kilogram", "kilograms": "kilogram", "g": "gram", "gram": "gram",
    "grams": "gram", "tonne": "tonne", "t": "tonne", "lbm": "pound", "pound_mass": "pound",
    "second": "second", "seconds": "second", "sec": "second", "s": "second", "millisecond": "millisecond",
    "ms": "millisecond", "minute": "minute", "min": "minute", "hour": "hour", "h": "hour",
    "pascal": "pascal", "pa": "pascal", "kpa": "kilopascal", "mpa": "megapascal", "bar": "bar",
    "mbar": "millibar", "psi": "psi", "n/m2": "pascal", "n/m^2": "pascal", "n/mm2": "newton / millimeter ** 2",
}
#: the values tcal reads that carry a unit, and the [UNITS] kind they are in
DIMENSIONAL: dict[str, str] = {"FNOMIN": "FORCE", "FZMIN": "FORCE", "FZMAX": "FORCE", "UNLOADED_RADIUS": "LENGTH",
                               "LONGVL": "LENGTH/TIME", "NOMPRES": "PRESSURE", "INFLPRES": "PRESSURE"}


def unit_factors(tir: TirFile) -> dict[str, float]:
    """SI factor of each [UNITS] kind (1 when the file has no [UNITS] or leaves a kind out: SI assumed).

    Spellings are case-insensitive ('meter', 'mm', 'newton', 'N', 'kN', 'radian(s)', 'deg', 'kg', 'second',
    'pascal', 'psi' …); a unit tcal does not know, or one of the wrong kind ('furlong' as FORCE), is a
    TcalError naming the key and its line."""
    from tcal.toolkit.units import si_factor

    out = dict.fromkeys(UNIT_KINDS, 1.0)
    for key, entry in tir.sections.get("UNITS", {}).items():
        if key not in UNIT_KINDS or entry.value is None:
            continue
        where = f"line {entry.line}"
        if not isinstance(entry.value, str):
            raise TcalError(f"[UNITS] {key} = {entry.value!r} is not a unit name", path=tir.source, where=where)
        raw = entry.value.strip()
        name = UNIT_SPELLINGS.get(raw.lower(), raw)
        if name == UNIT_KINDS[key]:  # already SI: no need to build pint's registry (≈ 0.5 s)
            continue
        try:
            scale, offset, _ = si_factor(name, UNIT_KINDS[key])
        except TcalError:
            raise TcalError(f"[UNITS] {key} = {raw!r} is not a {key.lower()} unit tcal knows (SI: "
                            f"{UNIT_KINDS[key]}; e.g. {_EXAMPLES[key]})", path=tir.source, where=where) from None
        if offset != 0.0 or not (math.isfinite(scale) and scale > 0):
            raise TcalError(f"[UNITS] {key} = {raw!r} is not a plain scale of {UNIT_KINDS[key]}", path=tir.source,
                            where=where)
        out[key] = scale
    return out


_EXAMPLES = {"LENGTH": "'meter', 'mm'", "FORCE": "'newton', 'N', 'kN'", "ANGLE": "'radian', 'deg'",
             "MASS": "'kg'", "TIME": "'second'", "PRESSURE": "'pascal', 'bar', 'psi'"}


def si_value(tir: TirFile, key: str, value: float, factors: dict[str, float] | None = None) -> float:
    """`value` of the dimensional key `key` (DIMENSIONAL) in SI, from the file's [UNITS]."""
    f = unit_factors(tir) if factors is None else factors
    kind = DIMENSIONAL[key.upper()]
    if "/" in kind:
        num, den = kind.split("/")
        return value * f[num] / f[den]
    return value * f[kind]


def load_tir(path: str | os.PathLike[str]) -> LongitudinalMF:
    """Read a .tir and return its longitudinal pure-slip coefficients."""
    return longitudinal_from_tir(read_tir(path))


@dataclass(frozen=True)
class LoadPoint:
    """The MF quantities at one load: eq. 10 shape (B, C, D = μx, E for κx > 0 and < 0) plus shifts."""

    fz: float
    B: float
    C: float
    D: float
    E: float
    E_braking: float
    shx: float
    svx_per_fz: float


def _lmux_prime(p: LongitudinalMF) -> float:
    """λ'μx of SVx: λμx in MF 5.2/PAC2002; Aμ·λ/(1 + (Aμ − 1)·λ) with Aμ = 10 in MF 6.1."""
    if p.family == "MF6.1":
        a_mu = 10.0
        return a_mu * p.lmux / (1.0 + (a_mu - 1.0) * p.lmux)
    return p.lmux


def _terms(p: LongitudinalMF, fz: np.ndarray, dpi: float = 0.0) -> dict[str, np.ndarray]:
    """Load-dependent terms, Pacejka (2006) eqs. 4.E1–4.E2, 4.E11–4.E18 at camber 0 (ζ1 = 1).

    The 6.1 pressure factors use dpi = (p − p0)/p0 = 0 (nominal pressure) unless given.
    """
    fz0 = p.fnomin * p.lfzo  # 4.E1
    dfz = (fz - fz0) / fz0  # 4.E2
    cx = p.pcx1 * p.lcx  # 4.E11
    press_mu = 1.0 + p.ppx3 * dpi + p.ppx4 * dpi * dpi if p.family == "MF6.1" else 1.0
    press_k = 1.0 + p.ppx1 * dpi + p.ppx2 * dpi * dpi if p.family == "MF6.1" else 1.0
    mux = (p.pdx1 + p.pdx2 * dfz) * press_mu * p.lmux  # 4.E13 with γ = 0
    dx = mux * fz  # 4.E12
    e0 = (p.pex1 + p.pex2 * dfz + p.pex3 * dfz * dfz) * p.lex  # 4.E14 without the sgn(κx) factor
    kx = fz * (p.pkx1 + p.pkx2 * dfz) * np.exp(p.pkx3 * dfz) * press_k * p.lkx  # 4.E15
    with np.errstate(divide="ignore", invalid="ignore"):
        bx = kx / (cx * dx)  # 4.E16 (εx = 0)
    shx = (p.phx1 + p.phx2 * dfz) * p.lhx  # 4.E17
    svx = fz * (p.pvx1 + p.pvx2 * dfz) * p.lvx * _lmux_prime(p)  # 4.E18
    return {"dfz": dfz, "cx": np.broadcast_to(cx, np.shape(fz)), "mux": mux, "dx": dx, "e0": e0, "bx": bx,
            "shx": shx, "svx": svx}


def fx0(p: LongitudinalMF, kappa: ArrayLike, fz: ArrayLike, dpi: float = 0.0) -> np.ndarray:
    """Longitudinal pure-slip force Fx0(κ, Fz) in N, Pacejka (2006) eq. 4.E9; broadcasts κ against Fz.

    Fx0 = Dx·sin(Cx·atan(Bx·κx − Ex·(Bx·κx − atan(Bx·κx)))) + SVx, κx = κ + SHx,
    Ex = (pEx1 + pEx2·dfz + pEx3·dfz²)(1 − pEx4·sgn κx)·λEx ≤ 1.
    """
    kappa, fz = np.broadcast_arrays(np.asarray(kappa, dtype=float), np.asarray(fz, dtype=float))
    t = _terms(p, fz, dpi)
    kx = kappa + t["shx"]  # 4.E10
    ex = np.minimum(t["e0"] * (1.0 - p.pex4 * np.sign(kx)), 1.0)  # 4.E14
    bk = t["bx"] * kx
    return t["dx"] * np.sin(t["cx"] * np.arctan(bk - ex * (bk - np.arctan(bk)))) + t["svx"]


def at_load(p: LongitudinalMF, fz: float, dpi: float = 0.0) -> LoadPoint:
    """B, C, D (= μx), E (traction and braking side, clipped at 1) and shifts at one load."""
    t = _terms(p, np.asarray(float(fz)), dpi)
    e0 = float(t["e0"])
    return LoadPoint(fz=float(fz), B=float(t["bx"]), C=float(t["cx"]), D=float(t["mux"]),
                     E=min(e0 * (1.0 - p.pex4), 1.0), E_braking=min(e0 * (1.0 + p.pex4), 1.0),
                     shx=float(t["shx"]), svx_per_fz=float(t["svx"]) / float(fz))


# ------------------------------------------------------------------------------------------------ writing


def _num(v: float) -> str:
    """Shortest round-tripping text of a float (repr), so a written .tir reproduces the curve exactly."""
    if not math.isfinite(v):
        raise TcalError(f"cannot write a non-finite coefficient ({v}) to a .tir")
    return repr(float(v))


_COMMENTS = {
    "PCX1": "Shape factor Cfx for longitudinal force",
    "PDX1": "Longitudinal friction Mux at Fznom",
    "PDX2": "Variation of friction Mux with load",
    "PEX1": "Longitudinal curvature Efx at Fznom",
    "PEX2": "Variation of curvature Efx with load",
    "PEX3": "Variation of curvature Efx with load squared",
    "PEX4": "Factor in curvature Efx while driving",
    "PKX1": "Longitudinal slip stiffness Kfx/Fz at Fznom",
    "PKX2": "Variation of slip stiffness Kfx/Fz with load",
    "PKX3": "Exponent in slip stiffness Kfx/Fz with load",
    "PHX1": "Horizontal shift Shx at Fznom",
    "PHX2": "Variation of shift Shx with load",
    "PVX1": "Vertical shift Svx/Fz at Fznom",
    "PVX2": "Variation of shift Svx/Fz with load",
}


def format_tir(p: LongitudinalMF, *, unloaded_radius: float = 0.394, kpumin: float = -1.5, kpumax: float = 1.5,
               fzmin: float | None = None, fzmax: float | None = None, comments: list[str] | None = None) -> str:
    """The longitudinal pure-slip subset of a TNO .tir (MF 6.1 layout, FITTYP 61), every number round-tripping.

    UNLOADED_RADIUS is not measured by a slip test; the default is the reference machine's r_d (a placeholder).
    """
    lines = ["[MDI_HEADER]", "FILE_TYPE                = 'tir'", "FILE_VERSION             = 3.0",
             "FILE_FORMAT              = 'ASCII'"]
    for c in comments or []:
        lines.append(f"! {c}")
    lines += ["$" + "-" * 60 + "units", "[UNITS]", "LENGTH                   = 'meter'",
              "FORCE                    = 'newton'", "ANGLE                    = 'radian'",
              "MASS                     = 'kg'", "TIME                     = 'second'",
              "$" + "-" * 60 + "model", "[MODEL]", "FITTYP                   = 61               $Magic Formula 6.1",
              "PROPERTY_FILE_FORMAT     = 'MF_61'",
              "USE_MODE                 = 1                $Fx only (longitudinal pure slip subset)",
              "$" + "-" * 60 + "dimension", "[DIMENSION]",
              f"UNLOADED_RADIUS          = {_num(unloaded_radius)}  $placeholder (not from the slip test)",
              "$" + "-" * 60 + "vertical", "[VERTICAL]",
              f"FNOMIN                   = {_num(p.fnomin)}  $Nominal wheel load",
              "$" + "-" * 60 + "long_slip_range", "[LONG_SLIP_RANGE]",
              f"KPUMIN                   = {_num(kpumin)}  $Minimum valid wheel slip",
              f"KPUMAX                   = {_num(kpumax)}  $Maximum valid wheel slip"]
    if fzmin is not None and fzmax is not None:
        lines += ["$" + "-" * 60 + "vertical_force_range", "[VERTICAL_FORCE_RANGE]",
                  f"FZMIN                    = {_num(fzmin)}  $Minimum allowed wheel load",
                  f"FZMAX                    = {_num(fzmax)}  $Maximum allowed wheel load"]
    lines += ["$" + "-" * 60 + "scaling", "[SCALING_COEFFICIENTS]"]
    for name in _SCALING:
        lines.append(f"{name.upper():<24} = {_num(getattr(p, name))}")
    lines += ["$" + "-" * 60 + "longitudinal", f"[{_LONG}]"]
    for key, comment in _COMMENTS.items():
        lines.append(f"{key:<24} = {_num(getattr(p, key.lower())):<24} ${comment}")
    return "\n".join(lines) + "\n"


def write_tir(path: str | os.PathLike[str], p: LongitudinalMF, **kw: Any) -> None:
    """Write `format_tir(p, **kw)` atomically."""
    from tcal.toolkit.atomic import write_text_atomic

    write_text_atomic(path, format_tir(p, **kw))
