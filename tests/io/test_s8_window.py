"""Audit 9, findings 9 and 12: a --start/--stop window resampled with --rate interpolates its first and last rows
from the samples just outside it (the log has data there), a rate that leaves fewer than 2 rows is noted, and
time stamps that go backwards are sorted with a note naming where."""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pandas as pd
import pytest

from tcal.toolkit.io.decode import decode_log
from tcal.toolkit.io.writer import write_log


@pytest.fixture(scope="module")
def ramp(tmp_path_factory) -> Path:
    """wheel_speed_fl and boom_head_pressure ramps at 100 Hz; their messages follow drive_torque's (the log's
    first frame, t = 0) by 0.5 and 3 ms, so no 10 Hz grid point falls on one of their frames."""
    t = np.arange(0.0, 3.0, 0.001)
    df = pd.DataFrame({"time": t, "drive_torque": 100.0 + 0 * t, "wheel_speed_fl": 2.0 + 3.0 * t,
                       "boom_head_pressure": 1e6 + 2e6 * t})
    p = tmp_path_factory.mktemp("w") / "ramp.blf"
    write_log(df, p)
    return p


def test_window_edges_are_interpolated_from_the_neighbouring_samples(ramp: Path) -> None:
    whole = decode_log(ramp)
    win = decode_log(ramp, start=1.0, stop=2.0, rate=10)
    tab = win.signals
    np.testing.assert_allclose(tab["time"], np.arange(11) / 10 + 1.0)
    for ch in ("wheel_speed_fl", "boom_head_pressure"):
        t, v = whole.series[ch]
        assert t[0] < 1.0 and t[-1] > 2.0
        assert np.min(np.abs(tab["time"].to_numpy()[:, None] - t[None, :])) > 1e-4  # rows fall between frames
        assert tab[ch].notna().all(), tab[ch]
        np.testing.assert_allclose(tab[ch], np.interp(tab["time"], t, v), rtol=1e-12)


def test_window_counts_and_series_are_the_window_s_own(ramp: Path) -> None:
    win = decode_log(ramp, start=1.0, stop=2.0, rate=10)
    with can.BLFReader(str(ramp)) as r:
        stamps = np.array([m.timestamp for m in r if not (m.is_error_frame or m.is_remote_frame)])
    rel = stamps - stamps.min()
    assert win.stats["frames"] == win.stats["decoded"] == int(np.sum((rel >= 1.0) & (rel <= 2.0)))
    t, _ = win.series["wheel_speed_fl"]
    assert t.min() >= 1.0 and t.max() <= 2.0
    plain = decode_log(ramp, start=1.0, stop=2.0)  # without --rate: only the window's own samples
    assert plain.signals["time"].between(1.0, 2.0).all()


def test_a_rate_that_leaves_one_row_is_noted(ramp: Path) -> None:
    res = decode_log(ramp, rate=0.1)
    assert len(res.signals) == 1
    assert any("--rate 0.1 Hz gives 1 row" in n for n in res.stats["notes"]), res.stats["notes"]
    assert not any("--rate" in n for n in decode_log(ramp, rate=10).stats["notes"])


J1939_DBC = Path("/work/shared/realdata/can/css-electronics/CSS-Electronics-SAE-J1939-DEMO.dbc")
REF_DBC = Path(__file__).resolve().parents[2] / "sample_logs" / "reference_machine.dbc"


