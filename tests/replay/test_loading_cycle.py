"""`tcal replay` on a loading cycle (issue 12): every push found and replayed, `--push N`, markers in rerun.

The truth is the simulator's (synth's loading cycle, three surfaces): per push Σ μ* F_z over the last second
divided by the simulated baseline − 1, and the surface's κ*.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tcal.toolkit.params import MachineParams
from tcal.toolkit.synth.runs import loading_cycle_signals

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
LOG = SAMPLES / "loading_cycle.blf"


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "tcal.cli.main", *map(str, args)], capture_output=True, text=True,
                          timeout=900)


@pytest.fixture(scope="module")
def truth():
    _, t, _, _ = loading_cycle_signals(MachineParams(), seed=0)
    return t["pushes"]


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    rrd = tmp_path_factory.mktemp("cycle") / "cycle.rrd"
    p = run_cli("replay", LOG, "--rerun", rrd, "--json")
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout), rrd


def test_three_pushes_each_gain_and_kappa_within_their_intervals(full, truth):
    d, _ = full
    assert len(d["pushes"]) == len(truth) == 3
    for p, tr in zip(d["pushes"], truth, strict=True):
        assert p["t_start_s"] == pytest.approx(tr["t_contact_s"], abs=0.15)
        assert abs(p["traction_gain"] - tr["traction_gain_true"]) <= 0.08, p["index"]
        lo, hi = p["traction_gain_ci95"]
        assert lo <= tr["traction_gain_true"] <= hi, p["index"]
        k_lo, k_hi = p["surface"]["ci95"]["kappa_peak"]
        assert k_lo <= tr["kappa_peak_true"] <= k_hi, p["index"]
        assert p["surface"]["mu_peak"] == pytest.approx(tr["mu_peak_true"], rel=0.05)


def test_summary_and_headline_push(full):
    d, _ = full
    gains = [p["traction_gain"] for p in d["pushes"]]
    assert d["summary"]["n_pushes"] == 3
    assert d["summary"]["median_gain"] == pytest.approx(float(np.median(gains)))
    assert d["summary"]["gain_range"] == pytest.approx([min(gains), max(gains)])
    head = max(d["pushes"], key=lambda p: p["baseline_force_N"])
    assert d["summary"]["headline_push"] == head["index"] == d["push"]["index"]
    assert d["traction_gain"] == head["traction_gain"] and d["baseline_force_N"] == head["baseline_force_N"]
    assert set(d["uncertainty_budget"]["traction_gain_1sigma"]) >= {"surface_fit", "baseline_force", "mass",
                                                                   "dynamic_radius", "relaxation_length"}


def test_recording_marks_every_push(full):
    from tcal.replay.recording import PUSH_ACTIVE, PUSH_EVENTS, _reader, read_scalars

    d, rrd = full
    t, idx = read_scalars(rrd, PUSH_ACTIVE)
    for p in d["pushes"]:
        inside = (t > p["t_start_s"] + 0.05) & (t < p["t_end_s"] - 0.05)
        assert inside.any() and np.all(idx[inside, 0] == p["index"])
    assert np.all(idx[t < d["pushes"][0]["t_contact_s"] - 0.05, 0] == 0)
    texts, times = [], []
    reader = _reader(rrd)
    for c in reader.store().stream():
        if c.entity_path == f"/{PUSH_EVENTS}":
            b = c.to_record_batch()
            texts += [v[0] for v in b.column("TextLog:text").to_pylist()]
            times += list(b.column("time").cast("int64").to_numpy() * 1e-9)
    for p in d["pushes"]:
        marks = {txt.split(": ", 1)[1].split(" (")[0]: tm for txt, tm in zip(texts, times, strict=True)
                 if txt.startswith(f"push {p['index']}:")}
        assert marks["pile contact"] == pytest.approx(p["t_contact_s"], abs=1e-6)
        assert marks["push start"] == pytest.approx(p["t_start_s"], abs=1e-6)
        assert marks["push end"] == pytest.approx(p["t_end_s"], abs=1e-6)
        assert marks["baseline window start"] == pytest.approx(p["t_end_s"] - d["force_window_s"], abs=1e-6)
        assert marks["pile contact"] <= marks["push start"]


def test_push_option_replays_one(full):
    d, _ = full
    p = run_cli("replay", LOG, "--push", 2, "--no-rerun", "--json")
    assert p.returncode == 0, p.stderr
    one = json.loads(p.stdout)
    assert [q["index"] for q in one["pushes"]] == [2]
    assert one["traction_gain"] == pytest.approx(d["pushes"][1]["traction_gain"], abs=1e-9)
    bad = run_cli("replay", LOG, "--push", 4, "--no-rerun")
    assert bad.returncode == 2 and "--push 4: the log has 3 push(es)" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


def test_second_push_lifts_the_throttle(truth):
    """Read independently of tcal (python-can + cantools): the pedal falls 100 → 80 % over the last 3 s of push 2
    and stays at 100 % in pushes 1 and 3 (issue 12: 'a throttle lift in one')."""
    import can
    import cantools

    db = cantools.database.load_file(SAMPLES / "reference_machine.dbc")
    eec2 = db.get_message_by_name("EEC2")
    pgn = eec2.frame_id & 0x3FFFF00
    t, pedal = [], []
    with can.BLFReader(str(LOG)) as reader:
        for msg in reader:
            if msg.is_extended_id and (msg.arbitration_id & 0x3FFFF00) == pgn:
                t.append(msg.timestamp)
                pedal.append(eec2.decode(msg.data)["AcceleratorPedalPosition1"])
    t, pedal = np.asarray(t) - t[0], np.asarray(pedal)
    assert [p["throttle_end"] for p in truth] == [None, 0.8, None]
    for p in truth:
        inside = (t > p["t_contact_s"]) & (t < p["t_end_s"] - 3.2)
        assert np.all(pedal[inside] > 99.0)  # full pedal into the pile
        last = (t > p["t_end_s"] - 0.15) & (t <= p["t_end_s"])
        assert last.any()
        expect = 100.0 * (p["throttle_end"] or 1.0)
        assert np.median(pedal[last]) == pytest.approx(expect, abs=1.5), p["index"]
