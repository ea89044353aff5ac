"""Mapping file (contract §2): unit conversion with pint, scale/offset, errors naming the channel."""

from __future__ import annotations

import math
from pathlib import Path

import cantools
import numpy as np
import pytest

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.dbc import compile_plan
from tcal.toolkit.io.mapping import CANONICAL, load_mapping
from tcal.toolkit.io.reference import reference_dbc, reference_map

ROOT = Path(__file__).resolve().parents[2]

DBC = '''VERSION ""
NS_ :
BS_:
BU_: X
BO_ 100 Speeds: 8 X
 SG_ wheel_speed_fl : 0|16@1+ (0.01,0) [0|655.35] "rpm" X
 SG_ Ground : 16|16@1- (0.01,0) [-327.68|327.67] "km/h" X
 SG_ Boom : 32|16@1+ (0.1,0) [0|6553.5] "kPa" X
 SG_ Gear : 48|4@1+ (1,0) [0|15] "" X
 SG_ Temp : 56|8@1+ (1,-40) [-40|215] "degC" X
VAL_ 100 Gear 0 "N" 1 "F1" 2 "R1" ;
'''


@pytest.fixture()
def plan():
    return compile_plan(cantools.database.load_string(DBC, database_format="dbc"), "mem.dbc")


def _map(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "map.toml"
    p.write_text("[channels]\n" + body)
    return p


def test_units_scale_offset(plan, tmp_path: Path) -> None:
    m = {c.channel: c for c in load_mapping(_map(tmp_path, '''
wheel_speed_fl = "Speeds.wheel_speed_fl"
vehicle_speed = { signal = "Speeds.Ground" }
boom_head_pressure = { signal = "Speeds.Boom", scale = 2.0, offset = 1.0, unit = "bar" }
'''), plan)}
    assert m["wheel_speed_fl"].to_si(60.0) == pytest.approx(2 * math.pi)  # rpm → rad/s
    assert m["vehicle_speed"].to_si(36.0) == pytest.approx(10.0)  # km/h from the DBC → m/s
    assert m["boom_head_pressure"].to_si(10.0) == pytest.approx(21.0e5)  # (10*2+1) bar
    x = np.array([0.3, 17.0])
    np.testing.assert_allclose(m["boom_head_pressure"].from_si(m["boom_head_pressure"].to_si(x)), x)


def test_default_mapping_by_canonical_names(plan) -> None:
    m = load_mapping(None, plan)
    assert [c.channel for c in m] == ["wheel_speed_fl"]


@pytest.mark.parametrize("body, words", [
    ('vehicle_speed = { signal = "Speeds.Ground", unit = "furlongs/fortnightx" }', ["vehicle_speed", "unit"]),
    ('vehicle_speed = { signal = "Speeds.Boom" }', ["vehicle_speed", "kPa"]),  # pressure is not a speed
    ('boom_angle = "Speeds.Gear"', ["boom_angle"]),  # dimensionless is not an angle
    ('vehicle_speed = "Speeds.Nope"', ["vehicle_speed", "Speeds.Nope"]),
    ('vehicle_speed = "Nope.Ground"', ["Nope.Ground"]),
    ('vehicle_sped = "Speeds.Ground"', ["vehicle_sped"]),
    ('vehicle_speed = { signal = "Speeds.Ground", gain = 2 }', ["gain"]),
    ('vehicle_speed = { signal = "Speeds.Ground", source_address = 3 }', ["source_address", "J1939"]),
])
def test_bad_mappings_name_the_problem(plan, tmp_path: Path, body: str, words: list[str]) -> None:
    with pytest.raises(TcalError) as exc:
        load_mapping(_map(tmp_path, body), plan)
    for w in words:
        assert w in str(exc.value)
    assert "map.toml" in str(exc.value)


def test_mapping_file_errors(plan, tmp_path: Path) -> None:
    with pytest.raises(TcalError, match="no such file"):
        load_mapping(tmp_path / "none.toml", plan)
    bad = tmp_path / "bad.toml"
    bad.write_text("[channels\nx=")
    with pytest.raises(TcalError, match="cannot parse"):
        load_mapping(bad, plan)
    wrong = tmp_path / "map.json"
    wrong.write_text("{}")
    with pytest.raises(TcalError, match="toml"):
        load_mapping(wrong, plan)


def test_reference_map_covers_every_canonical_channel() -> None:
    from tcal.toolkit.io.dbc import load_plan

    plan = load_plan(reference_dbc())
    m = load_mapping(reference_map(), plan)
    assert {c.channel for c in m} == set(CANONICAL)
    for c in m:
        assert c.unit, c.channel


def test_package_data_identical_to_sample_logs() -> None:
    for name in ("reference_machine.dbc", "reference_map.toml"):
        assert (ROOT / "sample_logs" / name).read_bytes() == (ROOT / "toolkit" / "data" / name).read_bytes()
    assert reference_dbc().read_bytes() == (ROOT / "sample_logs" / "reference_machine.dbc").read_bytes()
