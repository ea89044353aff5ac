"""Surfaces a user hands to `tcal tune-es --surfaces`: Magic Formula curves from a CSV of B, C, D, E, a fit-tire
FIT.json (one fit or several) or a .tir — each checked like every other tyre input (`tire_io.check_fit`, a
traction-side peak), with the row or fit named in the error."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from tcal.toolkit.errors import TcalError, existing_file, read_json
from tcal.toolkit.params import G, MachineParams
from tcal.toolkit.tire import MagicFormula

from .tire_io import TireCurve, curve_from_fit, load_tire, require_traction_peak, sniff_csv

ACCEPTED = "a CSV with columns B, C, D, E (one surface per row), a fit-tire FIT.json or a .tir"


def _mf(curve: TireCurve) -> MagicFormula:
    """Eq. 10's coefficients of a curve with a traction-side peak below slip 1.5 (the ES needs an optimum)."""
    curve = require_traction_peak(curve)
    if not curve.kappa_peak < 1.5:
        raise TcalError(f"friction rises up to slip 1.5 (κ* = {curve.kappa_peak:.4g}): no slip optimum to tune "
                        "the ES for", path=curve.source)
    c = curve.coefficients
    return MagicFormula(float(c.B), float(c.C), float(c.D), float(c.E))


def _csv_rows(p: Path) -> list[tuple[str, dict[str, Any]]]:
    """(where, {B, C, D, E}) per data row; the header must name B, C, D, E (other columns are ignored), and every
    row has as many fields as the header."""
    import csv

    try:
        lines = p.read_text(encoding="utf-8-sig").splitlines()
    except UnicodeDecodeError:
        raise TcalError(f"not a UTF-8 text file: expected {ACCEPTED}", path=p) from None
    sep, decimal = sniff_csv("\n".join(lines[:50]))  # the separators fit-tire reads (`;`, tab, decimal comma)
    parsed = ([ln.split() for ln in lines] if sep == r"\s+" else csv.reader(lines, delimiter=sep))
    rows = [(n, r) for n, r in enumerate(parsed, start=1) if any(f.strip() for f in r)]
    if not rows:
        raise TcalError(f"empty file: expected {ACCEPTED}", path=p)
    (_, header), data = rows[0], rows[1:]
    header = [h.strip() for h in header]
    missing = [c for c in "BCDE" if c not in header]
    if missing:
        raise TcalError(f"missing column(s) {', '.join(missing)}: expected {ACCEPTED} (header: "
                        f"{', '.join(header)})", path=p)
    out = []
    for n, r in data:
        if len(r) != len(header):
            raise TcalError(f"line {n}: {len(r)} fields under a header of {len(header)}", path=p)
        vals = {}
        for k in "BCDE":
            v = r[header.index(k)].strip()
            try:
                vals[k] = float(v.replace(",", ".") if decimal == "," else v)
            except ValueError:
                raise TcalError(f"line {n}: {k} = {v!r} is not a number", path=p) from None
        out.append((f"line {n}", vals))
    return out


def load_surfaces(path: str | os.PathLike[str], machine: MachineParams | None = None) -> list[MagicFormula]:
    """The surfaces of `path` as eq. 10 curves at `machine`'s mean static wheel load m g / 4 (eqs. 3–4 summed; it
    matters for a load-dependent .tir or mf61 fit; None: the file's own FNOMIN). TcalError naming the file and the
    row or fit for a value outside eq. 10's physical ranges or a curve without a traction-side peak."""
    fz = None if machine is None else machine.chassis.mass * G / 4.0
    p = existing_file(path, missing="surfaces file not found")
    suffix = p.suffix.lower()
    if suffix == ".tir":
        return [_mf(load_tire(p, fz))]
    if suffix == ".json":
        doc = read_json(p)
        if not isinstance(doc, dict):
            raise TcalError(f"a FIT.json must hold a JSON object: expected {ACCEPTED}", path=p)
        fits = doc["fits"] if isinstance(doc.get("fits"), dict) else {None: doc}
        if not fits:
            raise TcalError("no surfaces in the file ('fits' is empty)", path=p)
        return [_mf(curve_from_fit(fit, fz, source=str(p) if name is None else f"{p} (surface {name!r})"))
                for name, fit in fits.items()]
    if suffix not in (".csv", ".txt"):
        raise TcalError(f"unknown surfaces file type {p.suffix!r}: expected {ACCEPTED}", path=p)
    rows = _csv_rows(p)
    if not rows:
        raise TcalError("no surfaces in the file (a header but no rows)", path=p)
    return [_mf(curve_from_fit(vals, source=f"{p}: {where}")) for where, vals in rows]
