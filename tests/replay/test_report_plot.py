"""`tcal replay --report` (PNG/PDF/HTML pages with the expected panels) and run-specific rerun recordings."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tcal.replay.recording import RecordingData, inspect_rrd, recording_id_for, write_recording
from tcal.replay.report_plot import PANEL_TITLES, PANELS, ReportPage, report_figure, write_report
from tcal.toolkit.errors import TcalError

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
N = 300
T = np.linspace(0.0, 6.0, N)


def page(gain: float = 0.3) -> ReportPage:
    ones = np.ones((N, 4))
    data = RecordingData(
        time=T, wheel_speed=2.0 * ones, wheel_speed_replay=1.8 * ones, vehicle_speed=np.full(N, 0.5),
        vehicle_speed_replay=np.full(N, 0.45), kappa=0.6 * ones, kappa_replay=0.45 * ones,
        kappa_ref=np.full(N, 0.45), kappa_hat=np.full(N, 0.44), brake_pressure=np.zeros((N, 4)),
        brake_pressure_replay=5e6 * ones, force_total=np.full(N, 1.5e4), force_total_replay=np.full(N, 1.9e4),
        force_total_replay_lo=np.full(N, 1.8e4), force_total_replay_hi=np.full(N, 2.0e4))
    summary = {"log": "x.blf", "push": {"t_start_s": 1.0, "t_end_s": 5.0}, "force_window_s": 1.0,
               "baseline_force_N": 1.5e4, "predicted_force_N": 1.5e4 * (1 + gain), "traction_gain": gain,
               "traction_gain_ci95": [gain - 0.05, gain + 0.05], "kappa_setpoint_final": 0.44,
               "surface": {"B": 3.2, "C": 1.55, "D": 0.62, "E": 0.0, "kappa_peak": 0.5, "mu_peak": 0.62},
               "tire_source": "log", "warnings": ["a warning <b>"], "notes": []}
    return ReportPage(data, summary)


def test_figure_has_the_four_panels_per_push_and_shaded_window() -> None:
    fig = report_figure([page(), page(0.1)])
    titles = [ax.get_title(loc="left") for ax in fig.axes]
    assert titles == [PANEL_TITLES[p] for p in PANELS] * 2
    forces = fig.axes[3]
    spans = [p for p in forces.patches if p.get_alpha() and abs(p.get_alpha() - 0.18) < 1e-9]
    assert len(spans) == 1  # the baseline window, [t_end - 1 s, t_end]
    r = spans[0]
    assert (r.get_x(), r.get_x() + r.get_width()) == pytest.approx((4.0, 5.0))
    assert len(forces.collections) >= 1  # the predicted band


def test_png_pdf_html_written(tmp_path: Path) -> None:
    png = write_report(tmp_path / "r.png", [page()])
    with Image.open(png) as im:
        assert im.format == "PNG" and im.info["tcal:panels"] == ",".join(PANELS)
        assert np.asarray(im.convert("L")).std() > 10  # something is drawn
    pdf = write_report(tmp_path / "r.pdf", [page(), page(0.2)]).read_bytes()
    assert pdf.startswith(b"%PDF") and b"/Count 2" in pdf  # one page per push
    html = write_report(tmp_path / "r.html", [page(), page(0.2)]).read_text()
    assert html.count("<section class='push'>") == 2 and html.count("data:image/png;base64,") == 2
    assert "+30.0%" in html and "a warning &lt;b&gt;" in html


def test_bad_report_suffix(tmp_path: Path) -> None:
    with pytest.raises(TcalError, match="report must end in"):
        write_report(tmp_path / "r.jpg", [page()])


def test_recording_ids_depend_on_log_and_options(tmp_path: Path) -> None:
    log = SAMPLES / "push_high_mu.blf"
    a = recording_id_for(log, {"setpoint0": 0.4})
    assert a == recording_id_for(log, {"setpoint0": 0.4})
    assert a != recording_id_for(log, {"setpoint0": 0.3})
    assert a != recording_id_for(SAMPLES / "push_low_mu.blf", {"setpoint0": 0.4})
    rrd = tmp_path / "w.rrd"
    write_recording(rrd, RecordingData(time=T, vehicle_speed=np.ones(N), start_time=1.767e9),
                    recording_id=a, recording_name="push_high_mu.blf")
    assert inspect_rrd(rrd).recordings[0]["recording_id"] == a
    from rerun.chunk import RrdReader

    names = set()
    for c in RrdReader(rrd).store().stream():
        if c.entity_path == "/speeds/vehicle/measured":
            names |= set(c.to_record_batch().schema.names)
    assert {"time", "wall_time"} <= names


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tcal.cli.main", *args], capture_output=True, text=True,
                          timeout=900)


def test_cli_report_and_two_runs_have_different_recordings(tmp_path: Path) -> None:
    log = SAMPLES / "push_high_mu.blf"
    runs = []
    for k, (sp, rep) in enumerate(((0.4, "r.png"), (0.3, "r.html"))):
        p = _cli("replay", str(log), "--setpoint0", str(sp), "--rerun", str(tmp_path / f"{k}.rrd"),
                 "--report", str(tmp_path / rep), "--json")
        assert p.returncode == 0, p.stderr
        runs.append(json.loads(p.stdout))
    ids = [inspect_rrd(tmp_path / f"{k}.rrd").recordings[0]["recording_id"] for k in range(2)]
    assert ids[0] != ids[1] and ids == [r["recording_id"] for r in runs]
    with Image.open(tmp_path / "r.png") as im:
        assert im.info["tcal:panels"] == ",".join(PANELS)
    html = (tmp_path / "r.html").read_text()
    assert f"{runs[1]['traction_gain']:+.1%}" in html
    ents = inspect_rrd(tmp_path / "0.rrd").entities
    assert {"/forces/total/band_lo", "/implement/pressure/boom_head", "/implement/boom_angle"} <= set(ents)
