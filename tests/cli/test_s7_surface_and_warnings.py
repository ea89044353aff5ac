"""Session 7 audit: --surface on replay/validate for a FIT.json of several fits, validate's warning on a pile
push, and replay's contradictory --rerun/--no-rerun."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
S = REPO / "sample_logs"


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "tcal.cli.main", *map(str, args)], capture_output=True, text=True,
                          timeout=600, cwd=cwd)


@pytest.fixture(scope="module")
def two_surface_fit(tmp_path_factory):
    """The README's `tcal fit-tire tyre_test.csv -o fit.json`: one FIT.json holding two surfaces."""
    out = tmp_path_factory.mktemp("fit") / "fit.json"
    r = run("fit-tire", S / "tyre_test.csv", "-o", out)
    assert r.returncode == 0, r.stderr
    fits = json.loads(out.read_text())["fits"]
    assert len(fits) == 2
    return out, fits


def test_validate_takes_the_named_surface_of_a_two_surface_fit(two_surface_fit):
    path, fits = two_surface_fit
    r = run("validate", S / "drive_cycle.blf", "--tire", path)
    assert r.returncode == 2 and "several surfaces" in r.stderr and "Traceback" not in r.stderr
    name = sorted(fits)[-1]
    d = json.loads(run("validate", S / "drive_cycle.blf", "--tire", path, "--surface", name, "--json").stdout)
    # the curve used is that surface's fit (evaluated at the axle loads: D scales with load, B·C·D and C do not)
    assert d["surface"]["front"]["C"] == pytest.approx(fits[name]["C"], rel=0.02)
    other = json.loads(run("validate", S / "drive_cycle.blf", "--tire", path, "--surface", sorted(fits)[0],
                           "--json").stdout)
    assert other["surface"]["front"]["D"] != pytest.approx(d["surface"]["front"]["D"], rel=0.01)
    r = run("validate", S / "drive_cycle.blf", "--surface", name)
    assert r.returncode == 2 and "no --tire" in r.stderr


def test_replay_takes_the_named_surface_and_refuses_an_unknown_one(two_surface_fit, tmp_path):
    path, fits = two_surface_fit
    name = max(fits, key=lambda k: fits[k]["D"])
    d = json.loads(run("replay", S / "push_high_mu.blf", "--tire", path, "--surface", name, "--no-rerun",
                       "--json").stdout)
    assert d["surface"]["D"] == pytest.approx(fits[name]["D"], rel=1e-6)
    r = run("replay", S / "push_high_mu.blf", "--tire", path, "--surface", "no-such-surface", "--no-rerun")
    assert r.returncode == 2 and "no surface 'no-such-surface'" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_replay_refuses_rerun_with_no_rerun(tmp_path):
    r = run("replay", S / "push_high_mu.blf", "--no-rerun", "--rerun", tmp_path / "x.rrd")
    assert r.returncode == 2 and "contradict" in r.stderr
    assert not (tmp_path / "x.rrd").exists()


def test_validate_warns_on_a_pile_push():
    """A pile push driven open loop without a pile runs away (fit % far below 0): the report must say so."""
    d = json.loads(run("validate", S / "push_high_mu.blf", "--json").stdout)
    assert min(m["fit_pct"] for m in d["channels"].values()) < 0
    assert d["warnings"] and "pile" in d["warnings"][0]
    r = run("validate", S / "push_high_mu.blf")
    assert "warning: fit % below 0" in r.stderr and "warning" not in r.stdout  # messages on stderr (docs/cli.md)


def test_replay_prints_its_notes_and_warnings_on_stderr():
    r = run("replay", S / "push_throttle_lift.blf", "--no-rerun")
    assert r.returncode == 0, r.stderr
    assert "note: " in r.stderr and "note: " not in r.stdout and "warning: " not in r.stdout
    assert "traction gain" in r.stdout


def test_batch_validate_takes_the_named_surface(two_surface_fit, tmp_path):
    import shutil

    path, fits = two_surface_fit
    logs = tmp_path / "logs"
    logs.mkdir()
    shutil.copy(S / "drive_cycle.blf", logs / "drive_cycle.blf")
    out = tmp_path / "out"
    r = run("batch", "validate", logs, "-o", out, "--tire", path)
    assert r.returncode == 2 and "several surfaces" in r.stderr and not out.exists()
    name = min(fits, key=lambda k: fits[k]["D"])
    r = run("batch", "validate", logs, "-o", out, "--tire", path, "--surface", name, "--workers", "1")
    assert r.returncode == 0, r.stderr
    d = json.loads((out / "drive_cycle.blf.json").read_text())
    assert d["surface"]["front"]["C"] == pytest.approx(fits[name]["C"], rel=0.02)


