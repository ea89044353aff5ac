"""`tcal tune-es`: the chosen controller keeps or improves the defaults' settling time; its file is loadable."""

import json
import subprocess
import sys

import numpy as np

from tcal.toolkit.controller_file import load_controller
from tcal.toolkit.es_tune import Score, choose


def _score(ratio, settle):
    return Score(np.array(ratio, float), np.array(settle, float), np.zeros(len(ratio)))


def test_choose_never_trades_force_for_speed():
    default = _score([0.99, 0.98, 0.975], [5.0, 5.0, 6.0])
    faster_but_fails = _score([0.99, 0.96, 0.99], [1.0, 1.0, 1.0])
    faster_and_worse_worst = _score([0.99, 0.98, 0.97], [2.0, 2.0, 2.0])
    faster_ok = _score([0.99, 0.99, 0.975], [3.0, 3.5, 4.0])
    assert choose([default, faster_but_fails]) == 0
    assert choose([default, faster_but_fails, faster_ok]) == 2
    assert choose([default, faster_and_worse_worst]) == 1  # worst 0.970 vs 0.975: within the 0.005 allowance
    assert choose([default]) == 0


def test_tune_es_cli_writes_a_controller_that_settles_no_slower(tmp_path):
    out = tmp_path / "ctl.toml"
    p = subprocess.run([sys.executable, "-c", "from tcal.cli.main import main; main()", "tune-es", "--n-surfaces",
                        "3", "--candidates", "3", "-o", str(out), "--json"], capture_output=True, text=True,
                       timeout=900)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["cases"] == 18 and d["candidates"] == 3 and d["feedbacks"] == ["ideal", "estimated"]
    assert d["tuned"]["pass_share"] >= d["default"]["pass_share"]
    assert d["tuned"]["settle_s"]["median"] <= d["default"]["settle_s"]["median"]
    cfg = load_controller(out)
    assert cfg.es.frequency == d["chosen"]["es"]["frequency"] and cfg.pid.kp == d["chosen"]["pid"]["kp"]


def test_tune_es_bad_surfaces_file_exit_2(tmp_path):
    bad = tmp_path / "s.csv"
    bad.write_text("B,C,D\n10,1.5,0.8\n")
    p = subprocess.run([sys.executable, "-c", "from tcal.cli.main import main; main()", "tune-es", "--surfaces",
                        str(bad)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "missing column(s) E" in p.stderr and len(p.stderr.strip().splitlines()) == 1
