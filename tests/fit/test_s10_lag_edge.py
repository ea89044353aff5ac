"""Session 10 (s10b, audit13 #9): validate's torque-lag scan at the end of its range, a −0.0 lag, a lag longer
than the log.

Truth: the shipped drive cycle was synthesised without a torque lag (its unshifted run is the best, see
test_s10_validate); a log whose torque samples are restamped `lag` s late has that lag. The scan covers
−0.25…+0.85 s around the given --torque-lag; a true lag outside it was reported as the edge value."""

import json
import math

import numpy as np
import pandas as pd
import pytest
from helpers import run_cli
from test_s10_validate import S, _lagged_log


def _validate(argv, capsys) -> dict:
    code, out, err = run_cli(["validate", *argv, "--json"], capsys)
    assert code == 0, err
    return json.loads(out)


@pytest.mark.parametrize(("log_lag", "given", "side", "edge"), [
    (0.0, -1.0, "above", -0.15),  # true total lag 0, scanned −1.25…−0.15
    (0.0, 2.0, "below", 1.75),  # true 0, scanned 1.75…2.85
    (1.2, 0.0, "above", 0.85),  # true 1.2 s late, scanned −0.25…0.85
])
def test_a_lag_outside_the_scan_is_said_to_be_beyond_it(tmp_path, capsys, log_lag, given, side, edge):
    log = S / "drive_cycle.blf" if log_lag == 0.0 else _lagged_log(tmp_path, log_lag)
    d = _validate([str(log), "--torque-lag", str(given)], capsys)
    scan = d["torque_lag_scan"]
    lo, hi = (given + x for x in scan["scan_range_s"])
    assert not lo <= log_lag <= hi  # the premise: the truth is outside what was scanned
    assert scan["at_scan_edge"]
    w = [w for w in d["warnings"] if "drive_torque shifted" in w]
    assert len(w) == 1, d["warnings"]
    assert f"beyond the scanned range, {side} {edge:.3f} s" in w[0] and f"{lo:.3f}…{hi:.3f} s scanned" in w[0], w[0]
    assert "if that is the cause" not in w[0]  # not offered as the answer


def test_rerunning_at_the_edge_finds_the_true_lag(capsys):
    d = _validate([str(S / "drive_cycle.blf"), "--torque-lag", "-0.15"], capsys)
    assert not d["torque_lag_scan"]["at_scan_edge"]
    assert d["inputs"]["torque_lag_s"] + d["torque_lag_scan"]["lag_s"] == pytest.approx(0.0, abs=0.006)
    assert any("rerun with --torque-lag 0.000 " in w for w in d["warnings"]), d["warnings"]


def test_the_clean_log_reports_a_positive_zero_lag(capsys):
    scan = _validate([str(S / "drive_cycle.blf")], capsys)["torque_lag_scan"]
    assert scan["lag_s"] == 0.0 and math.copysign(1.0, scan["lag_s"]) == 1.0  # was -0.0
    assert not scan["at_scan_edge"]


@pytest.mark.parametrize("lag", ["3", "-5", "inf", "nan"])
def test_a_lag_not_shorter_than_the_log_or_not_finite_is_refused(tmp_path, capsys, lag):
    t = np.arange(0.0, 3.0, 0.01)  # 2.99 s of a steady 2 m/s roll
    cols = {"time": t, "drive_torque": np.full(t.size, 100.0), "vehicle_speed": np.full(t.size, 2.0)}
    cols.update({f"wheel_speed_{w}": np.full(t.size, 2.0 / 0.6) for w in ("fl", "fr", "rl", "rr")})
    log = tmp_path / "short.csv"
    pd.DataFrame(cols).to_csv(log, index=False)
    code, out, err = run_cli(["validate", str(log), "--torque-lag", lag], capsys)
    assert code == 2 and not out and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert ("not shorter than the 2.990 s" in err) if lag in ("3", "-5") else ("not a finite number" in err), err
