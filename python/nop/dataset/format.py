"""The dataset file format and `nop.Dataset`: training pairs for the neural predictors.

File format (`Dataset.save`): a NumPy ``.npz`` archive (uncompressed, no
pickles) holding the arrays below plus ``__nop_format__`` (the string
``"nop-dataset/1"``) and ``__nop_metadata__`` (JSON: configuration, options,
seed, robot, nop version and commit, wall time, threads).

=================  ==================  =============================================
array              shape               meaning
=================  ==================  =============================================
measurement        (n, 2nv)            noisy measured state X(T_i) = [q, q̇]
input_history      (n, N, nv)          delay line at T_i, oldest first (N = D/dt)
prediction         (n, 2nv)            Case 2 label P_i(0) ≈ X(T_i + D)
horizon            (n, H+1, 2nv)       Case 1 label Z over [T_i, T_i + h] (H = h/dt)
reference          (n, H+1, 3nv)       [q_d, q̇_d, q̈_d] at T_i + D + s·dt, s = 0..H
time               (n,)                T_i within its rollout, s
rollout            (n,)                rollout index (seeded from (seed, rollout))
delay              (n,)                only under a time-varying delay (below): the
                                       pair's prediction horizon L·dt, s
=================  ==================  =============================================

A time-varying delay (``Config(delay_variation=...)``, see nop-core's
``sim::delay``): the delay line at T_i holds the L = σ_i − i inputs the plant
receives before the newest command arrives, a number that varies. The pair
then stores ``input_history`` with N_max = ``config.max_delay_steps`` rows:
the L real inputs oldest first, then the newest of them repeated up to N_max
rows (zeros when L = 0); ``delay`` = L·dt; the label ``prediction`` is
P_i(0) ≈ X(T_i + L·dt), the exact predictor over the L real inputs; the
``reference`` rows start at T_i + L·dt (what the loop's controller tracks).
The Case 1 ``horizon`` is then the flow one step per row, not the loop's
trajectory: only Case 2 trains on such data. The metadata's ``delay_input``
records N_max and the variation. A constant delay's files are unchanged (no
``delay`` array; N_max = N).
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from nop import _core
from nop.config import Config, atomic_write_bytes
from nop.errors import NopIOError, config_error, io_error

if TYPE_CHECKING:
    from nop.dataset.shards import ShardedDataset


RolloutOptions = _core.RolloutOptions


FORMAT = "nop-dataset/1"


ARRAYS = ("measurement", "input_history", "prediction", "horizon", "reference", "time", "rollout")


# Arrays only some datasets hold (a varying delay's `delay`); None when absent.
OPTIONAL_ARRAYS = ("delay",)


@dataclass
class Dataset:
    """Training pairs; see the module docstring for the arrays."""

    measurement: np.ndarray
    input_history: np.ndarray
    prediction: np.ndarray
    horizon: np.ndarray
    reference: np.ndarray
    time: np.ndarray
    rollout: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)
    delay: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.measurement.shape[0])

    def __repr__(self) -> str:
        return (
            f"Dataset(n={len(self)}, nv={self.nv}, N={self.input_history.shape[1]}, H+1={self.horizon.shape[1]}, "
            f"dtype={self.measurement.dtype}, rollouts={int(self.rollout.max()) + 1 if len(self) else 0})"
        )

    @property
    def nv(self) -> int:
        return int(self.input_history.shape[2])

    @property
    def config(self) -> Config:
        return Config.from_dict(self.metadata["config"])

    @property
    def joint_names(self) -> list[str]:
        """Joints in coordinate order: column j of q, q̇ and the inputs (Pinocchio's order)."""
        return list(self.metadata["robot"].get("joint_names", []))

    def robot(self) -> _core.Robot:
        """The robot whose model made the labels: the bundled xArm6, or the URDF recorded in the
        metadata, checked against the recorded hash of its dynamics parameters (`ConfigError` when
        the file is gone or changed)."""
        return robot_for(self.metadata)

    # --- storage ----------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the documented ``.npz`` format atomically (temporary file, then rename)."""
        path = Path(path)
        atomic_write_bytes(path, npz_bytes(self))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Dataset:
        """Read a file written by `save`; a truncated or foreign file raises `NopIOError`."""
        if not isinstance(path, (str, os.PathLike)):
            raise config_error("path", repr(path), "a file path (a str or an os.PathLike)")
        return cls._read(Path(path), Path(path))

    @classmethod
    def from_npz_bytes(cls, data: bytes, path: str | os.PathLike[str]) -> Dataset:
        """Read the bytes of a file written by `save` (`path` names it in errors)."""
        return cls._read(io.BytesIO(data), Path(path))

    @staticmethod
    def open(folder: str | os.PathLike[str]) -> ShardedDataset:
        """A sharded dataset (`nop.dataset.shards`: shards plus a manifest), read lazily."""
        from nop.dataset.shards import ShardedDataset

        return ShardedDataset(folder)

    def slice(self, start: int, stop: int) -> Dataset:
        """Pairs [start, stop) as a Dataset (views of the arrays, the same metadata)."""
        delay = None if self.delay is None else self.delay[start:stop]
        return Dataset(**{a: getattr(self, a)[start:stop] for a in ARRAYS}, metadata=self.metadata, delay=delay)

    @classmethod
    def _read(cls, source: Path | io.BytesIO, path: Path) -> Dataset:
        try:
            loaded = np.load(source, allow_pickle=False)
            if not hasattr(loaded, "files"):
                raise io_error(path, "a single array (.npy), not a nop dataset (.npz written by Dataset.save)")
            with loaded as f:
                keys = set(f.files)
                if "__nop_format__" not in keys:
                    raise io_error(path, "not a nop dataset (no __nop_format__ entry)")
                fmt = str(f["__nop_format__"])
                if fmt != FORMAT:
                    raise io_error(path, f"format {fmt!r}; this nop reads {FORMAT!r}")
                missing = [a for a in ARRAYS if a not in keys]
                if missing:
                    raise io_error(path, f"lacks arrays {missing}")
                if "__nop_metadata__" not in keys:
                    raise io_error(path, "no __nop_metadata__ entry (the configuration that made it)")
                arrays = {}
                for a in ARRAYS + tuple(o for o in OPTIONAL_ARRAYS if o in keys):
                    try:
                        arrays[a] = f[a]
                    except ValueError as e:  # object (pickled) arrays among them
                        raise io_error(path, f"array {a} cannot be read ({e}); expected float32 or float64") from e
                metadata = json.loads(str(f["__nop_metadata__"]))
        except NopIOError:
            raise
        except FileNotFoundError as e:
            raise io_error(path, "no such file") from e
        except (zipfile.BadZipFile, EOFError, ValueError, OSError) as e:
            raise io_error(path, f"truncated or not a nop dataset: {e}") from e
        if not isinstance(metadata, dict) or "config" not in metadata or not ("robot" in metadata or "system" in metadata):
            raise io_error(path, "its metadata lacks the configuration or the robot (or system)")
        ds = cls(**arrays, metadata=metadata)
        ds._check_shapes(str(path))
        return ds

    def _check_shapes(self, where: str) -> None:
        """Every array's dtype and shape against the others and the metadata."""
        n = len(self)
        try:
            if "system" in self.metadata:
                # A system's pairs: states of state_dim, inputs of input_dim, the reference in state coordinates.
                width, nv = int(self.metadata["system"]["state_dim"]), int(self.metadata["system"]["input_dim"])
                ref_width = width
            else:
                nv = int(self.metadata["robot"]["nv"])
                width, ref_width = 2 * nv, 3 * nv
            big_n = int(round(float(self.metadata["config"]["delay"]) / float(self.metadata["config"]["dt"])))
            variation = self.metadata["config"].get("delay_variation") or {"kind": "constant"}
            if variation.get("kind", "constant") != "constant":
                # A varying delay's padded history: N_max rows, as the core counts them.
                big_n = Config.from_dict(self.metadata["config"]).max_delay_steps
        except (KeyError, TypeError, ValueError) as e:
            raise io_error(where, f"metadata without robot nv (or system sizes), dt or delay ({e})") from e
        varying = variation.get("kind", "constant") != "constant"
        if varying != (self.delay is not None):
            raise io_error(
                where,
                f"delay_variation '{variation.get('kind')}' with {'no' if self.delay is None else 'a'} delay array "
                "(a varying delay's pairs carry their horizon in delay (n,), a constant delay's none)",
            )
        if self.delay is not None and (self.delay.shape != (n,) or self.delay.dtype.kind != "f"):
            raise io_error(where, f"delay has shape {self.delay.shape} and dtype {self.delay.dtype}, expected ({n},) float")
        points = self.horizon.shape[1] if self.horizon.ndim == 3 else -1
        expected = {
            "measurement": (n, width),
            "input_history": (n, big_n, nv),
            "prediction": (n, width),
            "horizon": (n, points, width),
            "reference": (n, points, ref_width),
            "time": (n,),
            "rollout": (n,),
        }
        for a, shape in expected.items():
            arr = getattr(self, a)
            if arr.dtype.kind not in ("f", "i", "u") or (a != "rollout" and arr.dtype.kind != "f"):
                raise io_error(where, f"{a} has dtype {arr.dtype}, expected float32 or float64")
            if arr.shape != shape:
                raise io_error(where, f"{a} has shape {arr.shape}, expected {shape} (nv = {nv}, N = {big_n})")

    # --- checks -----------------------------------------------------------
    def validate(self, k: int = 20, seed: int = 0, robot: _core.Robot | None = None) -> dict[str, float]:
        """Recompute the labels of `k` random pairs; report the largest differences."""
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise config_error("k", k, "a positive number of pairs")
        if "system" in self.metadata:
            name = self.metadata["system"].get("name")
            raise config_error(
                "system", name, "a robot's dataset: validate recomputes robot labels (a system's are checked in tests/system.rs)"
            )
        if self.metadata.get("labels", "").startswith("the plant"):
            raise config_error("labels", self.metadata["labels"], "labels of the exact predictor: validate recomputes those only")
        robot = robot or robot_for(self.metadata)
        config = self.config
        picks = np.random.default_rng(seed).choice(len(self), size=min(k, len(self)), replace=False)
        worst_p = worst_h = 0.0
        for j in picks:
            # A varying delay's pair: its L real rows, without the padding.
            rows = len(self.input_history[j]) if self.delay is None else int(round(float(self.delay[j]) / config.dt))
            p0, hor = _core.label_pair(
                robot,
                config,
                self.measurement[j].astype(np.float64),
                self.input_history[j][:rows].astype(np.float64),
                self.reference[j].astype(np.float64),
            )
            worst_p = max(worst_p, float(np.abs(p0 - self.prediction[j]).max()))
            worst_h = max(worst_h, float(np.abs(hor - self.horizon[j]).max()))
        return {"checked": int(picks.size), "max_prediction_diff": worst_p, "max_horizon_diff": worst_h}

    def to_torch(self, case: int, dtype: Any = None):
        """A `torch.utils.data.TensorDataset`: case 2 → (measurement, input_history) → prediction;
        case 1 → (measurement, input_history, reference) → horizon; a varying delay's case 2 →
        (measurement, input_history, delay (n, 1)) → prediction. Imports torch only here."""
        from nop.torch_data import to_tensor_dataset

        return to_tensor_dataset(self, case, dtype)


def npz_bytes(ds: Dataset) -> bytes:
    """The bytes of `ds` in the documented ``.npz`` format (what `Dataset.save` writes)."""
    buf = io.BytesIO()
    np.savez(
        buf,
        __nop_format__=np.array(FORMAT),
        __nop_metadata__=np.array(json.dumps(ds.metadata)),
        **{name: getattr(ds, name) for name in ARRAYS},
        **{name: getattr(ds, name) for name in OPTIONAL_ARRAYS if getattr(ds, name) is not None},
    )
    return buf.getvalue()


def concatenate(parts: list[Dataset], metadata: dict[str, Any]) -> Dataset:
    """Consecutive parts of one run as one Dataset with `metadata`."""
    delay = None if any(p.delay is None for p in parts) else np.concatenate([p.delay for p in parts])
    return Dataset(**{a: np.concatenate([getattr(p, a) for p in parts]) for a in ARRAYS}, metadata=metadata, delay=delay)


def robot_for(metadata: dict[str, Any]) -> _core.Robot:
    """The robot a dataset's or model card's metadata describes (`Dataset.robot`): its
    ``model_robot`` (the model the labels and the loop use) or else its ``robot`` record."""
    record = metadata.get("model_robot") or metadata.get("robot") or {}
    source, recorded = record.get("source"), record.get("dynamics_hash")
    if source in (None, "bundled:xarm6") and record.get("name") == "xarm6":
        robot = _core.Robot.xarm6()
    elif source and source not in ("<string>", "bundled:xarm6") and Path(source).is_file():
        robot = _core.Robot.from_urdf(source, locked_joints=record.get("locked_joints") or None)
    else:
        raise config_error(
            "robot", record.get("name"), f"the bundled xArm6 or a URDF file that exists (recorded source: {source!r}); pass robot="
        )
    if recorded and robot.dynamics_hash != recorded:
        raise config_error(
            "robot.dynamics_hash",
            recorded,
            f"{robot.dynamics_hash}, the dynamics of {source}: the description changed since the data were made",
        )
    if record.get("modifications"):
        raise config_error("robot", record.get("name"), "a robot without modifications (payloads, scaled inertias): pass robot=")
    return robot


def system_for(metadata: dict[str, Any]) -> _core.Unicycle:
    """The system a dataset's or model card's metadata records (`metadata["system"]`)."""
    record = metadata.get("system") or {}
    if record.get("kind") != "unicycle":
        raise config_error("system", record.get("name"), "a recorded unicycle (the one built-in system besides robots)")
    return _core.Unicycle.from_dict(record.get("params", {}))
