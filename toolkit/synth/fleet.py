"""A fleet sample for `tcal batch` (`tcal synth --fleet N DIR`): N varied push logs from several machines of the
reference model (or of the model a machine file gives), with their truth and one corrupt file. Deterministic for a
given N, seed, duration and machine."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import TcalError
from ..params import MachineParams
from .runs import synth_log

FLEET_LOGS_PER_MACHINE = 6
#: a unit's files when the fleet brings its own force calibration (`synth_fleet(calibrate=…)`)
UNIT_MACHINE, UNIT_CAL, UNIT_CONFIG = "machine.toml", "force_cal.json", "tcal.toml"
#: fits a force calibration on a synthetic load-cell run: (run log, the unit's machine, CAL.json to write,
#: a description of the run for messages) → a JSON-able summary (fleet.json)
Calibrate = Callable[[Path, MachineParams, Path, str], dict[str, object]]


@dataclass
class FleetResult:
    """A fleet sample: the logs written (relative names), the corrupt one, and the truth per log."""

    folder: str
    logs: list[str]
    corrupt: str
    truth: dict[str, dict[str, object]]
    calibrations: dict[str, dict[str, object]] = field(default_factory=dict)  # unit folder → its CAL.json

    def to_dict(self) -> dict[str, object]:
        d: dict[str, object] = {"folder": self.folder, "n_logs": len(self.logs), "logs": self.logs,
                                "corrupt": self.corrupt}
        if self.calibrations:
            d["calibrations"] = self.calibrations
        return d


def synth_fleet(n: int, folder: str | os.PathLike[str], *, seed: int = 0, duration: float | None = None,
                machine: MachineParams | None = None, calibrate: Calibrate | None = None) -> FleetResult:
    """Write `n` varied push logs under `folder` for trying `tcal batch` (deterministic for `seed`).

    Machines: one folder per unit (`loader-01`, …, six logs each), each with its own machine file:
    `machine` (default the reference) with the unit's operating mass (±15 %, bucket payload and ballast) and
    rolling resistance (0.015–0.03). The model name and implement stay the machine's, so one force calibration
    of that model applies to every unit (a push's fill and implement loads scale with the unit's mass,
    `runs.RunScale`). Without `calibrate` the file is `reference_machine.toml` (which replay picks up next to the
    log) and the shipped force calibration is the one (the reference's: within its range). Surfaces: high-μ and
    low-μ pushes alternate. Pushes: 7–12 s (or `duration`), a new noise seed each. Formats: BLF, every fourth ASC
    and one gzip'd ASC. The last log is cut in half (a truncated BLF): the corrupt file a batch must report.
    `folder/fleet.json` lists the logs and each one's truth (true gain, κ*).

    `calibrate`: for a machine the shipped force calibration is not for (another name or implement; the caller
    decides, `tcal synth` by the machine id), each unit gets its own: a load-cell run (`force-calibration`, as
    `tcal synth force-calibration --machine`, on the unit's machine, seed `1000 seed + 900 + unit`) is written to
    a scratch file and fitted by `calibrate` into `loader-NN/force_cal.json`; the unit's machine file is then
    `machine.toml` (it is not the reference machine) and `loader-NN/tcal.toml` names both, so `tcal batch replay`
    and `tcal replay` of the unit's logs use them. fleet.json then also lists the calibrations.
    """
    import gzip
    import io
    import json

    from ..atomic import atomic_path, write_text_atomic
    from ..outputs import immediate_writes
    from ..params import machine_to_toml
    from ..scenarios import check_duration

    if n < 2:
        raise TcalError(f"--fleet needs at least 2 logs (one is corrupt), got {n}")
    if seed < 0:
        raise TcalError(f"--seed must be >= 0, got {seed}")
    if duration is not None:  # before the folder exists: a bad --duration leaves nothing behind
        check_duration(duration, 1.5, " (pile contact is near t = 1 s)")
    base = machine or MachineParams()
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    logs: list[str] = []
    truth: dict[str, dict[str, object]] = {}
    units: dict[int, MachineParams] = {}
    calibrations: dict[str, dict[str, object]] = {}
    for i in range(n):
        u = i // FLEET_LOGS_PER_MACHINE
        if u not in units:
            m = base.with_values({"chassis.mass": base.chassis.mass * float(rng.uniform(0.85, 1.15)),
                                  "chassis.rolling_resistance": float(rng.uniform(0.015, 0.03))})
            units[u] = m
            unit = root / f"loader-{u + 1:02d}"
            unit.mkdir(exist_ok=True)
            if calibrate is None:
                write_text_atomic(unit / "reference_machine.toml", machine_to_toml(m))
            else:
                calibrations[unit.name] = _unit_calibration(unit, m, calibrate, seed=seed * 1000 + 900 + u)
        run = "push-high-mu" if i % 2 == 0 else "push-low-mu"
        dur = float(duration) if duration is not None else float(np.round(rng.uniform(7.0, 12.0), 1))
        last = i == n - 1
        suffix = ".asc.gz" if i == 3 else (".asc" if i % 4 == 1 and not last else ".blf")
        name = f"loader-{u + 1:02d}/push_{i + 1:03d}{suffix}"
        target = root / name
        if suffix == ".asc.gz" or last:  # written to a scratch file, read back, then staged like the others
            scratch = target.with_name(f".scratch-{target.name.removesuffix('.gz')}")
            try:
                with immediate_writes():
                    res = synth_log(run, scratch, seed=seed * 1000 + i, duration=dur, machine=units[u])
                data = scratch.read_bytes()
            finally:
                scratch.unlink(missing_ok=True)
            if suffix == ".asc.gz":  # mtime 0 and the target's name in the header: reproducible bytes
                buf = io.BytesIO()
                with gzip.GzipFile(filename=target.name, fileobj=buf, mode="wb", mtime=0) as dst:
                    dst.write(data)
                data = buf.getvalue()
            with atomic_path(target) as tmp:
                tmp.write_bytes(data[: len(data) // 2] if last else data)  # the last, corrupt one: cut in half
        else:
            res = synth_log(run, target, seed=seed * 1000 + i, duration=dur, machine=units[u])
        logs.append(name)
        truth[name] = {"run": run, "duration_s": dur, "machine_mass_kg": units[u].chassis.mass,
                       "corrupt": last, **{k: v for k, v in res.truth.items() if isinstance(v, float)}}
    doc: dict[str, object] = {"seed": seed, "logs": truth}
    if calibrations:
        doc["calibrations"] = calibrations
    write_text_atomic(root / "fleet.json", json.dumps(doc, indent=2) + "\n")
    return FleetResult(folder=str(root), logs=logs, corrupt=logs[-1], truth=truth, calibrations=calibrations)


def _unit_calibration(unit: Path, machine: MachineParams, calibrate: Calibrate, *, seed: int) -> dict[str, object]:
    """A unit's own machine file, force calibration (fitted on a scratch load-cell run) and tcal.toml naming
    both; returns what fleet.json records of it."""
    from ..atomic import write_text_atomic
    from ..outputs import immediate_writes
    from ..params import machine_to_toml
    from .runs import synth_log

    write_text_atomic(unit / UNIT_MACHINE, machine_to_toml(machine))
    scratch = unit / ".scratch-force_calibration.blf"
    source = (f"tcal synth force-calibration --machine {unit.name}/{UNIT_MACHINE} --seed {seed} "
              "(the fleet's load-cell run, not kept)")
    try:
        with immediate_writes():
            synth_log("force-calibration", scratch, seed=seed, machine=machine)
        summary = calibrate(scratch, machine, unit / UNIT_CAL, source)
    finally:
        scratch.unlink(missing_ok=True)
    write_text_atomic(unit / UNIT_CONFIG, "# written by tcal synth --fleet: this unit's machine and force calibration\n"
                      f'[defaults]\nmachine = "{UNIT_MACHINE}"\ncal = "{UNIT_CAL}"\n')
    return {"cal": f"{unit.name}/{UNIT_CAL}", "machine": f"{unit.name}/{UNIT_MACHINE}",
            "calibration_seed": seed, **summary}
