"""tcal.replay: push-phase detection, the replay pipeline and its report, the rerun recording."""

from tcal.toolkit.lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "pipeline": ("replay_log", "ReplayReport"),
    "identify": ("find_push", "PushPhase"),
    "recording": ("write_recording", "RecordingData", "inspect_rrd", "open_viewer"),
})
