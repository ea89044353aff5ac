"""tcal.toolkit, the ground floor: machine, tyre and vehicle model, controllers, simulator (I/O: toolkit.io)."""

from .lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "errors": ("TcalError",),
    "params": ("MachineParams", "load_machine", "machine_to_toml"),
    "tire": ("MagicFormula", "HIGH_MU", "LOW_MU", "kappa_peak", "mu_peak"),
    "control": ("PIDParams", "ESParams", "Controller", "NO_TC"),
    "simulate": ("SimConfig", "SimInputs", "SimResult", "surfaces_array"),  # the entry: tcal.toolkit.simulate.simulate
    "scenarios": ("get_scenario", "summarize_scenario", "ScenarioSummary"),
    "filters": ("zero_phase_lowpass", "hold_last"),
    "units": ("to_si",),
})
