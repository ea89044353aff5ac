"""`tcal decode --speed-estimate` (audit 12, findings 1, 2, 10): a window shorter than the pile's 0.5 s slope window,
a log without a usable drive torque (missing, or kN·m read as N·m), and the built-in machine used for a log.

Truths: the simulation's own speed series (the synthetic push stalls against the pile with its wheels spinning).
"""

import numpy as np
import pytest

from tcal.estimators.ground_speed import (
    decode_with_speed_estimate,
    estimate_from_signals,
    pile_speed_measurement,
)


@pytest.fixture(scope="module")
def push(tmp_path_factory):
    """The reference machine's high-μ push (`tcal synth push-high-mu`), decoded without its radar."""
    from tcal.toolkit.io.decode import decode_log
    from tcal.toolkit.io.reference import decode_files
    from tcal.toolkit.params import MachineParams
    from tcal.toolkit.synth import synth_log

    log = tmp_path_factory.mktemp("s9g") / "push.blf"  # no reference_machine.toml next to it
    res = synth_log("push-high-mu", log, seed=1)
    dbc, mapping = decode_files(log, None, None)
    sig = decode_log(log, dbc, mapping).signals.drop(columns=["vehicle_speed"])
    return MachineParams(), sig, res.truth, log


def _cover(est, truth) -> float:
    t_true, v_true = truth["vehicle_speed_series_m_s"]
    v = np.interp(est.time, t_true, v_true)
    return float(np.mean(np.abs(est.speed - v) <= 2.0 * est.speed_std))


def test_pile_measurement_on_a_grid_shorter_than_its_window():
    """eq. 5 differentiated on 21 samples (0.2 s < the 0.5 s window): F_p = k_p v t at a = 0 gives v back."""
    t = np.arange(21) * 0.01
    k_p, v = 2.0e6, 0.01
    z, r = pile_speed_measurement(t, k_p * v * t, np.full(21, 10.0), np.zeros(21), k_p, 1e4,
                                  np.ones(21, bool), per_window=True)
    assert z.shape == r.shape == (21,)
    inner = np.isfinite(z)
    assert inner.any() and np.allclose(z[inner], v, rtol=1e-9)
    z5, _ = pile_speed_measurement(t[:8], np.zeros(8), np.ones(8), np.zeros(8), k_p, 1e4, np.ones(8, bool))
    assert z5.shape == (8,) and np.isnan(z5).all()


def test_short_window_decodes_and_covers_the_truth(push, tmp_path):
    """`--start 5 --stop 5.2 --rate 100` (the stalled push): a table of 21 rows whose 2σ covers the truth."""
    import pandas as pd

    machine, _, truth, log = push
    out = tmp_path / "w.parquet"
    stats = decode_with_speed_estimate(log, out, machine=machine, start=5.0, stop=5.2, rate=100.0)
    d = pd.read_parquet(out)
    assert stats["rows"] == len(d) == 21
    t_true, v_true = truth["vehicle_speed_series_m_s"]
    v = np.interp(d["time"], t_true, v_true)  # time: s from the first frame, as the synthetic truth
    std = d["vehicle_speed_est_std"].to_numpy()
    assert np.all(std > 0) and np.all(np.abs(d["vehicle_speed_est"].to_numpy() - v) <= 2.0 * std)


@pytest.mark.parametrize("case", ["missing", "kNm"])
def test_without_a_usable_drive_torque_warns_and_its_sigma_covers(push, case):
    """No drive_torque, or one 1000x too small (a DBC scale giving kN·m as N·m): the drive balance cannot see the
    pile, so the wheels spinning on the stalled chassis must not be taken as the ground speed with a wheel's 1σ;
    the estimate says why, and 2σ covers the truth ≥ 95 % of the samples (it covered 2 % before)."""
    machine, sig, truth, _ = push
    bad = sig.drop(columns=["drive_torque"]) if case == "missing" else sig.assign(
        drive_torque=1e-3 * sig["drive_torque"])
    est = estimate_from_signals(bad, machine)
    assert len(est.warnings) == 1 and "drive_torque" in est.warnings[0]
    assert ("missing" if case == "missing" else "stall_torque") in est.warnings[0]
    assert _cover(est, truth) >= 0.95
    # the usable torque: no warning, and the estimate stays tight (the pile measurement from the drive balance)
    full = estimate_from_signals(sig, machine)
    assert full.warnings == [] and _cover(full, truth) >= 0.95 and np.median(full.speed_std) < 0.02


def test_builtin_machine_is_named_and_another_machines_torque_warned(push, tmp_path):
    """machine=None and no reference_machine.toml beside the log: a note names the built-in 3.6 t machine. A machine
    whose stall torque is a third of the log's 99th-percentile drive torque (> 1.5 x): a warning naming both."""
    from dataclasses import replace

    machine, sig, _, log = push
    stats = decode_with_speed_estimate(log, tmp_path / "a.parquet")
    assert stats["notes"][0].startswith("machine: the built-in 3.6 t reference machine")
    assert not any("stall torque" in w for w in stats["warnings"])  # the reference's own log
    peak = float(np.percentile(np.abs(sig["drive_torque"].dropna()), 99))
    small = replace(machine, drive=replace(machine.drive, stall_torque=peak / 3.0))
    stats = decode_with_speed_estimate(log, tmp_path / "b.parquet", machine=small)
    assert not any(n.startswith("machine:") for n in stats["notes"])
    w = [x for x in stats["warnings"] if "stall torque" in x]
    assert len(w) == 1 and f"{peak:.4g} N·m" in w[0] and "3.0 ×" in w[0]


def test_cli_prints_the_drive_torque_warning(push, tmp_path):
    """The --speed-estimate path prints `warning: drive_torque …` and carries it in the JSON `warnings`."""
    import json

    from click.testing import CliRunner

    from tcal.cli.main import cli
    from tcal.toolkit.io.reference import reference_map

    _, _, _, log = push
    m = tmp_path / "nodrive.toml"
    m.write_text("".join(x for x in reference_map().read_text().splitlines(keepends=True)
                         if not x.startswith("drive_torque")))
    r = CliRunner().invoke(cli, ["decode", str(log), "--map", str(m), "-o", str(tmp_path / "o.parquet"),
                                 "--rate", "100", "--speed-estimate", "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert any(w.startswith("drive_torque is missing") for w in out["warnings"])
    assert "warning: drive_torque is missing" in r.stderr
