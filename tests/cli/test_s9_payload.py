"""`tcal synth push-… --payload KG` against the machine (session 9): a warning above its rated load, a refusal at
its static tipping load, where the rear axle of the push model's own axle loads lifts off."""

import json

import numpy as np
import pytest
from helpers import run_cli

from tcal.toolkit.errors import TcalError
from tcal.toolkit.es_tune import scaled_machine
from tcal.toolkit.implement import edge_ahead_of_axle
from tcal.toolkit.params import G, MachineParams, machine_to_toml
from tcal.toolkit.synth import PushOptions
from tcal.toolkit.synth.implement import PUSH_BOOM_ANGLE
from tcal.toolkit.vehicle import implement_axle_loads

REF = MachineParams()


def _rear_wheel_load(m: MachineParams, payload_kg: float) -> float:
    """Static rear wheel load (N) with `payload_kg` at the cutting edge in the push posture: eqs. 3–4 (m g l1 / 2l)
    plus the implement's share (`vehicle.implement_axle_loads`, what a synthetic push carries on its axles)."""
    c = m.chassis
    d = float(edge_ahead_of_axle(m.implement, PUSH_BOOM_ANGLE, -PUSH_BOOM_ANGLE, c.boom_pivot_x))
    _, rear = implement_axle_loads(payload_kg * G, d, c.cg_to_front, c.cg_to_rear)
    return 0.5 * c.mass * G * c.cg_to_front / c.wheelbase + float(rear)


@pytest.mark.parametrize("m", [REF, scaled_machine(REF, 2000.0, np.random.default_rng(2)),
                               scaled_machine(REF, 20000.0, np.random.default_rng(20))], ids=["3.6t", "2t", "20t"])
def test_the_payload_is_refused_where_the_rear_axle_lifts(m):
    # the bisection of the axle-load model's own zero: where the push model would lift the rear axle
    lo, hi = 0.0, m.chassis.mass * 5.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _rear_wheel_load(m, mid) > 0 else (lo, mid)
    PushOptions(payload_kg=0.99 * lo).check_for(m, 10.0)
    with pytest.raises(TcalError, match=r"--payload .* static tipping load") as exc:
        PushOptions(payload_kg=1.001 * lo).check_for(m, 10.0)
    assert f"{lo:.0f} kg" in str(exc.value)


def test_synth_warns_above_the_rated_load_and_refuses_at_the_tipping_load(tmp_path, capsys):
    rated = REF.chassis.rated_load
    base = ["synth", "push-high-mu", "--duration", "2", "--json"]
    code, out, err = run_cli([*base, "--payload", f"{0.9 * rated:g}", "-o", str(tmp_path / "a.blf")], capsys)
    assert code == 0, err
    assert json.loads(out)["warnings"] == [] and "warning:" not in err

    code, out, err = run_cli([*base, "--payload", f"{1.2 * rated:g}", "-o", str(tmp_path / "b.blf")], capsys)
    assert code == 0, err
    (w,) = json.loads(out)["warnings"]
    assert "rated_load" in w and f"{rated:g} kg" in w and "warning: --payload" in err

    code, out, err = run_cli(["synth", "push-high-mu", "--payload", f"{2.1 * rated:g}", "-o", str(tmp_path / "c.blf")],
                             capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "--payload" in err and "tipping load" in err and "cg_to_front" in err
    assert not (tmp_path / "c.blf").exists()


def test_a_compact_machine_file_is_refused_below_its_own_mass(tmp_path, capsys):
    """The bound is the machine's tipping load, not its mass: 0.95 m on a 2 t family machine lifts its rear axle."""
    m = scaled_machine(REF, 2000.0, np.random.default_rng(2))
    f = tmp_path / "m2t.toml"
    f.write_text(machine_to_toml(m))
    payload = 0.95 * m.chassis.mass
    assert _rear_wheel_load(m, payload) < 0.0 < _rear_wheel_load(m, 0.0)
    code, out, err = run_cli(["synth", "push-high-mu", "--machine", str(f), "--payload", f"{payload:g}", "-o",
                              str(tmp_path / "p.blf")], capsys)
    assert code == 2 and "tipping load" in err
    assert not (tmp_path / "p.blf").exists()
