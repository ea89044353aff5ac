"""tcal.toml discovery and precedence: flag > nearest tcal.toml (paths relative to it) > command default."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from tcal.cli.main import cli
from tcal.toolkit.config import config_values, find_config, load_config, resolve_settings
from tcal.toolkit.errors import TcalError

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


@pytest.fixture()
def project(tmp_path: Path) -> Path:
    """proj/tcal.toml (dbc, tz) with proj/a/b/run.blf below it and proj/a/tcal.toml (machine) in between."""
    (tmp_path / "proj" / "a" / "b").mkdir(parents=True)
    (tmp_path / "proj" / "m.dbc").write_text("VERSION \"\"\n")
    (tmp_path / "proj" / "tcal.toml").write_text('[defaults]\ndbc = "m.dbc"\ntz = "Europe/Stockholm"\n')
    (tmp_path / "proj" / "a" / "b" / "run.blf").write_bytes(b"")
    return tmp_path / "proj"


def test_nearest_file_wins_and_paths_are_relative_to_it(project: Path) -> None:
    log = project / "a" / "b" / "run.blf"
    assert find_config(log) == project / "tcal.toml"
    s = resolve_settings(log)
    assert s["dbc"].value == str(project / "m.dbc") and s["dbc"].source == "tcal.toml"
    assert s["tz"].value == "Europe/Stockholm" and s["map"].source == "unset"
    (project / "a" / "mach.toml").write_text("")
    (project / "a" / "tcal.toml").write_text('[defaults]\nmachine = "mach.toml"\n')
    s = resolve_settings(log)
    assert find_config(log) == project / "a" / "tcal.toml"
    assert s["machine"].value == str(project / "a" / "mach.toml")
    assert s["dbc"].source == "unset"  # not merged with the file further up (the ruff convention)


def test_flag_overrides_file(project: Path) -> None:
    log = project / "a" / "b" / "run.blf"
    s = resolve_settings(log, {"dbc": "other.dbc", "tz": None})
    assert (s["dbc"].value, s["dbc"].source) == ("other.dbc", "flag")
    assert s["tz"].source == "tcal.toml"
    assert config_values(log, dbc=None, tz="UTC", rate=5.0) == {"dbc": str(project / "m.dbc"), "tz": "UTC",
                                                                 "rate": 5.0}


def test_defaults_are_reference_files_next_to_the_log(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TCAL_NO_CONFIG", "1")
    s = resolve_settings(SAMPLES / "push_high_mu.blf", with_defaults=True)
    assert s["dbc"].source == "next to the log" and Path(s["dbc"].value) == SAMPLES / "reference_machine.dbc"
    log = tmp_path / "x.blf"
    assert resolve_settings(log, with_defaults=True)["cal"].source == "built in"


@pytest.mark.parametrize("text, needle", [
    ('[defaults]\ndbcc = "x.dbc"\n', "unknown key 'dbcc'"),
    ('[defaults]\ndbc = "missing.dbc"\n', "no such file"),
    ('[defaults]\ntz = 3\n', "must be a non-empty string"),
    ('[other]\nx = 1\n', "unknown table"),
    ('[defaults\n', "cannot parse"),
])
def test_bad_config_names_the_file(tmp_path: Path, text: str, needle: str) -> None:
    cfg = tmp_path / "tcal.toml"
    cfg.write_text(text)
    with pytest.raises(TcalError, match=needle) as exc:
        load_config(cfg)
    assert str(cfg) in str(exc.value)


def test_shipped_sample_config_and_cli(project: Path) -> None:
    assert find_config(SAMPLES / "push_high_mu.blf") == SAMPLES / "tcal.toml"
    assert set(load_config(SAMPLES / "tcal.toml")) == {"dbc", "map", "machine", "cal"}
    r = CliRunner().invoke(cli, ["config", str(project / "a" / "b" / "run.blf"), "--tz", "UTC", "--json"])
    # the fixture's DBC is a stub without messages: given without a map, nothing in it maps to a channel —
    # config lists that as the map's problem (exit 2); the rest is clean
    assert r.exit_code == 2, r.output
    d = json.loads(r.stdout)
    assert "canonical" in d["settings"]["map"]["problem"] and d["problems"] == 1
    assert d["config"] == str(project / "tcal.toml")
    assert d["settings"]["tz"] == {"value": "UTC", "source": "flag", "where": None, "problem": None,
                                      "warnings": []}
    assert d["settings"]["dbc"]["source"] == "tcal.toml"
    assert d["settings"]["machine"]["source"] == "built in"


def test_commands_take_their_defaults_from_the_log_folder(tmp_path: Path) -> None:
    """decode: a tcal.toml naming a DBC that matches nothing makes the decode fail on that DBC; --dbc wins."""
    import shutil

    real = Path("/work/shared/realdata/can/cantools/motohawk.dbc")
    if not real.is_file():
        pytest.skip("realdata not present")
    log = tmp_path / "run.blf"
    shutil.copy(SAMPLES / "push_high_mu.blf", log)
    shutil.copy(real, tmp_path / "other.dbc")
    (tmp_path / "tcal.toml").write_text('[defaults]\ndbc = "other.dbc"\n')
    r = CliRunner().invoke(cli, ["decode", str(log), "-o", str(tmp_path / "o.parquet"), "--json"])
    assert r.exit_code != 0 and "other.dbc" in str(r.exception)
    r = CliRunner().invoke(cli, ["decode", str(log), "--dbc", str(SAMPLES / "reference_machine.dbc"),
                                 "--map", str(SAMPLES / "reference_map.toml"), "-o", str(tmp_path / "o.parquet"),
                                 "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["frames"] == 7701
    r = CliRunner().invoke(cli, ["info", str(log), "--json"])
    assert r.exit_code == 0 and json.loads(r.stdout)["dbc"] == str(tmp_path / "other.dbc")


def test_an_unknown_time_zone_in_tcal_toml_names_the_file(tmp_path: Path) -> None:
    cfg = tmp_path / "tcal.toml"
    cfg.write_text('[defaults]\ntz = "Nowhere/X"\n')
    with pytest.raises(TcalError, match=r"tcal\.toml.*tz = 'Nowhere/X': unknown time zone"):
        load_config(cfg)
    cfg.write_text('[defaults]\ntz = "Europe/Stockholm"\n')
    assert load_config(cfg) == {"tz": "Europe/Stockholm"}
