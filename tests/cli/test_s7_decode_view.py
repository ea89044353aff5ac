"""Session-7 audit, CLI side: `decode`/`info` notes on stderr naming --tz, `decode --start/--stop` below 0
refused, and `view` of a cut .rrd printing only its one-line error (no rerun warning)."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import run_cli

ROOT = Path(__file__).resolve().parents[2]
PUSH = ROOT / "sample_logs" / "push_high_mu.blf"
TZ_NOTE = "note: ASC date header read as UTC (set the logger clock's IANA zone with --tz)"


@pytest.fixture(scope="module")
def asc(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first 300 frames of the sample push as an ASC with a `date` header (python-can's ASCWriter)."""
    import can

    path = tmp_path_factory.mktemp("asc") / "push.asc"
    with can.ASCWriter(str(path)) as w:
        for m in itertools.islice(can.BLFReader(str(PUSH)), 300):
            w.on_message_received(m)
    return path


def test_decode_and_info_notes_go_to_stderr_and_name_the_tz_option(tmp_path, asc, capsys):
    out_file = tmp_path / "o.csv"
    code, out, err = run_cli(["decode", str(asc), "-o", str(out_file)], capsys)
    assert code == 0 and out_file.is_file()
    assert "note:" not in out and out.startswith("300 rows")
    assert TZ_NOTE in err.splitlines() and "tz=" not in err
    code, out, err = run_cli(["info", str(asc)], capsys)
    assert code == 0 and "note:" not in out and TZ_NOTE in err.splitlines()


@pytest.mark.parametrize(("args", "match"), [
    (["--start", "-5"], "--start must be >= 0 s"),
    (["--stop", "-1"], "--stop must be >= 0 s"),
    (["--start", "-5", "--stop", "-2"], "--start must be >= 0 s"),
    (["--start", "3", "--stop", "3"], "--start (3 s) must be before --stop (3 s)"),
])
def test_decode_refuses_a_negative_or_empty_window(tmp_path, args, match, capsys):
    out_file = tmp_path / "o.csv"
    code, out, err = run_cli(["decode", str(PUSH), *args, "-o", str(out_file)], capsys)
    assert code == 2 and not out and len(err.strip().splitlines()) == 1 and match in err, err
    assert not out_file.exists()


def test_view_of_a_cut_rrd_prints_one_line_and_no_rerun_warning(tmp_path):
    import numpy as np
    import rerun as rr

    whole = tmp_path / "whole.rrd"
    rec = rr.RecordingStream("tcal_test")
    rec.save(str(whole))
    for i in range(200):
        rec.set_time("time", duration=0.01 * i)
        rec.log("x", rr.Scalars(np.sin(0.1 * i)))
    rec.flush()
    del rec
    data = whole.read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: len(data) // 2])  # the footer (manifest) is gone: rerun warns before it fails
    # a subprocess: in-process, pytest would capture the warning that the command must keep off stderr
    p = subprocess.run([sys.executable, "-m", "tcal.cli.main", "view", str(cut), "--dry-run"], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 2 and not p.stdout, (p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"tcal: error: {cut}: cannot read the .rrd file"), p.stderr
    ok = subprocess.run([sys.executable, "-m", "tcal.cli.main", "view", str(whole), "--dry-run"], capture_output=True,
                        text=True, timeout=300)
    assert ok.returncode == 0 and "would open" in ok.stdout, ok.stderr
