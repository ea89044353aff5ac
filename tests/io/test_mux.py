"""Multiplexed signals (issue 12): the writer encodes them, every resampling path uses only their own samples.

References: cantools decodes the written frames (independent of tcal's vectorised decoder); a multiplexed
signal on a grid equals np.interp of the frames that carried it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcal.toolkit.io.dbc import load_plan
from tcal.toolkit.io.decode import decode_frames, decode_log
from tcal.toolkit.io.frames import Frames
from tcal.toolkit.io.mapping import load_mapping
from tcal.toolkit.io.writer import write_log

REFERENCE = Path(__file__).resolve().parents[2] / "sample_logs"
MUX_CHANNELS = ("boom_head_pressure", "boom_rod_pressure", "bucket_head_pressure", "bucket_rod_pressure",
                "wheel_speed_fl", "wheel_speed_fr", "wheel_speed_rl", "wheel_speed_rr")
PA_CHANNELS = ("boom_head_pressure", "boom_rod_pressure", "bucket_head_pressure", "bucket_rod_pressure",
               "brake_pressure_fl", "brake_pressure_fr", "brake_pressure_rl", "brake_pressure_rr",
               "tc_valve_command_fl", "tc_valve_command_fr", "tc_valve_command_rl", "tc_valve_command_rr",
               "foot_brake_pressure")
_MUXED = {
    "CylinderPressures": ("BoomHeadPressure", "BoomRodPressure", "BucketHeadPressure", "BucketRodPressure",
                          '(0.01,0) [0|642.55] "bar"'),
    "WheelSpeeds": ("WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR", '(0.01,0) [-327.68|327.67] "rpm"'),
}


def write_mux_files(folder: Path) -> tuple[Path, Path]:
    """The reference DBC with the cylinder pressures and the wheel speeds multiplexed (as an OEM DBC sends them):
    page 0 carries the boom (front wheels), page 1 the bucket (rear wheels), one message id each."""
    lines = (REFERENCE / "reference_machine.dbc").read_text().splitlines()
    out: list[str] = []
    skip = False
    for line in lines:
        head = line.split()
        if head[:1] == ["BO_"] and head[2].rstrip(":") in _MUXED:
            a, b, c, d, unit = _MUXED[head[2].rstrip(":")]
            signed = "-" if "rpm" in unit else "+"
            out += [line, ' SG_ Page M : 0|8@1+ (1,0) [0|1] "" Vector__XXX']
            for page, names in ((0, (a, b)), (1, (c, d))):
                out += [f" SG_ {n} m{page} : {8 + 16 * j}|16@1{signed} {unit} Vector__XXX" for j, n in enumerate(names)]
            skip = True
            continue
        if skip and line.startswith(" SG_"):
            continue
        skip = False
        out.append(line)
    dbc = folder / "mux_machine.dbc"
    dbc.write_text("\n".join(out) + "\n")
    mapping = folder / "mux_map.toml"
    mapping.write_text((REFERENCE / "reference_map.toml").read_text())
    return dbc, mapping


def test_writer_sends_every_page_each_cycle_and_cantools_reads_it(tmp_path):
    import can
    import cantools

    dbc, mapping = write_mux_files(tmp_path)
    t = np.arange(0.0, 0.5, 0.005)
    table = pd.DataFrame({"time": t, "boom_head_pressure": 1e6 + 1e7 * t, "bucket_head_pressure": 5e6 - 4e6 * t,
                          "wheel_speed_fl": 3.0 + t, "wheel_speed_rl": 2.0 - t})
    log = tmp_path / "mux.blf"
    write_log(table, log, dbc=dbc, mapping=mapping)
    db = cantools.database.load_file(str(dbc))
    pages: dict[str, list[int]] = {"CylinderPressures": [], "WheelSpeeds": []}
    for msg in can.BLFReader(str(log)):
        m = db.get_message_by_frame_id(msg.arbitration_id)
        if m.name not in pages:
            continue
        d = m.decode(msg.data)
        pages[m.name].append(int(d["Page"]))
        if m.name == "CylinderPressures" and d["Page"] == 0:
            k = np.searchsorted(t, msg.timestamp - t[0] + 1e-12, side="right") - 1
            assert d["BoomHeadPressure"] == pytest.approx(table["boom_head_pressure"][k] / 1e5, abs=0.006)
            assert "BucketHeadPressure" not in d
    for name, seq in pages.items():
        assert seq[:4] == [0, 1, 0, 1], name  # each page once per cycle, in order
        assert abs(seq.count(0) - seq.count(1)) <= 1


def test_decode_rate_gives_finite_multiplexed_columns(tmp_path):
    dbc, mapping = write_mux_files(tmp_path)
    t = np.arange(0.0, 2.0, 0.005)
    scale = {c: 1e6 if c.endswith("pressure") else 1.0 for c in MUX_CHANNELS}  # Pa, rad/s
    table = pd.DataFrame({"time": t, **{c: scale[c] * (1.5 + np.sin(t + i)) for i, c in enumerate(MUX_CHANNELS)}})
    log = tmp_path / "mux.blf"
    write_log(table, log, dbc=dbc, mapping=mapping)
    res = decode_log(log, dbc, mapping, rate=100.0)
    sig = res.signals
    for c in MUX_CHANNELS:
        tc, _ = res.series[c]
        inside = (sig["time"] >= tc[0]) & (sig["time"] <= tc[-1])
        assert inside.sum() > 150
        col = sig.loc[inside, c].to_numpy()
        assert np.isfinite(col).all(), c
        truth = np.interp(sig.loc[inside, "time"], t, table[c])
        assert np.max(np.abs(col - truth)) < 0.02 * scale[c]  # zero-order hold at 100 Hz + quantisation


@st.composite
def mux_layouts(draw):
    """A message with a mux selector and 2–4 pages, each page 1–3 signals (random bit placement and scale)."""
    mux_len = draw(st.sampled_from([2, 4, 8]))
    mux_start = draw(st.sampled_from([0, 8, 56]))
    free = [b for b in range(0, 64, 8) if not (b <= mux_start < b + 8)]
    n_pages = draw(st.integers(2, 4))
    page_ids = sorted(draw(st.sets(st.integers(0, (1 << mux_len) - 1), min_size=n_pages, max_size=n_pages)))
    pages = []
    k = 0
    for pid in page_ids:
        n_sig = draw(st.integers(1, 3))
        starts = draw(st.permutations(free))[:n_sig]
        pages.append((pid, [(f"S{k + j}", int(s), draw(st.sampled_from([0.01, 0.1, 1.0])))
                            for j, s in enumerate(starts)]))
        k += n_sig
    rate = draw(st.sampled_from([10.0, 50.0, 100.0, 333.0]))
    order = draw(st.lists(st.integers(0, n_pages - 1), min_size=8, max_size=40))
    gaps = draw(st.lists(st.integers(1, 40), min_size=len(order), max_size=len(order)))
    return mux_len, mux_start, pages, rate, order, gaps


@given(mux_layouts())
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_random_mux_layouts_resample_from_own_samples(tmp_path_factory, layout):
    import cantools

    mux_len, mux_start, pages, rate, order, gaps = layout
    lines = ['VERSION ""', "", "NS_ :", "", "BS_:", "", "BU_: A", "", "BO_ 291 M: 8 A",
             f' SG_ Sel M : {mux_start}|{mux_len}@1+ (1,0) [0|{(1 << mux_len) - 1}] "" Vector__XXX']
    for pid, sigs in pages:
        for name, start, scale in sigs:
            lines.append(f' SG_ {name} m{pid} : {start}|8@1+ ({scale},0) [0|{255 * scale}] "" Vector__XXX')
    path = tmp_path_factory.mktemp("mux") / "m.dbc"
    path.write_text("\n".join(lines) + "\n")
    db = cantools.database.load_file(str(path))
    msg = db.get_message_by_name("M")
    times = np.cumsum(np.array(gaps) * 1e-3)
    data = np.zeros((len(order), 8), np.uint8)
    sent: dict[str, tuple[list[float], list[float]]] = {n: ([], []) for _, s in pages for n, _, _ in s}
    for i, p in enumerate(order):
        pid, sigs = pages[p]
        vals: dict[str, float] = {"Sel": pid}
        for j, (name, _, scale) in enumerate(sigs):
            vals[name] = ((i * 7 + j * 13) % 256) * scale
            sent[name][0].append(times[i])
            sent[name][1].append(vals[name])
        data[i] = np.frombuffer(msg.encode(vals, strict=False).ljust(8, b"\0"), np.uint8)
    n = len(order)
    frames = Frames(time=times, channel=np.zeros(n, np.int16), arbitration_id=np.full(n, 291, np.uint32),
                    is_extended=np.zeros(n, bool), dlc=np.full(n, 8, np.uint8), data=data, is_fd=np.zeros(n, bool))
    plan = load_plan(path)
    mapping_path = path.with_suffix(".toml")
    mapping_path.write_text("[channels]\n" + "".join(f'{c} = {{ signal = "M.{n}", unit = "bar" }}\n'
                                                     for c, n in zip(PA_CHANNELS, sent, strict=False)))
    mapping = load_mapping(mapping_path, plan)
    res = decode_frames(frames, plan, mapping, rate=rate)
    sig = res.signals
    grid = sig["time"].to_numpy()
    for cmap in mapping:
        ts = np.asarray(sent[cmap.signal][0]) - times[0]  # decoded time runs from the first frame
        vs = np.asarray(sent[cmap.signal][1]) * 1e5  # bar → Pa
        col = sig[cmap.channel].to_numpy()
        if ts.size == 0:  # a page never sent: no value anywhere
            assert not np.isfinite(col).any()
            continue
        inside = (grid >= ts[0] - 1e-12) & (grid <= ts[-1] + 1e-12)
        assert np.isfinite(col[inside]).all()
        assert not np.isfinite(col[~inside]).any()
        np.testing.assert_allclose(col[inside], np.interp(grid[inside], ts, vs), rtol=1e-9, atol=1e-6)


# ------------------------------------------------------------------ every command that reads a log, on a mux DBC


@pytest.fixture(scope="module")
def mux_logs(tmp_path_factory):
    """A push and a drive cycle written through the multiplexed DBC and through the reference DBC."""
    from tcal.toolkit.synth.runs import synth_table

    d = tmp_path_factory.mktemp("muxlogs")
    dbc, mapping = write_mux_files(d)
    out = {"dbc": dbc, "map": mapping}
    for name in ("push-high-mu", "drive-cycle"):
        table, truth, _, _ = synth_table(name, seed=0)
        out[name] = (d / f"{name}_mux.blf", d / f"{name}_ref.blf", truth)
        write_log(table, out[name][0], dbc=dbc, mapping=mapping, seed=1)
        write_log(table, out[name][1], seed=1)
    return out


def _run(args):
    import json

    from click.testing import CliRunner

    from tcal.cli.main import cli

    r = CliRunner().invoke(cli, [*map(str, args), "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)


def test_decode_rate_cli_on_mux_log(mux_logs, tmp_path):
    mux, _, _ = mux_logs["push-high-mu"]
    out = tmp_path / "sig.csv"
    _run(["decode", mux, "--dbc", mux_logs["dbc"], "--map", mux_logs["map"], "--rate", 100, "-o", out])
    sig = pd.read_csv(out)
    for c in MUX_CHANNELS:
        assert sig[c].iloc[2:-2].notna().all(), c


def test_estimate_force_and_validate_on_mux_log_match_the_plain_dbc(mux_logs, tmp_path):
    opts = ["--dbc", mux_logs["dbc"], "--map", mux_logs["map"]]
    mux, ref, _ = mux_logs["push-high-mu"]
    cal = REFERENCE / "reference_force_cal.json"
    _run(["estimate-force", mux, "--cal", cal, "-o", tmp_path / "mux.csv", *opts])
    _run(["estimate-force", ref, "--cal", cal, "-o", tmp_path / "ref.csv"])
    a, b = pd.read_csv(tmp_path / "mux.csv"), pd.read_csv(tmp_path / "ref.csv")
    fa = np.interp(b["time"], a["time"], a["push_force"])
    assert np.isfinite(a["push_force"]).all()
    # the bucket page arrives one cycle later at the boom rows (held, as on the machine): equal up to that lag
    assert np.sqrt(np.mean((fa - b["push_force"]) ** 2)) < 0.03 * b["push_force"].max()
    mux, ref, _ = mux_logs["drive-cycle"]
    vm, vr = _run(["validate", mux, *opts]), _run(["validate", ref])
    assert set(vm["channels"]) == set(vr["channels"]) >= {"vehicle_speed", "wheel_speed_rr"}
    for ch, m in vr["channels"].items():
        assert vm["channels"][ch]["fit_pct"] == pytest.approx(m["fit_pct"], abs=1.0), ch


def test_replay_on_mux_log(mux_logs):
    mux, _, truth = mux_logs["push-high-mu"]
    d = _run(["replay", mux, "--dbc", mux_logs["dbc"], "--map", mux_logs["map"], "--no-rerun"])
    g = truth["traction_gain_true"]
    assert abs(d["traction_gain"] - g) <= 0.08
    assert d["traction_gain_ci95"][0] <= g <= d["traction_gain_ci95"][1]
