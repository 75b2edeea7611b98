"""Making training pairs: `rollouts` (in memory, into shards in this process, or on Ray
through `nop.dataset.distributed`), `fresh_pairs` (a test set of a dataset's own
distribution) and the metadata every dataset records; the progress bar of long runs."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from nop import _core
from nop.config import Config, override
from nop.errors import config_error
from nop.machine import provenance
from nop.simulation import describe_robot

if TYPE_CHECKING:
    from nop.dataset.shards import ShardedDataset
from nop.dataset.format import FORMAT, Dataset, RolloutOptions
from nop.dataset.progress import Progress
from nop.dataset.shards import run_identity, shard_layout, shard_ranges


def default_data_config() -> Config:
    """The paper's data rollouts: its experiment with measurement noise σ = 0.01 (`Config.paper_data`)."""
    return Config.paper_data()


def rollouts(  # noqa: PLR0913 — the documented keyword API of nop.rollouts (docs/reference, README)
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
            `shard_rollouts` rollouts on a Ray cluster, `nop.dataset.distributed`; needs
            ``nop[distributed]``). Both give the same arrays bit for bit.
        out: a folder: write a sharded dataset there (`nop.dataset.shards`: one ``.npz``
            per `shard_rollouts` rollouts, then the manifest) and return it as a
            lazy `ShardedDataset`; memory then holds a few shards, not the run.
            Default: return one in-memory `Dataset`.
        shard_rollouts: rollouts per shard / Ray task (default: about 2 000 pairs).
        resume: with `out`, finish the interrupted run in that folder: every shard
            whose size and sha256 equal the record written when it was completed is
            kept, the others are made again, then the manifest is written; the
            result is an uninterrupted run's, shard for shard (`nop.dataset.shards`). The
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
            T_i + D + s·dt), in memory only (local or Ray), without robot,
            model_robot or the robot's randomised reference. The rollouts
            differ by initial state (`initial_state_range`), schedule and noise.

    Ctrl-C stops the workers within a fraction of a second and raises
    `KeyboardInterrupt`; nothing partial is returned.
    """
    if not isinstance(resume, bool):
        raise config_error("resume", resume, "True or False")
    if resume and out is None:
        raise config_error("resume", resume, "False without out= (resume finishes a sharded run in a folder)")
    request = _Request(
        n=n,
        seed=seed,
        config=config,
        robot=robot,
        threads=threads,
        progress=progress,
        model_robot=model_robot,
        stride=stride,
        horizon=horizon,
        sampling=sampling,
        duration=duration,
        noise_std=noise_std,
        initial_state_range=initial_state_range,
        amplitude_range=amplitude_range,
        frequency_range=frequency_range,
        random_phases=random_phases,
        torque_noise_std=torque_noise_std,
        float32=bool(float32),
        backend=backend,
        out=out,
        shard_rollouts=shard_rollouts,
        ray_address=ray_address,
        resume=resume,
    )
    if system is not None:
        return _system_rollouts(system, request)
    return _robot_rollouts(request)


@dataclass(frozen=True)
class _Request:
    """`rollouts`' arguments, as given, on their way to the robot's or the system's path."""

    n: int | None
    seed: int
    config: Config | None
    robot: _core.Robot | None
    threads: int | None
    progress: bool
    model_robot: _core.Robot | None
    stride: int | None
    horizon: float | None
    sampling: _core.Sampling | None
    duration: float | None
    noise_std: float | None
    initial_state_range: float | None
    amplitude_range: tuple[float, float] | None
    frequency_range: tuple[float, float] | None
    random_phases: bool
    torque_noise_std: float | None
    float32: bool
    backend: str
    out: str | os.PathLike[str] | None
    shard_rollouts: int | None
    ray_address: str | None
    resume: bool

    def config_and_options(self) -> tuple[Config, Any]:
        """The loop's config with the overrides applied, and the `RolloutOptions`: options left
        as None take the core's defaults (`RolloutOptions()`)."""
        config = override(
            self.config or default_data_config(),
            noise_std=self.noise_std,
            duration=self.duration,
            initial_state_range=self.initial_state_range,
            torque_noise_std=self.torque_noise_std,
        )
        given = dict(
            n_pairs=self.n,
            stride=self.stride,
            horizon=self.horizon,
            sampling=self.sampling,
            amplitude_range=self.amplitude_range,
            frequency_range=self.frequency_range,
        )
        return config, RolloutOptions(random_phases=self.random_phases, **{k: v for k, v in given.items() if v is not None})


