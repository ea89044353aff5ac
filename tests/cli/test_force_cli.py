"""`tcal calibrate-force` / `tcal estimate-force` through the click group and main() (exit codes)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from tcal.cli.main import cli, main
from tcal.toolkit.synth import implement as L

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def _write(path: Path, t: np.ndarray, truth: dict[str, np.ndarray], seed: int, ref: bool) -> Path:
    s = L.synthesize_implement(t, **truth, rng=np.random.default_rng(seed))
    s["time"] = t
    if ref:
        s["push_force_ref"] = truth["push_force"]
    pd.DataFrame(s).to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("force")
    tc = np.arange(0, 60, 0.01)
    cal_csv = _write(d / "cal.csv", tc, L.calibration_trajectory(tc, rng=np.random.default_rng(1)), 2, ref=True)
    tp = np.arange(0, 8, 0.01)
    push = L.push_trajectory(tp, rng=np.random.default_rng(3))
    push_csv = _write(d / "push.csv", tp, push, 4, ref=True)
    r = CliRunner().invoke(cli, ["calibrate-force", str(cal_csv), "-o", str(d / "cal.json"), "--json"])
    assert r.exit_code == 0, r.output
    return d, cal_csv, push_csv, json.loads(r.stdout), push["push_force"]


def _main(argv: list[str], capsys) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
        raise SystemExit(0)
    out = capsys.readouterr()
    return int(exc.value.code or 0), out.out, out.err


def test_calibrate_json_and_cal_file(files):
    d, _, _, summary, _ = files
    assert summary["n"] == 6000 and summary["n_val"] == 1500
    assert summary["rel_rmse_val"] < 0.05
    assert summary["rmse_N"] < summary["rmse_val_N"]  # the filter helps on the held-out part too
    cal = json.loads((d / "cal.json").read_text())
    assert cal["machine_name"] == "reference" and len(cal["machine_id"]) == 16
    assert set(cal["ranges"]) >= {"boom_angle", "bucket_angle", "lift_force", "tilt_force"}
    # the calibration as the ES's objective: its filter noise model over the reference machine's weight (3.6 t)
    es = summary["es_objective"]
    assert es["noise"] == pytest.approx(cal["filter"]["meas_var"] ** 0.5 / (3600.0 * 9.81), rel=1e-9)
    assert es["bias"] == pytest.approx(cal["filter"]["bias_var"] ** 0.5 / (3600.0 * 9.81), rel=1e-9)
    assert es["settles"] == (es["noise"] <= es["settling_noise"])


def test_estimate_writes_contract_csv_and_json(files):
    d, _, push_csv, _, truth = files
    out = d / "out.csv"
    r = CliRunner().invoke(cli, ["estimate-force", str(push_csv), "--cal", str(d / "cal.json"), "-o", str(out),
                                 "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    df = pd.read_csv(out)
    assert list(df.columns) == ["time", "push_force", "push_force_std"]
    assert res["n"] == len(df) == len(truth)
    assert res["rmse_N"] == pytest.approx(np.sqrt(np.mean((df["push_force"] - truth) ** 2)), rel=1e-6)
    assert res["rmse_N"] < 0.05 * truth.max()
    assert (df["push_force_std"] > 0).all()


def test_smooth_flag_changes_the_estimate(files):
    d, _, push_csv, _, _ = files
    r = CliRunner().invoke(cli, ["estimate-force", str(push_csv), "--cal", str(d / "cal.json"), "--smooth",
                                 "-o", str(d / "s.csv"), "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    assert res["smooth"] is True
    assert res["rmse_N"] < res["rmse_static_N"]


def test_human_output(files):
    d, _, push_csv, _, _ = files
    r = CliRunner().invoke(cli, ["estimate-force", str(push_csv), "--cal", str(d / "cal.json"), "-o",
                                 str(d / "h.csv")])
    assert r.exit_code == 0 and "peak push force" in r.stdout and "RMSE against push_force_ref" in r.stdout


def test_missing_channel_is_one_line_exit_2(files, capsys):
    d, _, push_csv, _, _ = files
    bad = d / "nochan.csv"
    pd.read_csv(push_csv).drop(columns=["bucket_head_pressure"]).to_csv(bad, index=False)
    code, out, err = _main(["estimate-force", str(bad), "--cal", str(d / "cal.json"), "-o", str(d / "x.csv")], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "bucket_head_pressure" in err and "nochan.csv" in err
    assert not (d / "x.csv").exists()


def test_calibration_log_without_reference_exit_2(files, capsys):
    d, _, push_csv, _, _ = files
    bad = d / "noref.csv"
    pd.read_csv(push_csv).drop(columns=["push_force_ref"]).to_csv(bad, index=False)
    code, _, err = _main(["calibrate-force", str(bad), "-o", str(d / "c2.json")], capsys)
    assert code == 2 and err.count("\n") == 1 and "push_force_ref" in err


def test_calibration_from_another_machine_exit_2(files, capsys):
    d, _, push_csv, _, _ = files
    other = d / "other.toml"
    other.write_text('name = "loader-17"\n[implement]\nboom_length = 2.3\n')
    code, _, err = _main(["estimate-force", str(push_csv), "--cal", str(d / "cal.json"), "--machine", str(other),
                          "-o", str(d / "y.csv")], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "calibrated for machine 'reference'" in err and "loader-17" in err


def test_not_a_calibration_file_exit_2(files, capsys):
    d, _, push_csv, _, _ = files
    (d / "junk.json").write_text('{"B": 1}')
    code, _, err = _main(["estimate-force", str(push_csv), "--cal", str(d / "junk.json"), "-o", str(d / "z.csv")],
                         capsys)
    assert code == 2 and "not a force calibration" in err


def test_help_has_examples():
    for cmd in ("calibrate-force", "estimate-force"):
        r = CliRunner().invoke(cli, [cmd, "--help"])
        assert r.exit_code == 0 and "Example:" in r.output and "--machine" in r.output


@pytest.mark.skipif(not (SAMPLES / "force_calibration.blf").is_file(), reason="sample logs not present")
def test_sample_logs_end_to_end(tmp_path):
    cal = tmp_path / "cal.json"
    r = CliRunner().invoke(cli, ["calibrate-force", str(SAMPLES / "force_calibration.blf"), "-o", str(cal),
                                 "--machine", str(SAMPLES / "reference_machine.toml"), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["rel_rmse_val"] < 0.05
    out = tmp_path / "push.csv"
    r = CliRunner().invoke(cli, ["estimate-force", str(SAMPLES / "push_high_mu.blf"), "--cal", str(cal), "-o",
                                 str(out), "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    assert res["warnings"] == [] and "rmse_N" not in res  # a field push has no load cell
    df = pd.read_csv(out)
    before = df[df["time"] < 0.8]  # contact at t ≈ 0.94 s
    assert np.all(np.abs(before["push_force"]) < 3 * before["push_force_std"] + 500.0)
    assert 10e3 < df["push_force"].max() < 40e3


@pytest.mark.skipif(not (SAMPLES / "force_calibration.blf").is_file(), reason="sample logs not present")
def test_shipped_calibration_is_what_calibrate_force_writes(tmp_path):
    """sample_logs/reference_force_cal.json (and the packaged copy replay defaults to) is not stale."""
    from tcal.estimators.force_cal import load_calibration

    cal = tmp_path / "cal.json"
    r = CliRunner().invoke(cli, ["calibrate-force", str(SAMPLES / "force_calibration.blf"), "-o", str(cal)])
    assert r.exit_code == 0, r.output
    fresh = load_calibration(cal)
    packaged = Path(__file__).resolve().parents[2] / "toolkit" / "data" / "reference_force_cal.json"
    assert packaged.read_bytes() == (SAMPLES / "reference_force_cal.json").read_bytes()
    shipped = load_calibration(SAMPLES / "reference_force_cal.json")
    assert shipped.machine_id == fresh.machine_id
    assert np.allclose(shipped.weights, fresh.weights, rtol=1e-6, atol=1e-9)
    assert shipped.noise_gain_ref == pytest.approx(fresh.noise_gain_ref, rel=1e-6)
    for k, v in fresh.filter.to_dict().items():
        assert shipped.filter.to_dict()[k] == pytest.approx(v, rel=1e-5), k
