"""J1939: PGN matching with source addresses, not-available values, transport protocol reassembly."""

from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tcal.toolkit.io import j1939
from tcal.toolkit.io.dbc import decode_rows, load_plan
from tcal.toolkit.io.decode import decode_frames, decode_log
from tcal.toolkit.io.frames import Frames
from tcal.toolkit.io.mapping import load_mapping

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "can"
PRETTY = REAL / "pretty_j1939"
TP_DBC = REAL / "css-electronics" / "tp_j1939.dbc"
CSS_DBC = REAL / "css-electronics" / "CSS-Electronics-SAE-J1939-DEMO.dbc"


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} not available")
    return path


@given(st.integers(0, 0x1FFFFFFF))
def test_pgn_matches_cantools(can_id: int) -> None:
    pgn = cantools.j1939.pgn_from_frame_id(can_id)
    assert j1939.pgn_of(can_id) == pgn
    assert int(j1939.pgn_array(np.array([can_id]))[0]) == pgn


def test_make_id_round_trip() -> None:
    # PDU1 (EC00 TP.CM) keeps the destination in PS; PDU2 (FEE3) keeps the group extension
    assert j1939.make_id(7, 0xEC00, 0x00, 0x49) == 0x1CEC4900
    assert j1939.make_id(6, 0xFEE3, 0x00) == 0x18FEE300
    assert j1939.pgn_of(0x1CEC4900) == 0xEC00


def test_na_thresholds_follow_j1939_71() -> None:
    assert j1939.na_threshold(8) == 0xFE
    assert j1939.na_threshold(16) == 0xFE00
    assert j1939.na_threshold(32) == 0xFE000000
    assert j1939.na_threshold(2) == 2  # 10b error, 11b not available
    assert j1939.na_threshold(4) == 0xE
    assert j1939.na_threshold(1) is None


def _candump(path: Path) -> Frames:
    """Minimal candump -L reader (independent of tcal's readers)."""
    t, ids, dlc, rows = [], [], [], []
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) < 3:
            continue
        ident, _, data = parts[2].partition("#")
        t.append(float(parts[0].strip("()")))
        ids.append(int(ident, 16))
        b = bytes.fromhex(data)
        dlc.append(len(b))
        rows.append(b.ljust(8, b"\0"))
    n = len(t)
    return Frames(np.array(t), np.zeros(n, np.int16), np.array(ids, np.uint32), np.ones(n, bool),
                  np.array(dlc, np.uint8), np.frombuffer(b"".join(rows), np.uint8).reshape(n, 8).copy(),
                  np.zeros(n, bool))


def _reassemble(f: Frames) -> j1939.TpResult:
    return j1939.reassemble(f.time, f.arbitration_id, f.is_extended, f.dlc.astype(np.int32), f.data)


def test_bam_reassembly() -> None:
    f = _candump(_need(PRETTY / "multipacket_bam.txt"))
    tp = _reassemble(f)
    assert tp.consumed.all() and tp.incomplete == 0
    assert tp.time.tolist() == [f.time[-1]]
    assert int(tp.arbitration_id[0]) == 0x1CFEE300  # priority 7, PGN FEE3 from the CM, SA 00
    expected = bytes.fromhex("5014BB7A44B620" "1CD16022E1E02E" "E1C044FFFF7509" "C0440341DC7DE1" "7A440000FFFFFF")
    assert int(tp.length[0]) == 0x22
    assert bytes(tp.data[0, :34]) == expected[:34]


def test_rts_cts_and_interleaved_sessions() -> None:
    cts = _reassemble(_candump(_need(PRETTY / "multipacket_cts.txt")))
    assert cts.arbitration_id.tolist() == [0x1CFEEC49]  # VI (FEEC) from SA 0x49 to 0x00
    assert int(cts.length[0]) == 22
    assert bytes(cts.data[0, :22]) == bytes.fromhex("2334567890FF23" * 3 + "23")
    inter = _reassemble(_candump(_need(PRETTY / "multipacket_interleaved.txt")))
    assert sorted(inter.arbitration_id.tolist()) == [0x1CFEE300, 0x1CFEEC49]
    assert inter.incomplete == 0


def test_incomplete_session_is_counted() -> None:
    f = _candump(_need(PRETTY / "multipacket_bam.txt"))
    tp = _reassemble(f.select(np.arange(len(f)) != 3))  # lose packet 3
    assert tp.time.size == 0 and tp.incomplete == 1 and "3/5" not in tp.examples[0] and "4/5" in tp.examples[0]


