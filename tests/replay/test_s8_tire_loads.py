"""Session 8 (audit 9, findings 1, 15, 25): `replay --tire` evaluates a load-dependent tyre at each axle's static
wheel load (as `validate` does), the ±1σ mass machines at theirs, and reports the FIT.json's ci95 (null for a .tir)
and the dropped SHx/SVx of a .tir."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tcal.fit.tir import LongitudinalMF, format_tir
from tcal.toolkit.params import G, load_machine

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
LC = {"PCX1": 1.6, "PDX1": 0.8, "PDX2": -0.25, "PEX1": 0.2, "PKX1": 23.0, "PKX2": 7.7, "PKX3": 0.04}
FNOMIN = 20000.0
CI95 = {"B": [17.9, 18.6], "C": [1.59, 1.61], "D": [0.797, 0.801], "E": [0.16, 0.22], "kappa_peak": [0.087, 0.089],
        "mu_peak": [0.797, 0.801]}


def _d(fz: float) -> float:
    """μx of the mf61 curve at Fz, by hand: PDX1 + PDX2·dfz (Pacejka 4.E13)."""
    return LC["PDX1"] + LC["PDX2"] * (fz - FNOMIN) / FNOMIN


def _fit61(tmp_path: Path) -> Path:
    doc = {"B": 18.3, "C": LC["PCX1"], "D": LC["PDX1"], "E": LC["PEX1"], "load_model": "mf61", "fnomin": FNOMIN,
           "load_coefficients": LC, "ci95": CI95, "fz_range": [4000.0, 20000.0], "slip_range": [0.0, 0.4]}
    p = tmp_path / "fit61.json"
    p.write_text(json.dumps(doc))
    return p


def test_replay_tire_is_evaluated_at_each_axles_wheel_load(tmp_path, monkeypatch):
    import tcal.toolkit.simulate as sim
    from tcal.replay.pipeline import replay_log

    seen: list[np.ndarray] = []
    real = sim.simulate

    def spy(machines, controller, inputs, duration, cfg=None):  # noqa: ANN001
        seen.append(np.array(inputs.surfaces, dtype=float).reshape(-1, 4, 4))
        return real(machines, controller, inputs, duration, cfg)

    monkeypatch.setattr(sim, "simulate", spy)
    fit = _fit61(tmp_path)
    report = replay_log(SAMPLES / "push_high_mu.blf", tire=str(fit))

    m = load_machine(SAMPLES / "reference_machine.toml")
    c = m.chassis
    wb = c.cg_to_front + c.cg_to_rear

    def loads(mass: float) -> tuple[float, float]:
        return mass * G * c.cg_to_rear / (2 * wb), mass * G * c.cg_to_front / (2 * wb)

    front, rear = loads(c.mass)
    open_loop, closed = seen[0], seen[-1]
    for rows in (open_loop[:1], closed[:1]):  # the nominal replay: D per wheel fl, fr, rl, rr
        np.testing.assert_allclose(rows[0][:, 2], [_d(front), _d(front), _d(rear), _d(rear)], rtol=1e-9)
    # the ±1σ mass machines carry the tyre at their own loads
    sigma = m.uncertainty.mass
    assert sigma > 0
    for sign in (1.0, -1.0):
        f_j, r_j = loads(c.mass * (1 + sign * sigma))
        assert any(np.allclose(r[:, 2], [_d(f_j), _d(f_j), _d(r_j), _d(r_j)], rtol=1e-9) for r in closed[1:])

    s = report.to_dict()["pushes"][0]["surface"]
    assert s["D"] == pytest.approx(_d(c.mass * G / 4), rel=1e-9)  # headline at the mean wheel load
    assert s["front"]["D"] == pytest.approx(_d(front), rel=1e-9) and s["rear"]["fz_N"] == pytest.approx(rear)
    # an mf61 fit's intervals hold at its FNOMIN only: null here, the file's given alongside
    assert "ci95" in s and s["ci95"] is None and s["ci95_at_fnomin"] == CI95
    assert report.uncertainty_budget["kappa_peak_1sigma"]["mass"] > 0  # the tyre's load sensitivity
    assert not any("extrapolated" in w for w in report.warnings)
    # the human summary copes with a null ci95 and names the load basis
    from tcal.cli.cmd_replay import _human

    text = _human(report.to_dict())
    assert "at the mean wheel load" in text and "front κ*" in text


def test_surface_ci95_is_the_fit_jsons_or_null_for_a_tir(tmp_path):
    from tcal.replay.pipeline import surface_from_tire

    const = tmp_path / "c.json"
    const.write_text(json.dumps({"B": 10.0, "C": 1.6, "D": 0.8, "E": 0.3, "ci95": CI95}))
    d = surface_from_tire(str(const)).to_dict()
    assert d["ci95"] == CI95
    p = LongitudinalMF(fnomin=9000.0, pcx1=1.6, pdx1=0.9, pkx1=20.0, phx1=0.004, pvx1=0.01)
    tir = tmp_path / "t.tir"
    tir.write_text(format_tir(p))
    s = surface_from_tire(str(tir))
    d = s.to_dict()
    assert "ci95" in d and d["ci95"] is None
    assert any("SHx/SVx shifts are dropped" in n for n in s.notes)  # finding 25: replay says so, as validate
