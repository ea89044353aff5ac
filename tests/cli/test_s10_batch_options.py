"""`tcal batch` options (session 10, audit13 findings 3 and 8): a --timeout too large for the pool's waits is
refused up front like the other bad values; the batch commands take the single commands' --bus / --torque-lag."""

from __future__ import annotations

import math

import pytest
from helpers import run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

BAD_TIMEOUTS = ["1e10", "1e300", "1000001", "0", "-1", "nan", "inf", "-inf", "x"]


def _refused(argv: list[str], out, capsys) -> str:  # noqa: ANN001
    code, stdout, err = run_cli(argv, capsys)
    assert code == 2, (argv, code, err)
    assert "Traceback" not in err and "--timeout" in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()  # refused before OUT_DIR is made
    return err


@pytest.mark.parametrize("command", ["decode", "replay", "validate", "estimate-force"])
@pytest.mark.parametrize("bad", BAD_TIMEOUTS)
def test_a_bad_timeout_is_refused_before_out_dir_exists(tmp_path, capsys, command, bad):
    """1e10 used to end in `OverflowError: timestamp out of range for platform time_t` (exit 1, a traceback and a
    batch.parquet left in OUT_DIR)."""
    out = tmp_path / "out"
    (tmp_path / "in").mkdir()
    _refused(["batch", command, str(tmp_path / "in"), "-o", str(out), "--timeout", bad, "--workers", "1"], out,
             capsys)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.floats(allow_nan=True, allow_infinity=True).filter(lambda v: not (math.isfinite(v) and 0 < v <= 1e6)))
def test_any_timeout_outside_zero_to_a_million_seconds_is_refused(tmp_path, capsys, value):
    out = tmp_path / "out_h"
    (tmp_path / "in").mkdir(exist_ok=True)
    _refused(["batch", "decode", str(tmp_path / "in"), "-o", str(out), "--timeout", repr(value)], out, capsys)


def test_the_api_refuses_the_same_values_and_the_bound_is_the_clis():
    from tcal.cli import cmd_batch
    from tcal.replay.batch import MAX_TIMEOUT_S, TcalError, check_timeout

    assert cmd_batch.MAX_TIMEOUT_S == MAX_TIMEOUT_S
    # the bound is below what the pool's waits can take (threading's limit, time_t)
    import threading
    assert MAX_TIMEOUT_S < threading.TIMEOUT_MAX
    for bad in (1e10, 1e300, MAX_TIMEOUT_S * 1.000001):
        with pytest.raises(TcalError, match="<= 1e\\+06"):
            check_timeout(bad)
    check_timeout(MAX_TIMEOUT_S)


def test_the_largest_timeout_runs_a_batch(tmp_path, capsys, monkeypatch):
    """The bound itself is usable: a batch with --timeout 1e6 runs (through the pool's waits) and succeeds."""
    import shutil
    from pathlib import Path

    monkeypatch.setenv("TCAL_NO_CONFIG", "1")
    samples = Path(__file__).resolve().parents[2] / "sample_logs"
    (tmp_path / "in").mkdir()
    shutil.copy(samples / "push_high_mu.blf", tmp_path / "in" / "a.blf")
    code, _, err = run_cli(["batch", "decode", str(tmp_path / "in"), "-o", str(tmp_path / "out"), "--timeout",
                            "1e6", "--workers", "1"], capsys)
    assert code == 0, err
    assert (tmp_path / "out" / "a.blf.parquet").exists()


@pytest.mark.parametrize("argv", [["batch"], ["batch", "replay"], ["batch", "decode"]])
def test_help_has_a_timeout_example(capsys, argv):
    code, stdout, _ = run_cli([*argv, "--help"], capsys)
    assert code == 0
    example = stdout[stdout.index("Example:"):]
    assert any(line.strip().startswith("tcal batch") and "--timeout" in line for line in example.splitlines())
