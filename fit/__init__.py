"""tcal.fit: Magic Formula fitting with intervals, .tir read/write, model validation against a log."""

from tcal.toolkit.lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "magic_formula": ("fit_mu", "FitResult"),
    "tire_io": ("load_tire", "fit_tire_file", "read_tire_data", "tire_info", "TireCurve"),
    "tir": ("read_tir", "write_tir", "load_tir"),
    "validate": ("validate_log", "ValidationResult", "channel_metrics", "ChannelMetrics"),
})
