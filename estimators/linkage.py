"""Planar statics of the loader implement: cylinder pressures + angles ↔ pile force at the cutting edge.

Paper §6.3 / §8 propose estimating the pushing force from the boom and bucket cylinder pressures and
angles, as payload-weighing systems do. Geometry and frames: see `tcal.toolkit.implement_params`.

The pile (and payload) act on the bucket at the cutting edge P with a horizontal force −F_p (F_p > 0
pushes back against the machine's forward motion) and a vertical force −F_v (F_v > 0 downward, e.g.
payload weight; F_v < 0 is a ground reaction). Two static moment balances, neglecting inertia:

* bucket about its pin B:      a_t·F_t + M_g,k(B) + r_BP,z·F_p − r_BP,x·F_v = 0
* boom + bucket about pivot A: a_l·F_l + M_g(A)  + r_AP,z·F_p − r_AP,x·F_v = 0

(the tilt cylinder is internal to the second body), with a = moment arm (r × u) of each cylinder's
line of action and F = p_head·A_head − p_rod·A_rod (per cylinder, times the count). Solving the
2×2 system gives F_p and F_v linear in the two cylinder forces and the two weights:
F_p = c_l·F_l + c_t·F_t + c_mb·m_b + c_mk·m_k (`static_coefficients`).

Also here: the inverse statics and `synthesize_implement`, which turns a true load/angle history
into the pressures and angles the machine's sensors would log (friction, lag, noise), plus
trajectory helpers for a pile push and a load-cell calibration run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tcal.toolkit.implement_params import ImplementParams
from tcal.toolkit.params import G

ArrayLike = np.ndarray | float


def _rot(x: ArrayLike, z: ArrayLike, angle: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(angle), np.sin(angle)
    return x * c - z * s, x * s + z * c


def _cross(ax: ArrayLike, az: ArrayLike, bx: ArrayLike, bz: ArrayLike) -> np.ndarray:
    """z-component of the planar cross product a × b (positive = counter-clockwise, x fwd / z up)."""
    return np.asarray(ax * bz - az * bx)


@dataclass(frozen=True)
class Posture:
    """Linkage points (m, machine frame, origin at the boom pivot A) for arrays of angles."""

    B: tuple[np.ndarray, np.ndarray]  # bucket pin
    C: tuple[np.ndarray, np.ndarray]  # lift cylinder, frame end
    D: tuple[np.ndarray, np.ndarray]  # lift cylinder, boom end
    E: tuple[np.ndarray, np.ndarray]  # tilt cylinder, boom end
    F: tuple[np.ndarray, np.ndarray]  # tilt cylinder, bucket end
    P: tuple[np.ndarray, np.ndarray]  # cutting edge (pile force point)
    Gb: tuple[np.ndarray, np.ndarray]  # boom CG
    Gk: tuple[np.ndarray, np.ndarray]  # bucket CG


def posture(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike) -> Posture:
    """Forward kinematics of the linkage for boom angle θ_b and bucket-to-boom angle θ_k (rad)."""
    tb = np.asarray(boom_angle, dtype=float)
    phi = tb + np.asarray(bucket_angle, dtype=float)
    bx, bz = _rot(p.boom_length, 0.0, tb)

    def on_boom(a: float, o: float) -> tuple[np.ndarray, np.ndarray]:
        return _rot(a, o, tb)

    def on_bucket(x: float, z: float) -> tuple[np.ndarray, np.ndarray]:
        rx, rz = _rot(x, z, phi)
        return bx + rx, bz + rz

    zero = np.zeros_like(tb)
    return Posture(
        B=(bx, bz), C=(zero + p.lift_frame_x, zero + p.lift_frame_z),
        D=on_boom(p.lift_boom_along, p.lift_boom_offset), E=on_boom(p.tilt_boom_along, p.tilt_boom_offset),
        F=on_bucket(p.tilt_bucket_x, p.tilt_bucket_z), P=on_bucket(p.edge_x, p.edge_z),
        Gb=on_boom(p.boom_cg_along, p.boom_cg_offset), Gk=on_bucket(p.bucket_cg_x, p.bucket_cg_z),
    )


def edge_height(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike) -> np.ndarray:
    """Height of the cutting edge above the ground (m): compare with pile.force_height."""
    return p.pivot_height + posture(p, boom_angle, bucket_angle).P[1]


def cylinder_areas(bore: float, rod: float, count: float = 1.0) -> tuple[float, float]:
    """Head-side and rod-side (annulus) areas (m²) of `count` equal cylinders in parallel."""
    a_head = np.pi / 4.0 * bore**2
    return count * a_head, count * (a_head - np.pi / 4.0 * rod**2)


def cylinder_force(p_head: ArrayLike, p_rod: ArrayLike, bore: float, rod: float, count: float = 1.0) -> np.ndarray:
    """Net extending force F = p_head·A_head − p_rod·A_rod (N) of `count` cylinders."""
    ah, ar = cylinder_areas(bore, rod, count)
    return np.asarray(p_head, dtype=float) * ah - np.asarray(p_rod, dtype=float) * ar


def cylinder_forces(p: ImplementParams, boom_head: ArrayLike, boom_rod: ArrayLike, bucket_head: ArrayLike,
                    bucket_rod: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(F_lift, F_tilt) in N from the four pressures (Pa); boom ≡ lift cylinders, bucket ≡ tilt cylinders."""
    return (cylinder_force(boom_head, boom_rod, p.lift_bore, p.lift_rod, p.lift_count),
            cylinder_force(bucket_head, bucket_rod, p.tilt_bore, p.tilt_rod, p.tilt_count))


