"""The output guard (tcal.toolkit.outputs) through every command: an output that is an input or has the wrong
suffix, a missing folder, any OS error on writing, SIGTERM and Ctrl-C — one line, the right exit code, the
inputs byte-for-byte unchanged and nothing new or changed on disk."""

from __future__ import annotations

import errno
import json
import os
import signal
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers import run_cli

from tcal.toolkit.atomic import atomic_path, write_text_atomic
from tcal.toolkit.errors import TcalError
from tcal.toolkit.outputs import Terminated, all_or_nothing, check_outputs

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_logs"


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def refused(argv, capsys, folder: Path, match: str, code: int = 2) -> str:
    before = snapshot(folder)
    got, out, err = run_cli(argv, capsys)
    assert got == code, (got, out, err)
    err = "\n".join(ln for ln in err.splitlines() if "compiling the simulator kernel" not in ln)  # first run only
    assert len(err.strip().splitlines()) == 1 and match in err, err
    assert "Traceback" not in err and not out
    assert snapshot(folder) == before  # nothing new, nothing changed, no temp file left
    return err


@pytest.fixture
def work(tmp_path) -> Path:
    (tmp_path / "p.blf").write_bytes((SAMPLE / "push_high_mu.blf").read_bytes())
    (tmp_path / "cal.json").write_bytes((SAMPLE / "reference_force_cal.json").read_bytes())
    rng = np.random.default_rng(1)
    k = rng.uniform(-0.2, 1.0, 200)
    bk = 8.0 * k
    mu = 0.8 * np.sin(1.6 * np.arctan(bk - 0.2 * (bk - np.arctan(bk)))) + rng.normal(0, 0.01, 200)
    pd.DataFrame({"slip_ratio": k, "fx": mu * 9000.0, "fz": 9000.0}).to_csv(tmp_path / "tyre.csv", index=False)
    (tmp_path / "fit.json").write_text(json.dumps({"B": 8.0, "C": 1.6, "D": 0.8, "E": 0.2}))
    return tmp_path


# ----------------------------------------------------------------------------------- the library guard


def test_an_output_that_is_an_input_is_refused_also_through_links(tmp_path):
    src = tmp_path / "log.csv"
    src.write_text("x\n")
    (tmp_path / "hard.csv").hardlink_to(src)
    (tmp_path / "soft.csv").symlink_to(src)
    for name in ("log.csv", "hard.csv", "soft.csv"):
        with pytest.raises(TcalError, match="would overwrite the input"):
            check_outputs([(tmp_path / name, (".csv",), "table")], inputs=[src])
    assert check_outputs([(tmp_path / "new.csv", (".csv",), "table")], inputs=[src]) == [tmp_path / "new.csv"]
    with pytest.raises(TcalError, match="two outputs on the same path"):
        check_outputs([(tmp_path / "a.csv", (".csv",), "a"), (tmp_path / "a.csv", (".csv",), "b")])
    with pytest.raises(TcalError, match=r"must end in \.json \(got \.blf\)"):
        check_outputs([(tmp_path / "a.blf", (".json",), "report")])
    with pytest.raises(TcalError, match="output folder does not exist"):
        check_outputs([(tmp_path / "missing" / "a.json", (".json",), "report")])
    (tmp_path / "d.json").mkdir()
    with pytest.raises(TcalError, match="is a folder"):
        check_outputs([(tmp_path / "d.json", (".json",), "report")])


