"""`tcal synth --fleet N DIR --machine M` writes a fleet that `tcal batch replay DIR` replays (session 9): for a
machine the shipped force calibration is not for, each unit gets its own calibration from a synthetic load-cell
run and a tcal.toml naming it; the default fleet (and one for the reference machine file) stays as it was."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
from helpers import run_cli

from tcal.estimators.force_cal import load_calibration, machine_identity
from tcal.toolkit.es_tune import family_departures, scaled_machine
from tcal.toolkit.params import MachineParams, load_machine, machine_to_toml

REF = MachineParams()
ROOT = Path(__file__).resolve().parents[2]


def test_a_fleet_of_a_19_t_machine_replays_and_only_the_corrupt_log_fails(tmp_path, capsys):
    m19 = scaled_machine(REF, 19000.0, np.random.default_rng(19))
    mfile = tmp_path / "m19.toml"
    mfile.write_text(machine_to_toml(m19))
    fleet = tmp_path / "fleet"
    code, out, err = run_cli(["synth", "--fleet", "3", str(fleet), "--machine", str(mfile), "--duration", "3",
                              "--json"], capsys)
    assert code == 0, err
    res = json.loads(out)
    unit = fleet / "loader-01"
    assert not (unit / "reference_machine.toml").exists()  # it is not the reference machine
    unit_m = load_machine(unit / "machine.toml")
    assert unit_m.name == m19.name and unit_m.implement == m19.implement
    cal = load_calibration(unit / "force_cal.json")
    assert cal.machine_id == machine_identity(m19.name, m19.implement)
    assert res["calibrations"]["loader-01"]["cal"] == "loader-01/force_cal.json"
    # the commands' own path gives the same file: tcal synth force-calibration --machine + tcal calibrate-force
    seed = res["calibrations"]["loader-01"]["calibration_seed"]
    run = tmp_path / "cal_run.blf"
    assert run_cli(["synth", "force-calibration", "--machine", str(unit / "machine.toml"), "--seed", str(seed),
                    "-o", str(run)], capsys)[0] == 0
    assert run_cli(["calibrate-force", str(run), "--machine", str(unit / "machine.toml"), "-o",
                    str(tmp_path / "cal.json")], capsys)[0] == 0
    assert (tmp_path / "cal.json").read_bytes() == (unit / "force_cal.json").read_bytes()
    assert sorted(p.name for p in unit.iterdir()) == sorted(
        [Path(n).name for n in res["logs"]] + ["machine.toml", "force_cal.json", "tcal.toml"])  # no scratch left

    code, out, err = run_cli(["batch", "replay", str(fleet), "-o", str(tmp_path / "out"), "--workers", "1",
                              "--json"], capsys)
    summary = json.loads(out)
    assert (summary["logs"], summary["ok"], summary["failed"]) == (3, 2, 1), err
    (failure,) = summary["failures"]
    assert failure["log"].endswith(res["corrupt"]) and "truncated" in failure["error"]
    truth = json.loads((fleet / "fleet.json").read_text())["logs"]
    table = pd.read_parquet(tmp_path / "out" / "batch.parquet")
    for _, row in table[table["status"] == "ok"].iterrows():
        t = truth[str(Path(row["log"]).relative_to(fleet))]
        # the unit's own calibration: the 19 t machine's forces, not the 3.6 t reference's (72 % low with it)
        assert abs(row["baseline_force_N"] / t["baseline_force_true_N"] - 1.0) < 0.05
        assert abs(row["mu_peak"] / t["mu_peak_true"] - 1.0) < 0.08
        # batch replay runs the ES defaults (no controller file): the unit (19 t ± 15 %, the same pile) is named
        # where it lies outside the family they were tuned on, as `tcal replay` names it
        rep = json.loads((tmp_path / "out" / f"{row['name']}.json").read_text())
        notices = [w for w in rep["warnings"] if w.startswith("the ES defaults were tuned on")]
        assert len(notices) == (1 if family_departures(unit_m) else 0)


def test_a_fleet_for_the_reference_machine_file_is_the_default_fleet(tmp_path, capsys):
    """The shipped calibration is the reference's: no calibration is made, the bytes are the default fleet's."""
    runs = {}
    for name, extra in (("default", []), ("ref", ["--machine", str(ROOT / "sample_logs" / "reference_machine.toml")])):
        code, _, err = run_cli(["synth", "--fleet", "2", str(tmp_path / name), "--duration", "2", *extra], capsys)
        assert code == 0, err
        runs[name] = {str(p.relative_to(tmp_path / name)): p.read_bytes()
                      for p in sorted((tmp_path / name).rglob("*")) if p.is_file()}
    assert runs["ref"] == runs["default"]
    assert "loader-01/reference_machine.toml" in runs["default"] and "loader-01/tcal.toml" not in runs["default"]
