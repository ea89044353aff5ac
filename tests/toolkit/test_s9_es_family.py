"""Where a machine lies outside the family the ES defaults were tuned on (session 9, `es_tune.family_departures`):
the family's own draws and the reference lie inside, the ranges are the draws' (not wider), and a machine just
outside one range is named for that property only."""

import numpy as np
import pytest

from tcal.toolkit.es_tune import (
    es_defaults_notice,
    family_cases,
    family_departures,
    family_properties,
    family_ranges,
    scaled_machine,
)
from tcal.toolkit.params import G, MachineParams

REF = MachineParams()


def test_the_family_and_the_reference_lie_inside():
    cases = family_cases(300, seed=1)
    assert [c for c in cases if family_departures(c.machine)] == []
    assert family_departures(REF) == [] and es_defaults_notice(REF) is None


def test_the_ranges_are_the_family_draws_not_wider():
    """300 draws come within 4 % of each end of every range (a range wider than the family would not be filled;
    12 % for the two ratios of two draws each, whose corners are rare), except where the reference itself widens
    it (its brake capacity 4 k_b p_max / (R T_stall) = 0.89)."""
    props = [family_properties(c.machine) for c in family_cases(300, seed=2)]
    ref = family_properties(REF)
    for k, (lo, hi) in family_ranges().items():
        vals = np.array([p[k] for p in props])
        tol = (0.12 if k in ("wheel_inertia", "relaxation") else 0.04) * (hi - lo)
        assert vals.min() - lo < tol or lo == ref[k], k
        assert hi - vals.max() < tol or hi == ref[k], k
    # the reference's brake capacity, computed here from its parameters
    b, d = REF.brake, REF.driveline
    assert family_ranges()["brake_capacity"][0] == pytest.approx(
        4 * b.torque_per_pressure * b.max_pressure / (REF.drive.stall_torque * d.diff_ratio))


def _with_unloaded_speed(m: MachineParams, v: float) -> MachineParams:
    return m.with_values({"drive.free_speed": v * m.driveline.diff_ratio / m.wheel.dynamic_radius})


@pytest.mark.parametrize("v", [0.88, 1.62, 1.91])
def test_a_machine_just_outside_the_speed_range_is_named_for_it(v):
    m = _with_unloaded_speed(scaled_machine(REF, 19000.0, np.random.default_rng(19)), v)
    ((key, value, lo, hi),) = family_departures(m)
    assert key == "unloaded_speed" and value == pytest.approx(v) and (lo, hi) == (0.9, 1.6)
    notice = es_defaults_notice(m, "m19.toml")
    assert f"{v:.2f} m/s" in notice and "0.90–1.60 m/s" in notice
    assert "tcal tune-es --machine m19.toml" in notice and "--controller" in notice
    inside = _with_unloaded_speed(m, 1.58)
    assert family_departures(inside) == [] and es_defaults_notice(inside) is None


def test_a_stiff_pile_and_a_weak_drive_are_named_too():
    """pile indentation m g / k_p and stall tractive force per weight, each computed here from the parameters."""
    m = REF.with_values({"pile.stiffness": REF.chassis.mass * G / 0.2,  # 0.2 m, below the family's ≈ 0.29 m
                         "drive.stall_torque": 0.7 * REF.chassis.mass * G * REF.wheel.dynamic_radius
                         / REF.driveline.diff_ratio})  # 0.7 m g
    out = {k: v for k, v, _, _ in family_departures(m)}
    assert out["pile_indentation"] == pytest.approx(0.2) and out["stall_force"] == pytest.approx(0.7)
    assert "pile indentation is 0.20 m" in es_defaults_notice(m)
