"""The controller file: PID gains, extremum-seeking parameters and the ES's feedback model as TOML.

`tcal tune-es` writes it; `simulate`, `replay` and `validate` read it with `--controller FILE`. Every key is
optional (the built-in defaults of `PIDParams`, `ESParams`, `FeedbackParams` fill the rest); units are SI
(Pa, s, rad/s, Hz); slips and the feedback's noise/bias are dimensionless. Format:

```toml
[controller]
setpoint0 = 0.4            # optional: the ES start κ0 (a command's --setpoint/--setpoint0 overrides it)
[controller.pid]           # PIDParams: kp (Pa), ki (Pa/s), kd (Pa·s), d_filter_tau, tracking_tau, dt (s), …
kp = 6.0e7
[controller.es]            # ESParams: mode, demodulation, relative_amplitude, frequency (Hz), hpf (rad/s), …
step_gain = 1.0
[controller.feedback]      # FeedbackParams: source ("ideal"/"estimated"/"pressure"/"torque"), noise, … (README)
source = "estimated"
```

Unknown tables or keys, wrong types and out-of-range values (a negative gain…) are TcalErrors naming the file
and the key.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from .atomic import atomic_path
from .control import WHEEL_FREQ_FACTORS, ESParams, FeedbackParams, PIDParams
from .errors import TcalError

FORMAT = "tcal.controller/1"
SECTIONS: dict[str, type] = {"pid": PIDParams, "es": ESParams, "feedback": FeedbackParams}


@dataclass(frozen=True)
class ControllerConfig:
    """PID + ES + feedback model, and optionally the ES start setpoint κ0 (None: the command's default)."""

    pid: PIDParams = field(default_factory=PIDParams)
    es: ESParams = field(default_factory=ESParams)
    feedback: FeedbackParams = field(default_factory=FeedbackParams)
    setpoint0: float | None = None

    def __post_init__(self) -> None:
        """The cross-section checks: a dither the controller's sample rate can represent, a PID that can brake."""
        es, pid = self.es, self.pid
        if es.mode != "off":
            top = es.frequency * (float(WHEEL_FREQ_FACTORS.max()) if es.per_wheel else 1.0)
            nyquist = 0.5 / pid.dt
            if top >= nyquist:
                raise TcalError(f"[controller.es] frequency = {es.frequency:g} Hz"
                                f"{' (× 1.41 for the fastest wheel)' if es.per_wheel else ''} is at or above the "
                                f"controller's Nyquist frequency 1/(2 dt) = {nyquist:g} Hz ([controller.pid] dt = "
                                f"{pid.dt:g} s): the sampled dither would alias")
        if pid.kp == 0 and pid.ki == 0 and pid.kd == 0:
            raise TcalError("[controller.pid] kp, ki and kd are all 0: the PID would never brake (the no-TC run "
                            "of simulate and replay already shows the machine without traction control)")

    def with_feedback(self, source: str | None) -> ControllerConfig:
        """Copy with the feedback source replaced (None keeps it)."""
        return self if source is None else replace(self, feedback=replace(self.feedback, source=source))


def _typed(where: str, default: Any, value: Any) -> Any:
    """Check `value` against the type of the field's default; numbers must be finite."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise TcalError(f"{where} must be true or false, got {value!r}")
        return value
    if default == "auto":  # a key that is "auto" or a number (FeedbackParams.held_weight)
        if value == "auto":
            return value
        if isinstance(value, str):
            raise TcalError(f'{where} must be "auto" or a number, got {value!r}')
        return _typed(where, 0.0, value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise TcalError(f"{where} must be a string, got {type(value).__name__} {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise TcalError(f"{where} must be an integer, got {type(value).__name__} {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TcalError(f"{where} must be a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(float(value)):
        raise TcalError(f"{where} must be finite, got {value}")
    return float(value)


def controller_from_dict(data: dict[str, Any], *, source: str = "<controller>") -> ControllerConfig:
    """Build a ControllerConfig from parsed TOML (the top-level table must be [controller])."""
    unknown = [k for k in data if k != "controller"]
    if unknown:
        raise TcalError(f"unknown top-level key {unknown[0]!r} (a controller file has one [controller] table)",
                        path=source)
    body = data.get("controller", {})
    if not isinstance(body, dict):
        raise TcalError("[controller] must be a table", path=source)
    kwargs: dict[str, Any] = {}
    setpoint0 = None
    for key, value in body.items():
        if key == "format":
            if value != FORMAT:
                raise TcalError(f"[controller] format must be {FORMAT!r}, got {value!r}", path=source)
            continue
        if key == "setpoint0":
            setpoint0 = _typed("[controller] setpoint0", 0.0, value)
            if not 0.0 < setpoint0 < 1.5:
                raise TcalError(f"[controller] setpoint0 must be in (0, 1.5), got {setpoint0}", path=source)
            continue
        if key not in SECTIONS:
            known = ", ".join(["format", "setpoint0"] + [f"[controller.{s}]" for s in SECTIONS])
            raise TcalError(f"unknown key [controller] {key} (known: {known})", path=source)
        if not isinstance(value, dict):
            raise TcalError(f"[controller.{key}] must be a table", path=source)
        cls = SECTIONS[key]
        defaults = {f.name: getattr(cls(), f.name) for f in fields(cls)}
        vals = {}
        for name, v in value.items():
            if name not in defaults:
                raise TcalError(f"unknown key [controller.{key}] {name} (known: {', '.join(defaults)})",
                                path=source)
            try:
                vals[name] = _typed(f"[controller.{key}] {name}", defaults[name], v)
            except TcalError as exc:
                raise TcalError(str(exc), path=source) from None
        try:
            kwargs[key] = cls(**vals)
        except TcalError as exc:
            raise TcalError(f"[controller.{key}]: {exc}", path=source) from None
    try:
        return ControllerConfig(**kwargs, setpoint0=setpoint0)
    except TcalError as exc:
        raise TcalError(str(exc), path=source) from None


def load_controller(path: str | os.PathLike[str] | None) -> ControllerConfig:
    """Load a controller TOML file; None gives the built-in defaults."""
    if path is None:
        return ControllerConfig()
    p = Path(path)
    if not p.is_file():
        raise TcalError("controller file not found", path=p)
    from .errors import read_toml

    return controller_from_dict(read_toml(p), source=str(p))


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


def controller_to_toml(cfg: ControllerConfig, header: str = "") -> str:
    """Serialise every key (round-trips through `controller_from_dict`)."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines += ["[controller]", f'format = "{FORMAT}"']
    if cfg.setpoint0 is not None:
        lines.append(f"setpoint0 = {float(cfg.setpoint0)!r}")
    for name in SECTIONS:
        sec = getattr(cfg, name)
        lines += ["", f"[controller.{name}]"]
        lines += [f"{f.name} = {_toml_value(getattr(sec, f.name))}" for f in fields(sec)]
    return "\n".join(lines) + "\n"


def write_controller(cfg: ControllerConfig, path: str | os.PathLike[str], header: str = "") -> None:
    """Write the controller file atomically (temp + rename)."""
    with atomic_path(path, suffix=".toml") as tmp:
        Path(tmp).write_text(controller_to_toml(cfg, header), encoding="utf-8")
