"""Synthetic implement channels: a true load/angle history → the pressures and angles the machine's sensors
would log (cylinder friction, sensor lag and noise), and the true histories of a pile push and of a load-cell
calibration run. Uses the implement model of tcal.toolkit.implement (inverse statics).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..implement import cylinder_lengths, first_order_lag, forces_for_loads, pressures_for_force
from ..implement_params import ImplementParams
from ..params import G


@dataclass(frozen=True)
class CylinderFriction:
    """Seal friction per cylinder: F_f = coulomb·tanh(v / v_eps) + viscous·v (N, v = rod speed in m/s)."""

    coulomb: float = 250.0  # N
    viscous: float = 5.0e3  # N·s/m
    v_eps: float = 0.004  # m/s, smoothing of the Coulomb sign

    def scaled(self, load_scale: float) -> CylinderFriction:
        """The same seals on a machine whose loads are `load_scale` × these (`runs.RunScale.load`, ∝ s³ under
        the family's similarity): the Coulomb force ∝ the loads (the same share of the cylinder force), the
        viscous coefficient ∝ load_scale^⅔ (rod speeds ∝ s at the same angular rates, so the viscous force also
        ∝ the loads). 1 returns these values."""
        return CylinderFriction(coulomb=self.coulomb * load_scale, viscous=self.viscous * load_scale ** (2.0 / 3.0),
                                v_eps=self.v_eps * load_scale ** (1.0 / 3.0))


@dataclass(frozen=True)
class SensorNoise:
    """White measurement noise (1σ) of the pressure transducers and the angle sensors."""

    pressure: float = 7.0e4  # Pa (0.7 bar, ~0.2 % of a 400 bar transducer)
    angle: float = 5.0e-4  # rad (0.03°)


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


def smoothstep(x: np.ndarray) -> np.ndarray:
    """3x² − 2x³ on x clipped to [0, 1]: a 0 → 1 ramp with zero slope at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


PUSH_BOOM_ANGLE = -0.576  # rad, boom at the reference push posture (edge 0.5 m above ground, bucket level)


def push_trajectory(time: np.ndarray, *, rng: np.random.Generator, peak_force: float | None = None,
                    payload_kg: float | None = None, boom_start: float = PUSH_BOOM_ANGLE, boom_rise: float = 0.12,
                    bucket_start: float = -PUSH_BOOM_ANGLE, bucket_curl: float = 0.30, contact_s: float = 1.0,
                    release_s: float | None = None, load_scale: float = 1.0) -> dict[str, np.ndarray]:
    """True loads and angles of one pile push: F_p rises on contact, fluctuates (~1.5 Hz), falls on release.

    The boom lifts by `boom_rise` and the bucket curls by `bucket_curl` while pushing; the vertical
    load grows with the fill (`payload_kg`·g at full fill) minus a ground reaction early in the push.
    `load_scale` (the machine's weight over the reference's, `runs.RunScale.load`) scales the reference's
    absolute loads: the default peak force 25 kN and fill 600 kg (when not given), the 4 kN ground reaction and
    the 300 N vertical-load noise; 1 is the reference machine.
    """
    peak_force = 25e3 * load_scale if peak_force is None else peak_force
    payload_kg = 600.0 * load_scale if payload_kg is None else payload_kg
    t = np.asarray(time, dtype=float)
    dt = float(np.median(np.diff(t)))
    end = t[-1] if release_s is None else release_s
    rel = end - 0.8 if release_s is None else release_s
    up = smoothstep((t - contact_s) / 1.2)
    down = 1.0 - smoothstep((t - rel) / 0.6)
    envelope = up * down
    wobble = 1.0 + 0.08 * _smooth_noise(rng, len(t), dt, 0.7) + 0.04 * np.sin(2 * np.pi * 0.4 * t)
    fp = peak_force * envelope * wobble
    prog = smoothstep((t - contact_s) / max(rel - contact_s, 1e-3))
    fill = prog
    fv = (payload_kg * G * fill - 4000.0 * load_scale * up * (1.0 - prog)
          + 300.0 * load_scale * _smooth_noise(rng, len(t), dt, 1.0) * envelope)
    return {"push_force": fp, "vertical_load": fv, "boom_angle": boom_start + boom_rise * prog,
            "bucket_angle": bucket_start + bucket_curl * prog}


def calibration_trajectory(time: np.ndarray, *, rng: np.random.Generator, n_pushes: int | None = None,
                           force_range: tuple[float, float] | None = None,
                           payload_range: tuple[float, float] | None = None,
                           boom_range: tuple[float, float] = (-0.66, -0.40),
                           bucket_range: tuple[float, float] = (0.45, 1.0),
                           load_scale: float = 1.0) -> dict[str, np.ndarray]:
    """A load-cell calibration run: repeated pushes of different peak force, payload and posture.

    Each push gets its own random peak force and payload; both angles wander slowly (sums of 0.1–0.4 Hz
    sinusoids) through the given ranges, so cylinder friction is seen with both signs at many postures.
    `load_scale` (the machine's weight over the reference's, `runs.RunScale.load`) scales the reference's
    absolute loads: the default force range 8–32 kN and payload range 0–900 kg (when not given; the reference's
    0.23–0.91 of its weight, past its friction-limited pushes' ≈ 0.65 m g), the 0–3 kN ground reaction and the
    300 N vertical-load noise; 1 is the reference machine.
    """
    if force_range is None:
        force_range = (8e3 * load_scale, 32e3 * load_scale)
    if payload_range is None:
        payload_range = (0.0 * load_scale, 900.0 * load_scale)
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
        env = smoothstep((tau - 0.08) / 0.2) * (1.0 - smoothstep((tau - 0.78) / 0.17))
        peak = rng.uniform(*force_range)
        fp[m] = peak * env
        payload = rng.uniform(*payload_range)
        fv[m] = payload * G * env - rng.uniform(0, 3000.0 * load_scale) * env * (1.0 - tau)
    tb = _wander(rng, t, boom_range)
    tk = _wander(rng, t, bucket_range)
    fp = fp * (1.0 + 0.08 * _smooth_noise(rng, len(t), dt, 0.7))
    fv = fv + 300.0 * load_scale * _smooth_noise(rng, len(t), dt, 1.0)
    return {"push_force": fp, "vertical_load": fv, "boom_angle": tb, "bucket_angle": tk}
