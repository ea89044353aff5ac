"""Session 10, finding 1: one identifier on two buses (two networks, a gateway's copy) is not merged into one
column. `tcal info` lists each id's buses; decode takes a message from its busiest bus (a note), or the bus
`--bus` / a mapping's `bus = N` names. Reference: python-can reads the same log, cantools decodes each bus's
frames on their own."""

from __future__ import annotations

import collections
import json
import math
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from helpers import run_cli

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.decode import decode_log
from tcal.toolkit.io.info import log_info

DBC = '''VERSION ""
BS_:
BU_: ECU
BO_ 256 Speed: 8 ECU
 SG_ engine_speed : 0|16@1+ (0.125,0) [0|8000] "rpm" Vector__XXX
 SG_ Temp : 16|8@1- (1,0) [-128|127] "degC" Vector__XXX
'''
RPM = 2 * math.pi / 60


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("bus")
    (d / "two.dbc").write_text(DBC)
    db = cantools.database.load_file(str(d / "two.dbc"))
    msg = db.get_message_by_name("Speed")
    rng = np.random.default_rng(7)
    lines = []
    for k in range(60):  # bus 0: 60 frames near 1000 rpm; bus 1: 40 frames near 2000 rpm, interleaved
        t = 1.7e9 + 0.01 * k
        lines.append(f"({t:.6f}) can0 100#{msg.encode({'engine_speed': 1000 + rng.uniform(-5, 5), 'Temp': 20}).hex()}")
        if k % 3:
            data = msg.encode({"engine_speed": 2000 + rng.uniform(-5, 5), "Temp": -5})
            lines.append(f"({t + 0.002:.6f}) can1 100#{data.hex()}")
    (d / "two.log").write_text("\n".join(lines) + "\n")
    return d / "two.log", d / "two.dbc"


def _reference(log: Path, dbc: Path, bus: str) -> tuple[np.ndarray, np.ndarray]:
    """(time from the log's first frame, engine_speed rad/s) of one bus: python-can + cantools."""
    db = cantools.database.load_file(str(dbc))
    msgs = list(can.CanutilsLogReader(str(log)))
    t0 = min(m.timestamp for m in msgs)
    own = [m for m in msgs if m.channel == bus]
    return (np.array([m.timestamp - t0 for m in own]),
            np.array([db.decode_message(m.arbitration_id, m.data)["engine_speed"] * RPM for m in own]))


def test_info_lists_each_ids_buses(log: tuple[Path, Path]) -> None:
    d = log_info(*log)
    ref = collections.Counter(m.channel for m in can.CanutilsLogReader(str(log[0])))
    (row,) = d["ids"]
    assert row["buses"] == [0, 1] and d["buses"] == [0, 1]
    assert row["bus_counts"] == {"0": ref["can0"], "1": ref["can1"]}
    assert any("several buses" in n for n in d["notes"])


def test_decode_takes_the_busiest_bus_with_a_note(log: tuple[Path, Path]) -> None:
    res = decode_log(*log)
    t, v = res.series["engine_speed"]
    rt, rv = _reference(*log, "can0")
    np.testing.assert_allclose(t, rt, atol=1e-6)
    np.testing.assert_allclose(v, rv, rtol=1e-12)
    assert any("Speed is on several buses: using bus 0" in n for n in res.stats["notes"])


@pytest.mark.parametrize("how", ["option", "mapping"])
def test_bus_chosen_by_option_or_mapping(log: tuple[Path, Path], tmp_path: Path, how: str) -> None:
    if how == "option":
        res = decode_log(*log, bus=1)
        assert res.stats["frames"] == 40
    else:
        m = tmp_path / "map.toml"
        m.write_text('[channels]\nengine_speed = { signal = "Speed.engine_speed", bus = 1 }\n')
        res = decode_log(log[0], log[1], m)
    t, v = res.series["engine_speed"]
    rt, rv = _reference(*log, "can1")
    np.testing.assert_allclose(t, rt, atol=1e-6)
    np.testing.assert_allclose(v, rv, rtol=1e-12)
    assert not any("several buses" in n for n in res.stats["notes"])


def test_bad_bus_is_one_line(log: tuple[Path, Path], tmp_path: Path, capsys) -> None:  # noqa: ANN001
    code, out, err = run_cli(["decode", str(log[0]), "--dbc", str(log[1]), "--bus", "3",
                              "-o", str(tmp_path / "o.csv")], capsys)
    assert code == 2 and "--bus 3: no frame on that bus (the log's buses: 0, 1" in err and "Traceback" not in err
    assert not (tmp_path / "o.csv").exists()
    m = tmp_path / "map.toml"
    m.write_text('[channels]\nengine_speed = { signal = "Speed.engine_speed", bus = "can1" }\n')
    with pytest.raises(TcalError, match="bus must be an integer"):
        decode_log(log[0], log[1], m)


