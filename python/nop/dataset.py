"""`nop.rollouts` and `nop.Dataset`: training pairs for the neural predictors.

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
import sys
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from nop import _core
from nop.config import Config, atomic_write_bytes, override
from nop.errors import NopIOError, config_error, io_error
from nop.machine import provenance
from nop.simulation import describe_robot

if TYPE_CHECKING:
    from nop.shards import ShardedDataset

RolloutOptions = _core.RolloutOptions

FORMAT = "nop-dataset/1"
ARRAYS = ("measurement", "input_history", "prediction", "horizon", "reference", "time", "rollout")
# Arrays only some datasets hold (a varying delay's `delay`); None when absent.
OPTIONAL_ARRAYS = ("delay",)


def default_data_config() -> Config:
    """The paper's data rollouts: its experiment with measurement noise σ = 0.01 (`Config.paper_data`)."""
    return Config.paper_data()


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
        return cls._read(Path(path), Path(path))

    @classmethod
    def from_npz_bytes(cls, data: bytes, path: str | os.PathLike[str]) -> Dataset:
        """Read the bytes of a file written by `save` (`path` names it in errors)."""
        return cls._read(io.BytesIO(data), Path(path))

    @staticmethod
    def open(folder: str | os.PathLike[str]) -> ShardedDataset:
        """A sharded dataset (`nop.shards`: shards plus a manifest), read lazily."""
        from nop.shards import ShardedDataset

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


