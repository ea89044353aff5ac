"""tcal.estimators: slip, linkage statics, push-force calibration and Kalman filter, tractive force, ground speed."""

from tcal.toolkit.lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "force": ("calibrate_force", "estimate_force", "static_estimate", "ForceEstimate", "run_calibrate_force",
              "run_estimate_force"),
    "force_cal": ("ForceCalibration", "load_calibration", "load_calibration_for", "feedback_from_calibration",
                  "load_feedback"),
    "kalman": ("PushForceFilter", "ForceFilterParams"),
    "slip": ("estimate_slip", "wheel_slip", "SlipEstimate"),
    "traction": ("measure_traction", "TractionMeasurement", "normal_loads", "implement_vertical_load"),
    "ground_speed": ("estimate_ground_speed", "estimate_from_signals", "GroundSpeedEstimate", "GroundSpeedParams"),
    "linkage": ("loads_from_pressures", "static_coefficients"),
})
