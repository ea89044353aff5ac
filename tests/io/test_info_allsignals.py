"""`tcal info` counts against python-can's readers; `decode --all-signals` against cantools on real DBCs;
units and absolute start time in the outputs; a DBC that matches nothing is one line and exit 2."""

from __future__ import annotations

import collections
import json
import math
from pathlib import Path

import can
import cantools
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from helpers import run_cli

from tcal.toolkit.io.decode import decode_log, decode_to_file
from tcal.toolkit.io.info import log_info

ROOT = Path(__file__).resolve().parents[2]
REAL = Path("/work/shared/realdata/can")
CSS_MF4 = REAL / "css-electronics" / "FCBF0606_00003482_00000001-60B621D9.MF4"
CSS_DBC = REAL / "css-electronics" / "CSS-Electronics-SAE-J1939-DEMO.dbc"
needs_real = pytest.mark.skipif(not CSS_MF4.is_file(), reason="realdata not present")

RPM = 2 * math.pi / 60  # independent of tcal's unit table
KMH = 1 / 3.6


def _python_can_counts(reader) -> collections.Counter:
    return collections.Counter((m.arbitration_id, m.is_extended_id) for m in reader
                               if not m.is_error_frame and not m.is_remote_frame)


def _ours(d: dict) -> collections.Counter:
    return collections.Counter({(int(r["id"], 16), r["extended"]): r["count"] for r in d["ids"]})


def test_info_counts_equal_python_can_blf() -> None:
    log = ROOT / "sample_logs" / "push_high_mu.blf"
    d = log_info(log)
    ref = _python_can_counts(can.BLFReader(str(log)))
    assert _ours(d) == ref
    assert d["frames"] == sum(ref.values())
    assert all(r["message"] for r in d["ids"])  # the reference DBC knows every id of its own sample log
    assert "push_force_ref" in d["unmatched_channels"] and "wheel_speed_fl" in d["channels"]


@needs_real
@pytest.mark.parametrize("name", ["python-can/logfile.asc", "python-can/test_CanFdMessage64.blf"])
def test_info_counts_equal_python_can_real(name: str) -> None:
    log = REAL / name
    d = log_info(log)
    reader = can.ASCReader(str(log)) if log.suffix == ".asc" else can.BLFReader(str(log))
    assert _ours(d) == _python_can_counts(reader)


@needs_real
def test_info_css_mf4_against_python_can_and_rates() -> None:
    d = log_info(CSS_MF4, CSS_DBC)
    msgs = list(can.MF4Reader(str(CSS_MF4)))
    ref = _python_can_counts(msgs)
    assert _ours(d) == ref and d["frames"] == 1815
    by = {r["id"]: r for r in d["ids"]}
    eec1 = by["0x0CF00400"]
    t = np.array([m.timestamp for m in msgs if m.arbitration_id == 0x0CF00400])
    assert eec1["message"] == "EEC1" and eec1["pgn"] == 61444 and eec1["source_address"] == 0
    assert eec1["rate_hz"] == pytest.approx((t.size - 1) / (t.max() - t.min()), rel=1e-9)
    assert by["0x18FEF147"]["message"] == "CCVS1" and by["0x0CF00300"]["message"] is None
    assert d["start_time"].startswith("2021-06-01T11:43:50")
    assert {t["pgn"] for t in d["transport"]} == {65251, 65260}


@needs_real
def test_all_signals_equal_cantools_css_mf4(tmp_path: Path) -> None:
    out = tmp_path / "css.parquet"
    stats = decode_to_file(CSS_MF4, out, CSS_DBC, all_signals=True, absolute_time=True)
    db = cantools.database.load_file(str(CSS_DBC))
    expect: dict[str, list[tuple[float, float]]] = collections.defaultdict(list)
    msgs = list(can.MF4Reader(str(CSS_MF4)))
    t0 = min(m.timestamp for m in msgs)
    for m in msgs:
        for dm in db.messages:  # J1939: match by PGN (priority and source address bits masked)
            if (m.arbitration_id & 0x03FFFF00) == (dm.frame_id & 0x03FFFF00):
                for name, v in db.decode_message(dm.frame_id, m.data, decode_choices=False).items():
                    unit = dm.get_signal_by_name(name).unit
                    k = {"rpm": RPM, "km/h": KMH}[unit]
                    raw_all_ones = v >= (2 ** dm.get_signal_by_name(name).length - 1) * \
                        dm.get_signal_by_name(name).scale + dm.get_signal_by_name(name).offset - 1e-9
                    expect[f"{dm.name}.{name}"].append((m.timestamp - t0, math.nan if raw_all_ones else v * k))
    table = pq.read_table(out)
    df = table.to_pandas()
    assert sorted(stats["channels"]) == sorted(expect) == ["CCVS1.WheelBasedVehicleSpeed", "EEC1.EngineSpeed"]
    for col, pairs in expect.items():
        got = df[["time", col]]
        t_exp = np.array([p[0] for p in pairs])
        v_exp = np.array([p[1] for p in pairs])
        rows = got.set_index("time").reindex(t_exp)[col].to_numpy()
        np.testing.assert_allclose(rows, v_exp, rtol=1e-12, atol=1e-12, equal_nan=True)
    units = {f.name: f.metadata[b"unit"].decode() for f in table.schema}
    assert units["EEC1.EngineSpeed"] == "rad/s" and units["CCVS1.WheelBasedVehicleSpeed"] == "m/s"
    assert units["time"] == "s"
    start = pd.Timestamp(table.schema.metadata[b"start_time"].decode())
    assert abs((start - pd.Timestamp(t0, unit="s", tz="UTC")).total_seconds()) < 1e-6
    assert (df["timestamp"] - start - pd.to_timedelta(df["time"], unit="s")).abs().max() < pd.Timedelta("1us")


