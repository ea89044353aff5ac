"""Session-7 audit: input files that used to be accepted although cut short, garbled or misspelt (a truncated
ASC or DBC, garbage in a DBC's NS_ block, an empty machine file, unknown keys in CAL.json and map files) and
the messages that blamed the wrong file or miscounted. Every hostile file is built in tmp_path from the
shipped samples."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers import run_cli

from tcal.toolkit.errors import PartialDataError, TcalError

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs"
PUSH = SAMPLES / "push_high_mu.blf"
DBC = SAMPLES / "reference_machine.dbc"
MAP = SAMPLES / "reference_map.toml"
CAL = SAMPLES / "reference_force_cal.json"
REALDATA = ROOT / ".." / "shared" / "realdata" / "can"


def one_line_exit_2(argv: list[str], capsys, match: str) -> str:  # noqa: ANN001
    code, out, err = run_cli(argv, capsys)
    assert code == 2, (code, out, err)
    assert len(err.strip().splitlines()) == 1 and match in err and "Traceback" not in err, err
    return err


# ----------------------------------------------------------------------------------------- 1: ASC footer


@pytest.fixture(scope="module")
def asc_lines(tmp_path_factory: pytest.TempPathFactory) -> list[str]:
    """The first 300 frames of the sample push as python-can's ASCWriter writes them (with its footer)."""
    import can

    path = tmp_path_factory.mktemp("asc") / "push.asc"
    with can.ASCWriter(str(path)) as w:
        for m in itertools.islice(can.BLFReader(str(PUSH)), 300):
            w.on_message_received(m)
    lines = path.read_text().splitlines()
    assert lines[-1] == "End TriggerBlock"
    return lines


def test_asc_cut_at_a_line_end_is_refused_naming_the_last_line(tmp_path, asc_lines, capsys):
    from tcal.toolkit.io.readers import read_log

    whole = tmp_path / "whole.asc"
    whole.write_text("\n".join(asc_lines) + "\n")
    assert len(read_log(whole).time) == 300  # the complete log still reads
    cut = tmp_path / "cut.asc"
    keep = len(asc_lines) // 2
    cut.write_text("\n".join(asc_lines[:keep]) + "\n")
    with pytest.raises(TcalError) as exc:
        read_log(cut)
    assert str(exc.value) == f"{cut}: no 'End TriggerBlock' after line {keep}: the log is truncated"
    # --keep-going: the frames before the cut, as for any other fault part-way
    with pytest.raises(PartialDataError) as part:
        read_log(cut, keep_going=True)
    assert len(part.value.partial.time) == keep - 5  # 4 header lines and "Start of measurement"
    one_line_exit_2(["decode", str(cut), "-o", str(tmp_path / "o.csv")], capsys, "the log is truncated")
    assert not (tmp_path / "o.csv").exists()


def test_asc_without_any_trigger_block_is_not_required_to_have_the_footer(tmp_path, asc_lines):
    """Exports without `Begin Triggerblock` (as python-can's issue_1256.asc, CANoe 10) have nothing to close."""
    from tcal.toolkit.io.readers import read_log

    log = tmp_path / "noblock.asc"
    log.write_text("\n".join(x for x in asc_lines if "riggerblock" not in x.lower()) + "\n")
    assert len(read_log(log).time) == 300


@pytest.mark.skipif(not REALDATA.is_dir(), reason="shared/realdata is absent")
def test_every_real_asc_still_reads():
    from tcal.toolkit.io.readers import read_log

    files = sorted((REALDATA / "python-can").glob("*.asc"))
    assert len(files) >= 10
    for f in files:
        read_log(f)  # no TcalError (issue_1256.asc has no trigger block at all)


# ----------------------------------------------------------------------------------------- 2, 14: DBC


