"""The rerun recording of a replay: time series column-wise, a moving 3D machine, and a blueprint.

`write_recording` turns a `RecordingData` (SI arrays on one time base) into one `.rrd` file holding
the recording *and* its default blueprint: four time-series views (speeds, slips + setpoint, forces,
brake pressures) beside a 3D view of the machine. `inspect_rrd` / `open_viewer` back `tcal view`.

rerun is imported inside the functions only (it is heavy), so importing this module stays cheap.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from tcal.toolkit.errors import TcalError
from tcal.toolkit.filters import hold_last
from tcal.toolkit.params import MachineParams
from tcal.toolkit.vehicle import WHEELS

# Entity paths of the time series, per blueprint view (origin = the first path component).
VIEW_ORIGINS = ("speeds", "slips", "forces", "brakes")
SCENE_ORIGIN = "world"
MEASURED_LANE_Y = 3.0  # m: the measured machine drives beside the replayed one

# tab10-like colours per wheel; the measured trace is a lighter shade of the replayed one.
_WHEEL_RGB = {"fl": (31, 119, 180), "fr": (255, 127, 14), "rl": (44, 160, 44), "rr": (214, 39, 40)}
_REPLAYED_WIDTH = 2.0
_MEASURED_WIDTH = 1.0


@dataclass(frozen=True)
class SceneGeometry:
    """Display-only dimensions of the 3D machine (m). Axles from the machine file, the rest nominal.

    The machine frame has its origin on the ground below the centre of gravity, x forward, y left,
    z up; the front axle is at +cg_to_front, the rear axle at −cg_to_rear.
    """

    wheel_radius: float = 0.394  # r_d
    cg_to_front: float = 0.95  # l1
    cg_to_rear: float = 0.79  # l2
    track: float = 1.5  # wheel centre to wheel centre across the machine (not in the machine file)
    wheel_width: float = 0.35
    body_length: float = 2.9
    body_width: float = 1.2
    body_height: float = 1.0
    boom_length: float = 2.2
    boom_pivot_height: float = 1.6
    bucket_width: float = 1.7
    machine_name: str = "reference"

    @property
    def wheelbase(self) -> float:
        """l = l1 + l2 (m)."""
        return self.cg_to_front + self.cg_to_rear

    @classmethod
    def from_machine(cls, m: MachineParams | None = None, **overrides: Any) -> SceneGeometry:
        """Take radius, axle positions and boom length from `MachineParams` (defaults: reference machine)."""
        m = m if m is not None else MachineParams()
        kw: dict[str, Any] = dict(wheel_radius=m.wheel.dynamic_radius, cg_to_front=m.chassis.cg_to_front,
                                  cg_to_rear=m.chassis.cg_to_rear, boom_length=m.implement.boom_length,
                                  machine_name=m.name)
        kw.update(overrides)
        return cls(**kw)


@dataclass(frozen=True)
class PushMarker:
    """One push on the timeline (s): pile contact, the push phase, and the window the gain is measured over."""

    index: int
    t_contact: float
    t_start: float
    t_end: float
    window: tuple[float, float]
    gain: float = float("nan")


@dataclass
class RecordingData:
    """Measured and replayed signals on one time base, all SI. Any array but `time` may be None (skipped).

    Per-wheel arrays have shape (n, 4) in the order fl, fr, rl, rr; the others shape (n,);
    `kappa_ref` and `kappa_hat` may be either (one setpoint for all wheels, or one per wheel).
    """

    time: np.ndarray  # s, non-decreasing
    wheel_speed: np.ndarray | None = None  # rad/s, measured (n, 4)
    wheel_speed_replay: np.ndarray | None = None  # rad/s, replayed (n, 4)
    vehicle_speed: np.ndarray | None = None  # m/s, measured
    vehicle_speed_replay: np.ndarray | None = None  # m/s, replayed
    kappa: np.ndarray | None = None  # slip ratio (eq. 12), measured (n, 4)
    kappa_replay: np.ndarray | None = None  # slip ratio, replayed (n, 4)
    kappa_ref: np.ndarray | None = None  # PID setpoint actually applied (incl. ES dither); (n,) or (n, 4)
    kappa_hat: np.ndarray | None = None  # ES estimate of the optimal slip κ*; (n,) or (n, 4)
    brake_pressure: np.ndarray | None = None  # Pa, measured (n, 4)
    brake_pressure_replay: np.ndarray | None = None  # Pa, replayed (n, 4)
    force_total: np.ndarray | None = None  # N, ΣF_x (eq. 14) measured / estimated from the log
    force_total_replay: np.ndarray | None = None  # N, ΣF_x predicted by the replay
    push_force: np.ndarray | None = None  # N, pile force F_p estimated from the log
    push_force_replay: np.ndarray | None = None  # N, pile force F_p in the replay
    position_x: np.ndarray | None = None  # m, machine position, measured
    position_x_replay: np.ndarray | None = None  # m, machine position, replayed
    wheel_angle_replay: np.ndarray | None = None  # rad, wheel rotation angles, replayed (n, 4)
    boom_angle: np.ndarray | None = None  # rad, boom above horizontal
    bucket_angle: np.ndarray | None = None  # rad, bucket relative to the boom
    force_total_replay_lo: np.ndarray | None = None  # N, 2.5 % of ΣF_x over the surface draws
    force_total_replay_hi: np.ndarray | None = None  # N, 97.5 % of ΣF_x over the surface draws
    boom_head_pressure: np.ndarray | None = None  # Pa, lift cylinder head side
    boom_rod_pressure: np.ndarray | None = None  # Pa
    bucket_head_pressure: np.ndarray | None = None  # Pa, tilt cylinder head side
    bucket_rod_pressure: np.ndarray | None = None  # Pa
    geometry: SceneGeometry = field(default_factory=SceneGeometry)
    pushes: list[PushMarker] = field(default_factory=list)  # every replayed push, for the timeline markers
    start_time: float | None = None  # epoch s (UTC) of time = 0, when the log records it: the `wall_time` timeline


_PER_WHEEL = {"wheel_speed", "wheel_speed_replay", "kappa", "kappa_replay", "brake_pressure",
              "brake_pressure_replay", "wheel_angle_replay"}


_EITHER = {"kappa_ref", "kappa_hat"}  # (n,) or (n, 4)


def _array_fields() -> list[str]:
    return [f.name for f in fields(RecordingData) if f.name not in ("time", "geometry", "pushes", "start_time")]


def validate_data(data: RecordingData) -> dict[str, np.ndarray]:
    """Check shapes and the time base; return the present arrays as float64 (TcalError naming the field)."""
    t = np.asarray(data.time, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise TcalError(f"recording: 'time' must be a non-empty 1-D array, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        bad = int(np.flatnonzero(~np.isfinite(t))[0])
        raise TcalError(f"recording: 'time' is not finite at sample {bad}")
    if t.size > 1 and np.any(np.diff(t) < 0):
        bad = int(np.flatnonzero(np.diff(t) < 0)[0]) + 1
        raise TcalError(f"recording: 'time' decreases at sample {bad} ({t[bad - 1]} s -> {t[bad]} s)")
    out = {"time": t}
    n = t.size
    for name in _array_fields():
        val = getattr(data, name)
        if val is None:
            continue
        arr = np.asarray(val, dtype=np.float64)
        want = (n, 4) if name in _PER_WHEEL else (n,)
        if name in _EITHER and arr.shape == (n, 4):
            want = (n, 4)
        if arr.shape != want:
            raise TcalError(f"recording: {name!r} must have shape {want} (time has {n} samples), got {arr.shape}")
        out[name] = arr
    return out


def replayed_fields(sim: Any, row: int = 0) -> dict[str, np.ndarray]:
    """The `*_replay`, `kappa_ref` and `kappa_hat` fields of one simulated run (tcal.toolkit.simulate.SimResult).

    Duck-typed on `sim[name]` → (S, n), `sim.wheels(prefix)` → (S, n, 4) and `sim.total_fx()` (eq. 14).
    The arrays are on `sim.time`; resample them onto the log's time base before building `RecordingData`.
    """
    return {
        "wheel_speed_replay": sim.wheels("omega")[row], "vehicle_speed_replay": sim["v"][row],
        "kappa_replay": sim.wheels("kappa")[row], "kappa_ref": sim.wheels("kappa_ref")[row],
        "kappa_hat": sim.wheels("kappa_hat")[row], "brake_pressure_replay": sim.wheels("p_brake")[row],
        "force_total_replay": sim.total_fx()[row], "push_force_replay": sim["f_pile"][row],
        "position_x_replay": sim["x"][row], "wheel_angle_replay": sim.wheels("theta")[row],
    }


# --- time series ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Series:
    """One time-series entity: which field, where, and how it is drawn."""

    field: str
    entity: str
    label: str  # series name; per-wheel series get " fl", " fr"… appended
    unit: str
    replayed: bool
    rgb: tuple[int, int, int] = (120, 120, 120)


SERIES: tuple[Series, ...] = (
    Series("wheel_speed", "speeds/wheel/measured", "ω measured", "rad/s", False),
    Series("wheel_speed_replay", "speeds/wheel/replayed", "ω replayed", "rad/s", True),
    Series("vehicle_speed", "speeds/vehicle/measured", "v measured", "m/s", False, (90, 90, 90)),
    Series("vehicle_speed_replay", "speeds/vehicle/replayed", "v replayed", "m/s", True, (0, 0, 0)),
    Series("kappa", "slips/kappa/measured", "κ measured", "1", False),
    Series("kappa_replay", "slips/kappa/replayed", "κ replayed", "1", True),
    Series("kappa_ref", "slips/kappa_ref", "κ_ref (PID setpoint)", "1", True, (148, 103, 189)),
    Series("kappa_hat", "slips/kappa_hat", "κ̂ (ES estimate)", "1", True, (23, 190, 207)),
    Series("force_total", "forces/total/measured", "ΣF_x measured", "N", False, (127, 127, 127)),
    Series("force_total_replay", "forces/total/replayed", "ΣF_x predicted", "N", True, (31, 119, 180)),
    Series("push_force", "forces/push/estimated", "F_p estimated", "N", False, (188, 189, 34)),
    Series("push_force_replay", "forces/push/replayed", "F_p replayed", "N", True, (214, 39, 40)),
    Series("brake_pressure", "brakes/pressure/measured", "p measured", "Pa", False),
    Series("brake_pressure_replay", "brakes/pressure/replayed", "p replayed", "Pa", True),
    Series("position_x", "position/x/measured", "x measured", "m", False, (127, 127, 127)),
    Series("position_x_replay", "position/x/replayed", "x replayed", "m", True, (31, 119, 180)),
    Series("boom_angle", "implement/boom_angle", "boom angle", "rad", False, (140, 86, 75)),
    Series("bucket_angle", "implement/bucket_angle", "bucket angle", "rad", False, (227, 119, 194)),
    Series("force_total_replay_lo", "forces/total/band_lo", "ΣF_x predicted 2.5 %", "N", True, (158, 202, 225)),
    Series("force_total_replay_hi", "forces/total/band_hi", "ΣF_x predicted 97.5 %", "N", True, (158, 202, 225)),
    Series("boom_head_pressure", "implement/pressure/boom_head", "boom head p", "Pa", False, (140, 86, 75)),
    Series("boom_rod_pressure", "implement/pressure/boom_rod", "boom rod p", "Pa", False, (196, 156, 148)),
    Series("bucket_head_pressure", "implement/pressure/bucket_head", "bucket head p", "Pa", False, (227, 119, 194)),
    Series("bucket_rod_pressure", "implement/pressure/bucket_rod", "bucket rod p", "Pa", False, (247, 182, 210)),
)


def _lighter(rgb: tuple[int, int, int], amount: float = 0.45) -> tuple[int, int, int]:
    return tuple(int(round(c + (255 - c) * amount)) for c in rgb)  # type: ignore[return-value]


def _series_style(s: Series, per_wheel: bool) -> tuple[list[str], list[tuple[int, int, int]], float]:
    """Names, colours and width of one entity's lines (4 for per-wheel arrays)."""
    width = _REPLAYED_WIDTH if s.replayed else _MEASURED_WIDTH
    if per_wheel:
        names = [f"{s.label} {w} ({s.unit})" for w in WHEELS]
        if s.field in _EITHER:  # the setpoint / estimate: the series' own hue, shaded per wheel
            colours = [_lighter(s.rgb, a) for a in (0.0, 0.2, 0.4, 0.6)]
        else:
            colours = [_WHEEL_RGB[w] if s.replayed else _lighter(_WHEEL_RGB[w]) for w in WHEELS]
        return names, colours, width
    return [f"{s.label} ({s.unit})"], [s.rgb], width


