"""`nop.Config`: the parameters of a closed-loop experiment.

The defaults are the paper's xArm6 experiment. The Rust core validates every
field (`Config.validate`) and the same values travel, as JSON, into every
result and artefact. Load and save as TOML (or YAML when PyYAML is installed).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nop import _core
from nop.errors import ConfigError, NopIOError


def _doc(unit: str, text: str) -> dict[str, str]:
    return {"unit": unit, "doc": text}


@dataclass
class Config:
    """Closed-loop parameters; each field lists its unit and default."""

    dt: float = field(default=0.001, metadata=_doc("s", "integration and control step"))
    delay: float = field(default=0.2, metadata=_doc("s", "input delay D, a whole multiple of dt"))
    duration: float = field(default=20.0, metadata=_doc("s", "simulated time, a whole multiple of dt"))
    kp: float = field(default=40.0, metadata=_doc("1/s²", "proportional gain K_p of the computed-torque law"))
    kd: float = field(default=14.0, metadata=_doc("1/s", "derivative gain K_d"))
    torque_limit: float = field(default=60.0, metadata=_doc("N·m", "torque clip ±τ_max on every joint"))
    use_urdf_effort_limits: bool = field(default=False, metadata=_doc("-", "clip at the URDF effort limits instead"))
    reference_amplitude: float = field(default=0.2, metadata=_doc("rad", "A in q_d = q_0 + A sin(ω t + φ_j)"))
    reference_frequency: float = field(default=0.6, metadata=_doc("rad/s", "ω"))
    reference_phases: list[float] = field(default_factory=list, metadata=_doc("rad", "φ_j per joint; empty: linspace(0, π/2, nv)"))
    reference_offset: list[float] = field(default_factory=list, metadata=_doc("rad", "q_0 per joint; empty: zeros"))
    initial_state_range: float = field(default=0.01, metadata=_doc("rad, rad/s", "initial q, q̇ uniform in ± this"))
    noise_std_q: float = field(default=0.005, metadata=_doc("rad", "measurement noise σ on q"))
    noise_std_v: float = field(default=0.005, metadata=_doc("rad/s", "measurement noise σ on q̇"))
    torque_noise_std: float = field(default=0.0, metadata=_doc("N·m", "disturbance noise σ added to the applied torque each step"))
    max_velocity: float = field(default=100.0, metadata=_doc("rad/s", "divergence bound on |q̇_j|"))
    predictor_step: float = field(default=0.0, metadata=_doc("s", "numerical/picard grid step, a whole multiple of dt; 0 = dt (exact)"))
    plant_substeps: int = field(default=1, metadata=_doc("-", "RK4 sub-steps of the plant per step (stiff joint friction needs several)"))
    picard_substeps: int = field(default=1, metadata=_doc("-", "Picard predictor: trapezoid sub-steps per predictor step"))
    picard_tolerance: float = field(default=1e-6, metadata=_doc("-", "Picard predictor: stopping tolerance"))
    picard_max_iterations: int = field(default=200, metadata=_doc("-", "Picard predictor: iteration cap"))

    # --- conversion -------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        values = self.to_dict()
        # JSON has no NaN or infinity: name the field here rather than fail to parse in Rust.
        for key, value in values.items():
            items = value if isinstance(value, list) else [value]
            if any(isinstance(v, float) and not math.isfinite(v) for v in items):
                raise _config_error(key, value, "a finite number")
        return json.dumps(values)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "Config":
        names = {f.name: f for f in dataclasses.fields(cls)}
        for key in values:
            if key not in names:
                raise _config_error(key, values[key], f"a known field ({', '.join(names)})")
        out = {}
        for key, value in values.items():
            default = names[key].default
            if isinstance(default, bool):
                if not isinstance(value, bool):
                    raise _config_error(key, value, "true or false")
            elif isinstance(default, int):
                if isinstance(value, bool) or not isinstance(value, int):
                    raise _config_error(key, value, "an integer")
            elif isinstance(default, float):
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise _config_error(key, value, "a number")
                value = float(value)
            else:  # lists
                if not isinstance(value, (list, tuple)) or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
                ):
                    raise _config_error(key, value, "a list of numbers")
                value = [float(v) for v in value]
            out[key] = value
        return cls(**out)

    def replace(self, **changes: Any) -> "Config":
        """A copy with some fields changed (checked like `from_dict`)."""
        return Config.from_dict({**self.to_dict(), **changes})

    def override(self, noise_std: "float | tuple[float, float] | None" = None, **fields: Any) -> "Config":
        """`replace` for keyword arguments of the high-level API: fields given as None are
        left alone; `noise_std` is σ for q and q̇ alike, or a pair (σ_q, σ_q̇)."""
        changes = {k: v for k, v in fields.items() if v is not None}
        if noise_std is not None:
            sq, sv = (noise_std, noise_std) if not isinstance(noise_std, (tuple, list)) else tuple(noise_std)
            changes.update(noise_std_q=float(sq), noise_std_v=float(sv))
        return self.replace(**changes) if changes else self

    def validate(self, robot: "_core.Robot | None" = None) -> "Config":
        """Check every field in the Rust core; raises `ConfigError` naming the field."""
        robot = robot or _core.Robot.xarm6()
        self.from_dict(self.to_dict())
        _core.validate_config(robot, self.to_json())
        return self

    # --- files ------------------------------------------------------------
    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "Config":
        """Read a TOML (or YAML) file; unknown keys raise `ConfigError`."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as e:
            raise ConfigError(f"{path}: not a text file (TOML or YAML): {e}") from e
        except OSError as e:
            raise NopIOError(f"cannot read {path}: {e}") from e
        if path.suffix in (".yaml", ".yml"):
            yaml = _yaml()
            try:
                values = yaml.safe_load(text) or {}
            except yaml.YAMLError as e:
                raise ConfigError(f"{path}: not valid YAML: {e}") from e
        else:
            import tomllib

            try:
                values = tomllib.loads(text)
            except tomllib.TOMLDecodeError as e:
                raise ConfigError(f"{path}: not valid TOML: {e}") from e
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: expected a table of fields")
        return cls.from_dict(values)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write TOML (or YAML for .yaml/.yml) atomically."""
        path = Path(path)
        if path.suffix in (".yaml", ".yml"):
            text = _yaml().safe_dump(self.to_dict(), sort_keys=False)
        else:
            text = self.to_toml()
        atomic_write_text(path, text)
        return path

    def to_toml(self) -> str:
        lines = ["# nop closed-loop configuration (units: see nop.Config)"]
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            lines.append(f"{f.name} = {_toml_value(value)}  # {f.metadata['unit']}: {f.metadata['doc']}")
        return "\n".join(lines) + "\n"

    @classmethod
    def describe(cls) -> str:
        """A table of every field with its unit, default and meaning."""
        rows = [f"{f.name:24s} {str(f.default if f.default is not dataclasses.MISSING else []):>8s}  [{f.metadata['unit']}]  {f.metadata['doc']}" for f in dataclasses.fields(cls)]
        return "\n".join(rows)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if not math.isfinite(value):
            return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def _yaml():
    try:
        import yaml  # type: ignore[import-untyped]
    except ImportError as e:
        raise ConfigError("YAML needs PyYAML: pip install pyyaml (or use a .toml file)") from e
    return yaml


def check_seed(seed: Any) -> int:
    """A seed is an integer in [0, 2⁶⁴) (the core's u64): else `ConfigError`."""
    import numbers

    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or not 0 <= int(seed) < 2**64:
        raise _config_error("seed", seed, "an integer in [0, 2**64)")
    return int(seed)


def _config_error(field_name: str, value: Any, expected: str) -> ConfigError:
    err = ConfigError(f"config error: {field_name} = {value!r}: expected {expected}")
    err.field, err.value, err.expected = field_name, repr(value), expected
    return err


def atomic_write_text(path: Path, text: str) -> None:
    """Write through a temporary file in the same folder, then rename."""
    atomic_write_bytes(path, text.encode())


class _Terminated(BaseException):
    """SIGTERM arrived during an atomic write: clean up, then terminate as asked."""


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write through a temporary file in the same folder, then rename. The
    temporary file is removed on any exit path, SIGTERM included; a folder that
    cannot be written is a `NopIOError` naming it."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise NopIOError(f"cannot write {path}: {e.strerror or e}") from e
    previous = _catch_sigterm()
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # mkstemp's 0600 is for the temporary file only
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(e, _Terminated):
            _restore_sigterm(previous)
            previous = None
            os.kill(os.getpid(), signal.SIGTERM)  # the default action, now that nothing is left behind
        if isinstance(e, OSError):
            raise NopIOError(f"cannot write {path}: {e.strerror or e}") from e
        raise
    finally:
        _restore_sigterm(previous)


def _catch_sigterm():
    """Route SIGTERM to an exception for the duration of a write (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise _Terminated()

    try:
        return (signal.signal(signal.SIGTERM, handler),)
    except (ValueError, OSError):
        return None


def _restore_sigterm(previous) -> None:
    if previous is not None:
        signal.signal(signal.SIGTERM, previous[0])
