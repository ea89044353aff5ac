"""Fuzz: every parameter-file loader (FIT.json, .tir, CAL.json, machine TOML, signal mapping) on random bytes,
truncations, bit flips, and a numeric value replaced by NaN, ±inf, 0, a negative, a huge number or text.

A loader either raises TcalError (one line naming the file) or returns parameters that are finite and in
their physical range: it never passes NaN or a nonsense coefficient on to the numbers a user reads.
"""

from __future__ import annotations

import functools
import json
import math
import re
import tempfile
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcal.toolkit.errors import TcalError

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_logs"
SETTINGS = settings(max_examples=50, deadline=None, derandomize=True, database=None,
                    suppress_health_check=list(HealthCheck))
FIT = {"B": 8.0, "C": 1.6, "D": 0.8, "E": 0.2, "load_model": "none", "fnomin": 9000.0}
FIT_MF61 = {"B": 8.0, "C": 1.6, "D": 0.8, "E": 0.2, "load_model": "mf61", "fnomin": 9000.0,
            "load_coefficients": {"PCX1": 1.6, "PDX1": 0.8, "PDX2": -0.05, "PEX1": 0.2, "PKX1": 10.24,
                                  "PKX2": 0.5, "PKX3": 0.1}}


def _check_tire(curve: Any) -> None:
    b, c, d, e = curve.coefficients
    assert all(math.isfinite(v) for v in (b, c, d, e))
    assert 0 < c <= 2 and 0 < d <= 3 and e <= 1
    mu = curve.mu(np.linspace(-1.5, 1.5, 61))
    assert np.all(np.isfinite(mu)) and np.max(np.abs(mu)) <= 3.5


def _load_tire(p: Path) -> None:
    from tcal.fit.tire_io import load_tire

    _check_tire(load_tire(p))


def _load_machine(p: Path) -> None:
    from tcal.toolkit.params import load_machine

    m = load_machine(p)
    for sec in ("chassis", "wheel", "driveline", "drive", "brake", "pile", "implement"):
        part = getattr(m, sec)
        assert all(math.isfinite(float(getattr(part, f.name))) for f in fields(part))
    assert 100 <= m.chassis.mass <= 1e6


def _load_cal(p: Path) -> None:
    from tcal.estimators.force_cal import load_calibration

    cal = load_calibration(p)
    assert np.all(np.isfinite(cal.weights)) and cal.filter.meas_var > 0 and math.isfinite(cal.lam)
    assert all(math.isfinite(lo) and math.isfinite(hi) and lo <= hi for lo, hi in cal.ranges.values())


def _load_mapping(p: Path) -> None:
    from tcal.toolkit.io.decode import resolve_inputs
    from tcal.toolkit.io.mapping import load_mapping
    from tcal.toolkit.io.reference import reference_dbc

    plan, _ = resolve_inputs(reference_dbc(), None)
    mapping = load_mapping(p, plan)
    assert mapping and all(math.isfinite(m.scale) and math.isfinite(m.offset) and m.scale != 0 for m in mapping
                           if hasattr(m, "scale"))


@functools.cache
def _seed(name: str) -> bytes:
    if name == "fit.json":
        return json.dumps(FIT, indent=1).encode()
    if name == "fit_mf61.json":
        return json.dumps(FIT_MF61, indent=1).encode()
    if name == "tyre.tir":
        return (ROOT / "tests" / "data" / "car_mf61_matlab.tir").read_bytes()
    if name == "machine.toml":
        return (SAMPLE / "reference_machine.toml").read_bytes()
    if name == "cal.json":
        return (SAMPLE / "reference_force_cal.json").read_bytes()
    return (SAMPLE / "reference_map.toml").read_bytes()


LOADERS: dict[str, Callable[[Path], None]] = {
    "fit.json": _load_tire, "fit_mf61.json": _load_tire, "tyre.tir": _load_tire, "machine.toml": _load_machine,
    "cal.json": _load_cal, "map.toml": _load_mapping,
}
BAD_VALUES = ["nan", "NaN", "inf", "-inf", "0", "-1", "-0.6", "5", "10", "1e300", "-1e300", "1e-300", '"x"', "null",
              "true", "[]"]
_NUM = re.compile(rb"(?<![A-Za-z_\d.])-?\d+(?:\.\d+)?(?:[eE][+-]?\d+)?(?![A-Za-z_\d])")


def _try(name: str, raw: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / name
        p.write_bytes(raw)
        try:
            LOADERS[name](p)
        except TcalError as exc:
            assert str(p) in str(exc) or name == "map.toml", str(exc)
            assert "\n" not in str(exc).strip()
        assert p.read_bytes() == raw


@pytest.mark.parametrize("name", list(LOADERS))
def test_seed_files_load(name):
    _try(name, _seed(name))
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / name
        p.write_bytes(_seed(name))
        LOADERS[name](p)  # and without error


@pytest.mark.parametrize("name", list(LOADERS))
@SETTINGS
@given(raw=st.binary(max_size=400))
def test_random_bytes(name, raw):
    _try(name, raw)


@pytest.mark.parametrize("name", list(LOADERS))
@SETTINGS
@given(data=st.data())
def test_truncations(name, data):
    raw = _seed(name)
    _try(name, raw[: data.draw(st.integers(0, len(raw) - 1))])


@pytest.mark.parametrize("name", list(LOADERS))
@SETTINGS
@given(data=st.data())
def test_bit_flips(name, data):
    raw = bytearray(_seed(name))
    for _ in range(data.draw(st.integers(1, 8))):
        raw[data.draw(st.integers(0, len(raw) - 1))] ^= 1 << data.draw(st.integers(0, 7))
    _try(name, bytes(raw))


@pytest.mark.parametrize("name", list(LOADERS))
@SETTINGS
@given(data=st.data())
def test_a_number_replaced_by_nonsense(name, data):
    raw = _seed(name)
    spots = list(_NUM.finditer(raw))
    m = spots[data.draw(st.integers(0, len(spots) - 1))]
    bad = data.draw(st.sampled_from(BAD_VALUES)).encode()
    _try(name, raw[: m.start()] + bad + raw[m.end():])
