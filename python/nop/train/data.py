"""The training pairs: where they come from (``--data`` or generated), the robot they
belong to, their tensors per case, the seeded training/validation split (whole or one
rank's part) and σ of the labels, the z-scored MSE's scale."""

from __future__ import annotations

import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

import nop
import nop.arguments
from nop.train.distributed import Part, World, all_sum, rank_part, world
from nop.train.options import FnoTrainOptions


def tensors(ds: nop.Dataset, case: int) -> tuple[list[torch.Tensor], torch.Tensor]:
    f = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
    inputs = [f(ds.measurement), f(ds.input_history)]
    delay = getattr(ds, "delay", None)
    if delay is not None:
        if case != 2:
            raise SystemExit("train_fno.py: a varying delay's dataset trains case 2 (P̂) only (its Case 1 labels are not the loop's)")
        inputs.append(f(delay[:, None]))
    if case == 1:
        inputs.append(f(ds.reference))
        return inputs, f(ds.horizon)
    return inputs, f(ds.prediction)


def recorded_system(args: FnoTrainOptions, cache: dict) -> nop.Unicycle | None:
    """The system (not a robot) the --data dataset records, if any (`nop.rollouts(system=...)`)."""
    if not args.data:
        return None
    ds, _, _ = load_data(args, cache, None)
    metadata = ds.ds.metadata if isinstance(ds, Part) else ds.metadata
    return nop.dataset.system_for(metadata) if "system" in metadata else None


def resolve_robot(args: FnoTrainOptions, cache: dict) -> nop.Robot | None:
    """--urdf, or the robot the --data dataset records, or the bundled xArm6; with both
    --urdf and --data, the URDF must have the dataset's dynamics. None for a system's dataset."""
    if args.urdf and args.robot:
        raise SystemExit("train_fno.py: give --urdf or --robot, not both")
    robot = nop.Robot.from_urdf(args.urdf, locked_joints=nop.arguments.locks(args)) if args.urdf else None
    if args.data:
        ds, _, _ = load_data(args, cache, robot)
        metadata = ds.ds.metadata if isinstance(ds, Part) else ds.metadata
        if "system" in metadata:
            if robot is not None:
                raise nop.errors.config_error("urdf", args.urdf, f"no robot: {args.data} holds pairs of the {metadata['system']['name']}")
            return None
        recorded = metadata["robot"].get("dynamics_hash")
        if robot is None:
            robot = nop.dataset.robot_for(metadata)
        elif recorded and recorded != robot.dynamics_hash:
            raise nop.errors.config_error(
                "urdf", args.urdf, f"the robot of {args.data} (dynamics hash {recorded}); this URDF's is {robot.dynamics_hash}"
            )
    return robot or nop.Robot.xarm6()


def load_data(args: FnoTrainOptions, cache: dict, robot: nop.Robot | None) -> tuple[nop.Dataset, dict, float]:
    """The training pairs: --data, or generated once for `robot` and shared by both cases."""
    key = args.data or ("generated", args.n, args.data_seed)
    if key not in cache:
        t0 = time.perf_counter()
        if args.data and Path(args.data).is_dir():
            ds = rank_part(nop.Dataset.open(args.data), world())
            source = {"path": str(args.data), "sharded": True}
        elif args.data:
            ds = nop.Dataset.load(args.data)
            source = {"path": str(args.data)}
        else:
            robot = robot or nop.Robot.xarm6()
            config = nop.Config.paper_data().for_robot(robot)
            ds = nop.rollouts(n=args.n, seed=args.data_seed, robot=robot, config=config, progress=not args.quiet)
            source = {"generated": True, "n": args.n, "seed": args.data_seed}
        cache[key] = (ds, source, time.perf_counter() - t0)
    return cache[key]


class Split(NamedTuple):
    """The training and validation pairs, and the generator that shuffles the epochs."""

    train_in: list[torch.Tensor]
    train_y: torch.Tensor
    val_in: list[torch.Tensor]
    val_y: torch.Tensor
    generator: torch.Generator


def split(ds: nop.Dataset, args: FnoTrainOptions) -> Split:
    """A seeded random split of the pairs into training and validation (--val-fraction)."""
    inputs, target = tensors(ds, args.case)
    gen = torch.Generator().manual_seed(args.seed)
    perm = torch.randperm(target.shape[0], generator=gen)
    n_val = max(1, int(round(args.val_fraction * target.shape[0])))
    val_idx, train_idx = perm[:n_val], perm[n_val:]
    return Split([t[train_idx] for t in inputs], target[train_idx], [t[val_idx] for t in inputs], target[val_idx], gen)


def split_part(part: Part, args: FnoTrainOptions, w: World) -> Split:
    """`split` of the whole run, restricted to this rank's pairs: the same seeded
    permutation picks the validation pairs on every rank."""
    inputs, target = tensors(part.ds, args.case)
    gen = torch.Generator().manual_seed(args.seed)
    perm = torch.randperm(part.total, generator=gen)
    n_val = max(1, int(round(args.val_fraction * part.total)))
    is_val = torch.zeros(part.total, dtype=torch.bool)
    is_val[perm[:n_val]] = True
    local_val = is_val[torch.as_tensor(part.indices)]
    val_idx, train_idx = torch.nonzero(local_val).flatten(), torch.nonzero(~local_val).flatten()
    # Each rank shuffles its own pairs, from its own stream.
    shuffle = torch.Generator().manual_seed(args.seed * 1_000_003 + w.rank + 1)
    return Split([t[train_idx] for t in inputs], target[train_idx], [t[val_idx] for t in inputs], target[val_idx], shuffle)


def label_std_of(data: Split, w: World | None = None) -> torch.Tensor:
    """σ of every label channel over the training pairs (of every rank under DDP): the
    z-scored MSE's scale."""
    if w is None or w.size == 1:
        return data.train_y.reshape(-1, data.train_y.shape[-1]).std(0).clamp_min(1e-8)
    flat = data.train_y.reshape(-1, data.train_y.shape[-1]).double()
    tot = all_sum([float(flat.shape[0]), *flat.sum(0).tolist()])
    mean = torch.tensor(tot[1:], dtype=torch.float64) / tot[0]
    sq = torch.tensor(all_sum(((flat - mean) ** 2).sum(0).tolist()), dtype=torch.float64)
    return (sq / max(tot[0] - 1, 1)).sqrt().float().clamp_min(1e-8)