def test_all_or_nothing_writes_every_output_or_none(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    b.write_text("old")
    with pytest.raises(RuntimeError):
        with all_or_nothing():
            write_text_atomic(a, "new a")
            write_text_atomic(b, "new b")
            raise RuntimeError("the plot failed")
    assert not a.exists() and b.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["b.txt"]
    with all_or_nothing():
        write_text_atomic(a, "new a")
        write_text_atomic(b, "new b")
        assert b.read_text() == "old"  # renamed only when the block succeeds
    assert a.read_text() == "new a" and b.read_text() == "new b"


def test_an_os_error_while_writing_names_the_target(tmp_path, monkeypatch):
    target = tmp_path / "out.csv"

    def full(_tmp):
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(TcalError, match=f"{target}: cannot write: No space left on device"):
        with atomic_path(target) as tmp:
            full(tmp)
    assert list(tmp_path.iterdir()) == []
    import tempfile

    def denied(**_kw):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", denied)
    with pytest.raises(TcalError, match=f"{target}: cannot write: Permission denied"):
        write_text_atomic(target, "x")


def test_sigterm_during_a_write_removes_the_temp_file(tmp_path):
    target = tmp_path / "big.csv"
    with pytest.raises(Terminated) as exc:
        with all_or_nothing():
            with atomic_path(target) as tmp:
                tmp.write_text("half of it")
                os.kill(os.getpid(), signal.SIGTERM)
    assert exc.value.code == 143 and list(tmp_path.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) is not None  # the previous handler is back


# -------------------------------------------------------------------------------------- every command


def test_outputs_onto_inputs_or_with_the_wrong_suffix_are_refused(work, capsys):
    log = str(work / "p.blf")
    refused(["calibrate-force", log, "-o", log], capsys, work, "calibration file must end in .json")
    refused(["replay", log, "-o", log], capsys, work, "report must end in .json")
    refused(["estimate-force", log, "--cal", str(work / "cal.json"), "-o", str(work / "cal.json")], capsys, work,
            "force table must end in .csv")
    refused(["decode", log, "-o", str(work / "report.blf")], capsys, work, "output table must end in .parquet or .csv")
    refused(["synth", "push-high-mu", "-o", str(work / "x.json")], capsys, work, "log must end in .blf or .asc")
    refused(["replay", log, "--no-rerun", "--report", str(work / "r.json")], capsys, work,
            "plot report must end in .png or .pdf or .html")
    refused(["replay", log, "--rerun", log], capsys, work, "rerun recording must end in .rrd")
    refused(["synth", "--fleet", "3", log], capsys, work, "fleet folder is a file")
    (work / "fl").mkdir()
    (work / "fl" / "m.toml").write_bytes((SAMPLE / "reference_machine.toml").read_bytes())
    refused(["synth", "--fleet", "3", str(work / "fl"), "--machine", str(work / "fl" / "m.toml")], capsys, work,
            "lies inside the fleet folder")
    refused(["fit-tire", str(work / "tyre.csv"), "-o", str(work / "tyre.csv")], capsys, work,
            "fit output must end in .json or .tir")
    refused(["fit-tire", str(work / "tyre.csv"), "-o", str(work / "f.json"), "--plot", str(work / "tyre.csv")],
            capsys, work, "plot must end in .png or .pdf or .svg")
    refused(["validate", log, "--fit-params", "mass", "-o", log], capsys, work, "machine file must end in .toml")
    refused(["simulate", "--scenario", "paper-high-mu", "--csv", str(work / "s.png")], capsys, work,
            "time series must end in .csv")


def test_decode_of_a_csv_log_onto_itself_is_refused_by_inode(work, capsys):
    import can

    log = work / "x.csv"
    w = can.CSVWriter(str(log))
    w.on_message_received(can.Message(timestamp=1.0, arbitration_id=0x123, data=b"\x01\x02"))
    w.stop()
    refused(["decode", str(log), "-o", str(log)], capsys, work, "would overwrite the input")
    (work / "alias.csv").hardlink_to(log)
    refused(["decode", str(log), "-o", str(work / "alias.csv")], capsys, work, "would overwrite the input")


def test_every_output_is_checked_before_any_work(work, capsys):
    log = str(work / "p.blf")
    refused(["replay", log, "-o", str(work / "missing" / "r.json"), "--rerun", str(work / "x.rrd")], capsys, work,
            "output folder does not exist")  # x.rrd not written
    refused(["fit-tire", str(work / "tyre.csv"), "-o", str(work / "fit.json"), "--plot",
             str(work / "missing" / "p.png")], capsys, work, "output folder does not exist")  # fit.json unchanged
    (work / "s.csv").write_text("old\n")
    refused(["simulate", "--scenario", "paper-high-mu", "--csv", str(work / "s.csv"), "--plot",
             str(work / "missing" / "p.png")], capsys, work, "output folder does not exist")  # s.csv unchanged


def test_a_failure_after_the_first_output_leaves_nothing_changed(work, capsys, monkeypatch):
    import tcal.fit.plot as plot

    def broken(path, *_a, **_k):
        raise OSError(errno.EIO, "Input/output error", str(path))

    monkeypatch.setattr(plot, "plot_fits", broken)
    refused(["fit-tire", str(work / "tyre.csv"), "-o", str(work / "fit.json"), "-o", str(work / "t.tir"),
             "--plot", str(work / "p.png")], capsys, work, "Input/output error")  # fit.json kept as it was


def test_permission_errors_on_writing_are_one_line(work, capsys, monkeypatch):
    import tempfile

    def denied(**_kw):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", denied)
    refused(["fit-tire", str(work / "tyre.csv"), "-o", str(work / "new.json")], capsys, work,
            f"{work / 'new.json'}: cannot write: Permission denied")
    refused(["simulate", "--scenario", "paper-high-mu", "--duration", "2", "--csv", str(work / "s.csv")], capsys,
            work, f"{work / 's.csv'}: cannot write: Permission denied")


def test_ctrl_c_exits_130_and_sigterm_143_with_nothing_written(work, capsys, monkeypatch):
    import tcal.fit.tire_io as tire_io

    real = tire_io.read_tire_data

    def interrupted(*a, **k):
        write_text_atomic(work / "fit.json", "half")  # an output staged before the interrupt
        raise KeyboardInterrupt

    monkeypatch.setattr(tire_io, "read_tire_data", interrupted)
    refused(["fit-tire", str(work / "tyre.csv"), "-o", str(work / "out.json")], capsys, work, "interrupted", 130)

    def terminated(*a, **k):
        with atomic_path(work / "out.json") as tmp:
            tmp.write_text("half")
            os.kill(os.getpid(), signal.SIGTERM)
        return real(*a, **k)

    monkeypatch.setattr(tire_io, "read_tire_data", terminated)
    refused(["fit-tire", str(work / "tyre.csv"), "-o", str(work / "out.json")], capsys, work, "terminated", 143)


@pytest.mark.parametrize("bad,match", [({"B": float("nan")}, "B must be finite"),
                                       ({"D": -0.6, "E": 5.0}, "D = -0.6 is outside")])
def test_replay_and_validate_refuse_a_nonsense_fit(work, capsys, bad, match):
    (work / "bad.json").write_text(json.dumps({"B": 8.0, "C": 1.6, "D": 0.8, "E": 0.2, **bad}))
    refused(["replay", str(work / "p.blf"), "--tire", str(work / "bad.json"), "--no-rerun"], capsys, work, match)
    refused(["validate", str(work / "p.blf"), "--tire", str(work / "bad.json")], capsys, work, match)


def test_estimate_force_refuses_a_calibration_holding_nan(work, capsys):
    d = json.loads((work / "cal.json").read_text())
    d["filter"]["meas_var"] = float("nan")
    (work / "nan.json").write_text(json.dumps(d))
    refused(["estimate-force", str(work / "p.blf"), "--cal", str(work / "nan.json"), "-o", str(work / "f.csv")],
            capsys, work, "filter.meas_var must be finite")


@pytest.mark.parametrize("value,match", [("nan", "finite"), ("inf", "finite"), ("1e7", "more than the 600 s")])
def test_simulate_duration_is_checked(work, capsys, value, match):
    refused(["simulate", "--scenario", "paper-high-mu", "--duration", value], capsys, work, match)


def test_synth_fleet_through_the_cli_writes_every_log_at_the_end(tmp_path, capsys):
    """Under the all-or-nothing guard the gzip'd and the cut log are built from scratch files and staged."""
    import gzip

    code, out, err = run_cli(["synth", "--fleet", "5", str(tmp_path / "fl"), "--duration", "2", "--json"], capsys)
    assert code == 0, err
    res = json.loads(out)
    unit = tmp_path / "fl" / "loader-01"
    assert sorted(p.name for p in unit.iterdir()) == sorted([Path(n).name for n in res["logs"]]
                                                            + ["reference_machine.toml"])  # no scratch left
    assert gzip.decompress((unit / "push_004.asc.gz").read_bytes()).startswith(b"date ")
    whole = tmp_path / "whole.blf"
    assert run_cli(["synth", "push-high-mu", "-o", str(whole), "--duration", "2"], capsys)[0] == 0
    assert 0 < (unit / "push_005.blf").stat().st_size < whole.stat().st_size  # the corrupt one is cut
