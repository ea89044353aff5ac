"""A machine file whose [implement] is not its chassis's (e.g. a 19 t file without [implement], which takes the
3.6 t reference's) and a rated load above the tipping load are plausibility warnings; the family is not."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tcal.toolkit.es_tune import scaled_machine
from tcal.toolkit.implement import edge_ahead_of_axle
from tcal.toolkit.params import G, MachineParams, load_machine, plausibility, tipping_load

REF = MachineParams()
DATA = Path(__file__).resolve().parent / "data"


def _heavy_chassis(mass: float) -> MachineParams:
    """The reference with only its chassis mass (and CG lengths, geometric similarity) scaled: its implement stays
    the 3.6 t one, as in a machine file written without [implement]."""
    s = (mass / REF.chassis.mass) ** (1 / 3)
    c = REF.chassis
    return replace(REF, chassis=replace(c, mass=mass, cg_to_front=c.cg_to_front * s, cg_to_rear=c.cg_to_rear * s,
                                        cg_height=c.cg_height * s))


@pytest.mark.parametrize("mass", [15000.0, 19000.0])
def test_a_heavy_chassis_with_the_reference_implement_warns(mass):
    w = plausibility(_heavy_chassis(mass))
    # the lift cylinders' pressure for a force of m g: m g / (2 × π 0.08² / 4) — 14.6 / 18.5 MPa
    p = mass * G / (2 * np.pi / 4 * 0.08 ** 2)
    assert p > 1.0e7
    assert any("lift-cylinder pressure" in x and f"{p / 1e6:.3g} MPa" in x and "[implement]" in x for x in w), w


def test_family_and_test_machines_have_their_own_implement():
    machines = [scaled_machine(REF, m, np.random.default_rng(int(m))) for m in (2000.0, 6000.0, 20000.0)]
    machines += [load_machine(p) for p in sorted(DATA.glob("machine_*.toml"))]
    assert [w for m in machines for w in plausibility(m)] == []


def test_tipping_load_is_the_front_axle_moment_balance():
    d = float(edge_ahead_of_axle(REF.implement, -0.576, 0.576, REF.chassis.boom_pivot_x))
    assert 0.5 < d < 3.0  # the cutting edge ahead of the front axle
    # a bucket load F_v at d lifts the rear axle when F_v d = m g l1
    assert tipping_load(REF) == pytest.approx(REF.chassis.mass * REF.chassis.cg_to_front / d, rel=1e-12)
    assert REF.chassis.rated_load < tipping_load(REF)


def test_a_rated_load_above_the_tipping_load_warns():
    over = replace(REF, chassis=replace(REF.chassis, rated_load=1.1 * tipping_load(REF)))
    assert any("tip the machine" in w for w in plausibility(over))
    under = replace(REF, chassis=replace(REF.chassis, rated_load=0.9 * tipping_load(REF)))
    assert not any("tip the machine" in w for w in plausibility(under))


def test_a_cutting_edge_behind_the_front_axle_warns():
    from tcal.toolkit.params import edge_ahead

    back = replace(REF, chassis=replace(REF.chassis, boom_pivot_x=-8.0))
    assert edge_ahead(back) < 0 and tipping_load(back) == float("inf")
    assert any("ahead of its front axle" in w and "boom_pivot_x" in w for w in plausibility(back))


def test_a_file_without_rated_load_gets_half_its_own_tipping_load(tmp_path):
    """ISO 14397-1 rates a loader at half its static tipping load; a 19 t file that does not state rated_load must
    not get the 3.6 t reference's 1200 kg (it would read as overloaded at 3 t)."""
    from tcal.toolkit.params import machine_to_toml

    heavy = scaled_machine(REF, 19000.0, np.random.default_rng(19))
    text = "\n".join(line for line in machine_to_toml(heavy).splitlines() if not line.startswith("rated_load"))
    f = tmp_path / "m.toml"
    f.write_text(text)
    m = load_machine(f)
    assert m.chassis.rated_load == pytest.approx(0.5 * tipping_load(m), rel=1e-12)
    assert m.chassis.rated_load > 5 * REF.chassis.rated_load
    stated = tmp_path / "s.toml"
    stated.write_text(machine_to_toml(heavy))
    assert load_machine(stated).chassis.rated_load == pytest.approx(heavy.chassis.rated_load)
