"""Rerun recording benchmark: tcal's column-wise `write_recording` vs the same series logged row by row.

Usage: python benchmarks/bench_recording.py [--seconds 120] [--rate 100]

Both write the same 18 time-series entities (every RecordingData field, 54 scalar lines) for a log of
`seconds` at `rate` Hz to an .rrd:
  * tcal.replay.recording.write_recording (send_columns, plus the 3D machine and blueprint),
  * the peer: `rec.set_time("time", duration=t)` + `rec.log(entity, rr.Scalars(row))` for every row and
    entity (the per-row idiom of rerun's tutorials), time series only, no 3D scene.
Prints the wall time of each, the ratio, and the file sizes.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def make_data(n: int, rate: float):  # noqa: ANN201
    from tcal.replay.recording import RecordingData

    t = np.arange(n) / rate
    w4 = np.sin(t[:, None] + np.arange(4))
    return RecordingData(
        time=t, wheel_speed=w4, wheel_speed_replay=w4, vehicle_speed=np.cos(t), vehicle_speed_replay=np.cos(t),
        kappa=0.1 * w4, kappa_replay=0.1 * w4, kappa_ref=np.full(n, 0.1), kappa_hat=np.full(n, 0.1),
        brake_pressure=1e6 * w4, brake_pressure_replay=1e6 * w4, force_total=t, force_total_replay=t,
        push_force=t, push_force_replay=t, position_x=t, position_x_replay=t, boom_angle=0 * t, bucket_angle=0 * t)


def per_row(path: Path, data) -> None:  # noqa: ANN001
    import rerun as rr

    from tcal.replay.recording import SERIES

    rec = rr.RecordingStream("tcal-bench", recording_id="peer", send_properties=False)
    rec.save(path)
    series = [(s.entity, np.asarray(getattr(data, s.field)).reshape(len(data.time), -1)) for s in SERIES]
    for i, ti in enumerate(data.time):
        rec.set_time("time", duration=float(ti))
        for entity, arr in series:
            rec.log(entity, rr.Scalars(arr[i]))
    rec.flush()
    rec.disconnect()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--rate", type=float, default=100.0)
    args = ap.parse_args()

    from tcal.replay.recording import write_recording

    n = int(args.seconds * args.rate)
    data = make_data(n, args.rate)
    with tempfile.TemporaryDirectory() as tmp:
        ours, peer = Path(tmp) / "ours.rrd", Path(tmp) / "peer.rrd"
        write_recording(Path(tmp) / "warmup.rrd", make_data(10, args.rate))  # rerun start-up cost
        t0 = time.perf_counter()
        write_recording(ours, data)
        t_ours = time.perf_counter() - t0
        t0 = time.perf_counter()
        per_row(peer, data)
        t_peer = time.perf_counter() - t0
        print(f"rows: {n} ({args.seconds:g} s at {args.rate:g} Hz), 18 series entities")
        print(f"write_recording (columns + 3D + blueprint): {t_ours:.3f} s, {ours.stat().st_size / 1e6:.2f} MB")
        print(f"per-row rr.log peer (series only):          {t_peer:.3f} s, {peer.stat().st_size / 1e6:.2f} MB")
        print(f"speed-up: {t_peer / t_ours:.1f}x")


if __name__ == "__main__":
    main()
