"""Seeded subset of the coverage study (issue 12; the full study is benchmarks/bench_coverage.py, docs/replay.md).

Pushes simulated on machines whose dynamic radius, relaxation length, mass, wheel inertia, brake gain and
drive-torque scale are off by draws within the machine file's [uncertainty], replayed with the nominal file:
the 95 % intervals of κ* and of the gain contain the truth; the intervals from the surface fit alone (what
replay reported before) do not contain κ*.
"""

from __future__ import annotations

import pytest

from tcal.replay.coverage import draw_case, run_case
from tcal.toolkit.params import MachineParams

SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    d = tmp_path_factory.mktemp("coverage")
    return [run_case(draw_case(s), d) for s in SEEDS]


def test_cases_are_perturbed_within_the_stated_uncertainty():
    nominal = MachineParams()
    for s in SEEDS:
        c = draw_case(s)
        assert 0.15 <= c.surface.kappa_peak <= 0.6
        for key, delta in c.deltas.items():
            assert abs(delta) <= 2 * getattr(nominal.uncertainty, key) + 1e-12
        assert c.machine_true.wheel.dynamic_radius == pytest.approx(
            nominal.wheel.dynamic_radius * (1 + c.deltas["dynamic_radius"]))
    assert draw_case(1).deltas == draw_case(1).deltas and draw_case(1).deltas != draw_case(2).deltas


def test_intervals_contain_the_truth(rows):
    for r in rows:
        assert r["kappa_lo"] <= r["kappa_true"] <= r["kappa_hi"], r["seed"]
        assert r["gain_lo"] <= r["gain_true"] <= r["gain_hi"], r["seed"]


def test_fit_only_intervals_miss_kappa(rows):
    missed = [not (r["kappa_fit_only"][0] <= r["kappa_true"] <= r["kappa_fit_only"][1]) for r in rows]
    assert sum(missed) >= 2  # the surface fit alone is far too sure of κ* on a machine that is not nominal
