"""Hostile and mislabelled logs through `tcal decode`: one line on stderr, exit 2, the input byte-for-byte
unchanged and nothing written; or, with --keep-going/--allow-empty, what was read plus a note."""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pytest
from helpers import run_cli

ROOT = Path(__file__).resolve().parents[2]
PUSH = ROOT / "sample_logs" / "push_high_mu.blf"
CAN = ROOT / ".." / "shared" / "realdata" / "can"
needs_real = pytest.mark.skipif(not CAN.is_dir(), reason="shared/realdata is absent")


def refused(argv: list[str], capsys, inputs: list[Path], out_dir: Path, *, match: str) -> str:
    """Run; assert exit 2, one stderr line containing `match`, nothing on stdout, inputs unchanged and no new
    file in out_dir. Returns the message."""
    before = {p: p.read_bytes() for p in inputs}
    listing = sorted(out_dir.iterdir())
    code, out, err = run_cli(argv, capsys)
    assert code == 2, (code, out, err)
    assert len(err.strip().splitlines()) == 1 and match in err, err
    assert "Traceback" not in err and not out
    assert all(p.read_bytes() == b for p, b in before.items())
    assert sorted(out_dir.iterdir()) == listing
    return err


def test_empty_asc_is_refused_unless_allow_empty(tmp_path, capsys):
    log = tmp_path / "empty.asc"
    log.write_bytes(b"")
    out = tmp_path / "o.csv"
    refused(["decode", str(log), "-o", str(out)], capsys, [log], tmp_path, match="empty file (0 bytes)")
    code, stdout, _ = run_cli(["decode", str(log), "-o", str(out), "--allow-empty", "--json"], capsys)
    assert code == 0 and json.loads(stdout)["rows"] == 0 and "the log has no data frames" in json.loads(stdout)["notes"]


def test_random_bytes_named_asc_say_what_they_look_like(tmp_path, capsys):
    log = tmp_path / "rand.asc"
    log.write_bytes(random.Random(1).randbytes(200))
    refused(["decode", str(log), "-o", str(tmp_path / "o.csv")], capsys, [log], tmp_path,
            match="content looks like binary data, not a Vector ASC log")


def test_a_blf_named_asc_or_read_with_format_asc_is_named_a_blf(tmp_path, capsys):
    log = tmp_path / "push.asc"
    log.write_bytes(PUSH.read_bytes())
    refused(["decode", str(log), "-o", str(tmp_path / "o.csv")], capsys, [log], tmp_path,
            match="content looks like a Vector BLF log, not a Vector ASC log")
    blf = tmp_path / "push.blf"
    blf.write_bytes(PUSH.read_bytes())
    refused(["decode", str(blf), "--format", "asc", "-o", str(tmp_path / "o.csv")], capsys, [blf], tmp_path,
            match="--format blf reads it")


def test_text_of_no_log_format_with_no_frames_is_refused(tmp_path, capsys):
    log = tmp_path / "notes.asc"
    log.write_text("shopping list\neggs\nmilk\n")
    refused(["decode", str(log), "-o", str(tmp_path / "o.csv")], capsys, [log], tmp_path, match="no CAN frames")


@needs_real
def test_trc_with_a_garbage_line_names_the_line(tmp_path, capsys):
    lines = (CAN / "python-can" / "test_CanMessage_V2_1.trc").read_text().splitlines()
    at = next(i for i, s in enumerate(lines) if s.strip() and not s.startswith(";"))
    lines.insert(at + 1, "garbage here 123 !!!")
    log = tmp_path / "g.trc"
    log.write_text("\n".join(lines) + "\n")
    refused(["decode", str(log), "-o", str(tmp_path / "o.csv")], capsys, [log], tmp_path,
            match=f"line {at + 2}: not a TRC message line")


