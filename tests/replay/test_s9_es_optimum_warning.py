"""A replayed ES that ends far from the push's κ* is a warning: the gain is then what that ES reaches, below what
TC at κ* would, and the interval (the machine's parameters) does not cover the ES's path."""

from dataclasses import replace
from pathlib import Path

from tcal.replay.pipeline import ES_SETTLED_REL, replay_log
from tcal.toolkit.control import ESParams

LOG = Path(__file__).resolve().parents[2] / "sample_logs" / "push_high_mu.blf"


def test_an_es_that_cannot_move_from_a_poor_start_is_named():
    slow = replace(ESParams(), step_gain=1e-3)  # κ̂ stays near its start: 0.15 on a κ* 0.50 push
    rep = replay_log(LOG, setpoint0=0.15, es_params=slow, feedback="ideal")
    k_star = rep.surface.nominal.kappa_peak
    assert abs(rep.kappa_setpoint_final / k_star - 1) > ES_SETTLED_REL
    assert any(w.startswith("the replayed ES ends at κ̂") and "not found the optimum" in w for w in rep.warnings)


def test_the_default_es_on_the_shipped_push_gives_no_such_warning():
    rep = replay_log(LOG, feedback="ideal")
    assert abs(rep.kappa_setpoint_final / rep.surface.nominal.kappa_peak - 1) <= ES_SETTLED_REL
    assert not any(w.startswith("the replayed ES ends at κ̂") for w in rep.warnings)
