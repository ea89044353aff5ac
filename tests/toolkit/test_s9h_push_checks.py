"""synth push checks (session 9, s9h): a payload below the static tipping load can still lift the rear axle in
the simulated push (the pile's vertical edge reaction adds to it) and is refused, with the share of the push the
rear wheels were off the ground; a machine whose cutting edge is not ahead of the front axle never prints "inf kg"."""

import re

import pytest

from tcal.toolkit.errors import TcalError
from tcal.toolkit.params import MachineParams, tipping_load
from tcal.toolkit.synth import runs

REF = MachineParams()


def _rear_lifted_share(payload: float, monkeypatch) -> float:
    """The run's own share of post-contact samples with a rear wheel load of 0, the check switched off."""
    seen = {}
    orig = runs._simulate_push

    def hook(machine, scenario, cfg, pedal=None, fz_extra=None, tc_setpoint=None):
        r = orig(machine, scenario, cfg, pedal, fz_extra, tc_setpoint)
        if fz_extra is not None and tc_setpoint is None:
            seen["r"] = r
        return r

    with monkeypatch.context() as mp:
        mp.setattr(runs, "_simulate_push", hook)
        mp.setattr(runs, "_check_rear_axle", lambda *a: None)
        _, truth, _, _ = runs.push_signals("paper-low-mu", REF, seed=0, duration=6.0,
                                           options=runs.PushOptions(payload_kg=payload))
    r = seen["r"]
    rear = r.wheels("fz")[0][:, 2:].min(axis=1)
    after = r.time >= truth["t_contact_s"]
    return float((rear[after] <= 0.0).mean())


def test_a_payload_below_the_static_tipping_load_that_lifts_the_rear_axle_is_refused(monkeypatch) -> None:
    tip = tipping_load(REF)
    heavy = 0.9 * tip  # below the static bound: the static check alone accepts it
    share = _rear_lifted_share(heavy, monkeypatch)
    assert share > 0.05  # the simulation itself has the rear wheels off the ground
    with pytest.raises(TcalError) as exc:
        runs.push_signals("paper-low-mu", REF, seed=0, duration=6.0, options=runs.PushOptions(payload_kg=heavy))
    msg = str(exc.value)
    assert f"--payload {heavy:g} kg" in msg and "rear axle" in msg and "\n" not in msg
    assert float(re.search(r"in ([\d.]+)% of the push after pile contact", msg).group(1)) == round(100 * share, 1)
    light = 0.5 * tip  # a payload whose run keeps load on the rear wheels is still accepted
    assert _rear_lifted_share(light, monkeypatch) == 0.0
    runs.push_signals("paper-low-mu", REF, seed=0, duration=6.0, options=runs.PushOptions(payload_kg=light))


def test_an_edge_behind_the_front_axle_never_prints_inf() -> None:
    m = REF.with_values({"chassis.boom_pivot_x": -8.0})  # the cutting edge far behind the front axle
    assert tipping_load(m) == float("inf")
    rated = m.chassis.rated_load
    texts = runs.PushOptions(payload_kg=rated * 2).warnings_for(m)
    with pytest.raises(TcalError) as exc:
        runs.PushOptions(payload_kg=m.chassis.mass + 1).check_for(m, 10.0)
    texts.append(str(exc.value))
    for text in texts:
        assert "inf" not in text.replace("info", "") and "undefined" in text and "not ahead of the front axle" in text
