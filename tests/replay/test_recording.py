"""The rerun recording of a replay: written with tcal, read back with rerun's own RrdReader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import run_cli
from hypothesis import given, settings
from hypothesis import strategies as st

from tcal.replay import recording as recmod
from tcal.replay.recording import RecordingData, SceneGeometry, inspect_rrd, read_scalars, write_recording
from tcal.toolkit.errors import TcalError
from tcal.toolkit.params import MachineParams

N = 400
DT = 0.01
T = np.arange(N) * DT
PHASES = np.array([0.0, 0.5, 1.0, 1.5])
SINE4 = np.sin(2 * np.pi * 0.7 * T[:, None] + PHASES)
OMEGA = np.array([2.0, 2.1, 1.9, 2.05])  # rad/s, constant replayed wheel speeds


def full_data() -> RecordingData:
    """Every field present, each with a distinct known shape."""
    kref = 0.12 + 0.01 * np.sin(2 * np.pi * 5 * T)
    return RecordingData(
        time=T, wheel_speed=3.0 * SINE4, wheel_speed_replay=np.tile(OMEGA, (N, 1)),
        vehicle_speed=0.8 + 0.1 * np.cos(T), vehicle_speed_replay=np.full(N, 0.75),
        kappa=0.1 * SINE4, kappa_replay=0.1 * SINE4 + 0.01, kappa_ref=kref, kappa_hat=np.full(N, 0.12),
        brake_pressure=1e6 * np.abs(SINE4), brake_pressure_replay=2e6 * np.abs(SINE4),
        force_total=3.0e4 + 10 * T, force_total_replay=3.3e4 + 10 * T,
        push_force=2.0e4 - T, push_force_replay=2.1e4 - T,
        position_x=0.8 * T, position_x_replay=0.75 * T, wheel_angle_replay=OMEGA * T[:, None],
        boom_angle=np.full(N, -0.6), bucket_angle=0.05 * T,
        force_total_replay_lo=3.2e4 + 10 * T, force_total_replay_hi=3.4e4 + 10 * T,
        boom_head_pressure=1e7 + T, boom_rod_pressure=2e6 + T, bucket_head_pressure=5e6 - T,
        bucket_rod_pressure=1e6 + 2 * T)


def chunks_by_entity(path: Path, store: str = "recording") -> dict[str, list]:
    """Record batches per entity path, straight from rerun's reader (independent of tcal's helpers)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    entry = reader.recordings()[0] if store == "recording" else reader.blueprints()[0]
    out: dict[str, list] = {}
    for c in reader.store(store=entry).stream():
        out.setdefault(c.entity_path, []).append(c.to_record_batch())
    return out


def column(path: Path, entity: str, name: str) -> tuple[np.ndarray, list]:
    """(time ns, values) of one component column of one entity, sorted by time."""
    ts, vals = [], []
    for b in chunks_by_entity(path)[entity]:
        if name in b.schema.names and "time" in b.schema.names:
            ts += b.column("time").cast("int64").to_pylist()
            vals += b.column(name).to_pylist()
    order = np.argsort(ts, kind="stable")
    return np.asarray(ts)[order], [vals[i] for i in order]