def test_validate_refuses_to_calibrate_on_a_pile_push(tmp_path):
    """--fit-params on a pile push once fitted a 122 t machine and wrote it: now one line, exit 2, nothing written."""
    out = tmp_path / "m_fit.toml"
    r = run("validate", S / "push_high_mu.blf", "--fit-params", "mass", "-o", out)
    assert r.returncode == 2 and "fit % is below 0" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_surface_with_a_tir_is_refused_not_ignored():
    from tcal.fit.tire_io import load_tire
    from tcal.toolkit.errors import TcalError

    tir = REPO / "tests" / "data" / "car_mf61_matlab.tir"
    load_tire(tir)  # the file itself is fine
    with pytest.raises(TcalError, match=r"\.tir holds one tyre"):
        load_tire(tir, surface="gravel")


def test_an_error_quoting_binary_bytes_stays_one_printable_line(tmp_path):
    rng = __import__("random").Random(3)
    dbc = tmp_path / "rand.dbc"
    dbc.write_bytes(bytes(rng.randrange(256) for _ in range(400)))
    r = run("info", S / "push_high_mu.blf", "--dbc", dbc)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert not any(ord(c) < 0x20 and c != "\n" for c in r.stderr) and "\x1b" not in r.stderr
    assert len(r.stderr) < 700


def test_config_checks_every_file_it_lists(tmp_path):
    """`tcal config` loads each file as the commands would: a bad machine file, an unknown time zone and a
    missing controller are listed with their problem and the exit code is 2; the shipped settings are clean."""
    ok = run("config", S / "push_high_mu.blf", "--json")
    assert ok.returncode == 0, ok.stderr
    d = json.loads(ok.stdout)
    assert d["problems"] == 0 and all(s["problem"] is None for s in d["settings"].values())
    bad = tmp_path / "neg.toml"
    bad.write_text((S / "reference_machine.toml").read_text().replace("mass = 3600.0", "mass = -3600.0"))
    assert "mass = -3600.0" in bad.read_text()
    r = run("config", S / "push_high_mu.blf", "--machine", bad, "--tz", "Nowhere/X", "--controller",
            tmp_path / "absent.toml", "--json")
    assert r.returncode == 2
    s = json.loads(r.stdout)["settings"]
    assert "mass" in s["machine"]["problem"] and "time zone" in s["tz"]["problem"]
    assert "not found" in s["controller"]["problem"] and s["cal"]["problem"] is None
    r = run("config", tmp_path / "no_such.blf")
    assert r.returncode == 2 and "not found" in r.stderr and "Traceback" not in r.stderr


def test_replay_warns_when_the_log_contradicts_the_given_tyre(two_surface_fit):
    """The high-μ push reached μ ≈ 0.57; replayed with the low-μ fit (μ* ≈ 0.35) the prediction is not this
    machine's, and the report must say so; with the matching high-μ fit it does not."""
    path, fits = two_surface_fit
    lo, hi = sorted(fits, key=lambda k: fits[k]["D"])
    bad = json.loads(run("replay", S / "push_high_mu.blf", "--tire", path, "--surface", lo, "--no-rerun",
                         "--json").stdout)
    assert any("above the --tire curve's peak" in w for w in bad["warnings"])
    good = json.loads(run("replay", S / "push_high_mu.blf", "--tire", path, "--surface", hi, "--no-rerun",
                          "--json").stdout)
    assert not any("--tire curve's peak" in w for w in good["warnings"])


def test_fit_tire_names_a_single_surface_tir_as_given(tmp_path):
    """One surface (a surface column with one value): -o FIT.tir writes FIT.tir, not FIT_<surface>.tir."""
    import pandas as pd

    df = pd.read_csv(S / "tyre_test.csv")
    one = df[df["surface"] == df["surface"].iloc[0]]
    csv = tmp_path / "one.csv"
    one.to_csv(csv, index=False)
    r = run("fit-tire", csv, "-o", tmp_path / "fit.tir")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "fit.tir").is_file() and not list(tmp_path.glob("fit_*.tir"))


def test_replay_surface_fit_statistics_are_in_their_own_fields():
    """A field added to SurfaceEstimate once shifted the positional ones (n got the inflation, r2 got n, the
    inflation 1.0, which changed the identified radius and the gain): each statistic must be what it says."""
    d = json.loads(run("replay", S / "push_high_mu.blf", "--no-rerun", "--json").stdout)
    s = d["surface"]
    assert isinstance(s["n"], int) and s["n"] > 100
    assert 0.0 <= s["r2"] <= 1.0 and 0.0 < s["rmse"] < 0.1 and s["ci_inflation"] >= 1.0
