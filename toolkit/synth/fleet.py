"""A fleet sample for `tcal batch` (`tcal synth --fleet N DIR`): N varied push logs from several machines of the
reference model (or of the model a machine file gives), with their truth and one corrupt file. Deterministic for a
given N, seed, duration and machine."""

from __future__ import annotations

import os
import shutil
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
    warnings: list[str] = field(default_factory=list)  # per log, "loader-NN/push_…: …" (drive-limited pushes)

    def to_dict(self) -> dict[str, object]:
        d: dict[str, object] = {"folder": self.folder, "n_logs": len(self.logs), "logs": self.logs,
                                "corrupt": self.corrupt}
        if self.calibrations:
            d["calibrations"] = self.calibrations
        return d


def synth_fleet(n: int, folder: str | os.PathLike[str], *, seed: int = 0, duration: float | None = None,
                machine: MachineParams | None = None, calibrate: Calibrate | None = None,
                machine_file: str | os.PathLike[str] | None = None) -> FleetResult:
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

    `folder` must be new or empty (TcalError otherwise: an earlier fleet's logs would stay and mix in). A unit's
    mass draw is clamped into `params.PHYSICAL_RANGES` (a machine file at the range's edge stays a valid
    fleet for every seed); any other unit the variation makes invalid is refused before `folder` is created,
    naming `machine_file` (the --machine file), the unit and its variation.
    """
    from ..scenarios import check_duration

    if n < 2:
        raise TcalError(f"--fleet needs at least 2 logs (one is corrupt), got {n}")
    if seed < 0:
        raise TcalError(f"--seed must be >= 0, got {seed}")
    if duration is not None:  # before the folder exists: a bad --duration leaves nothing behind
        check_duration(duration, 1.5, " (pile contact is near t = 1 s)")
    base = machine or MachineParams()
    root = Path(folder)
    if root.is_dir() and any(root.iterdir()):  # old logs left in DIR would be batch-replayed with the new fleet's
        raise TcalError("the fleet folder exists and is not empty (an earlier fleet's logs would stay and be "
                        "batch-replayed with this one's): give a new or empty folder", path=root)
    # every unit's machine and every push's length, drawn (in the order they always were) before DIR exists:
    # a unit the machine file's ±15 % cannot make leaves nothing behind
    rng = np.random.default_rng(seed)
    units: dict[int, MachineParams] = {}
    durations: list[float] = []
    for i in range(n):
        u = i // FLEET_LOGS_PER_MACHINE
        if u not in units:
            units[u] = _unit_machine(base, u, float(rng.uniform(0.85, 1.15)), float(rng.uniform(0.015, 0.03)),
                                     machine_file)
        durations.append(float(duration) if duration is not None else float(np.round(rng.uniform(7.0, 12.0), 1)))
    created = not root.exists()
    root.mkdir(parents=True, exist_ok=True)
    try:
        return _write_fleet(root, n, seed, units, durations, calibrate)
    except TcalError as e:  # a refusal part-way (a unit's calibration, a push's check) leaves nothing behind either
        if created:
            shutil.rmtree(root, ignore_errors=True)
        else:  # it was empty
            for p in root.iterdir():
                shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        unit = getattr(e, "fleet_unit", None)
        if unit is None:
            raise
        src = f"--machine {os.fspath(machine_file)}" if machine_file is not None else "the fleet's machine"
        m = units[unit]
        raise TcalError(f"{src}: fleet unit loader-{unit + 1:02d} (mass {m.chassis.mass:g} kg = "
                        f"{m.chassis.mass / base.chassis.mass:.3f} × the file's, ±15 %): {e}") from None


def _write_fleet(root: Path, n: int, seed: int, units: dict[int, MachineParams], durations: list[float],
                 calibrate: Calibrate | None) -> FleetResult:
    """`synth_fleet`'s writing part, into the (new or empty) folder `root`."""
    import json

    from ..atomic import write_text_atomic

    logs: list[str] = []
    truth: dict[str, dict[str, object]] = {}
    calibrations: dict[str, dict[str, object]] = {}
    warnings: list[str] = []
    for i in range(n):
        u = i // FLEET_LOGS_PER_MACHINE
        try:
            _write_fleet_log(root, i, u, n, seed, units, durations, calibrate, logs, truth, calibrations, warnings)
        except TcalError as e:
            e.fleet_unit = u  # type: ignore[attr-defined]  # synth_fleet names the unit and the machine file
            raise
    doc: dict[str, object] = {"seed": seed, "logs": truth}
    if calibrations:
        doc["calibrations"] = calibrations
    write_text_atomic(root / "fleet.json", json.dumps(doc, indent=2) + "\n")
    return FleetResult(folder=str(root), logs=logs, corrupt=logs[-1], truth=truth, calibrations=calibrations,
                       warnings=warnings)


def _write_fleet_log(root: Path, i: int, u: int, n: int, seed: int, units: dict[int, MachineParams],
                     durations: list[float], calibrate: Calibrate | None, logs: list[str],
                     truth: dict[str, dict[str, object]], calibrations: dict[str, dict[str, object]],
                     warnings: list[str]) -> None:
    """Log `i` of the fleet (unit `u`'s folder and files first if they are not there yet), appended to the lists."""
    import gzip
    import io

    from ..atomic import atomic_path, write_text_atomic
    from ..outputs import immediate_writes
    from ..params import machine_to_toml

    unit = root / f"loader-{u + 1:02d}"
    if not unit.exists():
        unit.mkdir()
        m = units[u]
        if calibrate is None:
            write_text_atomic(unit / "reference_machine.toml", machine_to_toml(m))
        else:
            calibrations[unit.name] = _unit_calibration(unit, m, calibrate, seed=seed * 1000 + 900 + u)
    run = "push-high-mu" if i % 2 == 0 else "push-low-mu"
    dur = durations[i]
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
    if res.warnings:  # e.g. a drive-limited push: its truth is what TC holding κ* reaches under the drive
        truth[name]["warnings"] = res.warnings
        warnings += [f"{name}: {w}" for w in res.warnings]


def _unit_machine(base: MachineParams, u: int, mass_factor: float, rolling: float,
                  machine_file: str | os.PathLike[str] | None) -> MachineParams:
    """Unit `u`'s machine: `base` with its mass × `mass_factor` (clamped into PHYSICAL_RANGES: a unit heavier
    than 1e6 kg or lighter than 100 kg is no machine, and the fleet must not fail for one --seed and pass for
    another) and rolling resistance `rolling`; a TcalError naming the file and the unit if it is still invalid."""
    from ..params import PHYSICAL_RANGES

    lo, hi, _ = PHYSICAL_RANGES[("chassis", "mass")]
    mass = min(max(base.chassis.mass * mass_factor, lo), hi)
    try:
        return base.with_values({"chassis.mass": mass, "chassis.rolling_resistance": rolling})
    except TcalError as e:
        src = f"--machine {os.fspath(machine_file)}" if machine_file is not None else "the fleet's machine"
        raise TcalError(f"{src}: fleet unit loader-{u + 1:02d} (the file's mass {base.chassis.mass:g} kg × "
                        f"{mass_factor:.3f} = {mass:g} kg, rolling resistance {rolling:.4f}; a fleet varies its "
                        f"units' mass ±15 %) is not a valid machine: {e}") from None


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