def _send_series(rec: Any, time_col: Any, arrays: dict[str, np.ndarray]) -> list[str]:
    """Every present series: one static SeriesLines + one `send_columns` call per entity.

    `time_col` is one TimeColumn or a list of them (the relative `time` and the absolute `wall_time`).
    """
    import rerun as rr

    sent = []
    indexes = time_col if isinstance(time_col, list) else [time_col]
    for s in SERIES:
        if s.field not in arrays:
            continue
        names, colours, width = _series_style(s, arrays[s.field].ndim == 2)
        rec.log(s.entity, rr.SeriesLines(names=names, colors=colours, widths=[width] * len(names)), static=True)
        rec.send_columns(s.entity, indexes=indexes, columns=rr.Scalars.columns(scalars=arrays[s.field]))
        sent.append(s.entity)
    return sent


PUSH_EVENTS = "events/pushes"  # TextLog markers: contact, push start/end, baseline window
PUSH_ACTIVE = "events/push_index"  # scalar: the push's number while it lasts, 0 between pushes


def push_marker_events(pushes: list[PushMarker]) -> list[tuple[float, str]]:
    """(time s, text) of every marker, in time order."""
    ev = []
    for p in pushes:
        g = "" if not np.isfinite(p.gain) else f" (gain {p.gain:+.1%})"
        ev += [(p.t_contact, f"push {p.index}: pile contact"), (p.t_start, f"push {p.index}: push start"),
               (p.window[0], f"push {p.index}: baseline window start"),
               (p.window[1], f"push {p.index}: baseline window end"), (p.t_end, f"push {p.index}: push end{g}")]
    return sorted(ev, key=lambda e: e[0])


