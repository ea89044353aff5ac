"""Unit conversion at the edges of tcal (pint). Inside tcal everything is SI.

The pint registry is built lazily on first use so importing tcal stays fast.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from .errors import TcalError

# Unit spellings found in real DBCs that pint does not know as written.
_ALIASES: dict[str, str] = {
    "": "dimensionless",
    "-": "dimensionless",
    "%": "percent",
    "rpm": "revolution / minute",
    "RPM": "revolution / minute",
    "1/min": "revolution / minute",
    "U/min": "revolution / minute",
    "Nm": "newton * meter",
    "N.m": "newton * meter",
    "N*m": "newton * meter",
    "km/h": "kilometer / hour",
    "kph": "kilometer / hour",
    "kmh": "kilometer / hour",
    "deg": "degree",
    "°": "degree",
    "degC": "degC",
    "°C": "degC",
    "rad/s": "radian / second",
    "m/s2": "meter / second ** 2",
    "m/s^2": "meter / second ** 2",
    "mps": "meter / second",
    "psi": "psi",
    "mbar": "millibar",
    "bar": "bar",
    "kPa": "kilopascal",
    "MPa": "megapascal",
    "kN": "kilonewton",
    # pint would read these with an SI prefix: kilo-mph (447 m/s), kilo-nanometre
    "kmph": "kilometer / hour",
    "kNm": "kilonewton * meter",
    "daNm": "decanewton * meter",
    # pint would read these as another unit: nanometre, pico-carat, a typographic point; nobody logs those on CAN
    "nm": "newton * meter",
    "N-m": "newton * meter",
    "pct": "percent",
    "PCT": "percent",
    "Pct": "percent",
    "rev/min": "revolution / minute",
    "r/min": "revolution / minute",
    "rev/s": "revolution / second",
    "deg C": "degC",
    # a rotational speed in Hz is revolutions per second (2π rad/s), as rpm is revolutions per minute; pint's
    # hertz is 1/s, which an angular-speed target would read as 1 rad/s
    "Hz": "revolution / second",
}

#: spellings pint reads as something no vehicle DBC means (an SI prefix on another unit, or another unit): a
#: TcalError saying what to write, never a factor of 10^3..10^11 (--all-signals keeps them unscaled, noted)
AMBIGUOUS: dict[str, str] = {
    "Grad": "German 'Grad' is degrees, pint reads gigaradian: write 'deg'",
    "grad": "German 'grad' is degrees, pint reads gradian (gon): write 'deg', or 'gon' for gradians",
    "Mbar": "millibar or megabar? write 'mbar'",
    "MBAR": "millibar or megabar? write 'mbar'",
    "Gs": "g-force (g's) or gigasecond? write 'g0' for standard gravity",
    "pa": "pascal or pint's pico-year? write 'Pa'",
    "mpa": "millipascal or megapascal? write 'MPa' or 'mPa'",
    "Mpa": "megapascal? write 'MPa'",
    "NM": "newton metre or nautical mile? write 'Nm'",
    "kn": "knot or kilonewton? write 'knot' or 'kN'",
    "mg": "milli-g (an accelerometer) or milligram? write 'mg0' for milli-g, 'milligram' for a mass",
    "pps": "pulses per second, or pint's typographic point? write '1/s'",
}

# Canonical SI unit of each dimensionality that tcal uses.
_SI_TARGETS = [
    "radian / second",  # before dimensionless: rpm is angle/time
    "meter / second ** 2",
    "meter / second",
    "newton * meter",
    "newton",
    "pascal",
    "radian",
    "meter",
    "second",
    "kilogram",
    "kelvin",
    "dimensionless",
]


@lru_cache(maxsize=1)
def ureg() -> Any:
    """The shared pint UnitRegistry (created once, lazily)."""
    import pint

    return pint.UnitRegistry(autoconvert_offset_to_baseunit=True)


#: spellings matched whatever their case when pint does not know them as written ('Bar', 'KPA', 'Deg'); only
#: those whose other cases name no other unit (not mbar/Mbar, mPa/MPa, kN/kn, Nm/nm/NM, g/G, Hz)
_CASELESS: dict[str, str] = {
    "bar": "bar", "kpa": "kilopascal", "psi": "psi", "rpm": "revolution / minute",
    "km/h": "kilometer / hour", "kph": "kilometer / hour", "kmh": "kilometer / hour", "deg": "degree",
    "degc": "degC", "rad": "radian", "rad/s": "radian / second", "deg/s": "degree / second",
    "m/s": "meter / second", "m/s2": "meter / second ** 2", "m/s^2": "meter / second ** 2",
    "mps": "meter / second", "u/min": "revolution / minute", "1/min": "revolution / minute",
    "kmph": "kilometer / hour",
}


def _parse(unit: str) -> Any:
    reg = ureg()
    if unit.strip() in AMBIGUOUS:
        raise TcalError(f"ambiguous unit {unit.strip()!r} ({AMBIGUOUS[unit.strip()]})")
    text = _ALIASES.get(unit.strip(), unit.strip())
    try:
        return reg.parse_units(text)
    except Exception as exc:  # pint raises several types; all mean "unknown unit"
        caseless = _CASELESS.get(text.lower())
        if caseless is not None:
            return reg.parse_units(caseless)
        raise TcalError(f"unknown unit {unit!r}") from exc


def is_angle(unit: str) -> bool:
    """True if `unit` names an angle (deg, rad, rev, rpm...): pint treats angles as dimensionless, so a
    plain number or a percentage would otherwise pass as radians."""
    reg = ureg()
    return any("radian" in str(reg.get_root_units(name)[1]) for name in _parse(unit)._units)


#: pint unit names of energies (joule, kilowatt_hour, W*h...): the dimension of a torque, but not one
_ENERGY = ("joule", "watt", "calorie", "electron_volt", "thermal_unit")

#: spellings converted on a mapped rotational-speed channel (Hz = rev/s) but kept as written by --all-signals:
#: a frequency in a DBC (a toothed wheel's pulses, a PWM) is not necessarily revolutions
FREQUENCIES = frozenset({"Hz"})


@lru_cache(maxsize=256)
def si_factor(unit: str, target: str | None = None) -> tuple[float, float, str]:
    """Return (scale, offset, si_unit) with value_si = value * scale + offset.

    `target` forces the SI unit (e.g. ``"pascal"``); a dimensionally wrong unit is a TcalError.
    """
    reg = ureg()
    src = _parse(unit)
    candidates = [target] if target else _SI_TARGETS
    for cand in candidates:
        dst = reg.parse_units(cand)
        if reg.Quantity(1.0, src).dimensionality == reg.Quantity(1.0, dst).dimensionality:
            if cand == "newton * meter" and any(e in name for name in src._units for e in _ENERGY):
                if target:  # J = N·m dimensionally, but a kWh signal is an energy, never a torque
                    raise TcalError(f"unit {unit!r} is an energy, not a torque: cannot convert it to {target!r}")
                break
            q0 = reg.Quantity(0.0, src).to(dst).magnitude
            q1 = reg.Quantity(1.0, src).to(dst).magnitude
            return float(q1 - q0), float(q0), cand
    if target:
        raise TcalError(f"unit {unit!r} cannot be converted to {target!r}")
    raise TcalError(f"unit {unit!r} has no SI target known to tcal")


def to_si(values: np.ndarray | float, unit: str, target: str | None = None) -> np.ndarray:
    """Convert `values` given in `unit` to SI (or to `target`)."""
    scale, offset, _ = si_factor(unit, target)
    return np.asarray(values, dtype=float) * scale + offset


_SYMBOLS: dict[str, str] = {
    "radian / second": "rad/s", "meter / second ** 2": "m/s²", "meter / second": "m/s", "newton * meter": "N·m",
    "newton": "N", "pascal": "Pa", "radian": "rad", "meter": "m", "second": "s", "kilogram": "kg",
    "kelvin": "K", "dimensionless": "",
}


def unit_symbol(si_unit: str) -> str:
    """Short symbol of one of tcal's SI targets as the contract writes it (`newton * meter` → `N·m`)."""
    return _SYMBOLS.get(si_unit, si_unit)