class _Progress:
    """A one-line progress bar on stderr, shown for runs longer than a second."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label, self.enabled, self.start, self.shown = label, enabled, time.perf_counter(), False
        # Redraw a terminal 4 times a second; a log file every 5 s.
        self.every = 0.25 if sys.stderr.isatty() else 5.0
        self.last = 0.0

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        elapsed = now - self.start
        if not self.enabled or (elapsed < 1.0 and done < total) or (done == total and not self.shown):
            return
        if done < total and now - self.last < self.every:
            return
        self.last = now
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else float("inf")
        width = 30
        bar = "#" * int(width * done / max(total, 1))
        sys.stderr.write(f"\r{self.label} [{bar:<{width}}] {done}/{total} pairs, {rate:,.0f} pairs/s, ETA {eta:4.1f} s ")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()
        self.shown = True


def rollouts(
    n: int | None = None,
    seed: int = 0,
    config: Config | None = None,
    robot: _core.Robot | None = None,
    threads: int | None = None,
    progress: bool = True,
    *,
    model_robot: _core.Robot | None = None,
    stride: int | None = None,
    horizon: float | None = None,
    sampling: _core.Sampling | None = None,
    duration: float | None = None,
    noise_std: float | None = None,
    initial_state_range: float | None = None,
    amplitude_range: tuple[float, float] | None = None,
    frequency_range: tuple[float, float] | None = None,
    random_phases: bool = False,
    torque_noise_std: float | None = None,
    float32: bool = False,
    backend: str = "local",
    out: str | os.PathLike[str] | None = None,
    shard_rollouts: int | None = None,
    ray_address: str | None = None,
    system: _core.Unicycle | None = None,
    resume: bool = False,
) -> Any:
    """Build `n` training pairs from noisy closed-loop rollouts, in parallel in Rust.

    Defaults are the paper's, defined in the core (`Config.paper_data()` and
    `RolloutOptions()`): 20 000 pairs from 20 s rollouts with the numerical
    predictor, uniform sampling h = 0.05 s, measurement noise σ = 0.01, one pair
    every 20 steps (1000 pairs per rollout), Case 1 horizon h = 0.05 s (51 points).
    Options given as None take those defaults.

    Args:
        n: pairs wanted (rollouts = ⌈n / pairs per rollout⌉): `RolloutOptions.n_pairs`,
            the name its errors give.
        seed: rollout i draws from streams seeded by (seed, i): the result is
            identical for any `threads`.
        config: closed-loop parameters; default `default_data_config()`.
        robot: default the bundled xArm6.
        model_robot: the robot the controller believes in when the plant
            `robot` differs from it (`Robot.with_payload`, ...). The rollouts
            then run the nominal controller on the plant's physics, and the
            labels are the plant's true future states X(T_i + D) (and the
            plant's flow over the Case 1 horizon): what logs of the real robot
            give. Default: no mismatch, labels from the exact predictor.
        threads: worker threads (default: all cores).
        progress: show a progress bar (pairs, rate, ETA) on runs over 1 s.
        stride: steps between two pairs of a rollout.
        horizon: Case 1 horizon h, s.
        sampling: schedule of the rollouts' measurements (default uniform 0.05 s).
        duration, noise_std, initial_state_range, torque_noise_std: override the config.
        amplitude_range, frequency_range: draw each rollout's reference amplitude
            (rad) and frequency (rad/s) uniformly in these ranges.
        random_phases: draw each joint's reference phase in [0, 2π) per rollout.
        float32: store the arrays as float32 (half the memory).
        backend: ``"local"`` (this process, rayon threads) or ``"ray"`` (tasks of
            `shard_rollouts` rollouts on a Ray cluster, `nop.distributed`; needs
            ``nop[distributed]``). Both give the same arrays bit for bit.
        out: a folder: write a sharded dataset there (`nop.shards`: one ``.npz``
            per `shard_rollouts` rollouts, then the manifest) and return it as a
            lazy `ShardedDataset`; memory then holds a few shards, not the run.
            Default: return one in-memory `Dataset`.
        shard_rollouts: rollouts per shard / Ray task (default: about 2 000 pairs).
        resume: with `out`, finish the interrupted run in that folder: every shard
            whose size and sha256 equal the record written when it was completed is
            kept, the others are made again, then the manifest is written; the
            result is an uninterrupted run's, shard for shard (`nop.shards`). The
            run's seed, n, robot, config and options must be the recorded ones (a
            `ConfigError` names the first that differs). A folder with nothing in it
            starts a new run; a finished one is returned as it is when every shard
            verifies. Without `resume`, a folder holding an interrupted run is a
            `NopIOError` (never overwritten).
        ray_address: the cluster for ``ray.init(address=...)``; default a local one
            (or the one ``RAY_ADDRESS`` names).
        system: a system other than a robot (`nop.Unicycle(...)`): its pairs
            (measurement (n, 3), input_history (n, N, 2), prediction (n, 3),
            horizon (n, H+1, 3), reference (n, H+1, 3): the desired state at
            T_i + D + s·dt), local backend in memory only, without robot,
            model_robot or the robot's randomised reference. The rollouts
            differ by initial state (`initial_state_range`), schedule and noise.

    Ctrl-C stops the workers within a fraction of a second and raises
    `KeyboardInterrupt`; nothing partial is returned.
    """
    if not isinstance(resume, bool):
        raise config_error("resume", resume, "True or False")
    if resume and out is None:
        raise config_error("resume", resume, "False without out= (resume finishes a sharded run in a folder)")
    if system is not None:
        return _system_rollouts(system, n, seed, config, threads, progress, robot, model_robot, backend, out, float32, locals())
    robot = robot or _core.Robot.xarm6()
    config = override(
        config or default_data_config(),
        noise_std=noise_std,
        duration=duration,
        initial_state_range=initial_state_range,
        torque_noise_std=torque_noise_std,
    )
    # Options left as None take the core's defaults (RolloutOptions()).
    given = dict(
        n_pairs=n, stride=stride, horizon=horizon, sampling=sampling, amplitude_range=amplitude_range, frequency_range=frequency_range
    )
    options = RolloutOptions(random_phases=random_phases, **{k: v for k, v in given.items() if v is not None})
    nominal = model_robot if model_robot is not None else robot
    plant = robot if model_robot is not None else None
    if backend not in ("local", "ray"):
        raise config_error("backend", backend, "'local' or 'ray'")
    if backend == "local" and out is None:
        bar = _Progress("rollouts", progress)
        start = time.perf_counter()
        arrays = _core.rollouts(nominal, config, options, seed, threads, bool(float32), bar, plant=plant)
        wall = time.perf_counter() - start
        return Dataset(**arrays, metadata=_metadata(config, options, seed, robot, nominal, model_robot, wall, threads or os.cpu_count()))
    # Sharded: contiguous rollout ranges, each generated alone (bit-identical to the whole run).
    options.validate(config, nominal.nv)
    ranges = shard_ranges(options, config, shard_rollouts)
    if backend == "ray":
        from nop.distributed import ray_rollouts

        if model_robot is not None or not _is_bundled_xarm6(robot):
            raise config_error(
                "robot", robot.name, "the bundled xArm6 without model_robot with backend='ray' (robots are not picklable yet)"
            )
        return ray_rollouts(config, options, seed, ranges, bool(float32), threads, out, ray_address, progress, resume)
    return _local_shards(nominal, plant, config, options, seed, ranges, bool(float32), threads, out, progress, robot, model_robot, resume)


def fresh_pairs(
    config: Config,
    options: dict[str, Any],
    n: int,
    seed: int,
    robot: _core.Robot | None = None,
    min_references: int = 20,
    progress: bool = False,
    system: _core.Unicycle | None = None,
) -> Dataset:
    """`n` fresh pairs of a dataset's own distribution (its `config` and `options`, as a
    dataset's metadata or a model card's ``dataset`` records) from another `seed`, of
    `robot` (default the xArm6) or `system`: the test set of `train_fno.py` and of the
    shipped models' card checks.

    When the reference is drawn per rollout (a range of amplitudes or frequencies, or
    random phases), the stride is doubled until the `n` pairs come from at least
    `min_references` rollouts (or a rollout would hold no pair): a few long rollouts would
    test a handful of references only, and the figure would depend on which were drawn.
    Data of one reference (the paper's) keeps its stride, so its test pairs stay what they were.
    """
    opts = RolloutOptions.from_dict(options).replace(n_pairs=n)
    if opts.random_phases or any(lo != hi for lo, hi in (opts.amplitude_range, opts.frequency_range)):
        while opts.rollout_count(config) < min_references and opts.replace(stride=2 * opts.stride).pairs_per_rollout(config) >= 1:
            opts = opts.replace(stride=2 * opts.stride)
    return rollouts(
        n=n,
        seed=seed,
        config=config,
        robot=robot,
        progress=progress,
        system=system,
        stride=opts.stride,
        horizon=opts.horizon,
        sampling=opts.sampling,
        amplitude_range=opts.amplitude_range,
        frequency_range=opts.frequency_range,
        random_phases=opts.random_phases,
    )


def _system_rollouts(
    system: _core.Unicycle,
    n: int | None,
    seed: int,
    config: Config | None,
    threads: int | None,
    progress: bool,
    robot: Any,
    model_robot: Any,
    backend: str,
    out: Any,
    float32: bool,
    given: dict[str, Any],
) -> Dataset:
    """`rollouts(system=...)`: the generic core path (`nop_core::system::rollouts`)."""
    if not isinstance(system, _core.Unicycle):
        raise config_error("system", system, "a nop.Unicycle")
    for name, value in (("robot", robot), ("model_robot", model_robot), ("out", out)):
        if value is not None:
            raise config_error(name, value, f"None with system= (a {system.name} has no {name})")
    if backend != "local":
        raise config_error("backend", backend, "'local' with system=")
    config = override(
        config or default_data_config(),
        noise_std=given["noise_std"],
        duration=given["duration"],
        initial_state_range=given["initial_state_range"],
        torque_noise_std=given["torque_noise_std"],
    )
    fields = dict(
        n_pairs=n,
        stride=given["stride"],
        horizon=given["horizon"],
        sampling=given["sampling"],
        amplitude_range=given["amplitude_range"],
        frequency_range=given["frequency_range"],
    )
    options = RolloutOptions(random_phases=given["random_phases"], **{k: v for k, v in fields.items() if v is not None})
    bar = _Progress("rollouts", progress)
    start = time.perf_counter()
    arrays = _core.rollouts_system(system, config, options, seed, threads, bool(float32), bar)
    wall = time.perf_counter() - start
    record = arrays.pop("system")
    metadata = {
        "format": FORMAT,
        "config": config.to_dict(),
        "options": options.to_dict(),
        "seed": int(seed),
        "system": {**record, "state_dim": len(record["state_names"]), "input_dim": len(record["input_names"])},
        "labels": "the exact predictor on the system from the measurement",
        "dt": config.dt,
        "delay": config.delay,
        "wall_seconds": wall,
        "threads": threads or os.cpu_count(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        **provenance(),
    }
    return Dataset(**arrays, metadata=metadata)


def system_for(metadata: dict[str, Any]) -> _core.Unicycle:
    """The system a dataset's or model card's metadata records (`metadata["system"]`)."""
    record = metadata.get("system") or {}
    if record.get("kind") != "unicycle":
        raise config_error("system", record.get("name"), "a recorded unicycle (the one built-in system besides robots)")
    return _core.Unicycle.from_dict(record.get("params", {}))


def _is_bundled_xarm6(robot: _core.Robot) -> bool:
    """Whether `robot` is the unmodified bundled xArm6 (which a Ray worker rebuilds): description and mass matrix."""
    ref = _core.Robot.xarm6()
    q = np.linspace(-1.0, 1.0, ref.nv)
    return describe_robot(robot) == describe_robot(ref) and np.array_equal(robot.crba(q), ref.crba(q))


def shard_ranges(options: RolloutOptions, config: Config, shard_rollouts: int | None = None) -> list[tuple[int, int]]:
    """The run's rollouts cut into consecutive ranges of `shard_rollouts` (default: about 2 000 pairs each)."""
    count, per = options.rollout_count(config), options.pairs_per_rollout(config)
    if shard_rollouts is None:
        shard_rollouts = max(1, round(2000 / per))
    if isinstance(shard_rollouts, bool) or not isinstance(shard_rollouts, (int, np.integer)) or shard_rollouts < 1:
        raise config_error("shard_rollouts", shard_rollouts, "a positive number of rollouts per shard")
    return [(a, min(a + int(shard_rollouts), count)) for a in range(0, count, int(shard_rollouts))]


def run_identity(
    config: Config, options: RolloutOptions, seed: int, nominal: _core.Robot, plant: _core.Robot | None, float32: bool, ranges: list
) -> dict[str, Any]:
    """What makes a sharded run's bytes, flat (the fields a resumed run must repeat, `nop.shards`)."""
    identity: dict[str, Any] = {
        "seed": int(seed),
        "n": int(options.n_pairs),
        "dtype": "float32" if float32 else "float64",
        "shard_rollouts": int(ranges[0][1] - ranges[0][0]),
        "robot.name": nominal.name,
        "robot.dynamics_hash": nominal.dynamics_hash,
        "plant.dynamics_hash": None if plant is None else plant.dynamics_hash,
    }
    identity.update({f"config.{k}": v for k, v in config.to_dict().items()})
    identity.update({f"options.{k}": v for k, v in options.to_dict().items() if k != "n_pairs"})
    identity["nop_version"] = _core.__version__
    return identity


def shard_layout(options: RolloutOptions, config: Config, ranges: list[tuple[int, int]]) -> list[tuple[int, int, int, int]]:
    """Each shard's (first rollout, end rollout, first pair, pairs)."""
    rows, first = [], 0
    for a, b in ranges:
        pairs = options.range_pairs(config, a, b)
        rows.append((a, b, first, pairs))
        first += pairs
    return rows


def run_metadata(config: Config, options: RolloutOptions, seed: int, wall: float, workers: int | None, **extra: Any) -> dict[str, Any]:
    """The metadata of a run on the bundled xArm6 (the sharded and Ray paths)."""
    robot = _core.Robot.xarm6()
    return {**_metadata(config, options, seed, robot, robot, None, wall, workers), **extra}


def _metadata(
    config: Config,
    options: RolloutOptions,
    seed: int,
    robot: _core.Robot,
    nominal: _core.Robot,
    model_robot: _core.Robot | None,
    wall: float,
    threads: int | None,
) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "config": config.to_dict(),
        "options": options.to_dict(),
        "seed": int(seed),
        # The model's robot: what the labels' predictor and a model card check use.
        "robot": {
            "name": robot.name,
            "nv": robot.nv,
            "joint_names": robot.joint_names,
            "dynamics_hash": nominal.dynamics_hash,
            "source": nominal.source,
            # A model card copies this record: a model of a robot with locked joints is refused on another.
            **({"locked_joints": dict(nominal.locked_joints)} if nominal.locked_joints else {}),
            **({"mimic_joints": nominal.mimic_joints} if nominal.mimic_joints else {}),
        },
        "plant": describe_robot(robot),
        "model_robot": describe_robot(nominal),
        "labels": "the plant's true future states" if model_robot is not None else "the exact predictor on the robot from the measurement",
        "dt": config.dt,
        "delay": config.delay,
        **_delay_input(config),
        "wall_seconds": wall,
        "threads": threads,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        **provenance(),
    }


