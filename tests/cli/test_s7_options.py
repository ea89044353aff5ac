"""Option checks that fail before any work: finite floats, seeds, synth payload and throttle lift, tune-es caps,
no progress bar under --json, tune-es's "wrote" on stderr only (audit 7, items 3, 4, 5, 15, 16, 20)."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import click
import pytest
from helpers import run_cli

from tcal.cli.common import FiniteFloat, json_option, live_terminal, progress
from tcal.toolkit.errors import TcalError
from tcal.toolkit.params import MachineParams
from tcal.toolkit.synth import PushOptions

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs"
TYRES = str(SAMPLES / "tyre_test.csv")


def _usage_error(code: int, stdout: str, stderr: str, needle: str) -> None:
    """Exit 2, one line on stderr naming `needle`, no traceback, nothing on stdout."""
    assert code == 2, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], stderr
    assert "Traceback" not in stderr and stdout == ""


# ------------------------------------------------------------------------------------------- FiniteFloat


@pytest.mark.parametrize("text", ["nan", "NaN", "inf", "-inf", "+inf", "1e999"])
def test_finite_float_refuses_nan_and_inf_even_without_bounds(text: str) -> None:
    with pytest.raises(click.BadParameter, match="not a finite number"):
        FiniteFloat().convert(text, None, None)
    with pytest.raises(click.BadParameter):
        FiniteFloat(min=0, min_open=True).convert(text, None, None)


def test_finite_float_keeps_the_float_range_bounds() -> None:
    t = FiniteFloat(min=0, max=1.5, min_open=True, max_open=True)
    assert t.convert("0.25", None, None) == 0.25 and t.convert(1, None, None) == 1.0
    for bad in ("0", "1.5", "-1", "2"):
        with pytest.raises(click.BadParameter, match="not in the range"):
            t.convert(bad, None, None)
    assert FiniteFloat().convert("-1e300", None, None) == -1e300


@pytest.mark.parametrize("argv, option", [
    (["fit-tire", TYRES, "--fnomin", "nan", "-o", "{tmp}/fn.json", "-o", "{tmp}/fn.tir"], "--fnomin"),
    (["fit-tire", TYRES, "--load-model", "mf61", "--fnomin", "nan", "-o", "{tmp}/fn.json"], "--fnomin"),
    (["fit-tire", TYRES, "--fnomin", "inf", "-o", "{tmp}/fn.json"], "--fnomin"),
    (["tire-info", "{tmp}/t.tir", "--fz", "nan"], "--fz"),
    (["synth", "push-high-mu", "--payload", "inf", "-o", "{tmp}/p.blf"], "--payload"),
    (["synth", "push-high-mu", "--payload", "nan", "-o", "{tmp}/p.blf"], "--payload"),
    (["synth", "push-high-mu", "--throttle-lift", "0.8", "--throttle-lift-s", "inf", "-o", "{tmp}/p.blf"],
     "--throttle-lift-s"),
    (["simulate", "--scenario", "paper-high-mu", "--setpoint", "nan"], "--setpoint"),
    (["simulate", "--scenario", "paper-high-mu", "--duration", "inf"], "--duration"),
    (["decode", str(SAMPLES / "push_high_mu.blf"), "-o", "{tmp}/d.parquet", "--rate", "nan"], "--rate"),
    (["decode", str(SAMPLES / "push_high_mu.blf"), "-o", "{tmp}/d.parquet", "--stop", "inf"], "--stop"),
])
def test_nan_and_inf_options_are_usage_errors(argv: list[str], option: str, tmp_path: Path, capsys) -> None:
    code, out, err = run_cli([a.format(tmp=tmp_path) for a in argv], capsys)
    _usage_error(code, out, err, option)
    assert "finite" in err
    assert list(tmp_path.iterdir()) == []  # nothing written (FNOMIN = 1.0 was, before)


# ----------------------------------------------------------------------------------------------- seeds


@pytest.mark.parametrize("argv", [
    ["synth", "push-high-mu", "--seed", "-1", "-o", "{tmp}/p.blf"],
    ["synth", "--fleet", "3", "{tmp}/fleet", "--seed", "-1"],
    ["tune-es", "--seed", "-1", "--n-surfaces", "1", "--candidates", "1"],
    ["fit-tire", TYRES, "--bootstrap", "10", "--seed", "-1", "-o", "{tmp}/f.json"],
])
def test_negative_seed_is_a_usage_error_before_any_work(argv: list[str], tmp_path: Path, capsys) -> None:
    code, out, err = run_cli([a.format(tmp=tmp_path) for a in argv], capsys)
    _usage_error(code, out, err, "--seed")
    assert list(tmp_path.iterdir()) == []  # the fleet folder is not left behind either


def test_synth_fleet_refuses_a_bad_duration_before_creating_its_folder(tmp_path: Path, capsys) -> None:
    code, out, err = run_cli(["synth", "--fleet", "3", str(tmp_path / "fleet"), "--duration", "1"], capsys)
    _usage_error(code, out, err, "--duration")
    assert not (tmp_path / "fleet").exists()


# ------------------------------------------------------------------------------------ synth push options


def test_payload_is_bounded_by_the_machine_mass() -> None:
    m = MachineParams()  # 3600 kg
    PushOptions(payload_kg=0.6 * m.chassis.mass).check_for(m, 10.0)  # below its tipping load (0.68 m)
    with pytest.raises(TcalError, match="own mass"):
        PushOptions(payload_kg=1.01 * m.chassis.mass).check_for(m, 10.0)
    heavy = m.with_values({"chassis.mass": 20000.0})
    PushOptions(payload_kg=1.01 * m.chassis.mass).check_for(heavy, 10.0)  # the bound is the machine's, not 3600
    for bad in (math.inf, math.nan, -1.0):
        with pytest.raises(TcalError, match="--payload"):
            PushOptions(payload_kg=bad)


def test_throttle_lift_must_fit_in_the_push() -> None:
    m = MachineParams()
    PushOptions(throttle_end=0.8, throttle_lift_s=10.0).check_for(m, 10.0)
    with pytest.raises(TcalError, match="longer than the 10 s push"):
        PushOptions(throttle_end=0.8, throttle_lift_s=10.5).check_for(m, 10.0)
    PushOptions(throttle_lift_s=100.0).check_for(m, 10.0)  # no lift asked for: its length is not used
    with pytest.raises(TcalError):
        PushOptions(throttle_end=0.8, throttle_lift_s=math.inf)


@pytest.mark.parametrize("argv, needle", [
    (["synth", "push-high-mu", "--payload", "1e9", "-o", "{tmp}/p.blf"], "own mass (3600 kg)"),
    (["synth", "push-high-mu", "--throttle-lift", "0.8", "--throttle-lift-s", "100", "-o", "{tmp}/p.blf"],
     "--throttle-lift-s 100 s is longer than the 10 s push"),
    (["synth", "push-high-mu", "--duration", "6", "--throttle-lift", "0.8", "--throttle-lift-s", "7", "-o",
      "{tmp}/p.blf"], "longer than the 6 s push"),
    (["synth", "push-high-mu", "--throttle-lift-s", "2", "-o", "{tmp}/p.blf"], "give --throttle-lift"),
    (["synth", "--fleet", "3", "{tmp}/fleet", "--payload", "100"], "--fleet"),
])
def test_synth_refuses_implausible_push_options(argv: list[str], needle: str, tmp_path: Path, capsys) -> None:
    code, out, err = run_cli([a.format(tmp=tmp_path) for a in argv], capsys)
    _usage_error(code, out, err, needle)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------------ tune-es


@pytest.mark.parametrize("argv, option", [
    (["--n-surfaces", "100000"], "--n-surfaces"),
    (["--n-surfaces", "129"], "--n-surfaces"),
    (["--n-surfaces", "0"], "--n-surfaces"),
    (["--candidates", "65"], "--candidates"),
    (["--n-surfaces", "128", "--candidates", "13"], "3328 is more than the 3072"),
    (["--n-surfaces", "64", "--candidates", "64"], "8192 is more than the 3072"),
])
def test_tune_es_caps_its_size(argv: list[str], option: str, capsys) -> None:
    code, out, err = run_cli(["tune-es", *argv], capsys)
    _usage_error(code, out, err, option)


def test_tune_es_caps_a_surfaces_file_too(tmp_path: Path, capsys) -> None:
    csv = tmp_path / "surf.csv"
    csv.write_text("B,C,D,E\n" + "10,1.6,0.8,0.0\n" * 129)
    code, out, err = run_cli(["tune-es", "--surfaces", str(csv)], capsys)
    _usage_error(code, out, err, "129 surfaces; tune-es takes at most 128")


def test_tune_es_help_states_the_caps(capsys) -> None:
    code, out, _ = run_cli(["tune-es", "--help"], capsys)
    text = " ".join(out.split())
    assert code == 0 and "at most 128" in text and "at most 64" in text and "at most 3072" in text


def test_tune_es_says_wrote_on_stderr_only(tmp_path: Path) -> None:
    out = tmp_path / "ctl.toml"
    p = subprocess.run([sys.executable, "-c", "from tcal.cli.main import main; main()", "tune-es", "--n-surfaces",
                        "1", "--candidates", "1", "--feedback", "ideal", "-o", str(out)], capture_output=True,
                       text=True, timeout=900)
    assert p.returncode == 0, p.stderr
    assert out.is_file() and f"wrote {out}" in p.stderr
    assert "wrote" not in p.stdout and str(out) not in p.stdout
    assert "chosen" in p.stdout  # the result itself is still there


# ------------------------------------------------------------------------------- progress under --json


def test_no_live_bar_under_json_even_on_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    seen: dict[str, bool] = {}

    @click.command()
    @json_option
    def cmd(as_json: bool) -> None:
        seen["live"] = live_terminal()
        with progress("x", 1) as advance:  # the caller forgot enabled=not as_json (replay, tune-es did)
            seen["noop"] = getattr(advance, "__name__", "") == "<lambda>"
            advance(1)

    cmd.main(["--json"], standalone_mode=False)
    assert seen == {"live": False, "noop": True}
    cmd.main([], standalone_mode=False)
    assert seen["live"] is True


@pytest.mark.skipif(shutil.which("script") is None, reason="needs util-linux `script` for a pseudo-terminal")
def test_no_progress_bar_on_a_terminal_under_json(tmp_path: Path) -> None:
    """stderr a real pty (the audit's `script -qec …` check): under --json it stays empty, the JSON in the file."""
    out = tmp_path / "j.out"
    cmd = (f"{sys.executable} -c 'from tcal.cli.main import main; main()' fit-tire {TYRES} --bootstrap 300 "
           f"--json > {out}")
    p = subprocess.run(["script", "-qec", cmd, "/dev/null"], capture_output=True, timeout=300)
    assert p.returncode == 0, p.stdout
    assert out.read_text().lstrip().startswith("{")
    assert b"bootstrap" not in p.stdout and b"\x1b[" not in p.stdout, p.stdout[:300]
