"""CLI conventions: results on stdout, "wrote …" on stderr; --json errors are one JSON object on stdout."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers import run_cli

from tcal.cli.common import human_table

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs"


def test_decode_wrote_goes_to_stderr(tmp_path: Path, capsys) -> None:
    out = tmp_path / "d.csv"
    code, stdout, stderr = run_cli(["decode", str(SAMPLES / "push_high_mu.blf"), "-o", str(out)], capsys)
    assert code == 0 and f"wrote {out}" in stderr and "wrote" not in stdout
    assert "frames 7701" in stdout


def test_fit_tire_wrote_goes_to_stderr(tmp_path: Path, capsys) -> None:
    fit = tmp_path / "fit.json"
    code, stdout, stderr = run_cli(["fit-tire", str(SAMPLES / "tyre_test.csv"), "-o", str(fit)], capsys)
    assert code == 0 and f"wrote {fit}" in stderr and "wrote" not in stdout
    assert "surface high_mu" in stdout and "{" not in stdout  # no raw dict


@pytest.mark.parametrize("argv, needle", [
    (["decode", "missing.blf", "-o", "x.parquet", "--json"], "missing.blf: no such file"),
    (["fit-tire", "missing.csv", "--json"], "missing.csv"),
    (["info", "missing.blf", "--json"], "missing.blf: no such file"),
    (["decode", "--no-such-option", "--json"], "No such option"),
])
def test_json_errors_are_one_object_on_stdout(argv: list[str], needle: str, capsys, tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    code, stdout, stderr = run_cli(argv, capsys)
    d = json.loads(stdout)  # exactly one object, nothing else
    assert code == 2 and d["exit_code"] == 2 and needle in d["error"]
    assert len(stderr.strip().splitlines()) == 1 and needle in stderr


def test_error_without_json_keeps_stdout_empty(capsys, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    code, stdout, stderr = run_cli(["info", "missing.blf"], capsys)
    assert code == 2 and stdout == "" and "no such file" in stderr


def test_human_table_rounds_floats() -> None:
    text = human_table({"t_contact_s": 0.9400000000000001, "surface": {"B": 3.18, "C": 1.5546}})
    assert "0.9400000000000001" not in text and "0.94" in text and "B 3.18, C 1.5546" in text