def _delay_input(config: Config) -> dict[str, Any]:
    """The metadata of a varying delay's pairs (nothing for a constant delay: its files stay as they were)."""
    variation = config.delay_variation
    if variation.get("kind", "constant") == "constant":
        return {}
    return {
        "delay_input": {
            "max_delay_steps": config.max_delay_steps,
            "variation": variation,
            "padding": _core.DELAY_PADDING,
        }
    }


def _local_shards(
    nominal: _core.Robot,
    plant: _core.Robot | None,
    config: Config,
    options: RolloutOptions,
    seed: int,
    ranges: list[tuple[int, int]],
    float32: bool,
    threads: int | None,
    out: str | os.PathLike[str],
    progress: bool,
    robot: _core.Robot,
    model_robot: _core.Robot | None,
    resume: bool = False,
) -> ShardedDataset:
    """Shard after shard in this process (all threads on each), written to `out` as it goes;
    with `resume`, only the shards the folder lacks."""
    from nop.shards import ShardedDataset, ShardWriter, shard_metadata

    layout = shard_layout(options, config, ranges)
    identity = run_identity(config, options, seed, nominal, plant, float32, ranges)
    writer = ShardWriter(out, identity, resume, layout)
    try:
        if writer.complete:
            return ShardedDataset(out)
        bar = _Progress("rollouts", progress)
        start = time.perf_counter()
        done = sum(layout[i][3] for i in writer.entries)
        base = _metadata(config, options, seed, robot, nominal, model_robot, 0.0, threads or os.cpu_count())
        for i in writer.todo(len(ranges)):
            a, b, first, _ = layout[i]
            arrays = _core.rollouts(nominal, config, options, seed, threads, float32, None, plant=plant, rollout_range=(a, b))
            part = Dataset(**arrays, metadata=shard_metadata(base, i, (a, b), first))
            writer.write(i, part, (a, b), first)
            done += len(part)
            del arrays, part
            bar(done, options.n_pairs)
        meta = {**base, "wall_seconds": time.perf_counter() - start, "backend": "local", "shards": len(ranges)}
        writer.finish(meta, len(ranges), "float32" if float32 else "float64")
    finally:
        writer.release()  # a failed or interrupted run leaves no lock of a live process behind
    return ShardedDataset(out)