@pytest.fixture(scope="module")
def rrd(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    write_recording(path, full_data())
    return path


def test_sine_comes_back_equal_at_the_same_times(rrd: Path) -> None:
    t_ns, vals = column(rrd, "/speeds/wheel/measured", "Scalars:scalars")
    assert t_ns.tolist() == [k * 10_000_000 for k in range(N)]  # exact ns: rounding, not truncation
    np.testing.assert_array_equal(np.array(vals), 3.0 * SINE4)
    t_ns, vals = column(rrd, "/slips/kappa_ref", "Scalars:scalars")
    np.testing.assert_array_equal(np.array(vals)[:, 0], 0.12 + 0.01 * np.sin(2 * np.pi * 5 * T))


def test_every_field_lands_on_its_entity(rrd: Path) -> None:
    d = full_data()
    for s in recmod.SERIES:
        _, vals = column(rrd, "/" + s.entity, "Scalars:scalars")
        want = np.asarray(getattr(d, s.field), dtype=float).reshape(N, -1)
        np.testing.assert_array_equal(np.array(vals), want, err_msg=s.entity)


def test_series_lines_name_each_wheel_and_unit(rrd: Path) -> None:
    batches = [b for b in chunks_by_entity(rrd)["/brakes/pressure/replayed"] if "SeriesLines:names" in b.schema.names]
    names = batches[0].column("SeriesLines:names").to_pylist()[0]
    assert names == [f"p replayed {w} (Pa)" for w in ("fl", "fr", "rl", "rr")]
    colours = batches[0].column("SeriesLines:colors").to_pylist()[0]
    assert len(set(colours)) == 4


def test_blueprint_has_four_time_series_views_beside_a_3d_view(rrd: Path) -> None:
    views = {}
    for batches in chunks_by_entity(rrd, store="blueprint").values():
        for b in batches:
            if "ViewBlueprint:space_origin" in b.schema.names:
                views[b.column("ViewBlueprint:space_origin").to_pylist()[0][0]] = \
                    b.column("ViewBlueprint:class_identifier").to_pylist()[0][0]
    assert {o: views[o] for o in ("/speeds", "/slips", "/forces", "/brakes")} == dict.fromkeys(
        ("/speeds", "/slips", "/forces", "/brakes"), "TimeSeries")
    assert views["/world"] == "3D"
    entities = set(chunks_by_entity(rrd))
    for origin in views:  # every view has something to show
        assert any(e.startswith(origin + "/") for e in entities), origin
    assert {"/slips/kappa_ref", "/slips/kappa_hat", "/forces/total/replayed", "/forces/push/estimated"} <= entities


def test_fixed_recording_id_and_same_entity_data_on_rewrite(rrd: Path, tmp_path: Path) -> None:
    other = tmp_path / "again.rrd"
    write_recording(other, full_data())

    def content(path: Path) -> dict[str, list]:
        out = {}
        for ent, batches in chunks_by_entity(path).items():
            rows = []
            for b in batches:
                cols = {n: b.column(n).to_pylist() for n in b.schema.names if n != "rerun.controls.RowId"}
                rows.append(sorted(cols.items()))
            out[ent] = sorted(rows, key=repr)
        return out

    assert content(rrd) == content(other)
    assert inspect_rrd(other).recordings == [{"application_id": "tcal", "recording_id": "tcal-replay"}]
    custom = tmp_path / "custom.rrd"
    write_recording(custom, RecordingData(time=T[:3]), recording_id="run-7", application_id="tcal-test")
    assert inspect_rrd(custom).recordings == [{"application_id": "tcal-test", "recording_id": "run-7"}]


def test_machine_moves_along_x_and_wheels_turn_by_their_angle(rrd: Path) -> None:
    t_ns, tr = column(rrd, "/world/replayed", "Transform3D:translation")
    np.testing.assert_allclose(np.array(tr)[:, 0, 0], 0.75 * T, rtol=0, atol=1e-5)  # float32 inside rerun
    _, tr_m = column(rrd, "/world/measured", "Transform3D:translation")
    np.testing.assert_allclose(np.array(tr_m)[:, 0, 0], 0.8 * T, rtol=0, atol=1e-5)
    g = SceneGeometry.from_machine(MachineParams())
    for i, w in enumerate(("fl", "fr", "rl", "rr")):
        _, q = column(rrd, f"/world/replayed/wheels/{w}", "Transform3D:quaternion")
        q = np.array(q)[:, 0, :]
        np.testing.assert_allclose(q[:, [0, 2]], 0.0, atol=1e-7)  # a pure rotation about the axle (y)
        angle = 2 * np.arctan2(q[:, 1], q[:, 3])
        want = np.angle(np.exp(1j * OMEGA[i] * T))  # wrapped to (−π, π]
        np.testing.assert_allclose(np.angle(np.exp(1j * (angle - want))), 0.0, atol=1e-5)
        _, pos = column(rrd, f"/world/replayed/wheels/{w}", "Transform3D:translation")
        x_axle = g.cg_to_front if w[0] == "f" else -g.cg_to_rear
        np.testing.assert_allclose(np.array(pos)[0, 0], [x_axle, (0.75 if w[1] == "l" else -0.75), 0.394], atol=1e-6)


def test_wheel_angle_integrated_from_speed_when_not_given(tmp_path: Path) -> None:
    path = tmp_path / "noangle.rrd"
    write_recording(path, RecordingData(time=T, wheel_speed_replay=np.tile(OMEGA, (N, 1))))
    _, q = column(path, "/world/replayed/wheels/rl", "Transform3D:quaternion")
    angle = 2 * np.arctan2(np.array(q)[:, 0, 1], np.array(q)[:, 0, 3])
    np.testing.assert_allclose(np.angle(np.exp(1j * (angle - OMEGA[2] * T))), 0.0, atol=1e-5)


@settings(max_examples=30, deadline=None)
@given(a=st.floats(-50, 50), b=st.floats(-50, 50), n=st.integers(2, 50))
def test_integrate_angle_exact_for_linear_speed(a: float, b: float, n: int) -> None:
    t = np.linspace(0.0, 2.0, n)
    theta = recmod.integrate_angle(t, np.column_stack([a + b * t] * 4))
    np.testing.assert_allclose(theta[:, 3], a * t + 0.5 * b * t**2, atol=1e-9 * (1 + abs(a) + abs(b)))


def test_missing_fields_are_skipped(tmp_path: Path) -> None:
    path = tmp_path / "sparse.rrd"
    write_recording(path, RecordingData(time=T, vehicle_speed=np.cos(T)))
    ents = set(inspect_rrd(path).entities)
    assert "/speeds/vehicle/measured" in ents
    assert not any(e.startswith(("/slips", "/forces", "/brakes", "/world/measured")) for e in ents)
    assert "/world/replayed/wheels/fr" in ents  # the machine is still drawn (standing at x = 0)
    t, v = read_scalars(path, "speeds/vehicle/measured")
    np.testing.assert_array_equal(v[:, 0], np.cos(T))
    np.testing.assert_allclose(t, T, atol=1e-12)


def test_logging_is_column_wise(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """The number of per-call logs does not grow with the number of samples."""
    import rerun as rr

    counts = []
    orig = rr.RecordingStream.log
    for n in (5, 300):
        calls = [0]

        def spy(self, path, *args, _calls=calls, **kw):  # noqa: ANN001
            if self.get_recording_id() == "tcal-replay":  # the data, not the blueprint's own stream
                _calls[0] += 1
                assert kw.get("static") is True, f"{path}: only static shapes/styles may be logged per call"
            return orig(self, path, *args, **kw)

        monkeypatch.setattr(rr.RecordingStream, "log", spy)
        d = full_data()
        sub = RecordingData(**{k: (v[:n] if isinstance(v, np.ndarray) else v) for k, v in d.__dict__.items()})
        write_recording(tmp_path / f"n{n}.rrd", sub)
        counts.append(calls[0])
    assert counts[0] == counts[1] > 0


@pytest.mark.parametrize("bad, needle", [
    (dict(time=T, kappa=np.zeros((N, 3))), "'kappa' must have shape (400, 4)"),
    (dict(time=T, force_total=np.zeros(N - 1)), "'force_total'"),
    (dict(time=T[::-1]), "'time' decreases at sample 1"),
    (dict(time=np.array([0.0, np.nan])), "'time' is not finite at sample 1"),
    (dict(time=np.array([])), "non-empty"),
])
def test_bad_input_is_a_tcal_error(tmp_path: Path, bad: dict, needle: str) -> None:
    with pytest.raises(TcalError) as exc:
        write_recording(tmp_path / "bad.rrd", RecordingData(**bad))
    assert needle in str(exc.value)
    assert not list(tmp_path.iterdir())


def test_failed_write_leaves_target_untouched(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    target = tmp_path / "keep.rrd"
    target.write_bytes(b"old")

    def boom(*_a, **_k):  # noqa: ANN002, ANN003
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(recmod, "_send_scene", boom)
    with pytest.raises(RuntimeError):
        write_recording(target, full_data())
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["keep.rrd"]


def test_geometry_follows_machine_params() -> None:
    m = MachineParams().with_values({"wheel.dynamic_radius": 0.7, "chassis.cg_to_front": 1.5})
    g = SceneGeometry.from_machine(m, track=2.0)
    assert (g.wheel_radius, g.cg_to_front, g.track, g.wheelbase) == (0.7, 1.5, 2.0, 1.5 + 0.79)


# --- tcal view ---------------------------------------------------------------------------------------------


def test_view_dry_run_json_names_file_command_and_views(rrd: Path, capsys: pytest.CaptureFixture[str],
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    import subprocess

    def no_gui(*_a, **_k):  # noqa: ANN002, ANN003
        raise AssertionError("dry run must not start anything")

    monkeypatch.setattr(subprocess, "Popen", no_gui)
    monkeypatch.setattr(subprocess, "run", no_gui)
    code, out, _ = run_cli(["view", str(rrd), "--dry-run", "--json"], capsys)
    assert code == 0
    res = json.loads(out)
    assert res["spawned"] is False and res["command"][-1] == str(rrd.resolve())
    assert Path(res["command"][0]).name.startswith("rerun")
    assert {"/speeds", "/slips", "/forces", "/brakes", "/world"} <= set(res["views"])
    assert res["recordings"] == [{"application_id": "tcal", "recording_id": "tcal-replay"}]


class FakePopen:
    """Stands in for the viewer process: records the command, exits with `code` (None = still running)."""

    code: int | None = None
    seen: dict = {}

    def __init__(self, cmd, **kw):  # noqa: ANN001, ANN003
        FakePopen.seen = {"cmd": cmd, "kw": kw}
        self.pid = 4242

    def wait(self, timeout=None):  # noqa: ANN001
        import subprocess

        if self.code is None:
            raise subprocess.TimeoutExpired("rerun", timeout)
        return self.code


def test_view_spawns_the_viewer_detached(rrd: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import subprocess

    monkeypatch.setattr(subprocess, "Popen", FakePopen)
    monkeypatch.setattr(FakePopen, "code", None)
    monkeypatch.setenv("DISPLAY", ":0")
    res = recmod.open_viewer(rrd)
    assert res.spawned and res.pid == 4242 and res.returncode is None
    assert FakePopen.seen["cmd"][-1] == str(rrd.resolve()) and FakePopen.seen["kw"]["start_new_session"] is True


def test_view_reports_a_viewer_that_dies_at_start(rrd: Path, monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    import subprocess

    monkeypatch.setattr(subprocess, "Popen", FakePopen)
    monkeypatch.setattr(FakePopen, "code", 3)
    monkeypatch.setenv("DISPLAY", ":0")
    code, out, err = run_cli(["view", str(rrd)], capsys)
    assert code == 1 and "opened" in out and "exited with code 3" in err


def test_view_without_display_suggests_web(rrd: Path, monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    import subprocess

    monkeypatch.setattr(subprocess, "Popen", FakePopen)
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(recmod.sys, "platform", "linux")
    code, out, err = run_cli(["view", str(rrd)], capsys)
    assert code == 2 and out == "" and "--web" in err and err.count("\n") == 1


def test_view_web_serves_in_the_foreground(rrd: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import subprocess

    ran = {}

    def fake_run(cmd, check):  # noqa: ANN001
        ran["cmd"] = cmd
        return subprocess.CompletedProcess(cmd, 0)

    monkeypatch.setattr(subprocess, "run", fake_run)
    res = recmod.open_viewer(rrd, web=True)
    assert ran["cmd"][-2:] == ["--web-viewer", str(rrd.resolve())] and res.returncode == 0


@pytest.mark.parametrize("make", ["missing", "text", "empty", "folder"])
def test_view_bad_file_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], make: str) -> None:
    path = tmp_path / "x.rrd"
    if make == "text":
        path.write_text("time,speed\n0,1\n")
    elif make == "empty":
        path.write_bytes(b"")
    elif make == "folder":
        path.mkdir()
    code, out, err = run_cli(["view", str(path), "--dry-run"], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and str(path) in err and "Traceback" not in err


def test_replayed_fields_maps_simulator_channels(tmp_path: Path) -> None:
    """A stand-in SimResult with distinct constants per channel: each lands on the documented field."""
    wheels = ("fl", "fr", "rl", "rr")
    names = ["x", "v", "f_pile"] + [f"{p}_{w}" for p in ("omega", "kappa", "kappa_ref", "kappa_hat", "p_brake",
                                                        "fx", "theta") for w in wheels]
    value = {n: float(i + 1) for i, n in enumerate(names)}

    class FakeSim:
        time = T

        def __getitem__(self, name: str) -> np.ndarray:
            return np.full((2, N), value[name])

        def wheels(self, prefix: str) -> np.ndarray:
            return np.stack([self[f"{prefix}_{w}"] for w in wheels], axis=2)

        def total_fx(self) -> np.ndarray:
            return self.wheels("fx").sum(axis=2)

    f = recmod.replayed_fields(FakeSim(), row=1)
    assert f["position_x_replay"][0] == value["x"] and f["push_force_replay"][0] == value["f_pile"]
    assert f["kappa_hat"][0].tolist() == [value[f"kappa_hat_{w}"] for w in wheels]
    assert f["force_total_replay"][0] == sum(value[f"fx_{w}"] for w in wheels)
    path = tmp_path / "sim.rrd"
    write_recording(path, RecordingData(time=T, **f))
    _, ref = read_scalars(path, "slips/kappa_ref")
    assert ref.shape == (N, 4) and ref[0].tolist() == [value[f"kappa_ref_{w}"] for w in wheels]


def test_position_gap_does_not_move_the_machine_to_the_origin(tmp_path: Path) -> None:
    x = 5.0 + 0.75 * T
    x[100:110] = np.nan
    path = tmp_path / "gap.rrd"
    write_recording(path, RecordingData(time=T, position_x_replay=x))
    _, tr = column(path, "/world/replayed", "Transform3D:translation")
    xs = np.array(tr)[:, 0, 0]
    np.testing.assert_allclose(xs[100:110], x[99], atol=1e-5)
    _, v = read_scalars(path, "position/x/replayed")  # the plotted series keeps the gap
    assert np.isnan(v[100:110, 0]).all() and v[99, 0] == x[99]


def test_a_failed_write_of_the_recording_is_one_error_and_leaves_nothing(tmp_path, monkeypatch):
    """rerun writes the file in a thread; when that thread dies (disk full) its flush raises RuntimeError —
    which must become a TcalError naming the file, with neither the target nor a temp file left behind."""
    import rerun as rr

    from tcal.toolkit.errors import TcalError

    def broken_flush(self, *a, **k):
        raise RuntimeError("File-writer thread shut down prematurely")

    monkeypatch.setattr(rr.RecordingStream, "flush", broken_flush)
    path = tmp_path / "r.rrd"
    with pytest.raises(TcalError, match=r"r\.rrd.*cannot write the recording.*disk full"):
        write_recording(path, full_data())
    assert list(tmp_path.iterdir()) == []