def _send_push_markers(rec: Any, t: np.ndarray, pushes: list[PushMarker]) -> None:
    """Every push on the timeline: a TextLog marker at each event, and the push number as a step series."""
    import rerun as rr

    if not pushes:
        return
    for when, text in push_marker_events(pushes):
        rec.set_time("time", duration=float(when))
        rec.log(PUSH_EVENTS, rr.TextLog(text, level="INFO"))
    rec.reset_time()
    active = np.zeros(t.size)
    for p in pushes:
        active[(t >= p.t_start - 1e-9) & (t <= p.t_end + 1e-9)] = p.index
    rec.log(PUSH_ACTIVE, rr.SeriesLines(names=["push"], colors=[(120, 120, 120)], widths=[1.0]), static=True)
    rec.send_columns(PUSH_ACTIVE, indexes=[rr.TimeColumn("time", duration=seconds_to_ns(t).astype("timedelta64[ns]"))],
                     columns=rr.Scalars.columns(scalars=active))


# --- 3D scene ---------------------------------------------------------------------------------------------

def _quat_about_y(angle: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of a rotation by `angle` (rad) about +y: positive = rolling forward (+x)."""
    half = 0.5 * np.asarray(angle, dtype=np.float64)
    z = np.zeros_like(half)
    return np.column_stack([z, np.sin(half), z, np.cos(half)])


def integrate_angle(time: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Wheel angle θ(t) = ∫ω dt (trapezoid, θ(0) = 0); NaN speeds count as 0. Shape follows `speed`."""
    w = np.nan_to_num(np.asarray(speed, dtype=np.float64))
    dt = np.diff(time)
    if w.ndim == 2:
        dt = dt[:, None]
    steps = 0.5 * (w[1:] + w[:-1]) * dt
    return np.concatenate([np.zeros_like(w[:1]), np.cumsum(steps, axis=0)], axis=0)


def _wheel_centres(g: SceneGeometry) -> dict[str, tuple[float, float, float]]:
    r, half = g.wheel_radius, 0.5 * g.track
    return {"fl": (g.cg_to_front, half, r), "fr": (g.cg_to_front, -half, r),
            "rl": (-g.cg_to_rear, half, r), "rr": (-g.cg_to_rear, -half, r)}


def _boom_pivot(g: SceneGeometry) -> tuple[float, float, float]:
    return (g.cg_to_front - 0.3, 0.0, g.boom_pivot_height)


def _default_boom_angle(g: SceneGeometry) -> float:
    """Boom angle (rad above horizontal) that puts the bucket pin at wheel-radius height: the push pose."""
    drop = g.boom_pivot_height - 0.6 * g.wheel_radius
    return -float(np.arcsin(np.clip(drop / g.boom_length, -1.0, 1.0)))


def _log_machine_static(rec: Any, root: str, g: SceneGeometry, alpha: int, label: str) -> None:
    """The rigid parts of one machine (body, cab, tyres + spokes, boom arm, bucket) as static shapes."""
    import rerun as rr

    body_rgb = (245, 180, 0, alpha)
    dark = (40, 40, 40, alpha)
    x_mid = 0.5 * (g.cg_to_front - g.cg_to_rear)
    z_body = g.wheel_radius + 0.15 + 0.5 * g.body_height
    rec.log(f"{root}/body", rr.Boxes3D(
        centers=[(x_mid, 0.0, z_body), (x_mid - 0.4, 0.0, z_body + 0.5 * g.body_height + 0.5)],
        half_sizes=[(0.5 * g.body_length, 0.5 * g.body_width, 0.5 * g.body_height), (0.5, 0.5 * g.body_width, 0.5)],
        colors=[body_rgb, body_rgb], fill_mode="solid", labels=[label, ""], show_labels=False), static=True)
    tyre_rot = rr.RotationAxisAngle(axis=(1.0, 0.0, 0.0), angle=rr.Angle(rad=np.pi / 2))  # cylinder axis z -> y
    for w in WHEELS:
        rec.log(f"{root}/wheels/{w}/tyre", rr.Cylinders3D(
            lengths=[g.wheel_width], radii=[g.wheel_radius], rotation_axis_angles=[tyre_rot], colors=[dark],
            fill_mode="solid"), static=True)
        # two crossed spokes, standing out of the tyre's side, make the rotation visible
        side = 0.5 * g.wheel_width + 0.01
        spoke = (0.9 * g.wheel_radius, 0.01, 0.06)
        rec.log(f"{root}/wheels/{w}/spokes", rr.Boxes3D(
            centers=[(0.0, side, 0.0), (0.0, side, 0.0), (0.0, -side, 0.0), (0.0, -side, 0.0)],
            half_sizes=[spoke, spoke[::-1], spoke, spoke[::-1]], colors=[(230, 230, 230, alpha)] * 4,
            fill_mode="solid"), static=True)
    arm = 0.5 * g.boom_length
    rec.log(f"{root}/boom/arm", rr.Boxes3D(centers=[(arm, 0.0, 0.0)], half_sizes=[(arm, 0.5 * g.body_width, 0.08)],
                                          colors=[body_rgb], fill_mode="solid"), static=True)
    rec.log(f"{root}/boom/bucket/shell", rr.Boxes3D(
        centers=[(0.25, 0.0, -0.1), (0.02, 0.0, 0.2)],
        half_sizes=[(0.3, 0.5 * g.bucket_width, 0.02), (0.02, 0.5 * g.bucket_width, 0.3)],
        colors=[(90, 90, 90, alpha)] * 2, fill_mode="solid"), static=True)


def _send_machine(rec: Any, time_col: Any, root: str, t: np.ndarray, x: np.ndarray | None,
                  wheel_angle: np.ndarray | None, boom: np.ndarray | None, bucket: np.ndarray | None,
                  g: SceneGeometry, alpha: int, label: str, y_offset: float = 0.0) -> None:
    """One machine: static shapes, then its time-varying transforms column-wise (one call per part)."""
    import rerun as rr

    n = t.size
    _log_machine_static(rec, root, g, alpha, label)
    xs = np.zeros(n) if x is None else hold_last(x)
    rec.send_columns(root, indexes=[time_col], columns=rr.Transform3D.columns(
        translation=np.column_stack([xs, np.full(n, y_offset), np.zeros(n)])))
    centres = _wheel_centres(g)
    for i, w in enumerate(WHEELS):
        theta = np.zeros(n) if wheel_angle is None else hold_last(wheel_angle[:, i])
        rec.send_columns(f"{root}/wheels/{w}", indexes=[time_col], columns=rr.Transform3D.columns(
            translation=np.tile(centres[w], (n, 1)), quaternion=_quat_about_y(theta)))
    pivot = _boom_pivot(g)
    # boom raised by +angle lifts its tip: that is a rotation by −angle about +y.
    boom_a = np.full(n, _default_boom_angle(g)) if boom is None else hold_last(boom, _default_boom_angle(g))
    rec.send_columns(f"{root}/boom", indexes=[time_col], columns=rr.Transform3D.columns(
        translation=np.tile(pivot, (n, 1)), quaternion=_quat_about_y(-boom_a)))
    # bucket kept level with the ground unless its angle is logged (then: relative to the boom, curl positive)
    bucket_a = boom_a if bucket is None else boom_a + hold_last(bucket)
    rec.send_columns(f"{root}/boom/bucket", indexes=[time_col], columns=rr.Transform3D.columns(
        translation=np.tile((g.boom_length, 0.0, 0.0), (n, 1)), quaternion=_quat_about_y(bucket_a)))


def _send_scene(rec: Any, time_col: Any, a: dict[str, np.ndarray], g: SceneGeometry) -> list[str]:
    """The replayed machine (solid) and, when the log has a position, the measured one (translucent)."""
    import rerun as rr

    t = a["time"]
    rec.log(SCENE_ORIGIN, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    xs = np.concatenate([np.zeros(1), a.get("position_x", np.zeros(1)), a.get("position_x_replay", np.zeros(1))])
    length = 10.0 + float(np.max(np.abs(xs[np.isfinite(xs)])))
    rec.log(f"{SCENE_ORIGIN}/ground", rr.Boxes3D(
        centers=[(0.5 * length - 3.0, 0.5 * MEASURED_LANE_Y, -0.02)],
        half_sizes=[(0.5 * length, 0.5 * MEASURED_LANE_Y + 2.0, 0.02)], colors=[(150, 130, 100)],
        fill_mode="solid"), static=True)
    roots = []
    angle = a.get("wheel_angle_replay")
    if angle is None and "wheel_speed_replay" in a:
        angle = integrate_angle(t, a["wheel_speed_replay"])
    _send_machine(rec, time_col, f"{SCENE_ORIGIN}/replayed", t, a.get("position_x_replay", a.get("position_x")),
                  angle, a.get("boom_angle"), a.get("bucket_angle"), g, 255, "replayed")
    roots.append(f"{SCENE_ORIGIN}/replayed")
    if "position_x" in a and "position_x_replay" in a:
        angle_m = integrate_angle(t, a["wheel_speed"]) if "wheel_speed" in a else None
        _send_machine(rec, time_col, f"{SCENE_ORIGIN}/measured", t, a["position_x"], angle_m, a.get("boom_angle"),
                      a.get("bucket_angle"), g, 110, "measured", y_offset=MEASURED_LANE_Y)
        roots.append(f"{SCENE_ORIGIN}/measured")
    return roots


# --- blueprint --------------------------------------------------------------------------------------------

VIEW_TITLES = {"speeds": "Speeds (rad/s, m/s)", "slips": "Slip κ, setpoint κ_ref, ES estimate κ̂",
               "forces": "Forces (N)", "brakes": "Brake pressures (Pa)"}


def build_blueprint(pushes: bool = False) -> Any:
    """Four time-series views (2×2) beside the 3D machine with the position trace under it.

    The 3D camera orbits and follows the replayed machine; the side panels start collapsed.
    """
    import rerun.blueprint as rrb

    series = [rrb.TimeSeriesView(origin=f"/{o}", name=VIEW_TITLES[o]) for o in VIEW_ORIGINS]
    eye = rrb.EyeControls3D(kind="Orbital", position=(-5.0, -9.0, 5.0), look_target=(0.5, 1.5, 0.8),
                            tracking_entity=f"/{SCENE_ORIGIN}/replayed")
    scene = rrb.Vertical(
        rrb.Spatial3DView(origin=f"/{SCENE_ORIGIN}", name="Machine", eye_controls=eye),
        rrb.TimeSeriesView(origin="/position", name="Position x (m)"),
        rrb.TimeSeriesView(origin="/implement", name="Implement angles (rad), pressures (Pa)"),
        *([rrb.TextLogView(origin="/events", name="Pushes: contact, start, baseline window, end")] if pushes else []),
        row_shares=[3, 1, 1, 1] if pushes else [3, 1, 1],
    )
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Grid(*series, grid_columns=2), scene, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="expanded", timeline="time"),
    )


