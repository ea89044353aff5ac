"""The uncertainty model's parts (issue 12): confounded parameters are named; [uncertainty] = 0 leaves the fit's
intervals alone; the defaults widen them."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from tcal.replay.identify import PushPhase
from tcal.replay.pipeline import _confounded, replay_log

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def _ident(kappa: np.ndarray, mu: np.ndarray) -> SimpleNamespace:
    return SimpleNamespace(meas=SimpleNamespace(kappa_mean=kappa, mu=mu),
                           push=PushPhase(0, kappa.size - 1, 0.0, 1.0, 2000.0))


def test_parameters_with_parallel_effects_are_named_as_confounded():
    x = np.linspace(0.0, 1.0, 200)
    base = _ident(0.5 * x, np.sin(3 * x))
    a = _ident(0.5 * x + 0.01 * x, np.sin(3 * x))  # slip stretched
    b = _ident(0.5 * x + 0.03 * x, np.sin(3 * x))  # the same shape, three times as large
    c = _ident(0.5 * x, np.sin(3 * x) + 0.01 * np.cos(7 * x))  # friction changed another way
    w = _confounded(base, [("mass", 1.0, a), ("brake_gain", 1.0, b), ("wheel_inertia", 1.0, c),
                           ("mass", -1.0, c)])
    assert len(w) == 1 and "mass and brake_gain" in w[0]


@pytest.mark.parametrize("zero", [True, False])
def test_uncertainty_table_sets_the_interval(tmp_path, zero):
    machine = tmp_path / "m.toml"
    machine.write_text((SAMPLES / "reference_machine.toml").read_text() + (
        "\n[uncertainty]\ndynamic_radius = 0\nrelaxation_length = 0\nmass = 0\nwheel_inertia = 0\n"
        "brake_gain = 0\ndrive_torque_scale = 0\n" if zero else ""))
    r = replay_log(SAMPLES / "push_high_mu.blf", machine=str(machine))
    b = r.uncertainty_budget
    k_ci, k_fit = r.surface.ci95["kappa_peak"], b["kappa_peak_ci95_fit_only"]
    if zero:
        assert k_ci == pytest.approx(k_fit) and r.traction_gain_ci95 == pytest.approx(b["traction_gain_ci95_fit_only"])
        assert all(v == 0 for k, v in b["kappa_peak_1sigma"].items() if k != "surface_fit")
    else:
        assert k_ci[1] - k_ci[0] > 10 * (k_fit[1] - k_fit[0])  # the relaxation length, mostly
        assert b["kappa_peak_largest"][0] == "relaxation_length"
        assert r.traction_gain_ci95[1] - r.traction_gain_ci95[0] > (b["traction_gain_ci95_fit_only"][1]
                                                                   - b["traction_gain_ci95_fit_only"][0])
