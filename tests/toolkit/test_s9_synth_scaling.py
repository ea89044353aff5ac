"""Synthetic runs and the family's implements scale with the machine (session 9): a 2 t and a 20 t machine of the
ES family (`scaled_machine`) get drive cycles, calibration runs and pushes like the 3.6 t reference's, measured in
the machine's own terms (speeds, decelerations in g, forces per weight m g, residual shares)."""

from dataclasses import replace

import numpy as np
import pytest

from tcal.estimators.force import _arrays, calibrate_force, range_warnings
from tcal.toolkit.control import Controller
from tcal.toolkit.es_tune import family_cases, run_cases, scaled_machine
from tcal.toolkit.implement import forces_for_loads, pressures_for_force
from tcal.toolkit.implement_params import ImplementParams, scaled_implement
from tcal.toolkit.params import G, MachineParams, machine_to_toml
from tcal.toolkit.synth.implement import PUSH_BOOM_ANGLE
from tcal.toolkit.synth.runs import drive_cycle_signals, synth_log, synth_table

REF = MachineParams()
SIZES = (2000.0, 20000.0)
FACTOR = 1.5  # "like the reference's": within this factor either way


def _machine(mass: float) -> MachineParams:
    return REF if mass == REF.chassis.mass else scaled_machine(REF, mass, np.random.default_rng(int(mass)))


def _within(x: float, ref: float, factor: float = FACTOR) -> bool:
    return ref / factor <= x <= ref * factor


# ------------------------------------------------------------------------------------ the implement scaling
def test_scaled_implement_keeps_the_working_pressures_of_forces_per_weight():
    """Loads ∝ m g (pile force, payload, and the implement's own weight ∝ s³) at the same posture give the same
    cylinder pressures on the scaled implement: bores ∝ s^1.5 make the piston areas grow like the forces."""
    base = ImplementParams()
    boom = np.array([PUSH_BOOM_ANGLE, -0.4, -0.2])
    bucket = np.array([-PUSH_BOOM_ANGLE, 0.8, 0.3])
    fp0, fv0 = np.array([20e3, 30e3, 5e3]), np.array([4e3, 8e3, 0.0])
    press = {}
    for ratio in (1.0, 2000.0 / 3600.0, 20000.0 / 3600.0):
        p = scaled_implement(base, ratio ** (1.0 / 3.0))
        fl, ft = forces_for_loads(p, boom, bucket, fp0 * ratio, fv0 * ratio)
        press[ratio] = (pressures_for_force(fl, p.lift_bore, p.lift_rod, p.lift_count, 1e6)[0],
                        pressures_for_force(ft, p.tilt_bore, p.tilt_rod, p.tilt_count, 1e6)[0])
    for ratio, (lift, tilt) in press.items():
        np.testing.assert_allclose(lift, press[1.0][0], rtol=1e-9, err_msg=f"mass ratio {ratio}")
        np.testing.assert_allclose(tilt, press[1.0][1], rtol=1e-9, err_msg=f"mass ratio {ratio}")
    assert scaled_implement(base, 1.0) == base


def test_implement_channels_of_similar_machines_are_the_same_pressures():
    """Synthetic implement channels (seal friction on, lag and noise off) of a 2 t / 20 t implement under loads ∝ m g
    and the same angle history equal the reference's pressures: the seals' Coulomb force ∝ the loads, the viscous
    one too (rod speeds ∝ s), so friction stays the same share of the cylinder force."""
    from tcal.toolkit.synth.implement import CylinderFriction, synthesize_implement

    t = np.arange(0.0, 4.0, 0.005)
    boom = -0.6 + 0.15 * np.sin(2 * np.pi * 0.3 * t)
    bucket = 0.7 + 0.2 * np.sin(2 * np.pi * 0.45 * t + 1.0)
    fp0 = 15e3 * (1.0 + np.sin(2 * np.pi * 0.2 * t))
    fv0 = 3e3 * (1.0 + np.cos(2 * np.pi * 0.25 * t))
    rng = np.random.default_rng(0)

    def pressures(ratio: float) -> np.ndarray:
        p = scaled_implement(ImplementParams(), ratio ** (1.0 / 3.0))
        out = synthesize_implement(t, fp0 * ratio, fv0 * ratio, boom, bucket, rng=rng, params=p,
                                   friction=CylinderFriction().scaled(ratio), noise=None, lag_s=0.0)
        return np.stack([out[k] for k in ("boom_head_pressure", "boom_rod_pressure", "bucket_head_pressure",
                                          "bucket_rod_pressure")])

    ref = pressures(1.0)
    frictionless = synthesize_implement(t, fp0, fv0, boom, bucket, rng=rng, friction=None, noise=None, lag_s=0.0)
    assert np.abs(ref[0] - frictionless["boom_head_pressure"]).max() > 1e4  # friction is visible in the pressures
    for ratio in (2000.0 / 3600.0, 20000.0 / 3600.0):
        np.testing.assert_allclose(pressures(ratio), ref, rtol=1e-9, atol=1e-3, err_msg=f"mass ratio {ratio}")


def test_drive_cycle_foot_brake_stays_below_the_valve_maximum():
    from tcal.toolkit.synth.runs import RunScale, drive_cycle_inputs

    _, foot = drive_cycle_inputs(10.0, 1e-3, RunScale(foot=10.0), max_pressure=1.2e7)
    assert foot.max() == pytest.approx(1.2e7)


