"""The simulator's compiled step loop (numba). Imported lazily by tcal.toolkit.simulate.

The physics lives in tcal.toolkit.vehicle, tcal.toolkit.tire and tcal.toolkit.control; this module compiles
those very functions (njit, inlined) and strings them together in the fixed-step loop described in
tcal.toolkit.simulate. No equation is written here.
"""

from __future__ import annotations

import types

import numpy as np
from numba import njit, prange

from . import simulate_layout as L
from . import tire as _tire
from . import vehicle as _v
from .control import es_centre as _es_centre_py
from .control import es_envelope as _es_envelope_py
from .control import es_filter_step as _es_filter_py
from .control import es_log_step as _es_log_step_py
from .control import es_significant as _es_significant_py
from .control import es_slip_regress as _es_slip_regress_py
from .control import es_update as _es_update_py
from .control import feedback_step as _feedback_step_py
from .control import fusion_step as _fusion_py
from .control import pid_step as _pid_step_py
from .control import pm_normal as _pm_normal_py
from .control import pm_uniform as _pm_uniform_py
from .control import sensor_reading as _sensor_py
from .control import torque_balance_force as _torque_balance_py
from .simulate_layout import (
    C_A,
    C_ADN,
    C_AREL,
    C_AUP,
    C_B,
    C_BTHR,
    C_DEMOD,
    C_DTC,
    C_ESMODE,
    C_FB,
    C_FBBIAS,
    C_FBBTAU,
    C_FBLAG,
    C_FBNOISE,
    C_GAIN,
    C_HI,
    C_HOLD,
    C_HPF,
    C_K0,
    C_KD,
    C_KI,
    C_KP,
    C_LO,
    C_LPF,
    C_PERWHEEL,
    C_PHASE,
    C_PREF,
    C_QFLOOR,
    C_SEED,
    C_SIGNIF,
    C_STEPK,
    C_TAUD,
    C_TAUT,
    C_TAVG,
    C_TCMODE,
    C_TRACK,
    C_W,
    DEMOD_SLIP,
    FB_ESTIMATED,
    FB_PRESSURE,
    FB_TORQUE,
    TORQUE_SERIES,
)

mf = njit(_tire.mf_mu, inline="always")
static_loads = njit(_v.static_axle_loads, inline="always")
load_gain = njit(_v.load_transfer_gain, inline="always")
pile = njit(_v.pile_force, inline="always")
shaft_speed = njit(_v.axle_shaft_speed, inline="always")
ds_torques = njit(_v.driveshaft_torques, inline="always")
wheel_torque = njit(_v.wheel_drive_torque, inline="always")
caliper = njit(_v.caliper_pressure, inline="always")
slip_speed = njit(_v.slip_speed, inline="always")
slip_step_at = njit(_v.slip_step_at, inline="always")
brake = njit(_v.brake_torque, inline="always")
valve_gain = njit(_v.valve_gain, inline="always")
valve = njit(_v.valve_step_gain, inline="always")
rolling = njit(_v.rolling_resistance, inline="always")
conv = njit(_v.converter_torque, inline="always")
conv_e = njit(_v.converter_torque_engine, inline="always")
pid = njit(_pid_step_py, inline="always")
es_f = njit(_es_filter_py, inline="always")
es_u = njit(_es_update_py, inline="always")
pm_uniform = njit(_pm_uniform_py, inline="always")
pm_normal = njit(_pm_normal_py, inline="always")
es_reg = njit(_es_slip_regress_py, inline="always")
es_log = njit(_es_log_step_py, inline="always")
es_ctr = njit(_es_centre_py, inline="always")
es_env = njit(_es_envelope_py, inline="always")
es_sig = njit(_es_significant_py, inline="always")
fb_step = njit(_feedback_step_py, inline="always")
sensor = njit(_sensor_py, inline="always")
torque_balance = njit(_torque_balance_py, inline="always")
fuse = njit(_fusion_py, inline="always")

