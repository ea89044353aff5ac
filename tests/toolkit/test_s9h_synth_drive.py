"""synth and the drive's limit (session 9, s9h): a drive cycle's torque never exceeds the converter's stall
torque, and a push whose drive already pushes at its stall force gets the truth TC (brakes only) can reach
under that drive (≈ 0), not Σ μ* F_z / baseline − 1, with a warning; the reference's pushes are not drive-limited."""

import pytest

from tcal.toolkit.params import MachineParams
from tcal.toolkit.synth import runs

REF = MachineParams()


def test_the_drive_cycle_torque_is_capped_at_the_stall_torque() -> None:
    heavy = REF.with_values({"chassis.mass": 1e6})  # RunScale.torque ≈ 280: 140 N·m × scale ≫ 900 N·m stall
    stall = heavy.drive.stall_torque
    assert 80.0 * runs.RunScale.of(heavy).torque > 10 * stall
    table, _, _, _ = runs.drive_cycle_signals(heavy, seed=0, duration=12.0)
    torque = table["drive_torque"].to_numpy()
    assert torque.max() <= stall * (1 + 1e-9) and torque.max() >= 0.999 * stall  # at stall, never beyond


def test_a_push_at_the_drives_stall_force_has_no_traction_control_gain() -> None:
    weak = REF.with_values({"drive.stall_torque": 450.0})  # half the reference's: stall force 0.25 m g
    stall = weak.drive.stall_torque * weak.driveline.diff_ratio / weak.wheel.dynamic_radius
    res = runs.synth_table("push-high-mu", machine=weak, duration=6.0)[1]
    base, best = res["baseline_force_true_N"], res["force_at_peak_friction_N"]
    assert base == pytest.approx(stall, rel=0.02)  # the push is at its stall force ...
    assert best / base - 1.0 > 0.4  # ... while friction alone would promise +40 % and more
    assert abs(res["traction_gain_true"]) < 0.01  # TC can only brake: nothing to gain under this drive
    assert res["force_tc_at_kappa_peak_N"] <= stall * 1.001
    assert any("drive-limited" in w for w in res["warnings"])


@pytest.mark.parametrize("stem", ["push_high_mu", "push_low_mu", *runs.SAMPLE_VARIANTS])
def test_the_reference_sample_pushes_are_not_drive_limited(stem: str) -> None:
    run, opts = runs.SAMPLE_VARIANTS.get(stem, (stem.replace("_", "-"), runs.PushOptions()))
    truth = runs.synth_table(run, machine=REF, options=opts)[1]
    stall = REF.drive.stall_torque * REF.driveline.diff_ratio / REF.wheel.dynamic_radius
    assert truth["force_at_peak_friction_N"] < runs.DRIVE_LIMITED_SHARE * stall
    assert "warnings" not in truth and "stall_tractive_force_N" not in truth
    if opts.throttle_end is None:  # the truth stays Σ μ* F_z / baseline − 1
        assert truth["traction_gain_true"] == truth["force_at_peak_friction_N"] / truth["baseline_force_true_N"] - 1


def test_fleet_json_carries_the_drive_limited_truth(tmp_path) -> None:
    import json

    from tcal.toolkit.synth import synth_fleet

    weak = REF.with_values({"drive.stall_torque": 450.0})
    res = synth_fleet(2, tmp_path / "fleet", seed=0, duration=5.0, machine=weak)
    logs = json.loads((tmp_path / "fleet" / "fleet.json").read_text())["logs"]
    high = logs["loader-01/push_001.blf"]  # the high-μ push
    assert high["run"] == "push-high-mu" and abs(high["traction_gain_true"]) < 0.01
    assert high["force_at_peak_friction_N"] / high["baseline_force_true_N"] - 1.0 > 0.4
    assert any("drive-limited" in w for w in high["warnings"])
    assert any(w.startswith("loader-01/push_001.blf: the push is drive-limited") for w in res.warnings)