def test_family_machines_carry_a_scaled_implement():
    for mass in SIZES:
        m = _machine(mass)
        s = (mass / REF.chassis.mass) ** (1.0 / 3.0)
        assert m.implement.boom_length == pytest.approx(REF.implement.boom_length * s)
        assert m.implement.boom_mass + m.implement.bucket_mass == pytest.approx(
            (REF.implement.boom_mass + REF.implement.bucket_mass) * mass / REF.chassis.mass)
        assert m.chassis.rated_load / mass == pytest.approx(REF.chassis.rated_load / REF.chassis.mass)
        m.implement.validate()


def test_family_pushes_do_not_see_the_implement():
    """The ES family's simulated numbers are those of the reference implement, bit for bit: the implement (and
    the boom pivot, rated load) enter only the synthetic implement channels, not a family push."""
    cases = family_cases(3, seed=1)
    unscaled = [replace(c.machine, implement=REF.implement,
                        chassis=replace(c.machine.chassis, boom_pivot_x=REF.chassis.boom_pivot_x,
                                        rated_load=REF.chassis.rated_load)) for c in cases]
    assert all(u != c.machine for u, c in zip(unscaled, cases, strict=True))
    ctl = [Controller(True, c.kappa0) for c in cases]
    a = run_cases([c.machine for c in cases], [c.surface for c in cases], ctl, duration=3.0)
    b = run_cases(unscaled, [c.surface for c in cases], ctl, duration=3.0)
    for key in ("v", "f_pile", "kappa_hat_fl"):
        assert np.array_equal(a[key], b[key]), key
    assert np.array_equal(a.total_fx(), b.total_fx())


# ------------------------------------------------------------------------------------------- the drive cycle
@pytest.fixture(scope="module")
def cycles():
    out = {}
    for mass in (REF.chassis.mass, *SIZES):
        table = drive_cycle_signals(_machine(mass), seed=0, duration=10.0)[0]
        out[mass] = (float(table["vehicle_speed"].max()), float(-table["accel_x"].min()) / G)
    return out


@pytest.mark.parametrize("mass", SIZES)
def test_drive_cycle_speed_and_deceleration_like_the_reference(cycles, mass):
    """The same tractive force and foot-brake force per weight: speeds and decelerations (in g) like the
    reference's (rolling resistance 0.015–0.035 and the brake lag still differ across the family)."""
    v, dec = cycles[mass]
    v_ref, dec_ref = cycles[REF.chassis.mass]
    assert _within(v, v_ref), (v, v_ref)
    assert _within(dec, dec_ref), (dec, dec_ref)


def test_validate_fits_the_machines_own_drive_cycle_like_the_reference(tmp_path):
    """`tcal validate` of a machine's own synthetic drive cycle: the residual share 100 − fit % of the worst
    channel within a factor 1.5 of the reference's (the same signals per weight, the same sensors)."""
    from tcal.fit.validate import validate_log

    miss = {}
    for mass in (REF.chassis.mass, *SIZES):
        toml = tmp_path / f"m{mass:.0f}.toml"
        toml.write_text(machine_to_toml(_machine(mass)))
        log = tmp_path / f"d{mass:.0f}.blf"
        synth_log("drive-cycle", log, duration=10.0, machine=_machine(mass))
        res = validate_log(log, machine=toml)
        miss[mass] = 100.0 - min(m.fit_pct for m in res.metrics.values())
    for mass in SIZES:
        assert _within(miss[mass], miss[REF.chassis.mass]), miss


# -------------------------------------------------------------------------- force calibration and pushes
@pytest.fixture(scope="module")
def calibrations():
    out = {}
    for mass in (REF.chassis.mass, *SIZES):
        m = _machine(mass)
        table = synth_table("force-calibration", machine=m, duration=40.0)[0]
        out[mass] = (table, calibrate_force(table, m.implement, machine_name=m.name))
    return out


@pytest.mark.parametrize("mass", SIZES)
@pytest.mark.parametrize("run", ["push-high-mu", "push-low-mu"])
def test_calibration_run_covers_the_machines_own_pushes(calibrations, mass, run):
    """The calibration run of a machine spans the forces of its own pushes (friction-limited, ≈ μ m g): the
    load cell's range covers the true pile force and the cylinder forces stay in the calibrated range."""
    m = _machine(mass)
    table, cal = calibrations[mass]
    push, truth, _, _ = synth_table(run, machine=m, duration=6.0)
    assert table["push_force_ref"].max() > truth["push_force_true_peak_N"]
    assert truth["push_force_true_peak_N"] > 0.3 * mass * G  # a real push, not a touch
    _, sig = _arrays(push, run)
    assert range_warnings(cal, sig, m.implement) == []


@pytest.mark.parametrize("mass", SIZES)
def test_calibration_error_per_weight_like_the_reference(calibrations, mass):
    """Held-out RMSE of the calibrated map (static and filtered) relative to m g within a factor 1.5 of the
    reference's: the scaled implement's pressures, friction and noise are the same share of its forces."""
    for key in ("rmse_N", "rmse_filtered_N"):
        rel = calibrations[mass][1].validation[key] / (mass * G)
        ref = calibrations[REF.chassis.mass][1].validation[key] / (REF.chassis.mass * G)
        assert _within(rel, ref), (key, rel, ref)