# --- writing ----------------------------------------------------------------------------------------------

def seconds_to_ns(t: np.ndarray) -> np.ndarray:
    """Time in s → int64 ns, rounded to nearest (rerun would truncate 0.07 s to 69 999 999 ns)."""
    return np.round(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)


def recording_id_for(log_path: str | os.PathLike[str], options: dict[str, Any]) -> str:
    """A recording id unique to the run: hash of the log's bytes and the options that shape the result.

    The same log replayed with the same options gets the same id (rerun then merges the two as one
    recording, which they are); any other option or log gives another id.
    """
    import hashlib
    import json

    h = hashlib.sha256()
    with open(log_path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    h.update(json.dumps(options, sort_keys=True, default=str).encode())
    return f"tcal-replay-{h.hexdigest()[:16]}"


def recording_name_for(log_path: str | os.PathLike[str], options: dict[str, Any]) -> str:
    """A readable recording name: the log's file name and the options that differ from the defaults."""
    shown = ", ".join(f"{k} {Path(str(v)).name if isinstance(v, str | os.PathLike) else v}"
                      for k, v in options.items() if v is not None)
    return f"{Path(log_path).name}" + (f" ({shown})" if shown else "")


def _wall_time_column(data: RecordingData, t: np.ndarray) -> Any:
    """The absolute `wall_time` timeline (UTC) beside the relative `time`, when the log records its start."""
    import rerun as rr

    if data.start_time is None:
        return None
    ns = np.int64(round(float(data.start_time) * 1e9)) + seconds_to_ns(t)
    return rr.TimeColumn("wall_time", timestamp=ns.astype("datetime64[ns]"))


def write_recording(path: str | os.PathLike[str], data: RecordingData, *, recording_id: str = "tcal-replay",
                    application_id: str = "tcal", recording_name: str | None = None) -> None:
    """Write `data` as a rerun .rrd (recording + default blueprint) atomically at `path`.

    Time series go out with `send_columns` on a `time` duration timeline (s) and, when `data.start_time` is
    known, an absolute `wall_time` timeline, one call per entity; the 3D machine's transforms are columns
    too. The same `recording_id` on two writes of the same data gives the same entities and values (rerun's
    row and chunk ids still differ, so bytes are not equal); `tcal replay` passes `recording_id_for(...)`.
    `recording_name` is shown by the viewer in its recordings list.
    """
    import rerun as rr

    from tcal.toolkit.atomic import atomic_path

    arrays = validate_data(data)
    t = arrays["time"]
    with atomic_path(path, suffix=".rrd") as tmp:
        rec = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False)
        try:
            rec.save(tmp, default_blueprint=build_blueprint(pushes=bool(data.pushes)))
            if recording_name:
                rec.send_recording_name(recording_name)
            time_col = rr.TimeColumn("time", duration=seconds_to_ns(t).astype("timedelta64[ns]"))
            wall = _wall_time_column(data, t)
            _send_series(rec, time_col if wall is None else [time_col, wall], arrays)
            _send_scene(rec, time_col, arrays, data.geometry)
            _send_push_markers(rec, t, data.pushes)
            _finish(rec.flush, path)
        finally:
            _finish(rec.disconnect, path)


