"""Issue 11: the augmented ES converges from poor start setpoints, on several machines and a seeded family.

The optimum each case is judged against comes from independent fixed-setpoint sweeps of the same simulator
(not from the ES), and κ_opt of the paper scenarios is the sweep's, as `tcal simulate` reports it.
"""

from pathlib import Path

import numpy as np
import pytest

from tcal.toolkit.control import Controller, ESParams, FeedbackParams, PIDParams
from tcal.toolkit.controller_file import ControllerConfig
from tcal.toolkit.es_tune import FORCE_SHARE, best_fixed, evaluate, family_cases
from tcal.toolkit.params import MachineParams, load_machine
from tcal.toolkit.scenarios import convergence_time, get_scenario, run_scenarios, sweep_setpoints

DATA = Path(__file__).parent / "data"
MACHINES = {"reference 3.6 t": MachineParams(), "3.2 t": load_machine(DATA / "machine_3.2t.toml"),
            "4.5 t": load_machine(DATA / "machine_4.5t.toml")}
SCENARIOS = ("paper-high-mu", "paper-low-mu")
STARTS = (0.15, 0.75)


@pytest.fixture(scope="module")
def paper_runs():
    """Per (machine, scenario): κ_opt from the 161-point sweep, and the ES runs from κ0 = 0.15 and 0.75."""
    out = {}
    for mname, m in MACHINES.items():
        for sname in SCENARIOS:
            sc = get_scenario(sname)
            ks, fs = sweep_setpoints(m, sc, PIDParams(), None)
            r = run_scenarios(m, sc, [Controller(True, k0, PIDParams(), ESParams()) for k0 in STARTS])
            out[mname, sname] = (float(ks[np.argmax(fs)]), r)
    return out


@pytest.mark.parametrize("machine", list(MACHINES))
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_paper_scenarios_converge_from_poor_starts(paper_runs, machine, scenario):
    k_opt, r = paper_runs[machine, scenario]
    contact = r.time[np.nonzero(r["f_pile"][0] > 0)[0][0]]
    for i, k0 in enumerate(STARTS):
        k_hat = r["kappa_hat_fl"][i]
        assert abs(k_hat[-1] - k_opt) <= 0.05, (k0, k_hat[-1], k_opt)
        t_conv = convergence_time(r.time, k_hat, k_opt, contact)
        assert t_conv is not None and t_conv <= 6.0, (k0, t_conv)


def test_augmented_property_holds_from_poor_starts(paper_runs):
    """κ̂ is exactly unchanged whenever no wheel is braked, also when the dither re-arms around the slip."""
    for (_, _), (_, r) in paper_runs.items():
        braked = r.wheels("braked").max(axis=2) > 0
        k_hat = r["kappa_hat_fl"]
        free = ~braked[:, 1:] & ~braked[:, :-1]
        assert free.sum() > 50 * len(STARTS)
        assert np.all(np.diff(k_hat, axis=1)[free] == 0.0)


@pytest.fixture(scope="module")
def family():
    cases = family_cases(200, seed=1)
    best, k_best = best_fixed([(c.machine, c.surface) for c in cases])
    return cases, best, k_best


def test_family_grid_reaches_97_percent_of_best_fixed(family):
    """≥ 97 % of 200 seeded (machine 2–20 t, surface, κ0 0.1–0.8) cases reach ≥ 97 % of the best fixed force."""
    cases, best, _ = family
    (score,) = evaluate(cases, [ControllerConfig()], best)
    assert len(cases) >= 200
    assert score.pass_share >= 0.97, sorted(score.ratio)[:8]
    # the paper's fig. 8 variant, tuned for the paper's start, does much worse on the same grid
    (paper,) = evaluate(cases, [ControllerConfig(es=ESParams.paper())], best)
    assert paper.pass_share < score.pass_share - 0.2


@pytest.mark.xfail(strict=True, reason="issue 11 criterion unmet: with the shipped force calibration's noise "
                   "(1.1 kN white, 0.18 kN bias at 0.5 s) about 86 % of the grid reaches 97 % (docs/model.md)")
def test_family_grid_with_estimated_feedback(family):
    cases, best, _ = family
    (score,) = evaluate(cases, [ControllerConfig(feedback=FeedbackParams(source="estimated"))], best,
                        feedbacks=("estimated",))
    assert score.pass_share >= FORCE_SHARE