def test_tp_message_decoded_with_css_tp_dbc(tmp_path: Path) -> None:
    _need(TP_DBC)
    m = tmp_path / "m.toml"
    m.write_text('[channels]\nengine_speed = { signal = "EC1.EngineSpeedAtPoint5", unit = "rpm" }\n')
    r = decode_log(_need(PRETTY / "multipacket_interleaved.txt"), TP_DBC, m)
    # EC1 bytes 12..13 of the BAM payload: 0x2EE0 * 0.125 rpm = 1500 rpm
    t, v = r.series["engine_speed"]
    assert v.tolist() == pytest.approx([1500 * 2 * np.pi / 60])
    assert r.stats["tp_messages"] == 2 and r.stats["decoded"] == 1 and r.stats["unknown_id"] == 1


def test_real_canedge_bam_ec1_from_candump_log(tmp_path: Path) -> None:
    log = _need(REAL / "css-electronics" / "derived_FCBF0606_j1939.log")
    m = tmp_path / "m.toml"
    m.write_text('[channels]\nengine_speed = "EC1.EngineSpeedAtPoint5"\n')
    r = decode_log(log, _need(TP_DBC), m)
    assert r.stats["tp_messages"] == 16 and r.stats["transport_frames"] == 80
    t, v = r.series["engine_speed"]
    assert t.size == 13  # 13 BAM announcements of EC1 (0xFEE3); 3 others carry VI (0xFEEC)
    # independent: cantools decodes the same 28-byte EC1 when allowed to (variable-length J1939 message)
    db = cantools.database.load_file(str(TP_DBC))
    f = _candump(log)
    tp = _reassemble(f)
    ec1 = np.flatnonzero(j1939.pgn_array(tp.arbitration_id) == 0xFEE3)
    ref = [db.get_message_by_name("EC1").decode(bytes(tp.data[k, : tp.length[k]]), decode_choices=False,
                                                 allow_truncated=True)["EngineSpeedAtPoint5"] for k in ec1]
    np.testing.assert_allclose(v, np.array(ref) * 2 * np.pi / 60, rtol=1e-15)


def _frames(ids: list[int], payloads: list[bytes], t: list[float] | None = None) -> Frames:
    n = len(ids)
    return Frames(np.array(t if t is not None else np.arange(n) * 0.01), np.zeros(n, np.int16),
                  np.array(ids, np.uint32), np.ones(n, bool), np.full(n, 8, np.uint8),
                  np.frombuffer(b"".join(payloads), np.uint8).reshape(n, 8).copy(), np.zeros(n, bool))


def _eec1(rpm_raw: int) -> bytes:
    return bytes([0xF0, 0xFF, 0x7D]) + rpm_raw.to_bytes(2, "little") + b"\xff\xff\xff"


def test_pgn_match_ignores_priority_and_source_address(tmp_path: Path) -> None:
    plan = load_plan(_need(CSS_DBC))  # DBC id 0x0CF004FE (SA 0xFE)
    mp = tmp_path / "m.toml"
    mp.write_text('[channels]\nengine_speed = { signal = "EEC1.EngineSpeed", source_address = 3 }\n')
    frames = _frames([0x0CF00400, 0x18F00403, 0x0CF00400, 0x0CF00403, 0x0CF00500],
                     [_eec1(8000), _eec1(16000), _eec1(8000), _eec1(24000), _eec1(1)])
    r = decode_frames(frames, plan, load_mapping(mp, plan))
    assert r.stats["decoded"] == 4 and r.stats["unknown_id"] == 1
    t, v = r.series["engine_speed"]
    assert t.tolist() == pytest.approx([0.01, 0.03])
    np.testing.assert_allclose(v, np.array([2000.0, 3000.0]) * 2 * np.pi / 60)
    # without source_address and several senders: the most frequent one, with a note
    r2 = decode_frames(frames, plan, _map_no_sa(plan, tmp_path))
    assert any("source address" in n for n in r2.stats["notes"])
    assert r2.series["engine_speed"][0].tolist() == pytest.approx([0.0, 0.02])


def _map_no_sa(plan, tmp_path: Path):
    p = tmp_path / "nosa.toml"
    p.write_text('[channels]\nengine_speed = "EEC1.EngineSpeed"\n')
    return load_mapping(p, plan)


def test_not_available_and_error_values_become_nan() -> None:
    plan = load_plan(_need(CSS_DBC))
    m = plan.message("EEC1")
    data = np.frombuffer(_eec1(0xFFFF) + _eec1(0xFE12) + _eec1(0xFDFF) + _eec1(0), np.uint8).reshape(4, 8)
    res = decode_rows(m, data, np.full(4, 8))
    v = res.values["EngineSpeed"]
    assert np.isnan(v[0]) and np.isnan(v[1])
    assert v[2] == 0xFDFF * 0.125 and v[3] == 0.0
    assert res.raw_na["EngineSpeed"].tolist() == [True, True, False, False]
    res_off = decode_rows(m, data, np.full(4, 8), j1939_na=False)
    assert res_off.values["EngineSpeed"][0] == 0xFFFF * 0.125


