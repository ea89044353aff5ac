"""Reference machine DBC + mapping, the synthetic log writer and the decode round trip."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.dbc import load_plan
from tcal.toolkit.io.decode import _resample, decode_log
from tcal.toolkit.io.mapping import CANONICAL, load_mapping, primary
from tcal.toolkit.io.reference import reference_dbc, reference_map
from tcal.toolkit.io.writer import STAGGER_S, write_log

BAR = 1e5


@pytest.fixture(scope="module")
def ref():
    plan = load_plan(reference_dbc())
    return plan, primary(load_mapping(reference_map(), plan))


ENGINE_CHANNELS = ("engine_speed", "accelerator_pedal", "engine_torque_demand", "engine_torque_actual")



def _si_resolution(plan, c) -> float:
    sig = plan.message(c.message).signal(c.signal)
    return sig.resolution * abs(c.scale) * c.si_scale


def test_reference_dbc_requirements(ref) -> None:
    plan, m = ref
    assert plan.j1939 and all(x.j1939 for x in plan.messages)
    eec1 = plan.message("EEC1")
    assert eec1.pgn == 0xF004 and eec1.signal("EngineSpeed").scale == 0.125 and eec1.cycle_time_s == 0.05
    assert plan.message("CCVS1").pgn == 0xFEF1
    db = plan.db
    assert db.get_message_by_name("EEC1").get_signal_by_name("EngineSpeed").spn == 190
    assert db.get_message_by_name("CCVS1").get_signal_by_name("WheelBasedVehicleSpeed").spn == 84
    limits = {  # channel: (max SI resolution, must be signed)
        "drive_torque": (0.1 + 1e-12, True), "vehicle_speed": (0.001 + 1e-12, True),
        "boom_angle": (math.radians(0.001) * 1.000001, True), "bucket_angle": (math.radians(0.001) * 1.000001, True),
        "push_force_ref": (1.0, True), "accel_x": (0.01, True),
    }
    assert set(m) == set(CANONICAL)
    for ch in m:
        c = m[ch]
        msg = plan.message(c.message)
        sig = msg.signal(c.signal)
        res = _si_resolution(plan, c)
        if ch.startswith("wheel_speed"):
            assert res <= 0.002 and sig.signed
        elif "pressure" in ch or "command" in ch:
            assert res <= 0.01 * BAR * 1.000001
        elif ch in limits:
            assert res <= limits[ch][0] and sig.signed == limits[ch][1], ch
        if ch not in ENGINE_CHANNELS:
            assert 0xFF00 <= msg.pgn <= 0xFFFF, ch  # Proprietary B
        if ch not in ENGINE_CHANNELS and not ch.endswith("_angle"):
            assert msg.cycle_time_s == 0.01, ch  # 100 Hz
    # the IMU alternative of accel_x (machines without a radar): standard ACCS, 100 Hz, ≤ 0.01 m/s²
    alt = [c for c in load_mapping(reference_map(), plan) if c.channel == "accel_x"]
    assert [c.message for c in alt] == ["GroundSpeed", "ACCS"]
    accs = plan.message("ACCS")
    assert accs.pgn == 61485 and accs.cycle_time_s == 0.01 and _si_resolution(plan, alt[1]) <= 0.01 + 1e-12


def _signals(t: np.ndarray) -> pd.DataFrame:
    df = pd.DataFrame({"time": t})
    for i, ch in enumerate(CANONICAL):
        w = 0.7 + 0.13 * i
        base = np.sin(w * t)
        if "pressure" in ch or "command" in ch:
            df[ch] = (60 + 50 * base) * BAR
        elif ch.endswith("angle"):
            df[ch] = 0.6 * base
        elif ch == "engine_speed":
            df[ch] = 150 + 50 * base
        elif ch == "drive_torque":
            df[ch] = 900 * base
        elif ch == "push_force_ref":
            df[ch] = 30000 * base
        elif CANONICAL[ch] == "dimensionless":  # pedal and percent torques, as fractions
            df[ch] = 0.5 + 0.4 * base
        else:
            df[ch] = 20 * base
    return df


@pytest.mark.parametrize("suffix", [".blf", ".asc"])
def test_write_then_decode_recovers_every_channel_within_one_resolution(ref, tmp_path: Path, suffix: str) -> None:
    plan, m = ref
    t = np.arange(0.0, 3.0, 0.001)
    df = _signals(t)
    out = tmp_path / f"synth{suffix}"
    n = write_log(df, out)
    r = decode_log(out)
    assert r.stats["frames"] == n and r.stats["decoded"] == n and r.stats["errors"] == 0
    assert r.stats["unknown_id"] == 0
    assert list(r.signals.columns) == ["time", *m]
    for ch, c in m.items():
        ts, v = r.series[ch]
        cycle = plan.message(c.message).cycle_time_s
        assert ts.size == pytest.approx(3.0 / cycle, abs=1), ch
        idx = np.searchsorted(t, ts + 1e-9, side="right") - 1  # zero-order hold of the input
        err = np.abs(v - df[ch].to_numpy()[idx])
        assert err.max() <= _si_resolution(plan, c) * 1.0001, ch
    # messages are staggered within a cycle, in DBC order
    k = [x.name for x in plan.messages].index("WheelSpeeds")
    assert r.series["wheel_speed_fl"][0][0] == pytest.approx(k * STAGGER_S, abs=1e-6)


def test_writer_is_deterministic_and_noise_is_seeded(tmp_path: Path) -> None:
    df = _signals(np.arange(0.0, 1.0, 0.01))
    paths = [tmp_path / f"{k}.blf" for k in range(4)]
    write_log(df, paths[0])
    write_log(df, paths[1])
    write_log(df, paths[2], noise={"vehicle_speed": 0.05}, seed=1)
    write_log(df, paths[3], noise={"vehicle_speed": 0.05}, seed=2)
    b = [p.read_bytes() for p in paths]
    assert b[0] == b[1] and b[2] != b[0] and b[2] != b[3]
    clean = decode_log(paths[0]).series["vehicle_speed"][1]
    noisy = decode_log(paths[2]).series["vehicle_speed"][1]
    assert 0.03 < np.std(noisy - clean) < 0.07


def test_writer_clips_to_range_and_sends_nan_as_not_available(tmp_path: Path) -> None:
    t = np.arange(0.0, 0.5, 0.01)
    df = pd.DataFrame({"time": t, "brake_pressure_fl": np.where(t < 0.25, 2000 * BAR, np.nan),
                       "vehicle_speed": np.full(t.size, 100.0)})
    out = tmp_path / "c.asc"
    write_log(df, out, start_time=1.7e9)
    r = decode_log(out)
    v = r.series["brake_pressure_fl"][1]
    assert np.all(v[:20] == pytest.approx(642.55 * BAR)) and np.all(np.isnan(v[-20:]))
    assert np.all(r.series["vehicle_speed"][1] == pytest.approx(32.767))
    # the other wheels' pressures share the message and were not given: J1939 "not available" → NaN
    assert np.all(np.isnan(r.series["brake_pressure_fr"][1]))
    assert r.stats["channels"] == list(CANONICAL)  # every mapped channel is a column, even if all NaN
    assert np.all(np.isnan(r.signals["drive_torque"]))


def test_writer_rejects_bad_input(tmp_path: Path) -> None:
    df = _signals(np.arange(0.0, 0.1, 0.01))
    with pytest.raises(TcalError, match="blf or .asc"):
        write_log(df, tmp_path / "x.trc")
    with pytest.raises(TcalError, match="time"):
        write_log(df.drop(columns="time"), tmp_path / "x.blf")
    with pytest.raises(TcalError, match="unknown channel"):
        write_log(df, tmp_path / "x.blf", noise={"speed": 1.0})


def test_resample_linear_and_previous() -> None:
    t = np.array([0.0, 1.0, 2.0, 4.0])
    v = np.array([0.0, 10.0, np.nan, 40.0])
    g = np.array([-0.5, 0.0, 0.25, 1.0, 1.5, 3.0, 4.0, 4.5])
    lin = _resample(t, v, g, previous=False)
    np.testing.assert_array_equal(lin[[1, 2, 3, 6]], [0.0, 2.5, 10.0, 40.0])
    assert np.isnan(lin[0]) and np.isnan(lin[4]) and np.isnan(lin[5]) and np.isnan(lin[7])
    prev = _resample(t, v, g, previous=True)
    np.testing.assert_array_equal(prev[[1, 2, 3, 4, 6]], [0.0, 0.0, 10.0, 10.0, 40.0])


def test_decode_rate_and_window(tmp_path: Path) -> None:
    t = np.arange(0.0, 2.0, 0.001)
    df = pd.DataFrame({"time": t, "vehicle_speed": 2.0 * t, "boom_angle": 0.1 * t})
    out = tmp_path / "w.blf"
    write_log(df, out)
    r = decode_log(out, rate=50.0, start=0.5, stop=1.5)
    s = r.signals
    np.testing.assert_allclose(s["time"], 0.5 + np.arange(51) / 50.0)
    # a ramp is reproduced by linear interpolation up to the quantisation and the ZOH delay (< 1 ms)
    np.testing.assert_allclose(s["vehicle_speed"], 2.0 * s["time"], atol=2 * 0.001 + 2.0 * 0.001)
    raw = decode_log(out, start=0.5, stop=1.5)
    assert raw.signals["time"].min() >= 0.5 and raw.signals["time"].max() <= 1.5
    assert raw.stats["frames"] < decode_log(out).stats["frames"]


def test_plan_cache_gives_the_same_decode(tmp_path: Path, monkeypatch) -> None:
    from tcal.toolkit.io import decode as dec

    df = _signals(np.arange(0.0, 0.5, 0.001))
    out = tmp_path / "c.blf"
    write_log(df, out)
    monkeypatch.setenv("TCAL_CACHE_DIR", "")
    fresh = decode_log(out)
    monkeypatch.setenv("TCAL_CACHE_DIR", str(tmp_path / "cache"))
    first = decode_log(out)  # compiles and stores
    stored = list((tmp_path / "cache" / "decode-plans").glob("*.json"))
    assert len(stored) == 1
    plan, mapping = dec.resolve_inputs(None, None)
    assert plan._db is None  # came from the cache: cantools not needed
    assert plan.messages == load_plan(reference_dbc()).messages
    second = decode_log(out)
    for r in (first, second):
        pd.testing.assert_frame_equal(r.signals, fresh.signals)


def test_channel_alternatives_machine_without_radar(tmp_path: Path) -> None:
    # accel_x is GroundSpeed.AccelX, else ACCS.LongitudinalAcceleration: a machine without the radar message
    t = np.arange(0.0, 1.0, 0.01)
    df = pd.DataFrame({"time": t, "accel_x": 0.5 * np.sin(3 * t), "vehicle_speed": 1.0 + t})
    with_radar, without = tmp_path / "radar.blf", tmp_path / "no_radar.blf"
    write_log(df, with_radar)
    write_log(df, without, omit_messages=("GroundSpeed",))
    a = decode_log(with_radar)
    b = decode_log(without)
    ta, va = a.series["accel_x"]
    tb, vb = b.series["accel_x"]
    assert ta.size >= 99 and tb.size >= 99  # 1 s at 100 Hz, staggered sends
    assert np.abs(vb - va[:tb.size]).max() <= 0.01 + 1e-9  # ACCS resolution, same samples
    assert a.series["vehicle_speed"][0].size == ta.size and b.series["vehicle_speed"][0].size == 0
    assert any("GroundSpeed (vehicle_speed)" in n for n in b.stats["notes"])
    assert not any("ACCS" in n for n in a.stats["notes"])  # accel_x came from its first alternative
    assert b.stats["frames"] == tb.size and a.stats["frames"] == ta.size  # one accelerometer message each
    with pytest.raises(TcalError, match="Nope"):
        write_log(df, tmp_path / "x.blf", omit_messages=("Nope",))
