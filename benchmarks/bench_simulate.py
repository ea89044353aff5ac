"""Simulator benchmark: real-time factor on one core, batch throughput on all cores, and scipy's solve_ivp peer.

Usage: python benchmarks/bench_simulate.py [--json] [--batch 256] [--repeat 20] [--no-cold]

Measured in one run:
  1. one 10 s closed-loop scenario (paper-high-mu, PID + augmented ES) on ONE numba thread, in multiples of
     real time (best and median of --repeat runs; JIT compile / first call timed separately);
  2. a batch of --batch scenarios (paper-high-mu, augmented ES, a different ES gain each) on all cores:
     aggregate speed = Σ simulated seconds / wall seconds (also on one thread, for the scaling, and with
     recording every 100 ms instead of 10 ms, to show what the 96 MB of records cost);
  3. the peer: the same model's continuous right-hand side (written below from tcal.toolkit.vehicle) for the
     open-loop no-TC push (converter drive curve, no brakes, pile contact), integrated by scipy.integrate.solve_ivp
     (RK45, DOP853, LSODA, Radau), once with the numpy right-hand side (the ordinary peer) and once with the same
     function compiled by numba (scipy's best case). rtol is swept from 1e-2 down (atol = rtol/100); two choices:
       agree   — the loosest rtol whose solution agrees with tcal's 1 ms result to max |Δv| < 3e-3 m/s and
                 max |ΔΣF_x| < 0.5 % of peak ΣF_x (1e-3 m/s is not reachable: tcal's own 1 ms error is 2.5e-3 m/s,
                 at the pile contact, which it detects at step granularity);
       matched — the loosest rtol whose error against a tight reference (DOP853, rtol 1e-10) is no larger than
                 tcal's on max |Δv|, max |ΔΣF_x| and the last-second ΣF_x.
     The pile contact is a jump in F_p (c_p·v at first touch), so solve_ivp stops at the contact with an event and
     restarts: that is how an adaptive integrator has to treat it.
  4. tcal's own accuracy: dt = 1 ms vs 0.25 ms (same controller period) on both cases, and the open-loop
     results against the reference.

ΣF_x is compared as recorded (tcal records the tyre forces of the state at the start of its last step) and the
solve_ivp value is evaluated on its state at the recorded instants.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import textwrap
import time

import numpy as np
from _timing import best_of

SCENARIO = "paper-high-mu"
DURATION = 10.0
V_TOL = 3e-3  # m/s, agreement criterion on the speed (tcal's own 1 ms error at the pile contact is 2.5e-3)
F_TOL = 5e-3  # fraction of peak ΣF_x, agreement criterion on the total tractive force
RTOLS = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6, 3e-7, 1e-7, 3e-8, 1e-8)
METHODS = ("RK45", "DOP853", "LSODA", "Radau")


# ----------------------------------------------------------------------------------------------------------
# timing helpers
# ----------------------------------------------------------------------------------------------------------
def cold_compile_seconds() -> float | None:
    """First simulator call in a fresh interpreter with an empty numba cache (import + JIT compile + 1 run)."""
    code = textwrap.dedent("""
        import time
        t0 = time.perf_counter()
        from tcal.toolkit.control import Controller, ESParams
        from tcal.toolkit.params import load_machine
        from tcal.toolkit.scenarios import get_scenario, run_scenarios
        run_scenarios(load_machine(None), get_scenario("paper-high-mu"), [Controller(es=ESParams())], duration=2.0)
        print(time.perf_counter() - t0)
    """)
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, NUMBA_NUM_THREADS="1")
        p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    if p.returncode != 0:
        print(p.stderr, file=sys.stderr)
        return None
    return float(p.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------------------------------------------------
# the peer: continuous right-hand side of the same model (no TC, no brakes, drive from the converter curve)
# ----------------------------------------------------------------------------------------------------------
# parameter vector of the peer (plain floats so the same right-hand side also compiles with numba)
(Q_M, Q_L1, Q_L2, Q_H, Q_FRR, Q_R, Q_IW, Q_BREL, Q_RD, Q_KDS, Q_CDS, Q_TSTALL, Q_WFREE, Q_KP, Q_CP, Q_HP, Q_XPILE,
 Q_V0, Q_G, Q_VFLOOR, Q_VSTICK) = range(21)


def open_loop_case(machine, scenario, config) -> tuple[np.ndarray, np.ndarray]:
    """(parameter vector, (4, 4) Magic Formula B, C, D, E per wheel) of the open-loop push."""
    from tcal.toolkit.params import G
    from tcal.toolkit.simulate import surfaces_array

    c, w, d, dr, p = machine.chassis, machine.wheel, machine.driveline, machine.drive, machine.pile
    q = np.array([c.mass, c.cg_to_front, c.cg_to_rear, c.cg_height, c.rolling_resistance, w.dynamic_radius,
                  w.inertia, w.relaxation_length, d.diff_ratio, d.shaft_stiffness, d.shaft_damping,
                  dr.stall_torque, dr.free_speed, p.stiffness, p.damping, p.force_height, scenario.pile_x,
                  scenario.v0, G, config.v_floor, config.v_stick])
    return q, surfaces_array(list(scenario.surfaces))


def build_model(jit: bool):
    """(forces, rhs) of the open-loop push from the tcal.toolkit.vehicle functions; numba-compiled if `jit`.

    State y = [x, v, ω_fl, ω_fr, ω_rl, ω_rr, κ×4, θ_F − θ_R]. forces(y, q, surf, contact) → (a_x, F_x (4,), F_p);
    rhs(t, y, q, surf, contact) → dy/dt: eqs. 1–9 and 13, converter drive curve, no brake torque.
    """
    from numba import njit

    from tcal.toolkit import vehicle as V
    from tcal.toolkit.tire import mf_mu

    wrap = njit if jit else (lambda f: f)
    mf, slip_rate, conv = wrap(mf_mu), wrap(V.slip_rate), wrap(V.converter_torque)
    rolling, static, transfer = wrap(V.rolling_resistance), wrap(V.static_axle_loads), wrap(V.load_transfer_gain)
    shaft_speed, ds_torques, wheel_torque = (wrap(V.axle_shaft_speed), wrap(V.driveshaft_torques),
                                             wrap(V.wheel_drive_torque))

    def forces(y, q, surf, contact):
        x, v, kap = y[0], y[1], y[6:10]
        # eq. 5 in contact (solve_ivp restarts at first touch, where F_p jumps to c_p·v)
        fp = max(q[Q_KP] * (x - q[Q_XPILE]) + q[Q_CP] * v, 0.0) if contact else 0.0
        froll = rolling(q[Q_FRR], q[Q_M], q[Q_G], v, q[Q_VSTICK])
        f0, r0 = static(q[Q_M], q[Q_G], q[Q_L1], q[Q_L2], q[Q_HP], fp)
        cf, cr = transfer(q[Q_M], q[Q_H], q[Q_L1], q[Q_L2])
        fz0 = np.array([f0, f0, r0, r0])
        cz = np.array([cf, cf, cr, cr])
        mu = mf(kap, surf[:, 0], surf[:, 1], surf[:, 2], surf[:, 3])
        ax = ((mu * fz0).sum() - fp - froll) / (q[Q_M] - (mu * cz).sum())  # eqs. 1, 3–4 solved for a_x
        fz = fz0 + cz * ax
        if (fz < 0.0).any():  # a lifted wheel carries no load
            fz = np.maximum(fz, 0.0)
            ax = ((mu * fz).sum() - fp - froll) / q[Q_M]
        return ax, mu * fz, fp

    forces = wrap(forces)

    def rhs(t, y, q, surf, contact):
        v, w, kap, twist = y[1], y[2:6], y[6:10], y[10]
        ax, fx, _ = forces(y, q, surf, contact)
        s_front = shaft_speed(q[Q_RD], w[0], w[1])
        s_rear = shaft_speed(q[Q_RD], w[2], w[3])
        te = conv(0.5 * (s_front + s_rear), q[Q_TSTALL], q[Q_WFREE])
        tdsf, tdsr = ds_torques(te, twist, s_front - s_rear, q[Q_KDS], q[Q_CDS])
        tdrv = wheel_torque(q[Q_RD], np.array([tdsf, tdsf, tdsr, tdsr]))
        dy = np.empty(11)
        dy[0] = v
        dy[1] = ax
        dy[2:6] = (tdrv - q[Q_R] * fx) / q[Q_IW]
        dy[6:10] = slip_rate(kap, w, v, q[Q_R], q[Q_BREL], q[Q_VFLOOR])
        dy[10] = s_front - s_rear
        return dy

    return forces, wrap(rhs)


def solve_peer(model, q: np.ndarray, surf: np.ndarray, t_eval: np.ndarray, method: str,
               rtol: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Integrate with solve_ivp (stop at pile contact, restart). Returns (v, ΣF_x) at t_eval and nfev."""
    from scipy.integrate import solve_ivp

    forces, rhs = model
    atol = rtol * 1e-2
    y0 = np.zeros(11)
    y0[1] = q[Q_V0]
    y0[2:6] = q[Q_V0] / q[Q_R]

    def touch(t, y, q, surf, contact):
        return y[0] - q[Q_XPILE]

    touch.terminal, touch.direction = True, 1.0
    t_end = float(t_eval[-1])
    a = solve_ivp(rhs, (0.0, t_end), y0, method=method, rtol=rtol, atol=atol, args=(q, surf, False),
                  events=touch, dense_output=True)
    t_c = float(a.t_events[0][0]) if len(a.t_events[0]) else t_end
    nfev = a.nfev
    b = None
    if t_c < t_end:
        b = solve_ivp(rhs, (t_c, t_end), a.y[:, -1], method=method, rtol=rtol, atol=atol, args=(q, surf, True),
                      dense_output=True)
        nfev += b.nfev
    v = np.empty(len(t_eval))
    f = np.empty(len(t_eval))
    for i, t in enumerate(t_eval):
        contact = b is not None and t >= t_c
        y = (b if contact else a).sol(t)
        v[i] = y[1]
        f[i] = forces(y, q, surf, contact)[1].sum()
    return v, f, nfev


