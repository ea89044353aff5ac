"""Index layout of the simulator's packed parameter, controller and record arrays."""

from __future__ import annotations

from .vehicle import WHEELS as _WHEELS

# --- parameter vector layout (per scenario) ------------------------------------------------------------
(P_M, P_L1, P_L2, P_H, P_FRR, P_R, P_IW, P_BRELAX, P_RDIFF, P_KDS, P_CDS, P_TSTALL, P_WFREE, P_KB, P_TAUB,
 P_PMAX, P_KP, P_CP, P_HP, P_XPILE, P_V0) = range(21)
NPAR = 21
# MachineParams keys of P_M … P_HP, in layout order (P_XPILE and P_V0 come from SimInputs)
MACHINE_KEYS = (
    "chassis.mass", "chassis.cg_to_front", "chassis.cg_to_rear", "chassis.cg_height", "chassis.rolling_resistance",
    "wheel.dynamic_radius", "wheel.inertia", "wheel.relaxation_length", "driveline.diff_ratio",
    "driveline.shaft_stiffness", "driveline.shaft_damping", "drive.stall_torque", "drive.free_speed",
    "brake.torque_per_pressure", "brake.time_constant", "brake.max_pressure", "pile.stiffness", "pile.damping",
    "pile.force_height",
)
# controller vector layout (per scenario)
(C_TCMODE, C_K0, C_KP, C_KI, C_KD, C_TAUD, C_TAUT, C_B, C_DTC, C_ESMODE, C_A, C_W, C_HPF, C_GAIN, C_LPF,
 C_PHASE, C_LO, C_HI, C_PERWHEEL, C_BTHR, C_HOLD, C_TRACK,
 # robust augmented ES (demodulation by the measured slip) and the feedback model (issue 11)
 C_DEMOD, C_AREL, C_STEPK, C_TAVG, C_QFLOOR, C_AUP, C_ADN,
 C_FB, C_FBNOISE, C_FBLAG, C_FBBIAS, C_FBBTAU, C_SEED, C_PREF, C_SIGNIF,
 # the torque-balance feedback and its fusion with the pressure-based force (FeedbackParams)
 C_FBXTAU, C_TQSCALE, C_TQOFF, C_TQNOISE, C_TQLAG, C_TQQ, C_BGERR, C_BPNOISE, C_BPQ, C_WSNOISE, C_WSQ, C_IWERR,
 C_RDERR, C_WSTOP, C_HTAU, C_HWEIGHT, C_ALIGN) = range(54)
NCTL = 54
# C_FB: the feedback source, control.FEEDBACKS.index(source)
FB_IDEAL, FB_ESTIMATED, FB_PRESSURE, FB_TORQUE = 0, 1, 2, 3
DEMOD_DITHER, DEMOD_SLIP = 0, 1
TC_OFF, TC_ON = 0, 1
TORQUE_CURVE, TORQUE_SERIES = 0, 1

# --- recorded channels (last axis of SimResult.rec) -------------------------------------------------------
REC_NAMES = (
    ["x", "v", "a_x", "f_pile", "t_e", "f_roll"]
    + [f"omega_{w}" for w in _WHEELS] + [f"kappa_{w}" for w in _WHEELS]
    + [f"fx_{w}" for w in _WHEELS] + [f"fz_{w}" for w in _WHEELS]
    + [f"p_brake_{w}" for w in _WHEELS] + [f"p_cmd_{w}" for w in _WHEELS]
    + [f"kappa_ref_{w}" for w in _WHEELS] + [f"kappa_hat_{w}" for w in _WHEELS]
    + [f"braked_{w}" for w in _WHEELS] + ["twist", "theta_fl", "theta_fr", "theta_rl", "theta_rr"]
)
REC = {name: i for i, name in enumerate(REC_NAMES)}
NREC = len(REC_NAMES)
