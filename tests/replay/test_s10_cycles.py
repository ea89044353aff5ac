"""`tcal replay` on loading cycles nobody shipped (session 10): every push found, none in the carry/dump phases,
pushes replay cannot speak for skipped with a reason instead of failing the log, and each push's gain and κ*
intervals against the synthetic truth (`toolkit.synth.runs.cycle_signals`: the simulator's Σ μ* F_z over the
last second / the simulated baseline − 1, and the surface's κ*)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tcal.replay.coverage import KAPPA_RANGE, draw_case, surface_with_peak
from tcal.replay.pipeline import replay_log
from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.writer import write_log
from tcal.toolkit.params import MachineParams
from tcal.toolkit.synth.runs import (
    LOADING_CYCLE,
    LOADING_CYCLE_OPTIONS,
    LOG_START_EPOCH,
    CyclePush,
    RunScale,
    add_sensor_noise,
    cycle_signals,
)
from tcal.toolkit.tire import HIGH_MU

LOW, K26 = LOADING_CYCLE[1], LOADING_CYCLE[2]


def write_cycle(path: Path, pushes, *, machine=None, seed=0, crop=None, torque_scale=1.0):
    """The cycle through the DBC as `tcal synth` writes it (noise, quantisation, rates); its truth's pushes, with
    times shifted when `crop` (t0, t1) cuts the log."""
    m = machine or MachineParams()
    table, truth, _, _ = cycle_signals(m, pushes, seed=seed)
    table = add_sensor_noise(table, seed + 1, RunScale.of(m))
    table["drive_torque"] = table["drive_torque"] * torque_scale
    if crop is not None:
        table = table[(table.time >= crop[0]) & (table.time <= crop[1])].reset_index(drop=True)
        table["time"] -= crop[0]
        for p in truth["pushes"]:
            for k in ("t_start_s", "t_contact_s", "t_end_s"):
                p[k] -= crop[0]
    write_log(table, path, seed=seed + 1, start_time=LOG_START_EPOCH)
    return truth["pushes"]


def covers(p, tr) -> bool:
    lo, hi = p["traction_gain_ci95"]
    k_lo, k_hi = p["surface"]["ci95"]["kappa_peak"]
    return lo <= tr["traction_gain_true"] <= hi and k_lo <= tr["kappa_peak_true"] <= k_hi


def test_v_cycle_with_dumps_finds_every_push_and_no_false_one(tmp_path):
    """Three pushes of 10, 5 and 8 s with the fill carried, lifted to dump height and dumped while reversing: three
    pushes found, each starting at its pile contact, every interval covering its truth — and no 'leaves the
    calibrated range' warning on the pushes (before: 9–18 % of 'samples' out of range on every push, all of them
    the previous back-off's dump posture in the rows before the push, which the force calibration need not cover)."""
    log = tmp_path / "v.blf"
    truth = write_cycle(log, [CyclePush(HIGH_MU, push_s=10.0, dump=True, backoff_s=9.0),
                              CyclePush(LOW, push_s=5.0, dump=True, backoff_s=9.0), CyclePush(K26, push_s=8.0)])
    d = replay_log(log).to_dict()
    assert len(d["pushes"]) == 3 and d["skipped_pushes"] == []
    for p, tr in zip(d["pushes"], truth, strict=True):
        assert p["t_start_s"] == pytest.approx(tr["t_contact_s"], abs=0.15)
        assert p["t_end_s"] == pytest.approx(tr["t_end_s"], abs=0.15)
        assert covers(p, tr), p["index"]
        assert not any("calibrated range" in w for w in p["warnings"]), p["warnings"]