def compare(v_a, f_a, v_b, f_b, t, window: float = 1.0) -> dict[str, float]:
    """max |Δv| (m/s), max |ΔΣF_x| / peak ΣF_x, and the last-second mean ΣF_x relative difference."""
    sel = t >= t[-1] - window + 1e-9
    fin_a, fin_b = f_a[sel].mean(), f_b[sel].mean()
    return {"max_dv": float(np.abs(v_a - v_b).max()),
            "max_dF_rel": float(np.abs(f_a - f_b).max() / np.abs(f_b).max()),
            "final_dF_rel": float(abs(fin_a - fin_b) / abs(fin_b))}


# ----------------------------------------------------------------------------------------------------------
def run(args: argparse.Namespace) -> dict:
    import numba
    import scipy

    from tcal.toolkit._kernel import kernel
    from tcal.toolkit.control import NO_TC, Controller, ESParams, PIDParams
    from tcal.toolkit.params import load_machine
    from tcal.toolkit.scenarios import get_scenario, run_scenarios
    from tcal.toolkit.simulate import SimConfig

    n_all = numba.config.NUMBA_NUM_THREADS
    machine, scenario = load_machine(None), get_scenario(SCENARIO)
    pid, es = PIDParams(), ESParams(mode="augmented")
    closed = [Controller(True, 0.4, pid, es)]
    out: dict = {"scenario": SCENARIO, "duration_s": DURATION, "integrator": "semi-implicit Euler",
                 "dt_s": SimConfig().dt, "controller_dt_s": pid.dt}

    # ---- 0. compile / first call ------------------------------------------------------------------------
    out["cold_compile_s"] = None if args.no_cold else cold_compile_seconds()
    numba.set_num_threads(1)
    t0 = time.perf_counter()
    run_scenarios(machine, scenario, closed, duration=1.0)
    out["first_call_s"] = time.perf_counter() - t0
    out["first_call_cache_hit"] = bool(sum(kernel.stats.cache_hits.values()))

    # ---- 1. one scenario, one thread ---------------------------------------------------------------------
    c0 = time.process_time()
    best, med, _ = best_of(lambda: run_scenarios(machine, scenario, closed, duration=DURATION), args.repeat)
    cpu = (time.process_time() - c0) / args.repeat
    out["single"] = {"threads": 1, "wall_best_s": best, "wall_median_s": med, "cpu_per_run_s": cpu,
                     "realtime_best": DURATION / best, "realtime_median": DURATION / med,
                     "realtime_per_cpu_s": DURATION / cpu, "goal": 300.0}

    # ---- 2. batch, all cores (and one thread for the scaling) -------------------------------------------
    gains = np.geomspace(10.0, 300.0, args.batch)
    batch = [Controller(True, 0.4, pid, ESParams(mode="augmented", gain=float(k))) for k in gains]
    sim_s = args.batch * DURATION
    res = {}
    for nt, rec_dt in ((1, 0.01), (n_all, 0.01), (n_all, 0.1)):
        numba.set_num_threads(nt)
        reps = max(3, args.repeat // 4)
        c0 = time.process_time()
        rec_cfg = SimConfig(record_dt=rec_dt)
        best, med, r = best_of(lambda b=batch, c=rec_cfg: run_scenarios(machine, scenario, b, c, duration=DURATION),
                             reps)
        cpu = (time.process_time() - c0) / reps
        res[nt, rec_dt] = {"threads": nt, "scenarios": args.batch, "record_dt_s": rec_dt, "wall_best_s": best,
                           "wall_median_s": med, "cpu_per_run_s": cpu, "aggregate_best": sim_s / best,
                           "aggregate_median": sim_s / med, "per_cpu_s": sim_s / cpu}
        assert np.isfinite(r.rec).all()
    full = res[n_all, 0.01]
    out["batch"] = full | {"goal": 10000.0, "one_thread_aggregate_best": res[1, 0.01]["aggregate_best"],
                           "scaling": res[1, 0.01]["wall_best_s"] / full["wall_best_s"],
                           "coarse_record": res[n_all, 0.1]}
    numba.set_num_threads(1)

    # ---- 3. peer: open-loop push, tcal vs solve_ivp -----------------------------------------------------
    cfg = SimConfig()
    notc = [NO_TC]
    best_t, med_t, r1 = best_of(lambda: run_scenarios(machine, scenario, notc, cfg, duration=DURATION), args.repeat)
    t = r1.time
    v_t, f_t = r1["v"][0], r1.total_fx()[0]
    q, surf = open_loop_case(machine, scenario, cfg)
    models = {"numpy": build_model(jit=False), "numba": build_model(jit=True)}
    for forces_fn, rhs_fn in models.values():  # compile / warm up
        for contact in (False, True):
            rhs_fn(0.0, np.ones(11), q, surf, contact)
            forces_fn(np.ones(11), q, surf, contact)
    v_ref, f_ref, nfev_ref = solve_peer(models["numba"], q, surf, t, "DOP853", 1e-10)
    v_chk, f_chk, _ = solve_peer(models["numpy"], q, surf, t, "LSODA", 1e-8)
    tcal_err = compare(v_t, f_t, v_ref, f_ref, t)
    peers = []
    for rhs_kind, model in models.items():
        for method in METHODS:
            row: dict = {"method": method, "rhs": rhs_kind, "agree": None, "matched": None}
            for rtol in RTOLS:
                t0 = time.perf_counter()
                v_p, f_p, nfev = solve_peer(model, q, surf, t, method, rtol)
                wall = time.perf_counter() - t0
                d_tcal, d_ref = compare(v_p, f_p, v_t, f_t, t), compare(v_p, f_p, v_ref, f_ref, t)
                agree = d_tcal["max_dv"] < V_TOL and d_tcal["max_dF_rel"] < F_TOL
                matched = all(d_ref[k] <= tcal_err[k] for k in tcal_err)
                new = [key for key, hit in (("agree", agree), ("matched", matched)) if hit and row[key] is None]
                if new and wall < 30.0:  # best of several, as for tcal (short runs dodge preemption)
                    wall = min(wall, best_of(lambda m=model, me=method, rt=rtol: solve_peer(m, q, surf, t, me, rt),
                                           5 if wall < 1.0 else 2)[0])
                for key in new:
                    row[key] = {"rtol": rtol, "atol": rtol * 1e-2, "nfev": nfev, "wall_s": wall,
                                "vs_tcal": d_tcal, "vs_reference": d_ref, "tcal_faster_x": wall / best_t}
                if row["agree"] is not None and row["matched"] is not None:
                    break
            peers.append(row)

    def fastest(key: str, rhs_kind: str) -> dict | None:
        rows = [p for p in peers if p[key] is not None and p["rhs"] == rhs_kind]
        if not rows:
            return None
        p = min(rows, key=lambda p: p[key]["wall_s"])
        return {"method": p["method"], "rtol": p[key]["rtol"], "wall_s": p[key]["wall_s"],
                "tcal_faster_x": p[key]["tcal_faster_x"]}

    out["peer"] = {"case": "open-loop no-TC push (converter curve, no brakes, pile contact)", "duration_s": DURATION,
                   "tolerance_vs_tcal": {"max_dv": V_TOL, "max_dF_rel": F_TOL},
                   "tcal_wall_best_s": best_t, "tcal_wall_median_s": med_t, "tcal_steps": int(round(DURATION / cfg.dt)),
                   "tcal_error_vs_reference": tcal_err, "methods": peers,
                   "fastest": {f"{key}_{kind}": fastest(key, kind) for key in ("agree", "matched")
                               for kind in models},
                   "reference": {"method": "DOP853", "rtol": 1e-10, "atol": 1e-12, "nfev": nfev_ref},
                   "numpy_vs_numba_rhs_max_dv": float(np.abs(v_chk - v_ref).max())}

    # ---- 4. tcal's own accuracy ----------------------------------------------------------------------------
    fine = SimConfig(dt=0.25e-3)
    acc = {}
    r_f = run_scenarios(machine, scenario, notc, fine, duration=DURATION)
    acc["open_loop_1ms_vs_0.25ms"] = compare(v_t, f_t, r_f["v"][0], r_f.total_fx()[0], t)
    acc["open_loop_1ms_vs_reference"] = compare(v_t, f_t, v_ref, f_ref, t)
    acc["open_loop_0.25ms_vs_reference"] = compare(r_f["v"][0], r_f.total_fx()[0], v_ref, f_ref, t)
    r_c = run_scenarios(machine, scenario, closed, cfg, duration=DURATION)
    r_cf = run_scenarios(machine, scenario, closed, fine, duration=DURATION)
    acc["closed_loop_1ms_vs_0.25ms"] = compare(r_c["v"][0], r_c.total_fx()[0], r_cf["v"][0], r_cf.total_fx()[0], t)
    acc["closed_loop_1ms_vs_0.25ms"]["kappa_hat_final_diff"] = float(
        abs(r_c["kappa_hat_fl"][0, -1] - r_cf["kappa_hat_fl"][0, -1]))
    out["accuracy"] = acc

    out["machine"] = {"cpus": os.cpu_count(), "numba_threads": n_all, "threading_layer": numba.threading_layer(),
                      "load_avg_1min": os.getloadavg()[0], "python": platform.python_version(),
                      "numba": numba.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
                      "processor": platform.processor() or platform.machine()}
    out["date"] = time.strftime("%Y-%m-%d %H:%M %Z")
    return out


def _f(x: float | None, fmt: str) -> str:
    return "n/a" if x is None else format(x, fmt)


def human(o: dict) -> str:
    s, b, p, a, mc = o["single"], o["batch"], o["peer"], o["accuracy"], o["machine"]
    lab1 = f"batch {b['scenarios']} × 10 s, 1 thread"
    lab2 = f"batch {b['scenarios']} × 10 s, {b['threads']} threads"
    lab3 = f"  same, recording every {b['coarse_record']['record_dt_s'] * 1e3:g} ms (not 10 ms)"
    lines = [
        f"tcal simulator benchmark  {o['date']}  ({mc['cpus']} CPUs, load {mc['load_avg_1min']:.2f}; python "
        f"{mc['python']}, numba {mc['numba']} [{mc['threading_layer']}], numpy {mc['numpy']}, scipy {mc['scipy']})",
        f"integrator {o['integrator']}, dt {o['dt_s'] * 1e3:g} ms, controller {o['controller_dt_s'] * 1e3:g} ms",
        "",
        f"JIT compile + first call, fresh cache : {_f(o['cold_compile_s'], '.2f')} s",
        f"first call in this process           : {o['first_call_s']:.3f} s "
        f"({'cache hit' if o['first_call_cache_hit'] else 'compiled'})",
        "",
        f"{'measurement':44s} {'wall best':>10s} {'median':>10s} {'× real time':>12s} {'goal':>8s}",
        f"{'1 scenario, 10 s, PID + aug. ES, 1 thread':44s} {s['wall_best_s'] * 1e3:8.2f}ms "
        f"{s['wall_median_s'] * 1e3:8.2f}ms {s['realtime_best']:12,.0f} {s['goal']:8,.0f}",
        f"{lab1:44s} {b['wall_best_s'] * b['scaling']:9.3f}s {'':>10s} "
        f"{b['one_thread_aggregate_best']:12,.0f}",
        f"{lab2:44s} {b['wall_best_s']:9.3f}s "
        f"{b['wall_median_s']:9.3f}s {b['aggregate_best']:12,.0f} {b['goal']:8,.0f}",
        f"{lab3:44s} {b['coarse_record']['wall_best_s']:9.3f}s {b['coarse_record']['wall_median_s']:9.3f}s "
        f"{b['coarse_record']['aggregate_best']:12,.0f}",
        f"  (scaling 1 → {b['threads']} threads: {b['scaling']:.2f}×; CPU {b['cpu_per_run_s']:.3f} s per batch = "
        f"{b['per_cpu_s']:,.0f} simulated s per CPU-second; single scenario {s['realtime_per_cpu_s']:,.0f} per "
        "CPU-second)",
        "",
        f"peer: {p['case']}, {p['duration_s']:g} s, scipy solve_ivp (event at the contact), atol = rtol/100",
        f"  agree   = loosest rtol with max|Δv| < {V_TOL:g} m/s and max|ΔΣF_x| < {F_TOL:.1%} of peak vs tcal 1 ms",
        "  matched = loosest rtol whose error vs the reference is <= tcal's on max|Δv|, max|ΔΣF_x|, final ΣF_x",
        f"{'integrator':24s} {'rtol':>6s} {'nfev':>6s} {'wall':>8s} {'max|Δv|':>9s} {'ΣF_x max':>8s} "
        f"{'tcal ×':>7s}   {'rtol':>6s} {'nfev':>6s} {'wall':>8s} {'tcal ×':>7s}",
        f"{'':24s} {'--- agree (Δ vs tcal) ---':>48s}   {'--- matched ---':>30s}",
        f"{'tcal 1 ms, 1 thread':24s} {'':>6s} {p['tcal_steps']:6d} {p['tcal_wall_best_s'] * 1e3:6.2f}ms",
    ]
    for m in p["methods"]:
        a_, m_ = m["agree"], m["matched"]
        left = (f"{a_['rtol']:6.0e} {a_['nfev']:6d} {a_['wall_s']:7.3f}s {a_['vs_tcal']['max_dv']:9.2e} "
                f"{a_['vs_tcal']['max_dF_rel']:8.2%} {a_['tcal_faster_x']:7,.0f}" if a_ else f"{'none':>48s}")
        right = (f"{m_['rtol']:6.0e} {m_['nfev']:6d} {m_['wall_s']:7.3f}s {m_['tcal_faster_x']:7,.0f}"
                 if m_ else f"{'none':>30s}")
        lines.append(f"{m['method'] + ' (' + m['rhs'] + ' rhs)':24s} {left}   {right}")
    e = p["tcal_error_vs_reference"]
    lines.append(f"tcal 1 ms error vs reference: max|Δv| {e['max_dv']:.2e} m/s, max|ΔΣF_x| {e['max_dF_rel']:.3%} "
                 f"of peak, final ΣF_x {e['final_dF_rel']:.1e}")
    lines.append(f"numpy and numba right-hand sides agree to max|Δv| {p['numpy_vs_numba_rhs_max_dv']:.1e} m/s "
                 "(LSODA 1e-8 vs the reference)")
    for key, f in p["fastest"].items():
        if f:
            lines.append(f"fastest peer, {key.replace('_', ', ')} rhs: {f['method']} rtol {f['rtol']:g} "
                         f"{f['wall_s']:.3f} s -> tcal faster by {f['tcal_faster_x']:,.0f}x")
    lines += ["", "tcal accuracy (max|Δv| m/s, max|ΔΣF_x| of peak, last-second ΣF_x):"]
    for k, d in a.items():
        extra = f", Δκ̂ final {d['kappa_hat_final_diff']:.1e}" if "kappa_hat_final_diff" in d else ""
        lines.append(f"  {k:32s} {d['max_dv']:.2e}  {d['max_dF_rel']:.3%}  {d['final_dF_rel']:.4%}{extra}")
    lines.append(f"  (reference: solve_ivp DOP853 rtol 1e-10, {p['reference']['nfev']} evaluations)")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    ap.add_argument("--batch", type=int, default=256, help="scenarios in the batch (default 256)")
    ap.add_argument("--repeat", type=int, default=20, help="repeats of the single-scenario timings")
    ap.add_argument("--no-cold", action="store_true", help="skip the fresh-cache compile measurement")
    args = ap.parse_args()
    o = run(args)
    print(json.dumps(o, indent=1) if args.json else human(o))


if __name__ == "__main__":
    main()