@needs_real
def test_mf4_cut_at_half_names_the_byte_and_keep_going_keeps_the_prefix(tmp_path, capsys):
    raw = (CAN / "css-electronics" / "FCBF0606_00003482_00000001-60B621D9.MF4").read_bytes()
    log = tmp_path / "cut.mf4"
    log.write_bytes(raw[: len(raw) // 2])
    refused(["decode", str(log), "-o", str(tmp_path / "o.csv")], capsys, [log], tmp_path, match="is cut")
    code, out, _ = run_cli(["decode", str(log), "-o", str(tmp_path / "o.csv"), "--keep-going", "--json"], capsys)
    d = json.loads(out)
    assert code == 0 and 0 < d["frames"] < 1815 and any("is cut" in n for n in d["notes"])


@needs_real
@pytest.mark.parametrize("seed", range(6))
def test_mf4_with_400_corrupted_bytes_is_refused_in_one_line(tmp_path, capsys, seed):
    b = bytearray((CAN / "css-electronics" / "FCBF0606_00003482_00000001-60B621D9.MF4").read_bytes())
    rng = random.Random(seed)
    for i in rng.sample(range(len(b)), 400):
        b[i] = rng.randrange(256)
    log = tmp_path / "bad.mf4"
    log.write_bytes(bytes(b))
    refused(["decode", str(log), "-o", str(tmp_path / "o.csv")], capsys, [log], tmp_path, match=str(log))


def test_empty_python_can_csv_is_refused(tmp_path, capsys):
    log = tmp_path / "e.csv"
    log.write_text("timestamp,arbitration_id,extended,remote,error,dlc,data\n")
    refused(["decode", str(log), "-o", str(tmp_path / "o.parquet")], capsys, [log], tmp_path, match="no CAN frames")


@pytest.mark.parametrize("args,match", [
    (["--start", "8", "--stop", "2"], "--start (8 s) must be before --stop (2 s)"),
    (["--start", "800"], "holds no frame"),
    (["--rate", "1e9"], "lower --rate"),
    (["--rate", "nan"], "--rate must be a finite number"),
    (["--rate", "-5"], "--rate must be > 0"),
])
def test_decode_window_and_rate_are_checked(tmp_path, capsys, args, match):
    log = tmp_path / "push.blf"
    log.write_bytes(PUSH.read_bytes())
    refused(["decode", str(log), *args, "-o", str(tmp_path / "o.csv")], capsys, [log], tmp_path, match=match)


def _css_style_asc(path: Path, payloads: list[tuple[int, bytes]]) -> None:
    """ASC as CSS Electronics' exporter writes CAN FD: classic `Rx d <code>` lines with the full payload."""
    lines = ["date Thu Jan 1 00:00:00.000 2026", "base hex  timestamps absolute", "no internal events logged",
             "Begin Triggerblock Thu Jan 1 00:00:00.000 2026"]
    for i, (code, data) in enumerate(payloads):
        lines.append(f"   {0.01 * (i + 1):.6f} 1  18FEF100x       Rx   d {code:X} "
                     + " ".join(f"{b:02X}" for b in data))
    lines.append("End TriggerBlock")
    path.write_text("\n".join(lines) + "\n")


def test_asc_classic_lines_with_dlc_9_to_15_keep_the_full_can_fd_payload(tmp_path):
    from tcal.toolkit.io.readers import read_log

    rng = np.random.default_rng(3)
    lengths = {9: 12, 10: 16, 11: 20, 12: 24, 13: 32, 14: 48, 15: 64}  # ISO 11898-1 CAN FD DLC table
    payloads = [(code, bytes(rng.integers(0, 256, n, dtype=np.uint8))) for code, n in lengths.items()]
    payloads.append((8, bytes(range(8))))
    log = tmp_path / "fd.asc"
    _css_style_asc(log, payloads)
    fr = read_log(log)
    assert fr.dlc.tolist() == [*lengths.values(), 8]
    for i, (_, data) in enumerate(payloads):
        assert bytes(fr.data[i, : len(data)]) == data and not fr.data[i, len(data):].any()
    assert fr.is_fd.tolist() == [True] * 7 + [False]
    assert any(n.startswith("7 classic ASC frame line(s) with a DLC above 8 carry a CAN FD payload") for n in fr.notes)
    # classic CAN: DLC 9–15 with 8 data bytes means 8 bytes
    _css_style_asc(log, [(15, bytes(range(8)))])
    fr = read_log(log)
    assert fr.dlc.tolist() == [8] and not fr.is_fd.any() and any("read as 8 bytes" in n for n in fr.notes)


def _jumped_blf(src: Path, dst: Path, back_s: float) -> int:
    """Rewrite `src` with python-can, the second half of the frames `back_s` earlier; returns the first such frame."""
    import can

    msgs = list(can.BLFReader(str(src)))
    half = len(msgs) // 2
    with can.BLFWriter(str(dst)) as w:
        for i, m in enumerate(msgs):
            if i >= half:
                m.timestamp -= back_s
            w.on_message_received(m)
    return half


def test_blf_clock_jumping_back_is_refused_or_cut_not_silently_overwritten(tmp_path, capsys):
    log = tmp_path / "jump.blf"
    half = _jumped_blf(PUSH, log, 5.0)
    refused(["decode", str(log), "-o", str(tmp_path / "o.csv")], capsys, [log], tmp_path,
            match=f"frame {half + 1}: the clock jumps back 4.99")  # 5 s less one 6 ms frame gap
    code, out, _ = run_cli(["decode", str(log), "-o", str(tmp_path / "o.csv"), "--keep-going", "--json"], capsys)
    d = json.loads(out)
    assert code == 0 and d["frames"] == half and any("clock jumps back" in n for n in d["notes"])
    import pandas as pd

    table = pd.read_csv(tmp_path / "o.csv")
    assert table["time"].is_monotonic_increasing and table["time"].max() < 5.0 + 1e-6


def test_an_altered_plan_cache_is_rebuilt_not_used(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("TCAL_CACHE_DIR", str(tmp_path / "cache"))
    log = tmp_path / "push.blf"
    log.write_bytes(PUSH.read_bytes())
    code, out, _ = run_cli(["decode", str(log), "-o", str(tmp_path / "a.csv"), "--json"], capsys)
    assert code == 0
    first = json.loads(out)
    (cache,) = (tmp_path / "cache").rglob("*.json")
    doc = json.loads(cache.read_text())
    doc["plan"]["messages"] = doc["plan"]["messages"][:1]  # valid JSON, most of the plan gone
    cache.write_text(json.dumps(doc))
    code, out, _ = run_cli(["decode", str(log), "-o", str(tmp_path / "b.csv"), "--json"], capsys)
    again = json.loads(out)
    assert code == 0 and again["rows"] == first["rows"] and again["decoded"] == first["decoded"] == 7701
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
