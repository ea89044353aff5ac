"""The robust ES's pieces on analytic cases, the feedback model's statistics and the controller file."""

import numpy as np
import pytest

from tcal.toolkit.control import (
    FeedbackParams,
    es_centre,
    es_log_step,
    es_significant,
    es_slip_regress,
    feedback_step,
    pm_uniform,
)
from tcal.toolkit.controller_file import (
    ControllerConfig,
    controller_from_dict,
    controller_to_toml,
    load_controller,
    write_controller,
)
from tcal.toolkit.errors import TcalError


def _regress(eps_true, x_amp=0.05, n=2000, dt=0.01, noise=0.0, seed=0):
    """Drive es_slip_regress with J = c·κ^ε (a power law: d ln J / d ln κ = ε everywhere) under a sine dither."""
    rng = np.random.default_rng(seed)
    a_h, a_avg = 1 - np.exp(-4.0 * dt), 1 - np.exp(-dt / 0.4)
    k0 = 0.3
    ej, ek, eps, conf, res, pw = 0.5 * k0 ** eps_true, k0, 0.0, 0.0, 0.0, 0.0
    for i in range(n):
        k = k0 * (1 + x_amp * np.sin(2 * np.pi * 0.6 * i * dt))
        j = 0.5 * k ** eps_true + noise * rng.standard_normal()
        ej, ek, eps, conf, res, pw = es_slip_regress(ej, ek, eps, conf, res, pw, j, k, a_h, a_avg, 1.0, 1e-4,
                                                     0.02, 0.01)
    return eps, conf, res, pw, a_avg


@pytest.mark.parametrize("eps_true", [0.8, 0.2, -0.3])
def test_regression_recovers_the_elasticity(eps_true):
    eps, conf, *_ = _regress(eps_true)
    assert eps == pytest.approx(eps_true, abs=0.03)
    assert 0.5 < conf <= 1.0  # a 5 % dither (3.4 % after the HPF) is informative against the 1e-4 floor


def test_no_slip_motion_means_no_confidence_and_inactive_freezes_everything():
    eps, conf, *_ = _regress(0.5, x_amp=0.0)
    assert eps == 0.0 and conf == 0.0
    out = es_slip_regress(0.3, 0.2, 0.7, 0.4, 1e-3, 2e-3, 0.5, 0.25, 0.1, 0.1, 0.0, 1e-4, 0.02, 0.01)
    assert out[2:] == (0.7, 0.4, 1e-3, 2e-3)  # ε̂, c, R, X exactly unchanged while inactive


def test_significance_shrinks_noise_not_signal():
    eps, _, res, pw, a = _regress(0.5, noise=0.0)
    assert es_significant(eps, res, pw, a, 1e-4, 2.0) == pytest.approx(eps, abs=0.02)
    eps_n, _, res_n, pw_n, _ = _regress(0.0, noise=0.05)
    assert abs(es_significant(eps_n, res_n, pw_n, a, 1e-4, 2.0)) < abs(eps_n) or eps_n == 0.0
    assert es_significant(-0.4, 0.0, 1e-3, a, 1e-4, 3.0) == -0.4


def test_log_step_rate_and_anchoring():
    # d ln κ̂ = k·c·ε·dt
    k = es_log_step(0.3, 0.5, 1.0, 2.0, 1.0, 0.3, 0.0, 0.05, 0.15, 0.05, 1.0, 0.01)
    assert np.log(k / 0.3) == pytest.approx(2.0 * 0.5 * 0.01)
    # not above the slip's envelope by more than anchor_above
    assert es_log_step(0.8, 0.0, 1.0, 2.0, 0.4, 0.4, 0.0, 0.05, 0.15, 0.05, 1.0, 0.01) == pytest.approx(0.42)
    # below the slip by more than anchor_below only while no brake is saturated
    assert es_log_step(0.1, 0.0, 1.0, 2.0, 0.5, 0.5, 0.0, 0.05, 0.15, 0.05, 1.0, 0.01) == pytest.approx(0.1)
    assert es_log_step(0.1, 0.0, 1.0, 2.0, 0.5, 0.5, 1.0, 0.05, 0.15, 0.05, 1.0, 0.01) == pytest.approx(0.425)
    # bounds
    assert es_log_step(0.02, -1.0, 1.0, 2.0, 0.5, 0.02, 0.0, 0.05, 0.15, 0.05, 1.0, 0.01) == 0.05


def test_dither_centre_follows_an_unreachable_setpoint_down_to_the_slip():
    assert es_centre(0.7, 0.2, 0.05, 0.05) == pytest.approx(0.21)
    assert es_centre(0.3, 0.5, 0.05, 0.05) == 0.3
    assert es_centre(0.4, 0.007, 0.05, 0.05) == 0.05  # rolling: no braking from the dither