def test_cli_bus_all_signals(log: tuple[Path, Path], tmp_path: Path, capsys) -> None:  # noqa: ANN001
    out_csv = tmp_path / "o.csv"
    code, out, err = run_cli(["decode", str(log[0]), "--dbc", str(log[1]), "--all-signals", "--bus", "1",
                              "-o", str(out_csv), "--json"], capsys)
    assert code == 0, err
    import pandas as pd

    temp = pd.read_csv(out_csv)["Speed.Temp"].to_numpy()
    assert json.loads(out)["frames"] == 40 and np.all(temp == -5 + 273.15)


def test_info_channel_needs_its_mapped_bus(log: tuple[Path, Path], tmp_path: Path) -> None:
    m = tmp_path / "map.toml"
    m.write_text('[channels]\nengine_speed = { signal = "Speed.engine_speed", bus = 2 }\n')
    d = log_info(log[0], log[1], m)
    assert d["unmatched_channels"] == ["engine_speed"] and d["channels"] == []
    m.write_text('[channels]\nengine_speed = { signal = "Speed.engine_speed", bus = 1 }\n')
    assert log_info(log[0], log[1], m)["channels"] == ["engine_speed"]


TP_DBC = Path("/work/shared/realdata/can/css-electronics/tp_j1939.dbc")
PRETTY = Path("/work/shared/realdata/can/pretty_j1939")


def _bam(bus: str, payload: bytes, t: float) -> list[tuple[float, str, str]]:
    n = (len(payload) + 6) // 7
    cm = bytes([0x20, len(payload) & 0xFF, len(payload) >> 8, n, 0xFF, 0xE3, 0xFE, 0x00])  # EC1, PGN 65251
    out = [(t, bus, f"1CECFF00#{cm.hex()}")]
    for i in range(n):
        chunk = payload[7 * i:7 * i + 7].ljust(7, b"\xff")
        out.append((t + 0.05 * (i + 1), bus, f"1CEBFF00#{(bytes([i + 1]) + chunk).hex()}"))
    return out


@pytest.mark.skipif(not TP_DBC.is_file(), reason="realdata not present")
@pytest.mark.parametrize("lead", ["can0", "can1"])
def test_simultaneous_bams_on_two_buses_do_not_mix(tmp_path: Path, lead: str) -> None:
    """Finding 15: the same sender's BAM on two buses at once was one session (the second announcement
    superseded the first, the packets of both filled it). Truth: each bus's payload, decoded by cantools."""
    db = cantools.database.load_file(str(TP_DBC))
    ec1 = db.get_message_by_name("EC1")
    rng = np.random.default_rng(3)
    pay = {b: bytes(rng.integers(0, 250, 40, dtype=np.uint8)) for b in ("can0", "can1")}
    other = "can1" if lead == "can0" else "can0"
    frames = sorted(_bam(lead, pay[lead], 1.7e9) + _bam(other, pay[other], 1.7e9 + 0.001))
    log = tmp_path / "tp.log"
    log.write_text("".join(f"({t:.6f}) {b} {f}\n" for t, b, f in frames))
    sig = "EngineSpeedAtPoint5"
    for bus in (0, 1):
        res = decode_log(log, TP_DBC, all_signals=True, bus=bus)
        want = ec1.decode(pay[f"can{bus}"])[sig] * RPM
        np.testing.assert_allclose(res.series[f"EC1.{sig}"][1], [want], rtol=1e-12)
        assert res.stats["errors"] == 0 and res.stats["tp_messages"] == 1
    both = decode_log(log, TP_DBC, all_signals=True)
    assert both.stats["tp_messages"] == 2 and both.stats["errors"] == 0


@pytest.mark.skipif(not PRETTY.is_dir(), reason="realdata not present")
@pytest.mark.parametrize(("name", "sessions"), [("multipacket_interleaved.txt", 2), ("multipacket_cts.txt", 1)])
def test_one_bus_named_two_ways_still_reassembles(name: str, sessions: int) -> None:
    """pretty_j1939 announces on can0 and sends the packets on 'cano' (channel 1): a packet on a bus without
    its session joins the one session of its sender and destination on another bus."""
    d = log_info(PRETTY / name, TP_DBC)
    assert sum(t["count"] for t in d["transport"]) == sessions
