"""`tcal synth --fleet N DIR` (session 9, s9h): DIR must be new or empty (an earlier fleet's logs would stay and
be batch-replayed with the new one's), and a machine file at the PHYSICAL_RANGES mass edge gives a fleet for every
seed (the units' ±15 % mass is clamped into the range) without leaving anything behind on a refusal."""

import json
from pathlib import Path

import numpy as np
from helpers import run_cli

from tcal.toolkit.params import PHYSICAL_RANGES, MachineParams, load_machine, machine_to_toml


def test_a_non_empty_fleet_folder_is_refused_and_left_as_it_was(tmp_path: Path, capsys) -> None:
    fleet = tmp_path / "fleet"
    assert run_cli(["synth", "--fleet", "3", str(fleet), "--duration", "2"], capsys)[0] == 0
    before = sorted(p.relative_to(fleet) for p in fleet.rglob("*"))
    code, out, err = run_cli(["synth", "--fleet", "2", str(fleet), "--duration", "2"], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and str(fleet) in err and "not empty" in err
    assert sorted(p.relative_to(fleet) for p in fleet.rglob("*")) == before  # the first fleet is untouched
    user = tmp_path / "user"
    user.mkdir()
    (user / "keep.txt").write_text("x")
    code, _, err = run_cli(["synth", "--fleet", "2", str(user), "--duration", "2"], capsys)
    assert code == 2 and str(user) in err
    assert [p.name for p in user.iterdir()] == ["keep.txt"]
    empty = tmp_path / "empty"
    empty.mkdir()  # an existing, empty folder is fine (a test's tmp dir, a freshly made target)
    assert run_cli(["synth", "--fleet", "2", str(empty), "--duration", "2"], capsys)[0] == 0
    assert json.loads((empty / "fleet.json").read_text())["logs"].keys() == {"loader-01/push_001.blf",
                                                                             "loader-01/push_002.blf"}


def test_a_machine_at_the_mass_range_edge_gives_a_fleet_for_every_seed(tmp_path: Path, capsys) -> None:
    lo, hi, _ = PHYSICAL_RANGES[("chassis", "mass")]
    mfile = tmp_path / "m.toml"
    mfile.write_text(machine_to_toml(MachineParams().with_values({"chassis.mass": hi})))
    # seeds whose first unit draws a mass factor above 1 (the fleet's draw: ±15 %): beyond the range's top
    seeds = [s for s in range(6) if np.random.default_rng(s).uniform(0.85, 1.15) > 1.0][:2]
    assert seeds
    for seed in seeds:
        fleet = tmp_path / f"fleet{seed}"
        code, _, err = run_cli(["synth", "--fleet", "2", str(fleet), "--machine", str(mfile), "--duration", "2",
                                "--seed", str(seed)], capsys)
        assert code == 0, err
        unit = load_machine(fleet / "loader-01" / "reference_machine.toml")
        assert unit.chassis.mass == hi  # clamped to the range's edge: the nearest valid unit
        truth = json.loads((fleet / "fleet.json").read_text())["logs"]
        assert all(t["machine_mass_kg"] == hi for t in truth.values())
    # the bottom edge: the unit is clamped too (a 0.9 × draw of a 100 kg machine is 100 kg) ...
    from tcal.toolkit.synth.fleet import _unit_machine

    assert _unit_machine(MachineParams().with_values({"chassis.mass": lo}), 0, 0.9, 0.02, None).chassis.mass == lo
    # ... but a 100 kg chassis under the reference's 3.6 t implement stands on its bucket in the push (the run's
    # rear wheel load 0): refused part-way through the fleet, and nothing is left behind
    mfile.write_text(machine_to_toml(MachineParams().with_values({"chassis.mass": lo})))
    fleet = tmp_path / "low"
    code, out, err = run_cli(["synth", "--fleet", "2", str(fleet), "--machine", str(mfile), "--duration", "2"],
                             capsys)
    assert code == 2 and out == "" and err.count("\n") == 1 and "rear axle" in err
    assert str(mfile) in err and "loader-01" in err and "±15 %" in err and "too light for its [implement]" in err
    assert not fleet.exists()


def test_an_invalid_unit_is_refused_naming_the_file_and_the_unit_before_the_folder_exists(tmp_path, capsys,
                                                                                           monkeypatch) -> None:
    from tcal.toolkit.synth import fleet as fleet_mod

    lo, hi, _ = PHYSICAL_RANGES[("chassis", "rolling_resistance")]
    real = np.random.default_rng

    class Rng:  # the rolling-resistance draw pushed out of its range: a unit the variation cannot make
        def __init__(self, seed):
            self._r = real(seed)
            self._k = 0

        def uniform(self, a, b):
            self._k += 1
            return hi * 2 if self._k == 2 else self._r.uniform(a, b)

    monkeypatch.setattr(fleet_mod.np.random, "default_rng", Rng)
    mfile = tmp_path / "m.toml"
    mfile.write_text(machine_to_toml(MachineParams()))
    fleet = tmp_path / "fleet"
    code, out, err = run_cli(["synth", "--fleet", "2", str(fleet), "--machine", str(mfile), "--duration", "2"],
                             capsys)
    assert code == 2 and err.count("\n") == 1
    assert str(mfile) in err and "loader-01" in err and "±15 %" in err and "rolling_resistance" in err
    assert not fleet.exists()


def test_synth_help_says_what_a_fleet_holds_and_what_machine_adds(capsys) -> None:
    code, out, _ = run_cli(["synth", "--help"], capsys)
    text = " ".join(out.split())
    assert code == 0
    assert "six per machine" in text and "N <= 6 is one machine" in text
    for name in ("force_cal.json", "machine.toml", "tcal.toml"):
        assert name in text
    assert "new or empty folder DIR" in text