def test_dbc_cut_mid_statement_is_refused_naming_the_line(tmp_path, capsys):
    from tcal.toolkit.io.dbc import load_dbc

    lines = DBC.read_text(encoding="cp1252").splitlines()
    i = next(k for k, x in enumerate(lines) if x.startswith("CM_ SG_") and k > len(lines) // 2)
    cut = tmp_path / "half.dbc"
    cut.write_text("\n".join(lines[:i]) + "\n" + lines[i][:9], encoding="cp1252")  # "CM_ SG_ 2"
    with pytest.raises(TcalError) as exc:
        load_dbc(cut)
    assert str(exc.value) == (f"{cut}: line {i + 1}: the last statement {lines[i][:9]!r} is incomplete: "
                              "the DBC is truncated")
    one_line_exit_2(["decode", str(PUSH), "--dbc", str(cut), "--all-signals", "-o", str(tmp_path / "o.parquet")],
                    capsys, "the DBC is truncated")


def test_garbage_in_the_ns_block_is_refused_naming_the_line(tmp_path):
    from tcal.toolkit.io.dbc import load_dbc

    lines = DBC.read_text(encoding="cp1252").splitlines()
    k = next(i for i, x in enumerate(lines) if x.strip() == "CM_")  # a symbol name inside NS_ :
    lines[k] = "    CM_ ((( this is garbage @@@"
    bad = tmp_path / "garbled.dbc"
    bad.write_text("\n".join(lines) + "\n", encoding="cp1252")
    with pytest.raises(TcalError, match=rf"^{bad}: line {k + 1}: '\(\(\(' in the NS_ block is not a symbol name"):
        load_dbc(bad)


def test_empty_dbc_is_refused(tmp_path):
    from tcal.toolkit.io.dbc import load_dbc

    (tmp_path / "e.dbc").write_text("  \n")
    with pytest.raises(TcalError, match="empty DBC"):
        load_dbc(tmp_path / "e.dbc")


def _whole_dbcs() -> list[Path]:
    real = sorted(REALDATA.glob("*/*.dbc")) if REALDATA.is_dir() else []
    return [DBC, *(p for p in real if p.name != "bad_message_length.dbc")]


@pytest.mark.parametrize("path", _whole_dbcs(), ids=lambda p: p.name)
def test_whole_dbcs_load_as_cantools_loads_them(path):
    """The checks and the sentinel statement change nothing cantools reads from a complete DBC."""
    import cantools

    from tcal.toolkit.io.dbc import load_dbc

    ours = load_dbc(path)
    ref = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    assert [(m.name, m.frame_id, m.length, [s.name for s in m.signals]) for m in ours.messages] == \
        [(m.name, m.frame_id, m.length, [s.name for s in m.signals]) for m in ref.messages]
    assert ours.version == ref.version
    assert dict(ours.dbc.attributes).keys() == dict(ref.dbc.attributes).keys()


def test_source_address_on_a_message_the_dbc_does_not_mark_j1939_blames_the_dbc(tmp_path):
    from tcal.toolkit.io.dbc import load_plan
    from tcal.toolkit.io.mapping import load_mapping

    text = DBC.read_text(encoding="cp1252")
    plain = tmp_path / "no_j1939_attrs.dbc"  # every statement whole, the J1939 attributes gone
    plain.write_text("\n".join(x for x in text.splitlines() if "ProtocolType" not in x and "VFrameFormat" not in x)
                     + "\n", encoding="cp1252")
    plan = load_plan(plain)
    assert not plan.message("EEC1").j1939 and plan.message("EEC1").is_extended
    with pytest.raises(TcalError) as exc:
        load_mapping(MAP, plan)
    msg = str(exc.value)
    assert msg.startswith(f"{plain}: does not mark EEC1 as J1939") and "ProtocolType" in msg and str(MAP) in msg
    assert len(load_mapping(MAP, load_plan(DBC))) > 0  # the same map with the whole DBC


# ----------------------------------------------------------------------------------------- 13: map, CAL, machine


@pytest.mark.parametrize(("head", "tail", "match"), [
    ("", "\n[extra]\nfoo = 1\n", r"unknown section \[extra\] \(known: \[channels\]\)"),
    ("version = 2\n", "", r"unknown key 'version' \(known: \[channels\]\)"),  # a top-level key: before [channels]
])
def test_map_with_an_unknown_table_or_key_is_refused(tmp_path, head, tail, match):
    from tcal.toolkit.io.dbc import load_plan
    from tcal.toolkit.io.mapping import load_mapping

    m = tmp_path / "map.toml"
    m.write_text(head + MAP.read_text() + tail)
    with pytest.raises(TcalError, match=rf"^{m}: {match}"):
        load_mapping(m, load_plan(DBC))


def test_calibration_with_an_unknown_top_level_key_is_refused(tmp_path):
    from tcal.estimators.force_cal import load_calibration

    load_calibration(CAL)
    d = json.loads(CAL.read_text())
    d["unknown_key"] = 1
    bad = tmp_path / "cal.json"
    bad.write_text(json.dumps(d))
    with pytest.raises(TcalError, match=rf"^{bad}: unknown key 'unknown_key' \(known: format, "):
        load_calibration(bad)


@pytest.mark.parametrize("body", ["", "\n  \n# only a comment\n"])
def test_empty_machine_file_is_an_error_not_the_reference_machine(tmp_path, body, capsys):
    from tcal.toolkit.params import MachineParams, load_machine

    m = tmp_path / "machine.toml"
    m.write_text(body)
    with pytest.raises(TcalError, match=rf"^{m}: empty machine file"):
        load_machine(m)
    (tmp_path / "named.toml").write_text('name = "x"\n')  # a file with a parameter still works
    assert load_machine(tmp_path / "named.toml").chassis == MachineParams().chassis
    one_line_exit_2(["decode", str(PUSH), "--speed-estimate", "--machine", str(m), "-o", str(tmp_path / "o.csv")],
                    capsys, "empty machine file")


# ----------------------------------------------------------------------------------------- 18: fit-tire counts


def test_infinite_values_are_counted_as_non_finite(tmp_path):
    from tcal.fit.tire_io import dropped_counts, read_tire_data

    df = pd.read_csv(SAMPLES / "tyre_test.csv")
    df.loc[3, "fx"] = np.inf
    df.loc[7, "fz"] = -np.inf
    f = tmp_path / "t.csv"
    df.to_csv(f, index=False)
    data = read_tire_data(f)
    assert data.dropped["nan"] == 2 and len(data.kappa) == len(df) - 2
    assert dropped_counts(data.dropped).startswith("2 non-finite (NaN or inf), ")
    df["fx"] = np.inf
    df.to_csv(f, index=False)
    with pytest.raises(TcalError, match=rf"no usable rows: {len(df)} rows, {len(df)} non-finite \(NaN or inf\)"):
        read_tire_data(f)


def test_candump_epoch_times_give_the_absolute_start(tmp_path):
    """candump -L writes epoch seconds: the first frame's time is the log's start (info/decode --absolute-time
    depend on it); a log with times relative to its start keeps start_time None. Chunks all carry it."""
    from tcal.toolkit.io.readers import iter_log_chunks, read_log

    t0 = 1622547830.084
    lines = [f"({t0 + 0.01 * i:.6f}) can0 18FEF100#{i % 256:02X}02030405060708" for i in range(300)]
    epoch = tmp_path / "epoch.log"
    epoch.write_text("\n".join(lines) + "\n")
    fr = read_log(epoch)
    assert fr.start_time == pytest.approx(t0, abs=1e-6)
    assert float(fr.time[0]) == pytest.approx(t0, abs=1e-6)
    starts = [c.start_time for c in iter_log_chunks(epoch, chunk_frames=64)]
    assert len(starts) > 1 and all(s == pytest.approx(t0, abs=1e-6) for s in starts)
    rel = tmp_path / "rel.log"
    rel.write_text("\n".join(f"({0.01 * i:.6f}) can0 123#0102" for i in range(10)) + "\n")
    assert read_log(rel).start_time is None


NMEA_LOG = Path("/work/shared/realdata/can/css-electronics/94C49784_00000005_00000002.MF4")
NMEA_DBC = Path("/work/shared/realdata/can/css-electronics/tp_nmea.dbc")


@pytest.mark.skipif(not (NMEA_LOG.is_file() and NMEA_DBC.is_file()), reason="realdata absent")
def test_nmea_fast_packet_fragments_are_not_decoded_as_whole_messages():
    """gnssPositionData (PGN 129029, 51 bytes) arrives as 8-byte fast-packet fragments: decoding each as the
    whole message gave dates of 5e9 days; now the fragments are set aside with a note and the columns are NaN."""
    from tcal.toolkit.io.decode import decode_log

    res = decode_log(NMEA_LOG, NMEA_DBC, None, all_signals=True)
    notes = " ".join(res.stats["notes"])
    assert "fast-packet" in notes and "gnssPositionData" in notes
    sig = res.signals
    cols = [c for c in sig.columns if c.startswith("gnssPositionData.")]
    assert cols and all(sig[c].isna().all() for c in cols)


def test_info_lists_a_channel_with_a_fallback_source_once(tmp_path):
    """reference_map.toml gives accel_x two sources; info's channel lists must name it once, and not as missing
    when one source is in the log."""
    from tcal.toolkit.io.info import log_info

    d = log_info(SAMPLES / "push_high_mu.blf")
    for key in ("channels", "unmatched_channels"):
        assert len(d[key]) == len(set(d[key]))
    assert not set(d["channels"]) & set(d["unmatched_channels"])
