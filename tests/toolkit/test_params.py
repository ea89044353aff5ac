"""Machine TOML (contract §3): defaults, round trip, and errors that name the key."""

import pytest

from tcal.toolkit.errors import TcalError
from tcal.toolkit.params import MachineParams, load_machine, machine_from_dict, machine_to_toml


def test_contract_defaults():
    m = MachineParams()
    assert (m.chassis.mass, m.chassis.cg_to_front, m.chassis.cg_to_rear, m.chassis.cg_height) == (3600, 0.95, 0.79, 0.9)
    assert (m.wheel.dynamic_radius, m.wheel.inertia, m.wheel.relaxation_length) == (0.394, 8.0, 0.25)
    assert (m.driveline.diff_ratio, m.driveline.shaft_stiffness, m.driveline.shaft_damping) == (15.0, 1e4, 100.0)
    assert (m.brake.torque_per_pressure, m.brake.time_constant, m.brake.max_pressure) == (2.5e-4, 0.04, 1.2e7)
    assert (m.pile.stiffness, m.pile.damping, m.pile.force_height) == (1e5, 1e4, 0.5)


def test_partial_file_keeps_defaults(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text("[chassis]\nmass = 4200\n")
    m = load_machine(p)
    assert m.chassis.mass == 4200.0 and m.chassis.cg_to_front == 0.95


def test_round_trip():
    m = MachineParams().with_values({"chassis.mass": 3900.0, "relaxation_length": 0.3})
    import tomllib

    assert machine_from_dict(tomllib.loads(machine_to_toml(m))) == m


@pytest.mark.parametrize("text, needle", [
    ("[chassis]\nmass = -1\n", "[chassis] mass must be > 0"),
    ("[chassis]\nmass = 'heavy'\n", "[chassis] mass must be a number"),
    ("[chassis]\nmas = 3000\n", "unknown key [chassis] mas"),
    ("[engine]\npower = 1\n", "unknown section [engine]"),
    ("mass = 3600\n", "top-level key 'mass': it belongs in a table ([chassis] mass"),  # written above its table
    ("speed = 3\n", "unknown top-level key 'speed'"),
    ("[chassis]\ncg_to_front = 0\ncg_to_rear = 0\n", "wheelbase"),
    ("[wheel]\ndynamic_radius = 0\n", "[wheel] dynamic_radius must be > 0"),
    ("[chassis\nmass = 1\n", "TOML syntax error"),
])
def test_errors_name_the_key(tmp_path, text, needle):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(TcalError) as exc:
        load_machine(p)
    assert needle in str(exc.value) and str(p) in str(exc.value)


def test_missing_file():
    with pytest.raises(TcalError, match="machine file not found"):
        load_machine("/nonexistent/machine.toml")


def test_uncertainty_table_overrides_defaults_and_bare_keys_stay_physical(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text("[uncertainty]\nrelaxation_length = 0.05\ndrive_torque_scale = 0\n")
    m = load_machine(p)
    assert m.uncertainty.relaxation_length == 0.05 and m.uncertainty.drive_torque_scale == 0.0
    assert m.uncertainty.dynamic_radius == MachineParams().uncertainty.dynamic_radius == 0.015
    assert m.with_values({"mass": 4000.0}).chassis.mass == 4000.0  # bare "mass" is the chassis mass
    assert m.with_values({"uncertainty.mass": 0.1}).uncertainty.mass == 0.1
    p.write_text("[uncertainty]\nmass = -0.1\n")
    with pytest.raises(TcalError, match=r"\[uncertainty\] mass must be >= 0"):
        load_machine(p)
