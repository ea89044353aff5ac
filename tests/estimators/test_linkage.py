"""Linkage statics: checked against a virtual-work computation written out here, and analytic cases."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tcal.estimators import linkage as L
from tcal.toolkit import implement as I
from tcal.toolkit.errors import TcalError
from tcal.toolkit.implement_params import ImplementParams
from tcal.toolkit.params import machine_from_dict, machine_to_toml
from tcal.toolkit.synth import implement as S

P = ImplementParams()
G = 9.81


def _virtual_work_loads(p: ImplementParams, tb: float, tk: float, f_lift: float, f_tilt: float) -> tuple[float, float]:
    """(F_p, F_v) from the principle of virtual work, by finite differences of plainly written kinematics.

    Generalised coordinates q = (θ_b, θ_k). For each q_i: F_l·∂L_l/∂q_i + F_t·∂L_t/∂q_i
    − m_b g ∂z_Gb/∂q_i − m_k g ∂z_Gk/∂q_i − F_p ∂x_P/∂q_i − F_v ∂z_P/∂q_i = 0.
    """

    def pts(b: float, k: float) -> dict[str, tuple[float, float]]:
        phi = b + k

        def boom(a: float, o: float) -> tuple[float, float]:
            return (a * math.cos(b) - o * math.sin(b), a * math.sin(b) + o * math.cos(b))

        pin = boom(p.boom_length, 0.0)

        def bucket(x: float, z: float) -> tuple[float, float]:
            return (pin[0] + x * math.cos(phi) - z * math.sin(phi), pin[1] + x * math.sin(phi) + z * math.cos(phi))

        d = boom(p.lift_boom_along, p.lift_boom_offset)
        e = boom(p.tilt_boom_along, p.tilt_boom_offset)
        f = bucket(p.tilt_bucket_x, p.tilt_bucket_z)
        return {
            "Ll": (math.dist(d, (p.lift_frame_x, p.lift_frame_z)), 0.0),
            "Lt": (math.dist(e, f), 0.0),
            "Gb": boom(p.boom_cg_along, p.boom_cg_offset),
            "Gk": bucket(p.bucket_cg_x, p.bucket_cg_z),
            "P": bucket(p.edge_x, p.edge_z),
        }

    h = 1e-6
    rows, rhs = [], []
    for db, dk in ((h, 0.0), (0.0, h)):
        a, b = pts(tb + db, tk + dk), pts(tb - db, tk - dk)

        def d(key: str, i: int, a=a, b=b) -> float:
            return (a[key][i] - b[key][i]) / (2 * h)

        known = (f_lift * d("Ll", 0) + f_tilt * d("Lt", 0)
                 - p.boom_mass * G * d("Gb", 1) - p.bucket_mass * G * d("Gk", 1))
        rows.append([d("P", 0), d("P", 1)])  # coefficients of F_p and F_v (work −F_p δx − F_v δz)
        rhs.append(known)
    fp, fv = np.linalg.solve(np.array(rows), np.array(rhs))
    return float(fp), float(fv)


postures = st.tuples(st.floats(-0.70, 0.30), st.floats(0.2, 1.2))
loads = st.tuples(st.floats(0.0, 40e3), st.floats(-8e3, 12e3))


@settings(max_examples=40, deadline=None)
@given(postures, loads)
def test_statics_recover_push_force_noise_free_and_match_virtual_work(angles, load):
    """Acceptance (3): true geometry, no calibration, noise-free synthetic pressures → F_p within 2 %."""
    tb, tk = angles
    fp, fv = load
    t = np.array([0.0, 0.01])
    s = S.synthesize_implement(t, np.full(2, fp), np.full(2, fv), np.full(2, tb), np.full(2, tk),
                               rng=np.random.default_rng(0), params=P, friction=None, noise=None, lag_s=0.0)
    est_fp, est_fv = L.loads_from_pressures(P, s["boom_angle"], s["bucket_angle"], s["boom_head_pressure"],
                                            s["boom_rod_pressure"], s["bucket_head_pressure"], s["bucket_rod_pressure"])
    fl, ft = I.cylinder_forces(P, s["boom_head_pressure"][0], s["boom_rod_pressure"][0],
                               s["bucket_head_pressure"][0], s["bucket_rod_pressure"][0])
    vw_fp, vw_fv = _virtual_work_loads(P, tb, tk, float(fl), float(ft))
    scale = max(abs(fp), 2000.0)
    assert abs(est_fp[0] - fp) <= 0.02 * scale
    assert abs(vw_fp - est_fp[0]) <= 1e-4 * scale  # an independent derivation of the same statics
    assert abs(vw_fv - est_fv[0]) <= 1e-4 * max(abs(fv), 2000.0)


def test_cylinder_force_analytic():
    # Ø80/45 mm, two cylinders: A_head = 2·π/4·0.08², A_rod = 2·π/4·(0.08² − 0.045²)
    f = I.cylinder_force(10e6, 2e6, 0.080, 0.045, 2.0)
    expected = 10e6 * 2 * math.pi / 4 * 0.08**2 - 2e6 * 2 * math.pi / 4 * (0.08**2 - 0.045**2)
    assert f == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(100531.0 - 13745.0, rel=1e-4)


@given(st.floats(-2e5, 2e5), st.floats(0.2e6, 3e6))
def test_pressures_for_force_roundtrip(force, back):
    head, rod = I.pressures_for_force(force, 0.09, 0.05, 1.0, back)
    assert I.cylinder_force(head, rod, 0.09, 0.05, 1.0) == pytest.approx(force, abs=1e-6 * max(1.0, abs(force)))
    assert min(head, rod) == pytest.approx(back)  # the low side sits at the back pressure


def test_edge_height_matches_pile_force_height_at_push_posture():
    from tcal.toolkit.params import MachineParams

    h_p = MachineParams().pile.force_height
    assert I.edge_height(P, S.PUSH_BOOM_ANGLE, -S.PUSH_BOOM_ANGLE) == pytest.approx(h_p, abs=0.01)


def test_pure_horizontal_force_on_a_weightless_bucket_hand_computed():
    """Weightless implement, boom level, bucket level: the tilt balance alone gives F_t = −r_BP,z·F_p / a_t."""
    p = replace(P, boom_mass=0.0, bucket_mass=0.0)
    fl, ft = I.forces_for_loads(p, 0.0, 0.0, 10e3, 0.0)
    # at θ_b = θ_k = 0: B = (2.2, 0); F = B + (0, −0.30); E = (1.2, −0.35); P − B = (0.65, −0.20)
    ux, uz = (2.2 - 1.2, -0.30 + 0.35)
    n = math.hypot(ux, uz)
    arm_t = (0.0 * uz / n) - (-0.30 * ux / n)
    assert ft == pytest.approx(0.20 * 10e3 / arm_t, rel=1e-9)
    fp, fv = L.loads_from_forces(p, 0.0, 0.0, fl, ft)
    assert (fp, fv) == (pytest.approx(10e3), pytest.approx(0.0, abs=1e-6))


def test_first_order_lag_step_response():
    t = np.arange(0, 1, 0.001)
    y = I.first_order_lag(t, np.where(t > 0, 1.0, 0.0), 0.1)
    assert y[500] == pytest.approx(1 - math.exp(-0.5 / 0.1), abs=2e-3)


def test_synthesized_friction_raises_head_pressure_when_extending():
    """Lift cylinder extending at v ≫ v_eps: head pressure exceeds the static one by count·(F_c + c·v)/A_head."""
    t = np.arange(0, 2, 0.01)
    tb = -0.6 + 0.05 * t  # boom rising at a constant rate
    fr = S.CylinderFriction(coulomb=400.0, viscous=1e4, v_eps=1e-4)
    kw = dict(rng=np.random.default_rng(0), params=P, noise=None, lag_s=0.0)
    args = (t, np.full_like(t, 10e3), np.zeros_like(t), tb, np.full_like(t, 0.6))
    with_f = S.synthesize_implement(*args, friction=fr, **kw)
    without = S.synthesize_implement(*args, friction=None, **kw)
    ll, _ = I.cylinder_lengths(P, tb, np.full_like(t, 0.6))
    v = np.gradient(ll, t)[100]
    assert v > 0.01
    a_head, _ = I.cylinder_areas(P.lift_bore, P.lift_rod, P.lift_count)
    dp = with_f["boom_head_pressure"][100] - without["boom_head_pressure"][100]
    assert dp == pytest.approx(P.lift_count * (400.0 + 1e4 * v) / a_head, rel=1e-6)


def test_trajectories_are_in_plausible_ranges():
    rng = np.random.default_rng(3)
    t = np.arange(0, 8, 0.01)
    tr = S.push_trajectory(t, rng=rng, peak_force=20e3)
    assert tr["push_force"][t < 1.0].max() == 0.0  # nothing before contact
    assert 15e3 < tr["push_force"].max() < 30e3
    tc = np.arange(0, 60, 0.01)
    cr = S.calibration_trajectory(tc, rng=rng)
    assert -0.67 < cr["boom_angle"].min() and cr["boom_angle"].max() < -0.39
    assert np.ptp(np.sign(np.diff(cr["bucket_angle"]))) == 2  # the bucket moves both ways


@pytest.mark.parametrize("key,value,msg", [
    ("lift_rod", 0.09, "[implement] lift_rod"), ("tilt_bore", -1.0, "[implement] tilt_bore"),
    ("lift_count", 1.5, "[implement] lift_count"), ("bucket_mass", -5.0, "[implement] bucket_mass"),
    ("edge_x", 0.0, "[implement] edge_x"),
])
def test_validate_names_the_key(key, value, msg):
    p = replace(P, **{key: value})
    if key == "edge_x":
        p = replace(p, edge_z=0.0)
    with pytest.raises(TcalError, match=msg.replace("[", r"\[").replace("]", r"\]")):
        p.validate()


def test_implement_section_round_trips_through_machine_toml():
    import tomllib

    m = machine_from_dict({"implement": {"boom_length": 2.4, "lift_bore": 0.085}})
    assert m.implement.boom_length == 2.4
    back = machine_from_dict(tomllib.loads(machine_to_toml(m)))
    assert back.implement == m.implement
    with pytest.raises(TcalError, match=r"\[implement\] lift_rod"):
        machine_from_dict({"implement": {"lift_rod": 0.2}})


def test_every_implement_field_is_a_float_with_a_default():
    from dataclasses import MISSING, fields

    for f in fields(ImplementParams):
        assert f.default is not MISSING and isinstance(f.default, float), f.name
    ImplementParams().validate()  # the reference machine is valid
