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
    assert "warning: fit % below 0" in r.stdout + r.stderr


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
