"""`simulate`, `replay` and `tune-es` say when the machine lies outside the family the ES defaults were tuned on
(session 9), but not once a controller file is given; tune-es puts the defaults' figures next to the tuned ones on
stderr."""

import json
import re
from pathlib import Path

import pytest
from helpers import run_cli

from tcal.toolkit.controller_file import ControllerConfig, write_controller
from tcal.toolkit.params import MachineParams, machine_to_toml

ROOT = Path(__file__).resolve().parents[2]
REF = MachineParams()
NOTICE = "the ES defaults were tuned on machines"


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("notice")
    # the reference with a converter free speed giving 1.62 m/s unloaded, just above the family's 0.9–1.6 m/s;
    # name and implement unchanged, so the shipped force calibration still applies to the sample logs
    fast = REF.with_values({"drive.free_speed": 1.62 * REF.driveline.diff_ratio / REF.wheel.dynamic_radius})
    (d / "fast.toml").write_text(machine_to_toml(fast))
    (d / "ref.toml").write_text(machine_to_toml(REF))
    write_controller(ControllerConfig(), d / "ctl.toml")  # the defaults, but as the user's file
    return {"fast": d / "fast.toml", "ref": d / "ref.toml", "ctl": d / "ctl.toml"}


def _notices(warnings: list[str]) -> list[str]:
    return [w for w in warnings if w.startswith(NOTICE)]


def test_simulate(files, capsys):
    base = ["simulate", "--scenario", "paper-low-mu", "--duration", "3", "--json", "--machine"]
    code, out, err = run_cli([*base, str(files["fast"])], capsys)
    assert code == 0, err
    (n,) = _notices(json.loads(out)["warnings"])
    assert "unloaded speed is 1.62 m/s" in n and f"tcal tune-es --machine {files['fast']}" in n
    assert f"warning: {NOTICE}" in err
    code, out, err = run_cli([*base, str(files["fast"]), "--controller", str(files["ctl"])], capsys)
    assert code == 0 and _notices(json.loads(out)["warnings"]) == [] and NOTICE not in err
    code, out, err = run_cli([*base, str(files["ref"])], capsys)
    assert code == 0 and _notices(json.loads(out)["warnings"]) == []


def test_replay(files, capsys):
    log = str(ROOT / "sample_logs" / "push_low_mu.blf")
    base = ["replay", log, "--no-rerun", "--json", "--machine", str(files["fast"])]
    code, out, err = run_cli(base, capsys)
    assert code == 0, err
    rep = json.loads(out)
    assert len(_notices(rep["warnings"])) == 1 and "1.62 m/s" in _notices(rep["warnings"])[0]
    assert all(len(_notices(p["warnings"])) == 1 for p in rep["pushes"])
    code, out, err = run_cli([*base, "--controller", str(files["ctl"])], capsys)
    assert code == 0, err
    rep = json.loads(out)
    assert _notices(rep["warnings"]) == [] and all(_notices(p["warnings"]) == [] for p in rep["pushes"])


def test_tune_es_names_it_and_prints_the_defaults_next_to_the_tuned(files, capsys):
    base = ["tune-es", "--n-surfaces", "1", "--candidates", "2", "--feedback", "ideal", "--json", "--machine"]
    code, out, err = run_cli([*base, str(files["fast"])], capsys)
    assert code == 0, err
    d = json.loads(out)
    (n,) = _notices(d["warnings"])
    assert "1.62 m/s" in n and "--controller" in n
    m = re.search(r"defaults: ([\d.]+) % of the cases .* the worst ([\d.]+) %; tuned[^:]*: ([\d.]+) % .* the worst "
                  r"([\d.]+) %", err)
    assert m, err
    got = [float(x) / 100 for x in m.groups()]
    want = [d["default"]["pass_share"], d["default"]["worst_force_of_best_fixed"], d["tuned"]["pass_share"],
            d["tuned"]["worst_force_of_best_fixed"]]
    assert got == pytest.approx(want, abs=6e-4)
    code, out, err = run_cli([*base, str(files["ref"])], capsys)
    assert code == 0 and _notices(json.loads(out)["warnings"]) == [] and "defaults: " in err