def _robot_rollouts(r: _Request) -> Any:
    """A robot's pairs: in memory, into shards in this process, or on Ray."""
    robot = r.robot or _core.Robot.xarm6()
    config, options = r.config_and_options()
    nominal = r.model_robot if r.model_robot is not None else robot
    plant = robot if r.model_robot is not None else None
    if r.backend not in ("local", "ray"):
        raise config_error("backend", r.backend, "'local' or 'ray'")
    if r.backend == "local" and r.out is None:
        bar = Progress("rollouts", r.progress)
        start = time.perf_counter()
        arrays = _core.rollouts(nominal, config, options, r.seed, r.threads, r.float32, bar, plant=plant)
        wall = time.perf_counter() - start
        metadata = _metadata(config, options, r.seed, robot, nominal, r.model_robot, wall, r.threads or os.cpu_count())
        return Dataset(**arrays, metadata=metadata)
    # Sharded: contiguous rollout ranges, each generated alone (bit-identical to the whole run).
    options.validate(config, nominal.nv)
    ranges = shard_ranges(options, config, r.shard_rollouts)
    if r.backend == "ray":
        from nop.dataset.distributed import RayRun, generate_range, ray_rollouts

        run = RayRun(
            task=generate_range,
            subject=(nominal, plant),
            metadata=_metadata(config, options, r.seed, robot, nominal, r.model_robot, 0.0, None),
            identity=run_identity(config, options, r.seed, nominal, plant, r.float32, ranges),
        )
        return ray_rollouts(run, config, options, r.seed, ranges, r.float32, r.threads, r.out, r.ray_address, r.progress, r.resume)
    return _local_shards(nominal, plant, config, options, r, ranges, robot)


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


def _system_rollouts(system: _core.Unicycle, r: _Request) -> Dataset:
    """`rollouts(system=...)`: the generic core path (`nop_core::system::rollouts`)."""
    if not isinstance(system, _core.Unicycle):
        raise config_error("system", system, "a nop.Unicycle")
    for name, value in (("robot", r.robot), ("model_robot", r.model_robot), ("out", r.out)):
        if value is not None:
            raise config_error(name, value, f"None with system= (a {system.name} has no {name})")
    if r.backend not in ("local", "ray"):
        raise config_error("backend", r.backend, "'local' or 'ray'")
    config, options = r.config_and_options()
    if r.backend == "ray":
        from nop.dataset.distributed import RayRun, generate_system_range, ray_rollouts

        options.validate(config, 1)  # the sizes are the system's, checked again by every task
        ranges = shard_ranges(options, config, r.shard_rollouts)
        metadata = _system_metadata(config, options, r.seed, _core.describe_system(system), 0.0, None)
        run = RayRun(task=generate_system_range, subject=(system,), metadata=metadata, identity=None)
        return ray_rollouts(run, config, options, r.seed, ranges, r.float32, r.threads, None, r.ray_address, r.progress)
    bar = Progress("rollouts", r.progress)
    start = time.perf_counter()
    arrays = _core.rollouts_system(system, config, options, r.seed, r.threads, r.float32, bar)
    wall = time.perf_counter() - start
    metadata = _system_metadata(config, options, r.seed, arrays.pop("system"), wall, r.threads or os.cpu_count())
    return Dataset(**arrays, metadata=metadata)


def _system_metadata(
    config: Config, options: RolloutOptions, seed: int, record: dict[str, Any], wall: float, threads: int | None
) -> dict[str, Any]:
    """The metadata of a system's pairs (`record`: the system as the core describes it)."""
    return {
        "format": FORMAT,
        "config": config.to_dict(),
        "options": options.to_dict(),
        "seed": int(seed),
        "system": {**record, "state_dim": len(record["state_names"]), "input_dim": len(record["input_names"])},
        "labels": "the exact predictor on the system from the measurement",
        "dt": config.dt,
        "delay": config.delay,
        "wall_seconds": wall,
        "threads": threads,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        **provenance(),
    }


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


def _local_shards(  # noqa: PLR0913 — the run (robots, config, options, ranges) and the caller's request
    nominal: _core.Robot,
    plant: _core.Robot | None,
    config: Config,
    options: RolloutOptions,
    r: _Request,
    ranges: list[tuple[int, int]],
    robot: _core.Robot,
) -> ShardedDataset:
    """Shard after shard in this process (all threads on each), written to ``r.out`` as it goes;
    with ``r.resume``, only the shards the folder lacks."""
    from nop.dataset.shards import ShardedDataset, ShardWriter, shard_metadata

    assert r.out is not None  # the caller's in-memory path has no out
    out, seed, threads, float32 = r.out, r.seed, r.threads, r.float32
    layout = shard_layout(options, config, ranges)
    identity = run_identity(config, options, seed, nominal, plant, float32, ranges)
    writer = ShardWriter(out, identity, r.resume, layout)
    try:
        if writer.complete:
            return ShardedDataset(out)
        bar = Progress("rollouts", r.progress)
        start = time.perf_counter()
        done = sum(layout[i][3] for i in writer.entries)
        base = _metadata(config, options, seed, robot, nominal, r.model_robot, 0.0, threads or os.cpu_count())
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