def test_a_push_too_short_is_skipped_and_the_others_replayed(tmp_path):
    """A 0.9 s bump (a 1.8 s run from the approach) ahead of a 1.6 s push and a 7 s one. Before: the whole log
    failed ('no push phase: the longest push lasts only 0.87 s') though it holds two replayable pushes. Now the
    bump is in `skipped_pushes` with its reason (a warning), the 1.6 s push is replayed with the short-push
    warning and the 7 s one covers its truth; `--push 1` is refused in one line."""
    log = tmp_path / "short.blf"
    truth = write_cycle(log, [CyclePush(HIGH_MU, push_s=1.8), CyclePush(LOW, push_s=2.5),
                              CyclePush(HIGH_MU, push_s=8.0)])
    assert truth[0]["t_end_s"] - truth[0]["t_contact_s"] < 1.0  # the truth's own push is under the 1 s minimum
    d = replay_log(log).to_dict()
    assert [s["index"] for s in d["skipped_pushes"]] == [1] and [p["index"] for p in d["pushes"]] == [2, 3]
    sk = d["skipped_pushes"][0]
    assert sk["t_start_s"] < truth[0]["t_end_s"] and sk["t_end_s"] > truth[0]["t_contact_s"]
    assert "too short" in sk["reason"] and any(w.startswith("skipped: push 1") for w in d["warnings"])
    assert d["summary"]["n_pushes"] == 2 and d["summary"]["n_skipped"] == 1
    short, long = d["pushes"]
    assert any("extremum seeking needs" in w for w in short["warnings"])
    assert covers(long, truth[2])
    with pytest.raises(TcalError, match="push 1 .*too short"):
        replay_log(log, push_index=1)
    # the HTML report names each page by its push's number in the log (before: pages 1 and 2 "of 2" for the JSON's
    # pushes 2 and 3) and lists the skipped push with its reason
    r = replay_log(log, push_index=3)
    r.plot(tmp_path / "one.html")
    assert "push 3 of 3" in (tmp_path / "one.html").read_text()
    full = replay_log(log)
    full.plot(tmp_path / "all.html")
    text = (tmp_path / "all.html").read_text()
    assert "push 2 of 3" in text and "push 3 of 3" in text and "skipped pushes" in text and "too short" in text


def test_a_log_starting_mid_push_skips_that_push(tmp_path):
    """The shipped cycle cut 1.5 s into its first push: that push has no pile contact and no approach to replay
    from. Before: it was replayed anyway, κ* 0.018 (interval −0.009 … 0.043) for a true 0.50 — a silent wrong
    number. Now it is skipped saying so; pushes 2 and 3 cover their truths. The CLI lists it and exits 0."""
    log = tmp_path / "mid.blf"
    pushes = [CyclePush(s, options=o) for s, o in zip(LOADING_CYCLE, LOADING_CYCLE_OPTIONS, strict=True)]
    truth = write_cycle(log, pushes, crop=(1.5, 1e9))
    assert truth[0]["t_contact_s"] < 0  # the contact lies before the log
    p = subprocess.run([sys.executable, "-m", "tcal.cli.main", "replay", str(log), "--no-rerun", "--json"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert [s["index"] for s in d["skipped_pushes"]] == [1]
    assert "already under way when the log starts" in d["skipped_pushes"][0]["reason"]
    assert "warning: skipped: push 1" in p.stderr
    assert [q["index"] for q in d["pushes"]] == [2, 3]
    for q, tr in zip(d["pushes"], truth[1:], strict=True):
        assert covers(q, tr), q["index"]


def cycle_case(seed: int):
    """A seeded cycle for the coverage study (docs/replay.md): the true machine and first surface of
    `coverage.draw_case(seed)` (the reference file's six [uncertainty] parameters off by δ ~ N(0, σ), ±2σ), two
    more surfaces (κ* 0.15–0.6, C 1.4–1.8, μ* 0.35–0.8), each push 5–12 s, half of the back-offs dumping."""
    case = draw_case(seed)
    rng = np.random.default_rng(30_000 + seed)
    surfs = [case.surface] + [surface_with_peak(float(rng.uniform(*KAPPA_RANGE)), float(rng.uniform(1.4, 1.8)),
                                                float(rng.uniform(0.35, 0.8))) for _ in range(2)]
    return case, [CyclePush(s, push_s=float(rng.uniform(5.0, 12.0)), dump=bool(rng.random() < 0.5), backoff_s=9.0)
                  for s in surfs]


@pytest.mark.parametrize("seed", [0, 3])
def test_cycle_coverage_seeded_subset(tmp_path, seed):
    """Two cycles of the study (seeds 0, 3: six pushes of 5–12 s on six surfaces, the true machine off the
    nominal file, drive torque read with the true machine's scale error): every push found at its contact, each
    gain and κ* interval covers the truth."""
    case, pushes = cycle_case(seed)
    log = tmp_path / f"cycle_{seed}.blf"
    truth = write_cycle(log, pushes, machine=case.machine_true, seed=seed,
                        torque_scale=1.0 / (1.0 + case.deltas["drive_torque_scale"]))
    d = replay_log(log, machine=MachineParams()).to_dict()
    assert len(d["pushes"]) == len(truth) == 3
    for p, tr in zip(d["pushes"], truth, strict=True):
        assert p["t_start_s"] == pytest.approx(tr["t_contact_s"], abs=0.15)
        assert covers(p, tr), (p["index"], p["traction_gain"], tr["traction_gain_true"])