def _candump(path: Path, stamps: list[float]) -> Path:
    """EEC1 frames (encoded by cantools) whose engine speed is 100 rpm × their line number − 100."""
    import cantools

    msg = cantools.database.load_file(str(REF_DBC)).get_message_by_name("EEC1")
    lines = []
    for k, s in enumerate(stamps):
        values = {sg.name: 0 for sg in msg.signals}
        values["EngineSpeed"] = 100.0 * k
        data = msg.encode(values, strict=False).hex().upper()
        lines.append(f"({1612543138 + s:.6f}) can0 {msg.frame_id & 0x1FFFFFFF:08X}#{data}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_backwards_time_stamps_are_sorted_with_a_note(tmp_path: Path) -> None:
    from tcal.toolkit.io.decode import order_note

    t = np.array([0.0, 0.1, 0.05, 0.2, 0.15, 0.3])
    note = order_note(t)
    assert note is not None and note.startswith("2 frame(s)") and "data frame 3" in note
    assert order_note(np.array([0.0, 0.0, 0.1])) is None  # equal stamps are not backwards
    log = _candump(tmp_path / "nm.log", list(t))
    res = decode_log(log, REF_DBC, all_signals=True)
    assert any(n.startswith("2 frame(s) have a time stamp earlier") for n in res.stats["notes"])
    tab = res.signals
    np.testing.assert_allclose(tab["time"], np.sort(t), atol=1e-6)  # epoch stamps: float64 at 1.6e9 s
    order = np.argsort(t, kind="stable")
    np.testing.assert_allclose(tab["EEC1.EngineSpeed"], 100.0 * order * 2 * np.pi / 60)  # rpm → rad/s


def test_tz_unused_for_candump_is_noted(tmp_path: Path) -> None:
    from tcal.toolkit.io.readers import read_log

    log = _candump(tmp_path / "a.log", [0.0, 0.1])
    assert any("--tz Europe/Berlin is not used" in n for n in read_log(log, tz="Europe/Berlin").notes)
    assert not any("--tz" in n for n in read_log(log).notes)


@pytest.mark.skipif(not J1939_DBC.parent.is_dir(), reason="shared/realdata is absent")
def test_tz_unused_for_a_utc_mf4_is_noted() -> None:
    from tcal.toolkit.io.readers import read_log

    mf4 = next(J1939_DBC.parent.glob("*.MF4"))
    notes = read_log(mf4, tz="Europe/Berlin").notes
    assert any("--tz Europe/Berlin is not used: the MF4 header" in n for n in notes), notes


MUX_DBC = '''VERSION ""
BS_:
BU_: ECU
BO_ 512 Paged: 8 ECU
 SG_ Page M : 0|8@1+ (1,0) [0|1] "" Vector__XXX
 SG_ A m0 : 8|16@1+ (0.01,0) [0|600] "km/h" Vector__XXX
 SG_ B m1 : 8|16@1+ (0.01,0) [0|600] "km/h" Vector__XXX
'''


def test_a_multiplexed_window_fills_the_edges_of_every_page(tmp_path: Path) -> None:
    """Pages 0 and 1 alternate (every 10 ms) and an undecodable page 7 frame sits just before the window: each
    page's edge rows still interpolate from that page's own last frame before the window."""
    import cantools

    (tmp_path / "m.dbc").write_text(MUX_DBC)
    msg = cantools.database.load_file(str(tmp_path / "m.dbc")).get_message_by_name("Paged")
    lines = []
    for k in range(100):
        t = 0.01 * k + 0.0037
        if k == 49:
            data = bytes([7, 0, 0, 0, 0, 0, 0, 0])  # a multiplexer value the DBC does not know
        else:
            page = k % 2
            data = msg.encode({"Page": page, "A" if page == 0 else "B": round(10 + 100 * t + 50 * page, 2)})
        lines.append(f"({1.7e9 + t:.6f}) can0 200#{data.hex().upper()}")
    log = tmp_path / "m.log"
    log.write_text("\n".join(lines) + "\n")
    whole = decode_log(log, tmp_path / "m.dbc", all_signals=True)
    win = decode_log(log, tmp_path / "m.dbc", all_signals=True, start=0.5, stop=0.8, rate=10)
    tab = win.signals
    np.testing.assert_allclose(tab["time"], [0.5, 0.6, 0.7, 0.8])
    for col in ("Paged.A", "Paged.B"):
        t, v = whole.series[col]
        assert tab[col].notna().all(), (col, tab[col])
        np.testing.assert_allclose(tab[col], np.interp(tab["time"], t, v), rtol=1e-12)