def test_feedback_model_statistics():
    """Lag: a step reaches 1 − e⁻¹ after τ; noise and bias have the set standard deviations."""
    dt, tau = 0.01, 0.05
    lag_a, phi = 1 - np.exp(-dt / tau), np.exp(-dt / 0.5)
    lag, b, rng = 0.0, 0.0, 12345.0
    for _ in range(int(tau / dt)):
        _, lag, b, rng = feedback_step(1.0, lag, b, rng, lag_a, phi, 0.0, 0.0)
    assert lag == pytest.approx(1 - np.exp(-1), abs=1e-9)
    n = 200_000
    js, bs = np.empty(n), np.empty(n)
    lag, b = 0.0, 0.0
    for i in range(n):
        js[i], lag, b, rng = feedback_step(0.0, lag, b, rng, lag_a, phi, 0.006, 0.03)
        bs[i] = b
    assert bs.std() == pytest.approx(0.006, rel=0.1)
    assert (js - bs).std() == pytest.approx(0.03, rel=0.02)
    assert abs((js - bs).mean()) < 3 * 0.03 / np.sqrt(n)


def test_park_miller_is_the_minimal_standard():
    s = 1.0
    for _ in range(10000):
        s, _ = pm_uniform(s)
    assert s == 1043618065.0  # Park & Miller (1988): the 10 000th value from seed 1


def test_controller_file_round_trip(tmp_path):
    cfg = controller_from_dict({"controller": {"setpoint0": 0.3, "pid": {"kp": 5e7}, "es": {"step_gain": 1.5,
                                "per_wheel": False, "mode": "augmented"}, "feedback": {"source": "estimated",
                                                                                       "seed": 7}}})
    assert cfg.pid.kp == 5e7 and cfg.es.step_gain == 1.5 and cfg.feedback.seed == 7 and cfg.setpoint0 == 0.3
    path = tmp_path / "c.toml"
    write_controller(cfg, path, header="test")
    assert load_controller(path) == cfg
    assert controller_to_toml(ControllerConfig()).count("[controller.") == 3


@pytest.mark.parametrize("body, words", [
    ({"controller": {"es": {"stepgain": 1.0}}}, "unknown key [controller.es] stepgain"),
    ({"controller": {"pid": {"kp": "fast"}}}, "[controller.pid] kp must be a number"),
    ({"controller": {"pid": {"kp": -1.0}}}, "kp must be >= 0"),
    ({"controller": {"es": {"step_gain": -2.0}}}, "step_gain must be >= 0"),
    ({"controller": {"es": {"per_wheel": 1}}}, "must be true or false"),
    ({"controller": {"feedback": {"seed": 1.5}}}, "must be an integer"),
    ({"controller": {"feedback": {"source": "oracle"}}}, "feedback must be one of"),
    ({"controller": {"plant": {}}}, "unknown key [controller] plant"),
    ({"controller": {"feedback": {"held_weight": "often"}}}, 'held_weight must be "auto" or a number'),
    ({"controller": {"feedback": {"held_weight": -0.5}}}, 'held_weight must be "auto" or a number >= 0'),
    ({"controller": {"feedback": {"held_weight": True}}}, "held_weight must be a number"),
    ({"tcal": {}}, "unknown top-level key"),
])
def test_bad_controller_files_name_the_key(body, words):
    with pytest.raises(TcalError) as exc:
        controller_from_dict(body, source="x.toml")
    assert words in str(exc.value) and "x.toml" in str(exc.value)


def test_cli_bad_controller_one_line_exit_2(tmp_path):
    from tcal.cli.main import main

    bad = tmp_path / "bad.toml"
    bad.write_text("[controller.pid]\nkp = -3.0\n")
    for cmd in (["simulate", "--scenario", "paper-high-mu"], ["replay", "nolog.blf"], ["validate", "nolog.blf"]):
        import subprocess
        import sys

        p = subprocess.run([sys.executable, "-c", "from tcal.cli.main import main; main()", *cmd, "--controller",
                            str(bad)], capture_output=True, text=True, timeout=120)
        assert p.returncode == 2, (cmd, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and "kp must be >= 0" in lines[0] and "bad.toml" in lines[0], p.stderr
    assert main is not None


def test_held_weight_auto_round_trips_and_follows_the_noise(tmp_path):
    """"auto" survives the controller file; the weight is 1 for an exact pressure-based force, ½ at the reference
    noise, falls with the noise; a number is taken as it is."""
    from tcal.toolkit.control import HELD_NOISE_REF, held_weight_for

    cfg = controller_from_dict({"controller": {"feedback": {"held_weight": "auto", "noise": 0.01}}})
    path = tmp_path / "c.toml"
    write_controller(cfg, path)
    back = load_controller(path)
    assert back.feedback.held_weight == "auto" and back == cfg
    assert held_weight_for(0.0) == 1.0 and held_weight_for(HELD_NOISE_REF) == pytest.approx(0.5)
    w = [FeedbackParams(noise=n).held_weight_value for n in (0.0, 0.01, 0.02, 0.03, 0.06)]
    assert np.all(np.diff(w) < 0) and 0.0 < w[-1] < 0.15
    assert controller_from_dict({"controller": {"feedback": {"held_weight": 1}}}).feedback.held_weight_value == 1.0


def test_feedback_params_validation():
    with pytest.raises(TcalError):
        FeedbackParams(noise=-0.1)
    with pytest.raises(TcalError):
        FeedbackParams(bias_tau=0.0)
