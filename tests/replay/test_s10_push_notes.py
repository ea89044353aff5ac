"""Every push's notes and warnings reach the user (session 10, audit 13 findings 2, 5, 11): `pushes[i].notes` in the
JSON, and on stderr each push's own lines with "push N:" in front (before, only the headline push's were printed and
the others showed as "[2 warning(s)]"). The cut-off note fires only on a push whose force still changes at the log's
end, not on every 10 s shipped push recording; an alignment note names its push."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import can
import numpy as np
from helpers import run_cli

from tcal.replay.pipeline import replay_log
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

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def _crop(src: Path, dst: Path, t1: float) -> None:
    msgs = list(can.BLFReader(str(src)))
    w = can.BLFWriter(str(dst))
    for m in msgs:
        if m.timestamp - msgs[0].timestamp < t1:
            w.on_message_received(m)
    w.stop()


def test_a_push_cut_while_building_has_its_note_and_warnings_under_its_number(tmp_path, capsys):
    """The shipped loading cycle cut at 18 s: push 2 (14.95 s on, a ≈ 5 s push in the cycle's script) is 3 s old
    and still building when the log ends."""
    for f in SAMPLES.glob("reference_*"):
        shutil.copy(f, tmp_path)
    log = tmp_path / "cycle_to18.blf"
    _crop(SAMPLES / "loading_cycle.blf", log, 18.0)
    out = tmp_path / "r.json"
    code, _, err = run_cli(["replay", str(log), "--no-rerun", "-o", str(out)], capsys)
    assert code == 0, err
    d = json.loads(out.read_text())
    assert [p["index"] for p in d["pushes"]] == [1, 2] and d["summary"]["headline_push"] == 1
    p1, p2 = d["pushes"]
    assert p2["t_end_s"] > 17.9 and p2["duration_s"] < 3.5
    assert any(n.startswith("push 2 is still under way when the log ends (17.99 s)") and " rises " in n
               for n in p2["notes"]), p2["notes"]
    assert not any("under way" in n for n in p1["notes"] + d["notes"])
    assert p1["notes"] == d["notes"]  # the headline push's are the top-level ones
    lines = err.splitlines()
    assert "push 2: warning: push lasts 3.0 s: extremum seeking needs ≈ 3–5 s to converge" in lines, err
    for w in p2["warnings"]:
        assert f"push 2: warning: {w}" in lines
    assert any(x.startswith("note: push 2 is still under way") for x in lines)  # not "push 2: note: push 2 …"


def test_a_shipped_push_at_steady_state_gets_no_cut_off_note():
    """push_high_mu ends at 10.00 s with its push at steady state (the synthetic push holds its force): no note."""
    r = replay_log(SAMPLES / "push_high_mu.blf")
    assert r.push.t_end >= 9.98  # the push does run to the end of the log
    assert not any("end of the log" in n or "when the log ends" in n for n in r.notes), r.notes


def test_an_alignment_of_push_2_is_in_push_2s_notes_and_names_it(tmp_path):
    """The drive torque 100 ms late only around push 2 (10–25 s) of a synthetic cycle."""
    m = MachineParams()
    pushes = [CyclePush(s, options=o) for s, o in zip(LOADING_CYCLE, LOADING_CYCLE_OPTIONS, strict=True)]
    table, _, _, _ = cycle_signals(m, pushes, seed=0)
    table = add_sensor_noise(table, 1, RunScale.of(m))
    t = table["time"].to_numpy(float)
    sel = (t > 10.0) & (t < 25.0)
    for c in ("drive_torque", "engine_speed"):
        x = table[c].to_numpy(float).copy()
        x[sel] = np.interp(t - 0.1, t, x)[sel]
        table[c] = x
    log = tmp_path / "torque_late_p2.blf"
    write_log(table, log, seed=1, start_time=LOG_START_EPOCH)
    d = replay_log(log).to_dict()
    by = {p["index"]: p for p in d["pushes"]}
    hit = [n for n in by[2]["notes"] if n.startswith("drive_torque and engine_speed lag the wheel speeds by")]
    assert len(hit) == 1 and "aligned to the wheel speeds for push 2 " in hit[0], by[2]["notes"]
    assert not any("drive_torque and engine_speed" in n for k in (1, 3) for n in by[k]["notes"])
