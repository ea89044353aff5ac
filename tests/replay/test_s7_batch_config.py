"""`tcal batch` resolves each log's settings as its single command does (tcal.toml), checks a --map's structure up
front, leaves non-CAN CSVs out of a folder search, and counts validate's warnings."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import can
import pandas as pd
import pytest
from helpers import run_cli

from tcal.replay.batch import collect_logs, headline

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
LOG = "push_high_mu.blf"


@pytest.fixture(autouse=True)
def _config_on(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("TCAL_NO_CONFIG", raising=False)


def _folder(root: Path, name: str, toml: str | None = None, log: str = LOG) -> Path:
    d = root / name
    d.mkdir(parents=True)
    shutil.copy(SAMPLES / log, d / log)
    if toml is not None:
        (d / "tcal.toml").write_text(toml, encoding="utf-8")
    return d


def _json(argv: list[str], capsys) -> tuple[int, dict, str]:
    code, out, err = run_cli(argv, capsys)
    return code, (json.loads(out) if out.strip().startswith("{") else {}), err


def _table(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "batch.parquet").set_index("name")


def _small_map(path: Path, channels: tuple[str, ...]) -> None:
    """A copy of the reference map with only `channels`."""
    lines = (SAMPLES / "reference_map.toml").read_text(encoding="utf-8").splitlines()
    keep = [ln for ln in lines if ln.split("=")[0].strip() in channels]
    path.write_text("[channels]\n" + "\n".join(keep) + "\n", encoding="utf-8")


# ------------------------------------------------------------------------------------------ 1. tcal.toml


def test_batch_decode_takes_each_logs_tcal_toml_and_its_content_in_the_resume_key(tmp_path, capsys, monkeypatch):
    root = tmp_path / "logs"
    a = _folder(root, "a", '[defaults]\nmap = "small_map.toml"\n')
    _small_map(a / "small_map.toml", ("vehicle_speed", "drive_torque"))
    _folder(root, "b")  # no tcal.toml: the reference map
    code, single, _ = _json(["decode", str(a / LOG), "-o", str(tmp_path / "single.parquet"), "--json"], capsys)
    assert code == 0 and len(single["channels"]) == 2
    code, _, _ = _json(["batch", "decode", str(root), "-o", str(tmp_path / "out"), "--json"], capsys)
    t = _table(tmp_path / "out")
    assert code == 0 and t.loc[f"a/{LOG}", "n_channels"] == 2
    assert t.loc[f"b/{LOG}", "n_channels"] > 20
    assert t.loc[f"a/{LOG}", "rows"] == single["rows"]
    # the map named by tcal.toml is part of the key: editing it redoes that log only
    _small_map(a / "small_map.toml", ("vehicle_speed", "drive_torque", "engine_speed"))
    _json(["batch", "decode", str(root), "-o", str(tmp_path / "out"), "--json"], capsys)
    t = _table(tmp_path / "out")
    assert t.loc[f"a/{LOG}", "status"] == "ok" and t.loc[f"a/{LOG}", "n_channels"] == 3
    assert t.loc[f"b/{LOG}", "status"] == "skipped"
    # TCAL_NO_CONFIG=1: no lookup, as for the single commands
    monkeypatch.setenv("TCAL_NO_CONFIG", "1")
    _json(["batch", "decode", str(root), "-o", str(tmp_path / "off"), "--json"], capsys)
    assert _table(tmp_path / "off").loc[f"a/{LOG}", "n_channels"] == t.loc[f"b/{LOG}", "n_channels"]
    # a flag wins over tcal.toml
    monkeypatch.delenv("TCAL_NO_CONFIG")
    _json(["batch", "decode", str(a), "-o", str(tmp_path / "flag"), "--map", str(SAMPLES / "reference_map.toml"),
           "--json"], capsys)
    assert _table(tmp_path / "flag").loc[LOG, "n_channels"] == t.loc[f"b/{LOG}", "n_channels"]


def test_batch_replay_agrees_with_single_replay_under_tcal_toml(tmp_path, capsys):
    heavy = (SAMPLES / "reference_machine.toml").read_text(encoding="utf-8")
    assert "mass = " in heavy
    d = _folder(tmp_path, "c", '[defaults]\nmachine = "heavy.toml"\ncontroller = "ctl.toml"\n')
    (d / "heavy.toml").write_text("\n".join("mass = 4500.0" if ln.startswith("mass = ") else ln
                                            for ln in heavy.splitlines()) + "\n", encoding="utf-8")
    (d / "ctl.toml").write_text("[controller]\nsetpoint0 = 0.25\n", encoding="utf-8")
    code, single, _ = _json(["replay", str(d / LOG), "--no-rerun", "--json"], capsys)
    assert code == 0
    code, _, _ = _json(["batch", "replay", str(d), "-o", str(tmp_path / "out"), "--json"], capsys)
    row = _table(tmp_path / "out").loc[LOG]
    assert code == 0 and row["status"] == "ok"
    report = json.loads((tmp_path / "out" / f"{LOG}.json").read_text(encoding="utf-8"))
    for k in ("traction_gain", "baseline_force_N", "predicted_force_N", "kappa_setpoint_final"):
        assert report[k] == single[k] and row[k] == single[k]
    # the flag wins: the reference machine and κ0 give another result
    code, _, _ = _json(["batch", "replay", str(d), "-o", str(tmp_path / "flag"), "--machine",
                        str(SAMPLES / "reference_machine.toml"), "--setpoint0", "0.4", "--json"], capsys)
    assert code == 0 and _table(tmp_path / "flag").loc[LOG, "baseline_force_N"] != single["baseline_force_N"]


def test_tcal_toml_naming_a_missing_file_fails_that_log_as_the_single_command(tmp_path, capsys):
    root = tmp_path / "logs"
    bad = _folder(root, "bad", '[defaults]\nmachine = "nomachine.toml"\n')
    _folder(root, "good")
    code, _, single_err = _json(["decode", str(bad / LOG), "-o", str(tmp_path / "x.parquet")], capsys)
    assert code == 2 and "nomachine.toml" in single_err
    code, summary, _ = _json(["batch", "decode", str(root), "-o", str(tmp_path / "out"), "--json"], capsys)
    t = _table(tmp_path / "out")
    assert code == 1 and summary["failed"] == 1 and t.loc[f"good/{LOG}", "status"] == "ok"
    err = t.loc[f"bad/{LOG}", "error"]
    assert t.loc[f"bad/{LOG}", "status"] == "failed" and err in single_err and "no such file" in err


def test_batch_estimate_force_takes_cal_from_tcal_toml_and_needs_one(tmp_path, capsys):
    root = tmp_path / "logs"
    withcal = _folder(root, "cal", '[defaults]\ncal = "cal.json"\n')
    shutil.copy(SAMPLES / "reference_force_cal.json", withcal / "cal.json")
    nocal = _folder(root, "nocal")
    code, single, _ = _json(["estimate-force", str(withcal / LOG), "-o", str(tmp_path / "f.csv"), "--json"], capsys)
    assert code == 0
    code, _, _ = _json(["batch", "estimate-force", str(withcal), "-o", str(tmp_path / "out"), "--json"], capsys)
    row = _table(tmp_path / "out").loc[LOG]
    assert code == 0 and row["status"] == "ok" and row["push_force_max_N"] == single["push_force_max_N"]
    # no log has a calibration: bad input before anything is created
    code, _, err = _json(["batch", "estimate-force", str(nocal), "-o", str(tmp_path / "none")], capsys)
    assert code == 2 and "missing --cal" in err and not (tmp_path / "none").exists() and "Traceback" not in err
    # one of two has none: that log fails with the single command's message
    code, _, _ = _json(["batch", "estimate-force", str(root), "-o", str(tmp_path / "mixed"), "--json"], capsys)
    t = pd.read_parquet(tmp_path / "mixed" / "batch.parquet").set_index("log")
    assert code == 1 and t.loc[str(withcal / LOG), "status"] == "ok"
    assert t.loc[str(nocal / LOG), "status"] == "failed" and "missing --cal" in t.loc[str(nocal / LOG), "error"]


# --------------------------------------------------------------------------------------- 2. --map structure


@pytest.mark.parametrize("body, needle", [
    ('[channels]\nvehicle_speed = "GroundSpeed.RadarSpeed"\n[extra]\nx = 1\n', "unknown section [extra]"),
    ('[channels]\nspeed = "GroundSpeed.RadarSpeed"\n', "unknown channel 'speed'"),
    ('[channels]\nvehicle_speed = "RadarSpeed"\n', "signal must be \"Message.Signal\""),
    ('[channels]\nvehicle_speed = { signal = "GroundSpeed.RadarSpeed", scale = 0 }\n', "scale must not be 0"),
])
def test_batch_map_without_dbc_is_checked_before_anything(body, needle, tmp_path, capsys):
    d = _folder(tmp_path, "logs")
    bad = tmp_path / "bad_map.toml"
    bad.write_text(body, encoding="utf-8")
    code, _, err = _json(["batch", "decode", str(d), "--map", str(bad), "-o", str(tmp_path / "out")], capsys)
    assert code == 2 and needle in err and "bad_map.toml" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------------------- 3. foreign CSVs


def _can_csv(path: Path) -> None:
    with can.CSVWriter(str(path)) as w:
        for i in range(3):
            w.on_message_received(can.Message(timestamp=0.01 * i, arbitration_id=0x100, data=[1, 2, i]))


def test_folder_search_skips_a_csv_that_is_not_can_frames_but_a_named_one_is_taken(tmp_path):
    d = _folder(tmp_path, "logs")
    shutil.copy(SAMPLES / "tyre_test.csv", d / "tyre_test.csv")
    _can_csv(d / "frames.csv")
    names = [r.name for r in collect_logs([d])]
    assert names == ["frames.csv", LOG]
    assert [r.name for r in collect_logs([d / "tyre_test.csv"])] == ["tyre_test.csv"]


def test_decoding_a_non_can_csv_says_so_in_words(tmp_path, capsys):
    code, _, err = _json(["decode", str(SAMPLES / "tyre_test.csv"), "-o", str(tmp_path / "t.parquet")], capsys)
    assert code == 2 and "Traceback" not in err and "ValueError" not in err
    assert "tyre_test.csv: not a CAN-frame CSV (header 'surface,slip_ratio,fx,fz'; expected" in err
    assert not (tmp_path / "t.parquet").exists()


def test_a_folder_search_of_sample_logs_takes_the_logs_and_not_the_tyre_table():
    names = [r.name for r in collect_logs([SAMPLES])]
    assert LOG in names and "tyre_test.csv" not in names
    assert sorted(names) == sorted(p.name for p in SAMPLES.glob("*.blf"))


# ----------------------------------------------------------------------------------- 4. validate warnings


def test_validate_headline_counts_warnings():
    assert headline("validate", {"warnings": ["a", "b"]})["n_warnings"] == 2.0
    assert headline("validate", {})["n_warnings"] == 0.0


def test_batch_validate_row_has_the_single_commands_warning_count(tmp_path, capsys):
    d = _folder(tmp_path, "logs")
    code, single, _ = _json(["validate", str(d / LOG), "--json"], capsys)
    assert code == 0 and len(single["warnings"]) >= 1  # a pile push: fit % below 0
    code, _, _ = _json(["batch", "validate", str(d), "-o", str(tmp_path / "out"), "--json"], capsys)
    assert code == 0 and _table(tmp_path / "out").loc[LOG, "n_warnings"] == len(single["warnings"])


def test_surface_with_the_tire_from_tcal_toml_runs_and_without_any_tire_is_exit_2(tmp_path, capsys):
    fit = tmp_path / "fit.json"
    code, _, _ = _json(["fit-tire", str(SAMPLES / "tyre_test.csv"), "-o", str(fit), "--json"], capsys)
    assert code == 0
    name = json.loads(fit.read_text(encoding="utf-8"))["surfaces"][-1]  # low_mu: not the default surface
    d = _folder(tmp_path, "with", f'[defaults]\ntire = "{fit}"\n')
    code, single, _ = _json(["validate", str(d / LOG), "--surface", name, "--json"], capsys)
    assert code == 0
    code, _, _ = _json(["batch", "validate", str(d), "--surface", name, "-o", str(tmp_path / "out"), "--json"],
                       capsys)
    row = _table(tmp_path / "out").loc[LOG]
    assert code == 0 and row["fit_pct_mean"] == single["overall"]["fit_pct_mean"]
    bare = _folder(tmp_path, "bare")
    code, _, err = _json(["batch", "validate", str(bare), "--surface", name, "-o", str(tmp_path / "no")], capsys)
    assert code == 2 and "no --tire was given" in err and not (tmp_path / "no").exists()