def _finish(step: Any, path: str | os.PathLike[str]) -> None:
    """Flush or disconnect a recording stream. rerun writes the file in a thread; when that thread has died (disk
    full, the folder gone) these raise RuntimeError, which becomes one error naming the file."""
    try:
        step()
    except RuntimeError as exc:
        raise TcalError(f"cannot write the recording: rerun's file writer stopped ({exc}; disk full?)",
                        path=path) from None


# --- reading / viewing ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RrdInfo:
    """What a .rrd file holds: its recordings, entity paths and blueprint views."""

    path: Path
    recordings: list[dict[str, str]]
    entities: list[str]
    views: list[str]  # space origins of the blueprint's views

    def to_dict(self) -> dict[str, Any]:
        return {"path": str(self.path), "recordings": self.recordings, "entities": self.entities,
                "views": self.views}


def _reader(path: str | os.PathLike[str]) -> Any:
    from rerun.chunk import RrdReader

    p = Path(path)
    if not p.exists():
        raise TcalError("recording file not found", path=p)
    if not p.is_file():
        raise TcalError("not a file", path=p)
    try:
        return RrdReader(p)
    except (RuntimeError, ValueError, OSError) as exc:
        raise TcalError(f"not a rerun .rrd file ({exc})", path=p) from None


def inspect_rrd(path: str | os.PathLike[str]) -> RrdInfo:
    """Open a .rrd with rerun's reader and list recordings, entities and blueprint view origins."""
    reader = _reader(path)
    p = Path(path)
    try:
        recs = reader.recordings()
        if not recs:
            raise TcalError("the .rrd file holds no recording", path=p)
        entities = sorted({c.entity_path for c in reader.store(store=recs[0]).stream()
                           if not c.entity_path.startswith("/__")})
        views: list[str] = []
        for bp in reader.blueprints():
            for c in reader.store(store=bp).stream():
                batch = c.to_record_batch()
                if "ViewBlueprint:space_origin" in batch.schema.names:
                    views += [str(v[0]) for v in batch.column("ViewBlueprint:space_origin").to_pylist() if v]
    except (RuntimeError, ValueError, OSError) as exc:
        raise TcalError(f"cannot read the .rrd file ({exc})", path=p) from None
    info = [{"application_id": r.application_id, "recording_id": r.recording_id} for r in recs]
    return RrdInfo(path=p, recordings=info, entities=entities, views=sorted(views))