def _random_blf(db, path: Path, n: int, seed: int) -> list[can.Message]:
    rng = np.random.default_rng(seed)
    msgs = []
    for k in range(n):
        dm = db.messages[k % len(db.messages)]
        data = bytes(rng.integers(0, 256, dm.length, dtype=np.uint8))
        msgs.append(can.Message(timestamp=1.7e9 + 0.001 * k, arbitration_id=dm.frame_id,
                                is_extended_id=dm.is_extended_frame, dlc=dm.length, data=data))
    with can.BLFWriter(str(path)) as w:
        for m in msgs:
            w.on_message_received(m)
    return msgs


@needs_real
@pytest.mark.parametrize("dbc", ["motohawk.dbc", "multiplex_2.dbc", "abs.dbc"])
def test_all_signals_equal_cantools_real_dbc(dbc: str, tmp_path: Path) -> None:
    """Random payloads through a real DBC (big-endian/scaled, extended multiplexing, many messages)."""
    path = REAL / "cantools" / dbc
    db = cantools.database.load_file(str(path))
    log = tmp_path / "r.blf"
    msgs = _random_blf(db, log, 600, seed=3)
    res = decode_log(log, path, all_signals=True)
    series = res.series
    t0 = msgs[0].timestamp
    checked = 0
    for m in msgs:
        dm = db.get_message_by_frame_id(m.arbitration_id)
        try:
            vals = db.decode_message(m.arbitration_id, m.data, decode_choices=False)
        except Exception:
            continue  # cantools rejects the frame (e.g. unknown multiplexer value): so does tcal (errors)
        for name, v in vals.items():
            sig = dm.get_signal_by_name(name)
            t, got = series[f"{dm.name}.{name}"]
            i = np.searchsorted(t, m.timestamp - t0 - 1e-7)
            assert abs(t[i] - (m.timestamp - t0)) < 1e-6
            unit = (sig.unit or "").strip()
            if unit in ("", "%", "-", "g", "ASCII") or sig.is_multiplexer or sig.choices:
                k = 1.0
            else:
                k = {"rpm": RPM, "km/h": KMH, "deg": math.pi / 180, "m/s": 1.0, "m/s2": 1.0, "bar": 1e5,
                     "s": 1.0, "m": 1.0}.get(unit)
                if k is None:
                    continue  # unit outside this independent table
            assert got[i] == pytest.approx(float(v) * k, rel=1e-12, abs=1e-12), (dm.name, name)
            checked += 1
    assert checked > 100


def test_dbc_matching_nothing_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    if not (REAL / "cantools" / "motohawk.dbc").is_file():
        pytest.skip("realdata not present")
    out = tmp_path / "o.parquet"
    code, _, err = run_cli(["decode", str(ROOT / "sample_logs" / "push_high_mu.blf"), "--dbc",
                            str(REAL / "cantools" / "motohawk.dbc"), "--all-signals", "-o", str(out)], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "no frame matches" in err
    assert not out.exists()


def test_absolute_time_needs_a_start(tmp_path: Path) -> None:
    if not (REAL / "pretty_j1939" / "tests_candump.log").is_file():
        pytest.skip("realdata not present")
    from tcal.toolkit.errors import TcalError
    from tcal.toolkit.io.decode import add_timestamp

    with pytest.raises(TcalError, match="no absolute start"):
        add_timestamp(pd.DataFrame({"time": [0.0]}), None, "x.log")


def test_csv_sidecar_units(tmp_path: Path) -> None:
    out = tmp_path / "o.csv"
    decode_to_file(ROOT / "sample_logs" / "push_high_mu.blf", out)
    meta = json.loads((tmp_path / "o.csv-metadata.json").read_text())
    assert meta["units"]["wheel_speed_fl"] == "rad/s" and meta["units"]["brake_pressure_fl"] == "Pa"
    assert meta["start_time"] == "2026-01-01T00:00:00.000000+00:00"
