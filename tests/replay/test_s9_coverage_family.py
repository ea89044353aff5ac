"""Seeded subset of the family coverage study (docs/replay.md "Coverage on the machine family";
the full study is `benchmarks/bench_coverage.py --family`).

A 2.2 t and an 18 t nominal machine scaled from the reference, each with its own synthesised force calibration,
a surface with κ* and E drawn as the ES family's and a drawn start setpoint; the push is simulated on a true
machine off by draws within the [uncertainty] and replayed with the nominal file: the 95 % intervals of κ* and of
the gain contain the truth, the surface fit alone (the uncertainty model off) does not contain κ*, and the
calibration covers the machine's own push (no "leaves the calibrated range" warning, which the reference's
8–32 kN run gives on a 12–20 t machine).
"""

from __future__ import annotations

import pytest

from tcal.replay.coverage import (
    FAMILY_E_RANGE,
    FAMILY_KAPPA0_RANGE,
    FAMILY_KAPPA_RANGE,
    FAMILY_MASS_RANGE,
    draw_family_case,
    run_case,
)
from tcal.toolkit.params import MachineParams

CASES = ((3, 2200.0), (5, 18000.0))  # (seed, nominal mass kg): one ≤ 3 t, one ≥ 15 t


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    d = tmp_path_factory.mktemp("coverage_family")
    return [run_case(draw_family_case(s, mass=m), d) for s, m in CASES]


def test_family_cases_span_the_family_and_perturb_within_the_stated_uncertainty():
    masses = []
    for s in range(20):
        c = draw_family_case(s)
        nom = c.nominal
        masses.append(nom.chassis.mass)
        assert FAMILY_MASS_RANGE[0] <= nom.chassis.mass <= FAMILY_MASS_RANGE[1]
        assert FAMILY_KAPPA_RANGE[0] - 1e-9 <= c.surface.kappa_peak <= FAMILY_KAPPA_RANGE[1] + 1e-9
        assert FAMILY_E_RANGE[0] <= c.surface.E <= FAMILY_E_RANGE[1]
        assert FAMILY_KAPPA0_RANGE[0] <= c.setpoint0 <= FAMILY_KAPPA0_RANGE[1]
        for key, delta in c.deltas.items():
            assert abs(delta) <= 2 * getattr(nom.uncertainty, key) + 1e-12
        # the true machine is the nominal one off by δ (same name: the calibration's identity check holds)
        assert c.machine_true.chassis.mass == pytest.approx(nom.chassis.mass * (1 + c.deltas["mass"]))
        assert c.machine_true.wheel.relaxation_length == pytest.approx(
            nom.wheel.relaxation_length * (1 + c.deltas["relaxation_length"]))
        assert c.machine_true.name == nom.name != MachineParams().name
    # log-uniform over 2–20 t: both ends of the decade are drawn
    assert min(masses) < 4000.0 and max(masses) > 10000.0
    assert draw_family_case(7, mass=18000.0).nominal.chassis.mass == 18000.0


def test_intervals_contain_the_truth(rows):
    for r in rows:
        assert r["kappa_lo"] <= r["kappa_true"] <= r["kappa_hi"], (r["seed"], r["mass"])
        assert r["gain_lo"] <= r["gain_true"] <= r["gain_hi"], (r["seed"], r["mass"])


def test_fit_only_intervals_miss_kappa(rows):
    for r in rows:  # the surface fit alone is far too sure of κ* on a machine that is not nominal
        lo, hi = r["kappa_fit_only"]
        assert not lo <= r["kappa_true"] <= hi, (r["seed"], r["mass"])
        assert r["kappa_hi"] - r["kappa_lo"] > 3 * (hi - lo)


def test_each_machine_gets_a_calibration_covering_its_push(rows):
    for r in rows:
        assert not [w for w in r["warning_texts"] if "calibrated range" in w], r["mass"]


def test_a_replayed_es_is_judged_by_its_slip_relative_to_the_surface_peak():
    """Eq. 10 is one curve in κ/κ* for given C, E (B only scales slip), so an ES that ends at the same κ̂/κ* loses
    the same share of μ* on a κ* 0.13 surface as on a κ* 0.40 one and must be judged alike; an absolute slip
    tolerance of 0.15 accepted κ̂ 0.22 on κ* 0.136 (a ±1σ replay of the family study, 1.6 κ*)."""
    from tcal.replay.coverage import surface_with_peak
    from tcal.replay.pipeline import es_found_optimum

    for C, E in ((1.4, 0.0), (1.65, -0.5), (1.55, 0.6)):
        low, high = surface_with_peak(0.13, C, 1.0, E), surface_with_peak(0.40, C, 1.0, E)
        for ratio in (0.3, 0.5, 0.7, 1.2, 1.3, 1.6, 2.0):
            loss_low = 1.0 - float(low.mu(ratio * low.kappa_peak)) / low.mu_peak
            loss_high = 1.0 - float(high.mu(ratio * high.kappa_peak)) / high.mu_peak
            assert loss_low == pytest.approx(loss_high, abs=1e-9)
            assert es_found_optimum(ratio * low.kappa_peak, low.kappa_peak) == \
                es_found_optimum(ratio * high.kappa_peak, high.kappa_peak)
        assert es_found_optimum(high.kappa_peak, high.kappa_peak)
    assert not es_found_optimum(0.22, 0.136)
    assert es_found_optimum(0.4 + 0.1, 0.4)  # the sample logs' range keeps its verdicts (0.15 at κ* 0.4)