def read_scalars(path: str | os.PathLike[str], entity: str, timeline: str = "time") -> tuple[np.ndarray, np.ndarray]:
    """(time in s, values (n, k)) of one Scalars entity, read back with rerun's reader, sorted by time."""
    reader = _reader(path)
    entity = entity if entity.startswith("/") else f"/{entity}"
    ts, vals = [], []
    for c in reader.store().stream():
        if c.entity_path != entity:
            continue
        batch = c.to_record_batch()
        if "Scalars:scalars" not in batch.schema.names or timeline not in batch.schema.names:
            continue
        ts.append(batch.column(timeline).cast("int64").to_numpy())
        vals.append(np.array(batch.column("Scalars:scalars").to_pylist(), dtype=np.float64))
    if not ts:
        raise TcalError(f"no scalar entity {entity!r} on timeline {timeline!r}", path=path)
    t = np.concatenate(ts)
    v = np.concatenate(vals)
    order = np.argsort(t, kind="stable")
    return t[order] * 1e-9, v[order]


def viewer_executable() -> list[str]:
    """The viewer binary bundled with rerun-sdk (package `rerun_cli`, or $RERUN_CLI_PATH), else `rerun` on PATH."""
    import importlib.util

    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return [override]
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        exe = Path(spec.origin).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
        if exe.is_file():
            return [str(exe)]
    found = shutil.which("rerun")
    if found is None:
        raise TcalError("the rerun viewer is not installed (pip install 'rerun-sdk>=0.41,<0.42')")
    return [found]


