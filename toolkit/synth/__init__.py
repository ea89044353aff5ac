"""tcal.toolkit.synth: synthetic logs from the models — simulated vehicle runs (`runs`, on tcal.toolkit.simulate),
synthetic implement channels (`implement`, on tcal.toolkit.implement), written through a DBC by toolkit.io.writer;
a fleet sample of such logs for `tcal batch` (`fleet`)."""

from ..lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "runs": ("SYNTH_RUNS", "SAMPLE_VARIANTS", "PushOptions", "SynthResult", "synth_log", "synth_table"),
    "implement": ("synthesize_implement", "push_trajectory", "calibration_trajectory"),
    "fleet": ("FleetResult", "synth_fleet"),
})