def test_pdu1_destination_byte_is_not_part_of_the_pgn(tmp_path: Path) -> None:
    dbc = tmp_path / "tsc1.dbc"
    dbc.write_text(f'''VERSION ""
NS_ :
BS_:
BU_: X
BO_ {0x80000000 | 0x0C000003} TSC1: 8 X
 SG_ RequestedSpeed : 8|16@1+ (0.125,0) [0|8031.875] "rpm" X
BA_DEF_  "ProtocolType" STRING ;
BA_DEF_DEF_  "ProtocolType" "";
BA_ "ProtocolType" "J1939";
''')
    plan = load_plan(dbc)
    assert plan.message("TSC1").pgn == 0x0000
    mp = tmp_path / "m.toml"
    mp.write_text('[channels]\nengine_speed = { signal = "TSC1.RequestedSpeed", source_address = 3 }\n')
    pay = b"\x00" + (4000).to_bytes(2, "little") + b"\xff" * 5
    frames = _frames([0x0C000003, 0x0C001103, 0x18002103, 0x0C010003], [pay] * 4)
    r = decode_frames(frames, plan, load_mapping(mp, plan))
    assert r.stats["decoded"] == 3 and r.stats["unknown_id"] == 1  # PF 0x01 is another PGN
    np.testing.assert_allclose(r.series["engine_speed"][1], 500 * 2 * np.pi / 60)


def test_pretty_j1939_candump_log_eec1_matches_cantools(tmp_path: Path) -> None:
    log = _need(PRETTY / "tests_candump.log")
    mp = tmp_path / "m.toml"
    mp.write_text('[channels]\nengine_speed = { signal = "EEC1.EngineSpeed", unit = "rpm" }\n')
    r = decode_log(log, _need(CSS_DBC), mp)
    assert r.stats["frames"] == 3 and r.stats["decoded"] == 1 and r.stats["unknown_id"] == 2
    db = cantools.database.load_file(str(CSS_DBC))
    ref = db.get_message_by_name("EEC1").decode(bytes.fromhex("207D87481400F087"), decode_choices=False)
    assert r.series["engine_speed"][1].tolist() == pytest.approx([ref["EngineSpeed"] * 2 * np.pi / 60])
    assert ref["EngineSpeed"] == 0x1448 * 0.125


@given(payload=st.binary(min_size=9, max_size=1785), bam=st.booleans(), sa=st.integers(0, 253),
       da=st.integers(0, 253), pgn=st.sampled_from([0xFEE3, 0xFECA, 0xFEEC, 0xEF00, 0x1200, 0x0000]),
       noise=st.lists(st.integers(0, 0x1FFFFFFF), max_size=5), seed=st.integers(0, 1000))
def test_tp_reassembly_round_trip(payload: bytes, bam: bool, sa: int, da: int, pgn: int, noise: list[int],
                                  seed: int) -> None:
    """Any payload sent as BAM or RTS/CTS (packets interleaved with unrelated traffic) comes back intact."""
    n_pk = -(-len(payload) // 7)
    dest = 0xFF if bam else da
    size = len(payload).to_bytes(2, "little")
    cm = bytes([32 if bam else 16]) + size + bytes([n_pk, 0xFF if bam else 16]) + pgn.to_bytes(3, "little")
    ids = [j1939.make_id(7, 0xEC00, sa, dest)]
    rows = [cm]
    if not bam:  # the receiver's CTS, which carries no data
        ids.append(j1939.make_id(7, 0xEC00, dest, sa))
        rows.append(bytes([17, n_pk, 1, 0xFF, 0xFF]) + pgn.to_bytes(3, "little"))
    rng = np.random.default_rng(seed)
    for k in range(n_pk):
        chunk = payload[7 * k: 7 * k + 7].ljust(7, b"\xff")
        ids.append(j1939.make_id(7, 0xEB00, sa, dest))
        rows.append(bytes([k + 1]) + chunk)
        if noise and rng.random() < 0.3:
            nid = noise[int(rng.integers(len(noise)))]
            if (nid >> 16) & 0xFF not in (0xEB, 0xEC):
                ids.append(nid)
                rows.append(bytes(8))
    f = _frames(ids, rows)
    tp = _reassemble(f)
    assert tp.incomplete == 0 and tp.time.size == 1
    assert int(tp.length[0]) == len(payload) and bytes(tp.data[0, : len(payload)]) == payload
    assert j1939.pgn_of(int(tp.arbitration_id[0])) == pgn and int(tp.arbitration_id[0]) & 0xFF == sa
    assert int(tp.consumed.sum()) == len(rows) - sum(1 for i in ids if (i >> 16) & 0xFF not in (0xEB, 0xEC))