@dataclass(frozen=True)
class ViewerLaunch:
    """What `open_viewer` opened (or, with dry_run, would open)."""

    info: RrdInfo
    command: list[str]
    spawned: bool
    pid: int | None = None  # of the detached viewer
    returncode: int | None = None  # of the viewer, when waited for
    others: tuple[RrdInfo, ...] = ()  # further files opened beside the first (`tcal view A.rrd B.rrd`)

    def to_dict(self) -> dict[str, Any]:
        d = self.info.to_dict()
        if self.others:  # recordings of every file; entities and views of the union
            infos = (self.info, *self.others)
            d["paths"] = [str(i.path) for i in infos]
            d["recordings"] = [{**r, "path": str(i.path)} for i in infos for r in i.recordings]
            d["entities"] = sorted({e for i in infos for e in i.entities})
            d["views"] = sorted({v for i in infos for v in i.views})
        return {**d, "command": self.command, "spawned": self.spawned, "pid": self.pid,
                "returncode": self.returncode}


def has_display(env: dict[str, str] | None = None) -> bool:
    """Whether a native window can open: always off Linux/BSD; there, DISPLAY or WAYLAND_DISPLAY must be set."""
    env = dict(os.environ) if env is None else env
    if sys.platform.startswith(("win", "darwin")):
        return True
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY") or env.get("WAYLAND_SOCKET"))