def step_loop(P, CTL, SURF, omega0, kappa0, torque, foot, engine, fz_extra, torque_mode, n_steps, dt, rec_every,
              v_floor, v_stick, g, freq_f, out):
    S = P.shape[0]
    for s in prange(S):
        m, l1, l2, h = P[s, L.P_M], P[s, L.P_L1], P[s, L.P_L2], P[s, L.P_H]
        frr, r, iw, brel = P[s, L.P_FRR], P[s, L.P_R], P[s, L.P_IW], P[s, L.P_BRELAX]
        rd, kds, cds = P[s, L.P_RDIFF], P[s, L.P_KDS], P[s, L.P_CDS]
        tstall, wfree = P[s, L.P_TSTALL], P[s, L.P_WFREE]
        kb, taub, pmax = P[s, L.P_KB], P[s, L.P_TAUB], P[s, L.P_PMAX]
        g_valve = valve_gain(taub, dt)
        kp_, cp_, hp, xpile = P[s, L.P_KP], P[s, L.P_CP], P[s, L.P_HP], P[s, L.P_XPILE]
        cf, cr = load_gain(m, h, l1, l2)
        tc_on = CTL[s, C_TCMODE] > 0.5
        es_mode = int(CTL[s, C_ESMODE] + 0.5)
        per_wheel = CTL[s, C_PERWHEEL] > 0.5
        dtc = CTL[s, C_DTC]
        ctl_every = max(1, int(dtc / dt + 0.5))
        dtc = ctl_every * dt
        a_es, w_es = CTL[s, C_A], CTL[s, C_W]
        hold = CTL[s, C_HOLD]
        # robust augmented ES (slip demodulation) and the feedback model
        slip_demod = int(CTL[s, C_DEMOD] + 0.5) == DEMOD_SLIP
        hpf_alpha = 1.0 - np.exp(-CTL[s, C_HPF] * dtc)
        avg_alpha = 1.0 - np.exp(-dtc / CTL[s, C_TAVG]) if CTL[s, C_TAVG] > 0.0 else 1.0
        fb_src = int(CTL[s, C_FB] + 0.5)
        fb_on = fb_src > 0
        p_on = fb_src == FB_ESTIMATED or fb_src == FB_PRESSURE  # the pressure-based force estimate
        tb_on = fb_src == FB_ESTIMATED or fb_src == FB_TORQUE  # the wheels' torque balance
        fb_lag_alpha = 1.0 - np.exp(-dtc / CTL[s, C_FBLAG]) if CTL[s, C_FBLAG] > 0.0 else 1.0
        fb_phi = np.exp(-dtc / CTL[s, C_FBBTAU]) if CTL[s, C_FBBTAU] > 0.0 else 0.0
        rng = float(int(CTL[s, C_SEED]))
        for _w in range(3):  # decorrelate small seeds
            rng, _u = pm_uniform(rng)
        fb_lag = 0.0
        fb_bias = 0.0
        fb_init = False
        # torque-balance feedback: constant errors of this run (seeded), sensor states
        tq_gain = 0.0
        tq_off = 0.0
        iw_gain = 0.0
        rd_gain = 0.0
        bk_gain = np.zeros(4)
        w_meas_prev = np.zeros(4)
        p_al = np.zeros(4)  # the estimator's aligning filter on the pressure and wheel-speed readings
        w_al = np.zeros(4)
        al_alpha = 1.0 - np.exp(-dtc / CTL[s, L.C_ALIGN]) if CTL[s, L.C_ALIGN] > 0.0 else 1.0
        if tb_on:
            rng, z = pm_normal(rng)
            tq_gain = CTL[s, L.C_TQSCALE] * z
            rng, z = pm_normal(rng)
            tq_off = CTL[s, L.C_TQOFF] * tstall * z
            for i in range(4):
                rng, z = pm_normal(rng)
                bk_gain[i] = CTL[s, L.C_BGERR] * z
            rng, z = pm_normal(rng)
            iw_gain = CTL[s, L.C_IWERR] * z
            rng, z = pm_normal(rng)
            rd_gain = CTL[s, L.C_RDERR] * z
        tq_alpha = 1.0 - np.exp(-dtc / CTL[s, L.C_TQLAG]) if CTL[s, L.C_TQLAG] > 0.0 else 1.0
        x_alpha = 1.0 - np.exp(-dtc / CTL[s, L.C_FBXTAU]) if CTL[s, L.C_FBXTAU] > 0.0 else 1.0
        tq_lag = 0.0
        x_diff = 0.0
        x_init = False
        j_fused = 0.0
        was_moving = True
        j_now = 0.0
        moving = True
        h_alpha = 1.0 - np.exp(-dtc / CTL[s, L.C_HTAU]) if CTL[s, L.C_HTAU] > 0.0 else 1.0
        tb_init = False
        j_tb_last = 0.0
        te = 0.0  # drive torque and foot-valve pressure of the last step (what the sensors see at a sample)
        pfoot = 0.0
        eta_k = 0.0
        pre_alpha = 1.0 - np.exp(-dtc / CTL[s, C_PREF]) if CTL[s, C_PREF] > 0.0 else 1.0
        j_pf = 0.0
        k_pf = 0.0
        k_env = 0.0
        env_decay = np.exp(-dtc * w_es / (2.0 * np.pi))
        pp = 0.0
        qq = 0.0
        res_p = 0.0
        pow_x = 0.0
        # state
        x = 0.0
        v = P[s, L.P_V0]
        w = np.empty(4)
        kap = np.empty(4)
        theta = np.zeros(4)
        ptc = np.zeros(4)
        pcmd = np.zeros(4)
        integ = np.zeros(4)
        dterm = np.zeros(4)
        kprev = np.empty(4)
        khat = np.empty(4)
        kref = np.empty(4)
        xi_f = np.zeros(4)
        braked = np.zeros(4)
        informs = np.zeros(4)
        fx = np.zeros(4)
        fz = np.zeros(4)
        mu = np.zeros(4)
        fz0 = np.zeros(4)
        cz = np.zeros(4)
        tdrv = np.zeros(4)
        for i in range(4):
            w[i] = omega0[s, i]
            kap[i] = kappa0[s, i]
            kprev[i] = kap[i]
            khat[i] = CTL[s, C_K0]
            kref[i] = khat[i]
            cz[i] = cf if i < 2 else cr
        eta = 0.0
        eta_init = False
        twist = 0.0
        t_first_brake = -1.0
        rec_i = 0
        for k in range(n_steps):
            t = k * dt
            # ---------------- controller (zero-order hold between samples) ----------------
            if tc_on and k % ctl_every == 0:
                any_braked = False
                any_informs = False
                track = CTL[s, C_TRACK]
                for i in range(4):
                    braked[i] = 1.0 if pcmd[i] > CTL[s, C_BTHR] else 0.0
                    informs[i] = braked[i]
                    if track > 0.0 and abs(kap[i] - kref[i]) > track:
                        informs[i] = 0.0
                    if braked[i] > 0.0:
                        any_braked = True
                    if informs[i] > 0.0:
                        any_informs = True
                if any_braked and t_first_brake < 0.0:
                    t_first_brake = t
                if es_mode > 0:
                    jn = 0.0
                    fzs = 0.0
                    for i in range(4):
                        jn += fx[i]
                        fzs += fz[i]
                    # J = ΣF_x / ΣF_z: = ΣF_x/(m g) without an implement load; with one (a bucket filling during
                    # the push) the load's trend would otherwise read as a gradient (docs/model.md, item 10)
                    jden = fzs if fzs > 0.5 * m * g else m * g
                    jn = jn / jden
                    if fb_on:  # J as the machine measures it (FeedbackParams)
                        j_p = jn
                        j_t = jn
                        if p_on:  # pushing force from the cylinder pressures (paper §8): lag, slow bias, noise
                            if not fb_init:
                                fb_lag = jn
                                fb_init = True
                            j_p, fb_lag, fb_bias, rng = fb_step(jn, fb_lag, fb_bias, rng, fb_lag_alpha, fb_phi,
                                                                CTL[s, C_FBBIAS], CTL[s, C_FBNOISE])
                        if tb_on:  # the wheels' torque balance (eq. 2) from measured T_E, pressures, speeds
                            if not tb_init:
                                tq_lag = te
                            rng, z = pm_normal(rng)
                            te_m, tq_lag = sensor(te, tq_lag, tq_alpha, tq_gain, tq_off,
                                                  CTL[s, L.C_TQNOISE] * tstall, z, CTL[s, L.C_TQQ] * tstall)
                            tb_sum = 0.0
                            wd_sum = 0.0
                            moving = True
                            for i in range(4):
                                rng, z = pm_normal(rng)
                                p_m, _pl = sensor(caliper(pfoot, ptc[i]), 0.0, 1.0, 0.0, 0.0,
                                                  CTL[s, L.C_BPNOISE] * pmax, z, CTL[s, L.C_BPQ] * pmax)
                                rng, z = pm_normal(rng)
                                w_m, _wl = sensor(w[i], 0.0, 1.0, 0.0, 0.0, CTL[s, L.C_WSNOISE], z,
                                                  CTL[s, L.C_WSQ])
                                if not tb_init:
                                    p_al[i] = p_m
                                    w_al[i] = w_m
                                # the estimator filters these readings like the drive-torque signal's lag, so
                                # every term of the balance is equally late (a lag between the large terms of a
                                # small difference biases the gradient)
                                p_al[i] += al_alpha * (p_m - p_al[i])
                                w_al[i] += al_alpha * (w_m - w_al[i])
                                tb_sum += kb * (1.0 + bk_gain[i]) * p_al[i]
                                if tb_init:
                                    wd_sum += (w_al[i] - w_meas_prev[i]) / dtc
                                w_meas_prev[i] = w_al[i]
                                if w_m < CTL[s, L.C_WSTOP]:
                                    moving = False
                            # a wheel its brake holds at rest takes less than k_b·p: the balance says nothing
                            # about its force then, and the estimate keeps its last value (FeedbackParams)
                            j_now = torque_balance(te_m, rd, tb_sum, iw * (1.0 + iw_gain), wd_sum,
                                                   r * (1.0 + rd_gain)) / jden
                            if moving or not tb_init:
                                j_tb_last = j_now
                            tb_init = True
                            j_t = j_tb_last
                        if fb_src == FB_ESTIMATED:  # complementary: pressure below the crossover, torque above
                            if not x_init:
                                x_diff = j_p - j_t
                                j_fused = j_p
                                was_moving = True
                                x_init = True
                            j_fused, x_diff = fuse(j_p, j_now, moving, was_moving, j_fused, x_diff, x_alpha,
                                                   h_alpha)
                            was_moving = moving
                            jn = j_fused
                        elif fb_src == FB_TORQUE:
                            jn = j_t
                        else:
                            jn = j_p
                    # updates start `hold` s after the TC first brakes; the HPF state is reset to J then,
                    # so the pile-impact step in J never reaches the integrator
                    if es_mode == 1:
                        hold_ok = True  # standard ES (fig. 6): no gating at all, from t = 0
                    else:
                        hold_ok = t_first_brake >= 0.0 and (t - t_first_brake) >= hold
                    if slip_demod:
                        # robust augmented ES: demodulate by the measured slip, log-domain step, anchoring
                        km = 0.25 * (kap[0] + kap[1] + kap[2] + kap[3])
                        k_env = es_env(k_env, km, env_decay)
                        sat = 0.0
                        for i in range(4):
                            if pcmd[i] >= 0.999 * pmax:
                                sat = 1.0
                        j_pf = j_pf + pre_alpha * (jn - j_pf)  # the same low-pass on J and κ_m (no bias)
                        k_pf = k_pf + pre_alpha * (km - k_pf)
                        if hold_ok and not eta_init:
                            eta = j_pf
                            eta_k = k_pf
                            eta_init = True
                        if hold_ok:
                            act = 1.0 if any_braked else 0.0
                            # estimated feedback: a held wheel leaves only the noisy pressure-based force
                            w_fb = CTL[s, L.C_HWEIGHT] if (fb_src == FB_ESTIMATED and not moving) else 1.0
                            a_reg = avg_alpha * w_fb
                            eta, eta_k, pp, qq, res_p, pow_x = es_reg(eta, eta_k, pp, qq, res_p, pow_x, j_pf, k_pf,
                                                                      hpf_alpha, a_reg, act, CTL[s, C_QFLOOR],
                                                                      0.02, 0.01)
                            if act > 0.0:  # κ̂ moves only while a wheel is braked (fig. 8)
                                eps_s = es_sig(pp, res_p, pow_x, avg_alpha, CTL[s, C_QFLOOR], CTL[s, C_SIGNIF])
                                khat[0] = es_log(khat[0], eps_s, qq, CTL[s, C_STEPK], k_env, km,
                                                 sat, CTL[s, C_AUP], CTL[s, C_ADN], CTL[s, C_LO], CTL[s, C_HI],
                                                 dtc)
                        centre = es_ctr(khat[0], k_env, CTL[s, C_AUP], CTL[s, C_LO])
                        dith = 1.0 + CTL[s, C_AREL] * np.sin(w_es * t)
                        for i in range(4):
                            khat[i] = khat[0]
                            kref[i] = centre * dith
                    else:
                        if hold_ok and not eta_init:
                            eta = jn
                            eta_init = True
                        y_hp, eta = es_f(jn, eta, CTL[s, C_HPF], dtc)
                        n_est = 4 if per_wheel else 1
                        for i in range(n_est):
                            wi = w_es * (freq_f[i] if per_wheel else 1.0)
                            demod = np.sin(wi * t - CTL[s, C_PHASE])
                            if es_mode == 1:
                                act = 1.0  # standard ES (fig. 6): always integrates
                            elif per_wheel:
                                act = informs[i]  # augmented, per wheel: while this wheel is braked and tracking
                            else:
                                act = 1.0 if any_informs else 0.0  # augmented (fig. 8): while a wheel is braked
                            if not hold_ok:
                                act = 0.0
                            if act > 0.0:
                                khat[i], xi_f[i] = es_u(khat[i], xi_f[i], y_hp, demod, CTL[s, C_LPF],
                                                        CTL[s, C_GAIN], CTL[s, C_LO], CTL[s, C_HI], 1.0, dtc)
                        for i in range(4):
                            j = i if per_wheel else 0
                            wi = w_es * (freq_f[i] if per_wheel else 1.0)
                            khat[i] = khat[j]
                            kref[i] = khat[j] + a_es * np.sin(wi * t)
                else:
                    for i in range(4):
                        kref[i] = khat[i]
                for i in range(4):
                    pcmd[i], integ[i], dterm[i] = pid(kap[i], kprev[i], kref[i], integ[i], dterm[i],
                                                      CTL[s, C_KP], CTL[s, C_KI], CTL[s, C_KD],
                                                      CTL[s, C_TAUD], CTL[s, C_TAUT], CTL[s, C_B], pmax, dtc)
                    kprev[i] = kap[i]
            # ---------------- drive torque ----------------
            shaft = 0.25 * rd * (w[0] + w[1] + w[2] + w[3])
            if torque_mode == TORQUE_SERIES:
                te = torque[s, k]
            else:
                te = conv_e(shaft, tstall, wfree, engine[s, k]) if engine.shape[1] > 1 else conv(shaft, tstall, wfree)
            pfoot = foot[s, k] if foot.shape[1] > 1 else 0.0
            # ---------------- pile (eq. 5), rolling resistance ----------------
            fp = pile(x - xpile, v, kp_, cp_)
            froll = rolling(frr, m, g, v, v_stick)
            # ---------------- tyre forces with exact a_x (eqs. 3-4, 10-11) ----------------
            # F_z = static + gain·a_x (wheel_loads) and F_x = μ F_z make eq. 1 linear in a_x: solved exactly
            f0, r0 = static_loads(m, g, l1, l2, hp, fp)
            if fz_extra.shape[1] > 1:  # the implement's vertical force (vehicle.implement_axle_loads), per wheel
                f0 += fz_extra[s, k, 0]
                r0 += fz_extra[s, k, 1]
            num = -fp - froll
            den = m
            for i in range(4):
                fz0[i] = f0 if i < 2 else r0
                mu[i] = mf(kap[i], SURF[s, i, 0], SURF[s, i, 1], SURF[s, i, 2], SURF[s, i, 3])
                num += mu[i] * fz0[i]
                den -= mu[i] * cz[i]
            ax = num / den
            lifted = False
            for i in range(4):
                fz[i] = fz0[i] + cz[i] * ax
                if fz[i] < 0.0:
                    lifted = True
            if lifted:
                # an axle leaves the ground (a hard pile impact, the bucket carrying the front): it carries nothing and
                # the other axle the whole vertical load Σ F_z,0 = m g + the implement's (load transfer is internal),
                # so Σ F_z stays balanced; the pitch motion itself is not modelled (docs/model.md)
                total = max(fz0[0] + fz0[1] + fz0[2] + fz0[3], 0.0)
                front_up = fz[0] < 0.0 or fz[1] < 0.0
                for i in range(4):
                    fz[i] = 0.0 if (i < 2) == front_up else 0.5 * total
                sfx = 0.0
                for i in range(4):
                    sfx += mu[i] * fz[i]
                ax = (sfx - fp - froll) / m
            for i in range(4):
                fx[i] = mu[i] * fz[i]
            # ---------------- driveline (eqs. 6-9) ----------------
            twist_rate = shaft_speed(rd, w[0], w[1]) - shaft_speed(rd, w[2], w[3])
            tdsf, tdsr = ds_torques(te, twist, twist_rate, kds, cds)
            for i in range(4):
                tdrv[i] = wheel_torque(rd, tdsf if i < 2 else tdsr)
            # ---------------- wheels (eq. 2) with brakes (3.4) ----------------
            for i in range(4):
                pb = caliper(pfoot, ptc[i])
                t_other = tdrv[i] - r * fx[i]
                tb = brake(w[i], t_other, kb * pb, iw, dt)
                w[i] = w[i] + dt * (t_other - tb) / iw
                theta[i] += dt * w[i]
                ptc[i] = valve(ptc[i], pcmd[i], g_valve)
            # ---------------- chassis (eq. 1) ----------------
            v = v + dt * ax
            x = x + dt * v
            twist = twist + dt * (shaft_speed(rd, w[0], w[1]) - shaft_speed(rd, w[2], w[3]))
            # ---------------- slip (eq. 13) ----------------
            speed = slip_speed(v, v_floor)
            for i in range(4):
                kap[i] = slip_step_at(kap[i], w[i], v, speed, r, brel, dt)
            # ---------------- record ----------------
            if (k + 1) % rec_every == 0 and rec_i < out.shape[1]:
                o = out[s, rec_i]
                o[0], o[1], o[2], o[3], o[4], o[5] = x, v, ax, fp, te, froll
                for i in range(4):
                    o[6 + i] = w[i]
                    o[10 + i] = kap[i]
                    o[14 + i] = fx[i]
                    o[18 + i] = fz[i]
                    o[22 + i] = caliper(pfoot, ptc[i])
                    o[26 + i] = pcmd[i]
                    o[30 + i] = kref[i]
                    o[34 + i] = khat[i]
                    o[38 + i] = braked[i]
                    o[43 + i] = theta[i]
                o[42] = twist
                rec_i += 1
    return out


