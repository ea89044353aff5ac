"""tcal.toolkit.io: CAN logs → Frames → Signals; `load_log` is the one way in for a log or a signals table."""

from ..lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "load": ("load_log", "LoadedLog"),
    "decode": ("decode_log", "decode_frames", "decode_to_file", "DecodeResult", "write_signals"),
    "readers": ("read_log", "iter_log_chunks", "detect_format"),
    "frames": ("Frames",),
    "dbc": ("load_plan", "describe_dbc", "DecodePlan"),
    "mapping": ("load_mapping", "CANONICAL", "ChannelMap"),
    "reference": ("reference_file", "reference_dbc", "reference_map"),
})
