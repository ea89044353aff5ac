"""`tcal batch` checks its options and shared inputs before it creates OUT_DIR or starts a log (audit 7, item 7),
and each sub-command's --help has its own example (item 19)."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pandas as pd
import pytest
from helpers import run_cli

from tcal.cli.cmd_batch import batch

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs"
CAL = SAMPLES / "reference_force_cal.json"


@pytest.fixture()
def logs(tmp_path: Path) -> Path:
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copy(SAMPLES / "push_high_mu.blf", folder / "a.blf")
    shutil.copy(SAMPLES / "push_low_mu.blf", folder / "b.blf")
    return folder


def _files(tmp_path: Path) -> dict[str, Path]:
    """Broken shared inputs, one per kind."""
    machine = (SAMPLES / "reference_machine.toml").read_text()
    neg = tmp_path / "negmass.toml"
    neg.write_text(machine.replace("mass = 3600.0", "mass = -3600.0", 1))
    other = tmp_path / "other.toml"
    other.write_text(machine.replace('name = "reference"', 'name = "other"', 1))
    half_cal = tmp_path / "half_cal.json"
    text = CAL.read_text()
    half_cal.write_text(text[: len(text) // 2])
    bad_dbc = tmp_path / "bad.dbc"
    bad_dbc.write_text("this is not a DBC ((( @@@\n")
    bad_map = tmp_path / "bad_map.toml"
    bad_map.write_text('[channels]\ndrive_torq = "EEC1.EngineTorque"\n')
    bad_fit = tmp_path / "bad_fit.json"
    bad_fit.write_text('{"B": 10, "C": ')
    return {"negmass": neg, "other": other, "half_cal": half_cal, "bad_dbc": bad_dbc, "bad_map": bad_map,
            "bad_fit": bad_fit}


CASES = [
    (["replay", "--setpoint0", "nan"], "--setpoint0"),
    (["replay", "--setpoint0", "-1"], "--setpoint0"),
    (["replay", "--setpoint0", "1.5"], "--setpoint0"),
    (["decode", "--rate", "-1"], "--rate"),
    (["decode", "--rate", "nan"], "--rate"),
    (["decode", "--start", "5", "--stop", "1"], "--start (5 s) must be before --stop (1 s)"),
    (["decode", "--tz", "Nowhere/X"], "Nowhere/X"),
    (["replay", "--machine", "{negmass}"], "negmass.toml: [chassis] mass must be > 0"),
    (["replay", "--cal", "{half_cal}"], "half_cal.json"),
    (["estimate-force", "--cal", "{half_cal}"], "half_cal.json"),
    (["estimate-force", "--cal", str(CAL), "--machine", "{other}"], "calibrated for machine"),
    (["replay", "--cal", "{tmp}/missing.json"], "missing.json"),
    (["decode", "--dbc", "{bad_dbc}"], "bad.dbc"),
    (["decode", "--dbc", str(SAMPLES / "reference_machine.dbc"), "--map", "{bad_map}"], "unknown channel"),
    (["replay", "--tire", "{bad_fit}"], "bad_fit.json"),
    (["validate", "--tire", "{bad_fit}"], "bad_fit.json"),
    (["replay", "--workers", "0"], "--workers"),
    (["decode", "--workers", "-2"], "--workers"),
]


@pytest.mark.parametrize("argv, needle", CASES)
def test_bad_options_exit_2_before_anything_is_created(argv: list[str], needle: str, logs: Path, tmp_path: Path,
                                                       capsys) -> None:
    files = {k: str(v) for k, v in _files(tmp_path).items()}
    out = tmp_path / "out"
    args = [a.format(tmp=tmp_path, **files) for a in argv]
    code, stdout, stderr = run_cli(["batch", args[0], str(logs), "-o", str(out), *args[1:]], capsys)
    lines = stderr.strip().splitlines()
    assert code == 2, stderr
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in stderr, stderr
    assert "to run" not in stderr and stdout == ""
    assert not out.exists()  # before: OUT_DIR with every log failed (exit 1)


def test_bad_option_under_json_is_one_error_object(logs: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    code, stdout, stderr = run_cli(["batch", "replay", str(logs), "-o", str(out), "--setpoint0", "nan", "--json"],
                                   capsys)
    d = json.loads(stdout)
    assert code == 2 and d["exit_code"] == 2 and "--setpoint0" in d["error"] and not out.exists()


def test_dask_without_the_extra_says_so_before_anything(logs: Path, tmp_path: Path, capsys,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # `import distributed` raises ImportError
    out = tmp_path / "out"
    code, stdout, stderr = run_cli(["batch", "decode", str(logs), "-o", str(out), "--dask", "tcp://127.0.0.1:1"],
                                   capsys)
    assert code == 2 and stderr.strip().splitlines() == ["tcal: error: --dask needs the optional extra: pip install "
                                                          "'tcal[dask]'"]
    assert stdout == "" and not out.exists()


def test_good_shared_inputs_still_run(logs: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    code, stdout, stderr = run_cli(["batch", "estimate-force", str(logs), "-o", str(out), "--cal", str(CAL),
                                    "--machine", str(SAMPLES / "reference_machine.toml"), "--workers", "1",
                                    "--json"], capsys)
    assert code == 0, stderr
    d = json.loads(stdout)
    assert d["ok"] == 2 and d["failed"] == 0
    table = pd.read_parquet(out / "batch.parquet")
    assert sorted(table["name"]) == ["a.blf", "b.blf"] and set(table["status"]) == {"ok"}
    assert (out / "a.blf.force.csv").is_file() and (out / "b.blf.force.csv").is_file()


# ------------------------------------------------------------------------------------------------ --help


def _examples(text: str) -> list[str]:
    """The command lines of the help text's Example: block."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip() == "Example:")
    out = []
    for line in lines[start + 1:]:
        if not line.strip() or not line.strip().startswith("tcal "):
            break
        out.append(line.strip())
    return out


@pytest.mark.parametrize("sub", ["replay", "decode", "estimate-force", "validate"])
def test_each_batch_subcommand_has_its_own_example(sub: str, capsys) -> None:
    code, out, _ = run_cli(["batch", sub, "--help"], capsys)
    assert code == 0
    ex = _examples(out)
    assert ex and any(f"tcal batch {sub} " in e for e in ex), out
    assert not any("tcal batch " in e and f"tcal batch {sub} " not in e for e in ex), ex  # no other sub-command's
    if sub == "estimate-force":
        assert all("--cal" in e for e in ex)  # it cannot run without one


def test_batch_subcommand_examples_differ_from_the_group(capsys) -> None:
    _, group, _ = run_cli(["batch", "--help"], capsys)
    shown = {sub: _examples(run_cli(["batch", sub, "--help"], capsys)[1]) for sub in batch.commands}
    assert set(shown) == {"replay", "decode", "estimate-force", "validate"}
    for sub, ex in shown.items():
        assert ex != _examples(group), sub