def _copy_named(f, name):
    """`f` under another name, so numba caches the two compiled variants in separate files."""
    g = types.FunctionType(f.__code__.replace(co_name=name, co_qualname=name), f.__globals__, name,
                           f.__defaults__, f.__closure__)
    g.__qualname__ = name
    return g


def _sources_tag() -> str:
    """A tag of every source file the kernel inlines (`_kernel_build.SOURCES`). numba's on-disk cache checks
    only this file's time stamp, so an edit to vehicle.py, tire.py or control.py alone would load a stale
    compiled kernel; with the tag in the function's name such an edit gets a cache entry of its own."""
    from ._kernel_build import source_hash

    return f"{source_hash():016x}"[:12]


# Sequential: small batches (a replay's 49 surface draws take ~0.1 s), and the variant built ahead of time at
# install (toolkit/_kernel_build.py; prange is range there). Compiles in ~5 s CPU when JIT-compiled.
_TAG = _sources_tag()
kernel = njit(cache=True, fastmath=False)(_copy_named(step_loop, f"kernel_{_TAG}"))
# Parallel over scenarios (prange): large batches on several cores; JIT only (~14 s CPU on first use).
kernel_par = njit(cache=True, parallel=True, fastmath=False)(_copy_named(step_loop, f"kernel_par_{_TAG}"))
