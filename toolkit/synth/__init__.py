"""Synthetic data from the models (`tcal synth`): simulated vehicle runs (tcal.toolkit.simulate), synthetic
implement channels (`implement`, on the implement model tcal.toolkit.implement), written as CAN logs through a
DBC (tcal.toolkit.io.writer)."""

from .runs import SYNTH_RUNS, SynthResult, synth_log, synth_table

__all__ = ["SYNTH_RUNS", "SynthResult", "synth_log", "synth_table"]
