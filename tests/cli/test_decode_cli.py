"""`tcal decode` through click: outputs, --json keys, --list, and one-line exit-2 errors on bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from helpers import run_cli

from tcal.cli.main import cli
from tcal.toolkit.io.mapping import CANONICAL
from tcal.toolkit.io.writer import write_log

ROOT = Path(__file__).resolve().parents[2]
REF_DBC = ROOT / "sample_logs" / "reference_machine.dbc"
REF_MAP = ROOT / "sample_logs" / "reference_map.toml"


@pytest.fixture(scope="module")
def blf(tmp_path_factory) -> Path:
    t = np.arange(0.0, 2.0, 0.005)
    df = pd.DataFrame({"time": t, "vehicle_speed": 1.5 + 0.0 * t, "wheel_speed_fl": 4.0 * np.ones_like(t),
                       "boom_head_pressure": 1.0e7 * np.ones_like(t)})
    p = tmp_path_factory.mktemp("logs") / "run.blf"
    write_log(df, p)
    return p


def test_decode_csv_json_keys(blf: Path, tmp_path: Path) -> None:
    out = tmp_path / "o.csv"
    r = CliRunner().invoke(cli, ["decode", str(blf), "--dbc", str(REF_DBC), "--map", str(REF_MAP), "-o", str(out),
                                 "--json"])
    assert r.exit_code == 0, r.output
    js = json.loads(r.stdout)
    for k in ("frames", "decoded", "unknown_id", "errors", "duration_s", "channels"):
        assert k in js
    assert js["channels"] == list(CANONICAL)
    assert js["frames"] == js["decoded"] == 3 * 200  # 3 messages at 100 Hz for 2 s
    df = pd.read_csv(out)
    assert list(df.columns) == ["time", *CANONICAL]
    assert df["vehicle_speed"].dropna().to_numpy() == pytest.approx(1.5)
    assert df["boom_head_pressure"].dropna().to_numpy() == pytest.approx(1.0e7)


def test_decode_parquet_with_rate_and_defaults(blf: Path, tmp_path: Path) -> None:
    out = tmp_path / "o.parquet"
    r = CliRunner().invoke(cli, ["decode", str(blf), "-o", str(out), "--rate", "10"])
    assert r.exit_code == 0, r.output
    assert "decoded 600" in r.stdout
    df = pd.read_parquet(out)
    assert len(df) == 20
    np.testing.assert_allclose(df["time"], np.arange(20) / 10)
    assert np.all(np.abs(df["wheel_speed_fl"].dropna() - 4.0) < 0.002)


def test_decode_list() -> None:
    r = CliRunner().invoke(cli, ["decode", "--list", "--dbc", str(REF_DBC), "--json"])
    assert r.exit_code == 0
    msgs = {m["message"]: m for m in json.loads(r.stdout)["messages"]}
    assert msgs["EEC1"]["pgn"] == "0xF004" and msgs["EEC1"]["cycle_time_s"] == 0.05
    assert "EngineSpeed" in [s["name"] for s in msgs["EEC1"]["signals"]]
    human = CliRunner().invoke(cli, ["decode", "--list"])
    assert "WheelSpeeds" in human.stdout and "rpm" in human.stdout


def test_help_has_example() -> None:
    r = CliRunner().invoke(cli, ["decode", "--help"])
    assert "Example:" in r.stdout and "--keep-going" in r.stdout


def _bad_files(tmp_path: Path, blf: Path) -> dict[str, list[str]]:
    bad_dbc = tmp_path / "bad.dbc"
    bad_dbc.write_text('VERSION ""\nBO_ 100 M: 8 X\n SG_ A : 0|8@1+ (1,0) [0|1] "" X\n SG_ B : 0|x@1+\n')
    missing_sig = tmp_path / "m1.toml"
    missing_sig.write_text('[channels]\nvehicle_speed = "GroundSpeed.NoSuchSignal"\n')
    bad_unit = tmp_path / "m2.toml"
    bad_unit.write_text('[channels]\nvehicle_speed = { signal = "GroundSpeed.RadarSpeed", unit = "blorps" }\n')
    trunc = tmp_path / "trunc.blf"
    data = blf.read_bytes()
    trunc.write_bytes(data[: len(data) // 2])
    wrong_log = tmp_path / "run.xyz"
    wrong_log.write_bytes(data)
    out = str(tmp_path / "o.csv")
    return {
        "no such file": [str(tmp_path / "none.blf"), "-o", out],
        "must end in": [str(blf), "-o", str(tmp_path / "o.xlsx")],
        "suffix": [str(wrong_log), "-o", out],
        "cannot parse DBC": [str(blf), "--dbc", str(bad_dbc), "-o", out],
        "NoSuchSignal": [str(blf), "--dbc", str(REF_DBC), "--map", str(missing_sig), "-o", out],
        "blorps": [str(blf), "--dbc", str(REF_DBC), "--map", str(bad_unit), "-o", out],
        "trunc": [str(trunc), "-o", out],
    }


def test_bad_input_is_one_line_exit_2(blf: Path, tmp_path: Path, capsys) -> None:
    for needle, args in _bad_files(tmp_path, blf).items():
        code, out, err = run_cli(["decode", *args], capsys)
        assert code == 2, (needle, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], (needle, err)
        assert "Traceback" not in err and out == ""
    assert not (tmp_path / "o.csv").exists()


def test_keep_going_keeps_data_before_the_fault(blf: Path, tmp_path: Path, capsys) -> None:
    args = _bad_files(tmp_path, blf)["trunc"]
    code, out, err = run_cli(["decode", *args, "--keep-going", "--json"], capsys)
    assert code == 0, err
    js = json.loads(out)
    assert 0 < js["decoded"] < 600 and js["errors"] == 0
    assert any("trunc" in n for n in js["notes"])
    df = pd.read_csv(tmp_path / "o.csv")
    assert len(df) == js["decoded"] and df["vehicle_speed"].dropna().to_numpy() == pytest.approx(1.5)


def test_real_bad_message_length_dbc_is_one_line(capsys) -> None:
    bad = ROOT / ".." / "shared" / "realdata" / "can" / "cantools" / "bad_message_length.dbc"
    if not bad.exists():
        pytest.skip("realdata not available")
    code, out, err = run_cli(["decode", "--list", "--dbc", str(bad)], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "bad_message_length.dbc" in err and "does not fit" in err


def test_format_option_reads_an_unknown_suffix(tmp_path: Path) -> None:
    src = ROOT / ".." / "shared" / "realdata" / "can" / "pretty_j1939" / "tests_candump.log"
    if not src.exists():
        pytest.skip("realdata not available")
    odd = tmp_path / "capture.dat"
    odd.write_bytes(src.read_bytes())
    dbc = src.parents[1] / "css-electronics" / "CSS-Electronics-SAE-J1939-DEMO.dbc"
    mp = tmp_path / "m.toml"
    mp.write_text('[channels]\nengine_speed = "EEC1.EngineSpeed"\n')
    out = tmp_path / "o.csv"
    r = CliRunner().invoke(cli, ["decode", str(odd), "--format", "candump", "--dbc", str(dbc), "--map", str(mp),
                                 "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["decoded"] == 1
    assert pd.read_csv(out)["engine_speed"].tolist() == pytest.approx([0x1448 * 0.125 * 2 * np.pi / 60])