def open_viewer(path: str | os.PathLike[str] | list[str | os.PathLike[str]], *, dry_run: bool = False,
                wait: bool = False, web: bool = False, startup_check_s: float = 1.0) -> ViewerLaunch:
    """Check that `path` (or each of several paths, opened together for comparison) is a readable .rrd,
    then start the rerun viewer on it.

    Native viewer: detached (unless `wait`); a viewer that dies within `startup_check_s` has its exit code in
    `returncode`. `web`: serve the web viewer (`rerun --web-viewer`, prints its URL) in the foreground until
    Ctrl-C. With no display for a native window, a TcalError suggests `web`.
    """
    paths = list(path) if isinstance(path, list | tuple) else [path]
    if not paths:
        raise TcalError("no recording given")
    infos = [inspect_rrd(p) for p in paths]
    info, others = infos[0], tuple(infos[1:])
    cmd = [*viewer_executable(), *(["--web-viewer"] if web else []), *(str(Path(p).resolve()) for p in paths)]
    if dry_run:
        return ViewerLaunch(info, cmd, spawned=False, others=others)
    if not web and not has_display():
        raise TcalError("no display for the viewer window (DISPLAY / WAYLAND_DISPLAY unset); "
                        "use --web to serve it to a browser", path=info.path)
    if wait or web:
        return ViewerLaunch(info, cmd, spawned=True, returncode=subprocess.run(cmd, check=False).returncode,
                            others=others)
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        rc = proc.wait(timeout=startup_check_s) if startup_check_s > 0 else None
    except subprocess.TimeoutExpired:
        rc = None
    return ViewerLaunch(info, cmd, spawned=True, pid=proc.pid, returncode=rc, others=others)