def cylinder_lengths(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Pin-to-pin lengths (m) of the lift (C–D) and tilt (E–F) cylinders."""
    q = posture(p, boom_angle, bucket_angle)
    return (np.hypot(q.D[0] - q.C[0], q.D[1] - q.C[1]), np.hypot(q.F[0] - q.E[0], q.F[1] - q.E[1]))


@dataclass(frozen=True)
class StaticCoefficients:
    """F_p = c_lift·F_l + c_tilt·F_t + c_boom_mass·m_b + c_bucket_mass·m_k (and d_* likewise for F_v)."""

    c_lift: np.ndarray  # 1
    c_tilt: np.ndarray  # 1
    c_boom_mass: np.ndarray  # N/kg
    c_bucket_mass: np.ndarray  # N/kg
    d_lift: np.ndarray
    d_tilt: np.ndarray
    d_boom_mass: np.ndarray
    d_bucket_mass: np.ndarray
    det: np.ndarray  # m², determinant of the 2×2 balance; near 0 = F_p and F_v not separable


def static_coefficients(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike) -> StaticCoefficients:
    """Coefficients of the two moment balances (module docstring) solved for (F_p, F_v) by Cramer's rule."""
    q = posture(p, boom_angle, bucket_angle)
    lux, luz = q.D[0] - q.C[0], q.D[1] - q.C[1]
    ln = np.hypot(lux, luz)
    tux, tuz = q.F[0] - q.E[0], q.F[1] - q.E[1]
    tn = np.hypot(tux, tuz)
    arm_l = _cross(q.D[0], q.D[1], lux / ln, luz / ln)  # about A (origin)
    arm_t = _cross(q.F[0] - q.B[0], q.F[1] - q.B[1], tux / tn, tuz / tn)  # about B
    rxa, rza = q.P
    rxb, rzb = q.P[0] - q.B[0], q.P[1] - q.B[1]
    # gravity moments per kg: about B (bucket) and about A (boom, bucket)
    gk_b = -(q.Gk[0] - q.B[0]) * G
    gk_a = -q.Gk[0] * G
    gb_a = -q.Gb[0] * G
    # [[rzb, -rxb], [rza, -rxa]] @ [Fp, Fv] = [b1, b2];  b1 = -arm_t Ft - gk_b mk,  b2 = -arm_l Fl - gb_a mb - gk_a mk
    det = -rzb * rxa + rxb * rza
    # Fp = (-rxa b1 + rxb b2)/det ; Fv = (rzb b2 - rza b1)/det
    return StaticCoefficients(
        c_lift=-rxb * arm_l / det, c_tilt=rxa * arm_t / det,
        c_boom_mass=-rxb * gb_a / det, c_bucket_mass=(rxa * gk_b - rxb * gk_a) / det,
        d_lift=-rzb * arm_l / det, d_tilt=rza * arm_t / det,
        d_boom_mass=-rzb * gb_a / det, d_bucket_mass=(rza * gk_b - rzb * gk_a) / det,
        det=np.asarray(det),
    )


def loads_from_forces(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike, lift_force: ArrayLike,
                      tilt_force: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Forward statics: cylinder forces (N) + angles → (F_p, F_v) at the cutting edge (N)."""
    k = static_coefficients(p, boom_angle, bucket_angle)
    fp = k.c_lift * lift_force + k.c_tilt * tilt_force + k.c_boom_mass * p.boom_mass + k.c_bucket_mass * p.bucket_mass
    fv = k.d_lift * lift_force + k.d_tilt * tilt_force + k.d_boom_mass * p.boom_mass + k.d_bucket_mass * p.bucket_mass
    return np.asarray(fp), np.asarray(fv)


def loads_from_pressures(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike, boom_head: ArrayLike,
                         boom_rod: ArrayLike, bucket_head: ArrayLike, bucket_rod: ArrayLike
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Forward statics from the four pressures (Pa) and the two angles (rad) → (F_p, F_v) in N."""
    fl, ft = cylinder_forces(p, boom_head, boom_rod, bucket_head, bucket_rod)
    return loads_from_forces(p, boom_angle, bucket_angle, fl, ft)


def forces_for_loads(p: ImplementParams, boom_angle: ArrayLike, bucket_angle: ArrayLike, push_force: ArrayLike,
                     vertical_load: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Inverse statics: (F_p, F_v) + angles → (F_lift, F_tilt) in N that hold the implement still."""
    q = posture(p, boom_angle, bucket_angle)
    lux, luz = q.D[0] - q.C[0], q.D[1] - q.C[1]
    ln = np.hypot(lux, luz)
    tux, tuz = q.F[0] - q.E[0], q.F[1] - q.E[1]
    tn = np.hypot(tux, tuz)
    arm_l = _cross(q.D[0], q.D[1], lux / ln, luz / ln)
    arm_t = _cross(q.F[0] - q.B[0], q.F[1] - q.B[1], tux / tn, tuz / tn)
    fp, fv = np.asarray(push_force, dtype=float), np.asarray(vertical_load, dtype=float)
    m_b = -(q.Gk[0] - q.B[0]) * G * p.bucket_mass + (q.P[1] - q.B[1]) * fp - (q.P[0] - q.B[0]) * fv
    m_a = -q.Gb[0] * G * p.boom_mass - q.Gk[0] * G * p.bucket_mass + q.P[1] * fp - q.P[0] * fv
    return -m_a / arm_l, -m_b / arm_t


def pressures_for_force(force: ArrayLike, bore: float, rod: float, count: float = 1.0,
                        back_pressure: float = 1.0e6) -> tuple[np.ndarray, np.ndarray]:
    """(p_head, p_rod) in Pa giving net extending `force` (N); the lower of the two sits at `back_pressure`."""
    f = np.asarray(force, dtype=float)
    ah, ar = cylinder_areas(bore, rod, count)
    head_side = f >= back_pressure * (ah - ar)  # force the head side must carry above the back pressure
    head = np.where(head_side, (f + back_pressure * ar) / ah, back_pressure)
    rodp = np.where(head_side, back_pressure, (back_pressure * ah - f) / ar)
    return head, rodp


# ---------------------------------------------------------------------------------------------- synthesis


@dataclass(frozen=True)
class CylinderFriction:
    """Seal friction per cylinder: F_f = coulomb·tanh(v / v_eps) + viscous·v (N, v = rod speed in m/s)."""

    coulomb: float = 250.0  # N
    viscous: float = 5.0e3  # N·s/m
    v_eps: float = 0.004  # m/s, smoothing of the Coulomb sign


@dataclass(frozen=True)
class SensorNoise:
    """White measurement noise (1σ) of the pressure transducers and the angle sensors."""

    pressure: float = 7.0e4  # Pa (0.7 bar, ~0.2 % of a 400 bar transducer)
    angle: float = 5.0e-4  # rad (0.03°)


def first_order_lag(time: np.ndarray, x: np.ndarray, tau: float) -> np.ndarray:
    """Sensor lag τ·ẏ + y = x, exact for piecewise-constant input, starting at y = x[0]."""
    if tau <= 0:
        return np.asarray(x, dtype=float).copy()
    y = np.empty_like(x, dtype=float)
    y[0] = x[0]
    a = np.exp(-np.diff(time) / tau)
    for k in range(1, len(x)):
        y[k] = a[k - 1] * y[k - 1] + (1.0 - a[k - 1]) * x[k]
    return y


def synthesize_implement(time: np.ndarray, push_force: np.ndarray, vertical_load: np.ndarray,
                         boom_angle: np.ndarray, bucket_angle: np.ndarray, *, rng: np.random.Generator,
                         params: ImplementParams | None = None, friction: CylinderFriction | None = CylinderFriction(),
                         noise: SensorNoise | None = SensorNoise(), lag_s: float = 0.02,
                         back_pressure: float = 1.0e6) -> dict[str, np.ndarray]:
    """Logged channels for a true load/angle history (contract §1 names, Pa and rad).

    Inverse statics (`forces_for_loads`) give the cylinder forces; each cylinder's seal friction
    (`CylinderFriction`, on the rod speed from the pin-to-pin length) adds to the force the oil must
    supply; `pressures_for_force` splits it into head/rod pressure; all six channels then pass a
    first-order sensor lag `lag_s` and get white noise. ``friction=None`` / ``noise=None`` / ``lag_s=0``
    switch those parts off, which makes the output exactly consistent with `loads_from_pressures`.
    """
    p = params or ImplementParams()
    t = np.asarray(time, dtype=float)
    fl, ft = forces_for_loads(p, boom_angle, bucket_angle, push_force, vertical_load)
    if friction is not None:
        ll, lt = cylinder_lengths(p, boom_angle, bucket_angle)
        for_l = p.lift_count * (friction.coulomb * np.tanh(np.gradient(ll, t) / friction.v_eps)
                                + friction.viscous * np.gradient(ll, t))
        for_t = p.tilt_count * (friction.coulomb * np.tanh(np.gradient(lt, t) / friction.v_eps)
                                + friction.viscous * np.gradient(lt, t))
        fl, ft = fl + for_l, ft + for_t
    bh, br = pressures_for_force(fl, p.lift_bore, p.lift_rod, p.lift_count, back_pressure)
    kh, kr = pressures_for_force(ft, p.tilt_bore, p.tilt_rod, p.tilt_count, back_pressure)
    out = {"boom_head_pressure": bh, "boom_rod_pressure": br, "bucket_head_pressure": kh,
           "bucket_rod_pressure": kr, "boom_angle": np.asarray(boom_angle, dtype=float),
           "bucket_angle": np.asarray(bucket_angle, dtype=float)}
    for name in list(out):
        y = first_order_lag(t, out[name], lag_s)
        if noise is not None:
            sigma = noise.angle if name.endswith("angle") else noise.pressure
            y = y + rng.normal(0.0, sigma, y.shape)
        out[name] = y
    return out


def _smooth_noise(rng: np.random.Generator, n: int, dt: float, bandwidth_hz: float) -> np.ndarray:
    """Unit-variance random signal, low-passed (2nd-order, causal) to `bandwidth_hz`."""
    from scipy.signal import butter, sosfilt

    sos = butter(2, bandwidth_hz, fs=1.0 / dt, output="sos")
    x = sosfilt(sos, rng.normal(size=n + 400))[400:]
    return x / (np.std(x) + 1e-12)


def _wander(rng: np.random.Generator, t: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    """Smooth signal spanning `bounds`: three sinusoids of random 0.1–0.4 Hz frequency and phase."""
    x = sum(np.sin(2 * np.pi * rng.uniform(0.1, 0.4) * t + rng.uniform(0, 2 * np.pi)) for _ in range(3))
    x = (x - x.min()) / (x.max() - x.min() + 1e-12)
    return bounds[0] + (bounds[1] - bounds[0]) * x


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


PUSH_BOOM_ANGLE = -0.576  # rad, boom at the reference push posture (edge 0.5 m above ground, bucket level)


def push_trajectory(time: np.ndarray, *, rng: np.random.Generator, peak_force: float = 25e3,
                    payload_kg: float = 600.0, boom_start: float = PUSH_BOOM_ANGLE, boom_rise: float = 0.12,
                    bucket_start: float = -PUSH_BOOM_ANGLE, bucket_curl: float = 0.30, contact_s: float = 1.0,
                    release_s: float | None = None) -> dict[str, np.ndarray]:
    """True loads and angles of one pile push: F_p rises on contact, fluctuates (~1.5 Hz), falls on release.

    The boom lifts by `boom_rise` and the bucket curls by `bucket_curl` while pushing; the vertical
    load grows with the fill (`payload_kg`·g at full fill) minus a ground reaction early in the push.
    """
    t = np.asarray(time, dtype=float)
    dt = float(np.median(np.diff(t)))
    end = t[-1] if release_s is None else release_s
    rel = end - 0.8 if release_s is None else release_s
    up = _smoothstep((t - contact_s) / 1.2)
    down = 1.0 - _smoothstep((t - rel) / 0.6)
    envelope = up * down
    wobble = 1.0 + 0.08 * _smooth_noise(rng, len(t), dt, 0.7) + 0.04 * np.sin(2 * np.pi * 0.4 * t)
    fp = peak_force * envelope * wobble
    prog = _smoothstep((t - contact_s) / max(rel - contact_s, 1e-3))
    fill = prog
    fv = payload_kg * G * fill - 4000.0 * up * (1.0 - prog) + 300.0 * _smooth_noise(rng, len(t), dt, 1.0) * envelope
    return {"push_force": fp, "vertical_load": fv, "boom_angle": boom_start + boom_rise * prog,
            "bucket_angle": bucket_start + bucket_curl * prog}


def calibration_trajectory(time: np.ndarray, *, rng: np.random.Generator, n_pushes: int | None = None,
                           force_range: tuple[float, float] = (8e3, 32e3),
                           payload_range: tuple[float, float] = (0.0, 900.0),
                           boom_range: tuple[float, float] = (-0.66, -0.40),
                           bucket_range: tuple[float, float] = (0.45, 1.0)) -> dict[str, np.ndarray]:
    """A load-cell calibration run: repeated pushes of different peak force, payload and posture.

    Each push gets its own random peak force and payload; both angles wander slowly (sums of 0.1–0.4 Hz
    sinusoids) through the given ranges, so cylinder friction is seen with both signs at many postures.
    """
    t = np.asarray(time, dtype=float)
    dt = float(np.median(np.diff(t)))
    span = t[-1] - t[0]
    n = n_pushes or max(2, int(span // 6.0))
    edges = np.linspace(t[0], t[-1], n + 1)
    fp, fv = np.zeros_like(t), np.zeros_like(t)
    for i in range(n):
        lo, hi = edges[i], edges[i + 1]
        m = (t >= lo) & (t <= hi) if i == n - 1 else (t >= lo) & (t < hi)
        tau = (t[m] - lo) / (hi - lo)
        env = _smoothstep((tau - 0.08) / 0.2) * (1.0 - _smoothstep((tau - 0.78) / 0.17))
        peak = rng.uniform(*force_range)
        fp[m] = peak * env
        payload = rng.uniform(*payload_range)
        fv[m] = payload * G * env - rng.uniform(0, 3000.0) * env * (1.0 - tau)
    tb = _wander(rng, t, boom_range)
    tk = _wander(rng, t, bucket_range)
    fp = fp * (1.0 + 0.08 * _smooth_noise(rng, len(t), dt, 0.7))
    fv = fv + 300.0 * _smooth_noise(rng, len(t), dt, 1.0)
    return {"push_force": fp, "vertical_load": fv, "boom_angle": tb, "bucket_angle": tk}
