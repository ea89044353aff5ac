"""What a folder search takes (session 10, findings 3-5): regular files only (a FIFO named *.blf blocked the batch
for ever), folder links followed once each (a linked folder was silently skipped), and a .txt/.log that is plain
text without a candump line left out and listed (a notes.txt failed every run). Candump logs written by python-can
(an independent writer) are always kept."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import can
from helpers import run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcal.replay.batch import collect_logs

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def test_fifo_and_dangling_link_are_left_out(tmp_path):
    shutil.copy(SAMPLES / "push_high_mu.blf", tmp_path / "a.blf")
    os.mkfifo(tmp_path / "pipe.blf")
    (tmp_path / "gone.blf").symlink_to(tmp_path / "nowhere.blf")
    ignored: list[dict[str, str]] = []
    logs = collect_logs([tmp_path], ignored=ignored)  # returns: nothing opened the FIFO
    assert [r.name for r in logs] == ["a.blf"]
    assert {Path(i["path"]).name: i["reason"] for i in ignored} == {"pipe.blf": "not a regular file",
                                                                     "gone.blf": "broken link"}


def test_linked_folders_are_followed_once(tmp_path):
    real = tmp_path / "data" / "unit1"
    real.mkdir(parents=True)
    shutil.copy(SAMPLES / "push_high_mu.blf", real / "r.blf")
    elsewhere = tmp_path / "other_disk"
    elsewhere.mkdir()
    shutil.copy(SAMPLES / "push_low_mu.blf", elsewhere / "x.blf")
    root = tmp_path / "data"
    (root / "a_link").symlink_to(real, target_is_directory=True)  # the same folder again: one log, its real name
    (root / "ext").symlink_to(elsewhere, target_is_directory=True)  # only reachable through the link
    (real / "up").symlink_to(root, target_is_directory=True)  # a loop
    logs = collect_logs([root])
    assert sorted(r.name for r in logs) == ["ext/x.blf", "unit1/r.blf"]
    assert {Path(r.path) for r in logs} == {(real / "r.blf").resolve(), (elsewhere / "x.blf").resolve()}


def test_plain_text_is_left_out_but_logs_empty_files_and_named_files_stay(tmp_path):
    shutil.copy(SAMPLES / "push_high_mu.blf", tmp_path / "a.blf")
    (tmp_path / "notes.txt").write_text("unit 3: left front sensor replaced\n")
    (tmp_path / "logger.log").write_text("2026-01-01 12:00:00 INFO logger started\n")
    (tmp_path / "empty.log").write_text("")  # a logger that wrote nothing: a log that fails, not a note
    with can.CanutilsLogWriter(str(tmp_path / "bus.log"), channel="can0") as w:
        w.on_message_received(can.Message(timestamp=1.0, arbitration_id=0x123, data=b"\x01\x02"))
    ignored: list[dict[str, str]] = []
    names = sorted(r.name for r in collect_logs([tmp_path], ignored=ignored))
    assert names == ["a.blf", "bus.log", "empty.log"]
    assert sorted(Path(i["path"]).name for i in ignored) == ["logger.log", "notes.txt"]
    assert [r.name for r in collect_logs([tmp_path / "notes.txt"])] == ["notes.txt"]  # named: taken as given


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frames=st.lists(st.tuples(st.integers(0, 0x1FFFFFFF), st.booleans(), st.binary(max_size=8),
                                 st.floats(0, 1e6, allow_nan=False)), min_size=1, max_size=5),
       suffix=st.sampled_from([".log", ".txt", ".LOG"]))
def test_python_can_candump_logs_are_kept(tmp_path, frames, suffix):
    import tempfile

    folder = Path(tempfile.mkdtemp(dir=tmp_path))
    path = folder / f"bus{suffix}"
    with can.CanutilsLogWriter(str(path), channel="vcan0") as w:
        for ident, ext, data, t in frames:
            w.on_message_received(can.Message(timestamp=t, arbitration_id=ident if ext else ident & 0x7FF,
                                              is_extended_id=ext, data=data))
    ignored: list[dict[str, str]] = []
    assert [r.name for r in collect_logs([folder], ignored=ignored)] == [path.name] and ignored == []


def test_a_notes_file_does_not_fail_the_batch(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("TCAL_NO_CONFIG", "1")
    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(SAMPLES / "push_high_mu.blf", src / "a.blf")
    (src / "notes.txt").write_text("pushes on gravel\n")
    code, out, err = run_cli(["batch", "decode", str(src), "-o", str(tmp_path / "out"), "--workers", "1", "--json"],
                             capsys)
    assert code == 0, err
    assert "left out" in err and "notes.txt" in err
    import json

    d = json.loads(out)
    assert d["logs"] == d["ok"] == 1 and [Path(i["path"]).name for i in d["ignored"]] == ["notes.txt"]
