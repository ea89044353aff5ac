"""Audit 9, finding 7: a signals table's declared units (Parquet field metadata `unit`, the CSV sidecar's
`units`, as tcal writes them) are converted to SI on reading, or refused when they do not fit the channel."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from helpers import run_cli

from tcal.toolkit.errors import TcalError
from tcal.toolkit.io.load import load_log


def _parquet(path: Path, cols: dict[str, np.ndarray], units: dict[str, str], start: str | None = None) -> Path:
    table = pa.table(cols)
    fields = [f.with_metadata({"unit": units[f.name]}) if f.name in units else f for f in table.schema]
    meta = {b"start_time": start.encode()} if start else None
    pq.write_table(table.cast(pa.schema(fields, metadata=meta)), path)
    return path


T = np.arange(5) * 0.1
CAL = Path(__file__).resolve().parents[2] / "sample_logs" / "reference_force_cal.json"


def test_parquet_bar_and_degrees_are_converted_to_si(tmp_path: Path) -> None:
    p = _parquet(tmp_path / "t.parquet", {"time": T, "boom_head_pressure": np.full(5, 120.0),
                                          "boom_angle": np.full(5, 30.0), "wheel_speed_fl": np.full(5, 60.0)},
                 {"time": "s", "boom_head_pressure": "bar", "boom_angle": "deg", "wheel_speed_fl": "rpm"})
    got = load_log(p)
    np.testing.assert_allclose(got.signals["boom_head_pressure"], 120.0 * 1e5)  # 1 bar = 1e5 Pa (exact)
    np.testing.assert_allclose(got.signals["boom_angle"], math.radians(30.0))
    np.testing.assert_allclose(got.signals["wheel_speed_fl"], 60.0 * 2 * math.pi / 60)  # 1 rev/s
    np.testing.assert_allclose(got.signals["time"], T)
    assert any("boom_head_pressure" in n and "bar" in n for n in got.notes)


def test_tcal_own_si_units_are_kept_as_they_are(tmp_path: Path) -> None:
    p = _parquet(tmp_path / "t.parquet", {"time": T, "boom_head_pressure": np.full(5, 1.2e7),
                                          "accel_x": np.full(5, 0.5), "drive_torque": np.full(5, 900.0)},
                 {"time": "s", "boom_head_pressure": "Pa", "accel_x": "m/s²", "drive_torque": "N·m"})
    got = load_log(p)
    np.testing.assert_array_equal(got.signals["boom_head_pressure"], 1.2e7)
    np.testing.assert_array_equal(got.signals["accel_x"], 0.5)
    assert got.notes == []


def test_csv_sidecar_units_and_start_time(tmp_path: Path) -> None:
    p = tmp_path / "t.csv"
    pd.DataFrame({"time": T * 1000, "boom_rod_pressure": np.full(5, 2.5)}).to_csv(p, index=False)
    (tmp_path / "t.csv-metadata.json").write_text(json.dumps(
        {"url": "t.csv", "start_time": "2024-01-02T03:04:05+00:00",
         "units": {"time": "ms", "boom_rod_pressure": "MPa"}}))
    got = load_log(p)
    np.testing.assert_allclose(got.signals["time"], T)
    np.testing.assert_allclose(got.signals["boom_rod_pressure"], 2.5e6)
    assert got.start_time == pd.Timestamp("2024-01-02T03:04:05Z").timestamp()


@pytest.mark.parametrize(("col", "unit"), [("boom_head_pressure", "degC"), ("boom_angle", "%"),
                                           ("vehicle_speed", "furlong")])
def test_a_unit_that_does_not_fit_the_channel_is_refused(tmp_path: Path, col: str, unit: str) -> None:
    p = _parquet(tmp_path / "t.parquet", {"time": T, col: np.ones(5)}, {col: unit})
    with pytest.raises(TcalError, match=rf"t\.parquet.*column '{col}' has unit '{unit}'"):
        load_log(p)


def test_estimate_force_on_a_bar_table_refuses_a_wrong_unit_in_one_line(tmp_path: Path, capsys) -> None:
    p = _parquet(tmp_path / "t.parquet", {"time": T, "boom_head_pressure": np.ones(5)}, {"boom_head_pressure": "N"})
    code, out, err = run_cli(["estimate-force", str(p), "--cal", str(CAL),
                              "-o", str(tmp_path / "f.csv")], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "not a pressure" in err
    assert not (tmp_path / "f.csv").exists()
