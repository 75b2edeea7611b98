#!/usr/bin/env python
"""Train the Case 1 (M̂) and/or Case 2 (P̂) Fourier Neural Operators and export them to ONNX.
`--family deeponet` trains a Case 2 DeepONet (`nop.deeponet`) instead, with the same data,
loss, schedule and I/O contract.

    python training/train_fno.py                                  # both, the shipped recipe, into out/train/
    python training/train_fno.py --dry-run                        # what that would do, and how long it takes
    python training/train_fno.py --case 2 --out my_models/        # one operator; data from nop.rollouts
    python training/train_fno.py --case 1 --data data/xarm6.npz --out my_models/
    python training/train_fno.py --case 2 --data data.npz --out models/  # a dataset of your robot: its URDF from the data
    python training/train_fno.py --case 2 --urdf my_arm.urdf --out models/  # generate the data for your robot
    python training/train_fno.py --case 2 --family deeponet --max-minutes 10 --threads 1
    python training/train_fno.py --case 2 --data unicycle.npz --out models/  # nop.rollouts(system=nop.Unicycle()) data
    python training/train_fno.py --case 2 --data varying.npz --out out/  # rollouts under Config(delay_variation=...)

A dataset made under a time-varying delay (its pairs carry `delay`, the horizon, and a
history padded to N_max rows; see `nop.dataset`) trains a delay-input P̂ (Case 2 only):
the FNO takes the horizon as a third input, the export has the input `delay` (B, 1), and
the card's `delay_input` records N_max and the delay variation of the data.

With no arguments it trains both operators with the recipe of the shipped
models (read from their model cards: sizes, learning rate, time budget,
threads) on the paper's data (20 000 pairs, generated once), and writes to
out/train/. It never replaces an existing model: writing over one (such as
the shipped models in models/) needs --overwrite. `--recipe paper` starts
from the paper's hyperparameters instead.

Seeded (torch, numpy, split); per-channel normalisation fitted on the training
split and baked into the export; Adam with a warm-up + cosine schedule;
early stopping on validation; a progress line per epoch; checkpoints every
epoch, written atomically, that `--resume` continues from (a kill loses the epoch
in flight; the resumed run draws the same batches, and the card records
`training.resumes`: docs/guide/faults.md); CPU by default, a GPU when present.

Distributed: `torchrun --nproc_per_node K training/train_fno.py ...` trains with
DistributedDataParallel (gloo on CPU, NCCL on GPU). Each rank holds its part of
the pairs (shards rank, rank + K, ... of a sharded `--data` folder; every K-th
pair of a .npz or of generated data); the split, the normalisation statistics,
the batch of each step (the global batch is --batch-size, cut across the
ranks, each rank's loss weighted by its share), the validation loss, the time
budget and early stopping are global, so the recipe is single-process
training's. Rank 0 alone writes checkpoints, the export and the card (which
records the world size and every rank's final-weight sha256). Without torchrun
nothing of this runs: single-process training is unchanged.

Reports on the held-out split and on a fresh test set from another seed (the training data's
distribution, `nop.dataset.fresh_pairs`: from at least 20 rollouts when the reference varies):
MSE on z-scored labels (the paper's figure), relative L2 error and max error in physical units;
writes `<name>.onnx` and its model card `<name>.json`.
"""

from __future__ import annotations

import argparse
import inspect
import io
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

import nop
import nop.cli
from nop import deeponet, fno
from nop.config import atomic_write_bytes
from nop.export import export_onnx, model_stem, write_card
from nop.machine import provenance


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--case",
        choices=("1", "2", "both"),
        default="both",
        help="1: trajectory operator M̂; 2: predictor operator P̂; both (default): 2 then 1",
    )
    p.add_argument(
        "--recipe",
        choices=("shipped", "paper"),
        default="shipped",
        help="defaults for the options not given: the shipped models' recipe (from their cards; default) or the paper's",
    )
    p.add_argument(
        "--family",
        choices=FAMILIES,
        default="fno",
        help="fno (default) or deeponet (Case 2 only; its own sizes: --width 256, --layers 3, --grid 20 history bins, "
        "unless given; the shipped recipe's other options apply)",
    )
    p.add_argument("--dry-run", action="store_true", help="print the plan (cases, recipe, data, output, time budget) and stop")
    p.add_argument("--overwrite", action="store_true", help="allow replacing existing models in --out")
    p.add_argument("--data", default=None, help="a nop dataset (.npz, or a sharded folder); default: generate --n pairs with nop.rollouts")
    p.add_argument(
        "--urdf",
        default=None,
        help="the robot's URDF (default: the one the --data dataset records, else the bundled xArm6); "
        "with --data it must have the dataset's dynamics",
    )
    p.add_argument("--robot", choices=("xarm6",), default=None, help="the bundled robot (the default without --urdf)")
    p.add_argument(
        "--lock",
        action="append",
        default=[],
        type=nop.cli.lock_argument,
        metavar="NAME[=VALUE]",
        help="hold joint NAME of --urdf fixed at VALUE (default 0), as `nop rollouts --lock`; repeatable "
        "(with --data the dataset's record says which joints are locked)",
    )
    n_default = nop.RolloutOptions().n_pairs
    p.add_argument("--n", type=int, default=n_default, help=f"pairs to generate when --data is not given (default {n_default})")
    p.add_argument("--data-seed", type=int, default=0, help="seed of the generated training data")
    p.add_argument("--test-n", type=int, default=2000, help="pairs in the fresh test set (another seed); 0 to skip")
    p.add_argument("--test-seed", type=int, default=1000)
    p.add_argument("--out", default="out/train", help="output folder (default out/train; the shipped models live in models/)")
    p.add_argument("--name", default=None, help="file stem (default <robot name>_case<case>, what nop demo --models looks for)")
    p.add_argument("--epochs", type=int, default=500)
    p.add_argument("--max-minutes", type=float, default=None, help="stop after this much training time")
    p.add_argument("--batch-size", type=int, default=None, help="default 256 (case 2) / 128 (case 1), as the paper")
    p.add_argument("--lr", type=float, default=5e-4, help="peak learning rate (the paper: 5e-4)")
    p.add_argument("--warmup", type=float, default=5, help="warm-up epochs (fractions allowed: the rate is set at every step)")
    p.add_argument("--patience", type=int, default=60, help="early stopping: epochs without validation improvement")
    p.add_argument("--weight-decay", type=float, default=0.0)
    p.add_argument(
        "--loss",
        choices=("change", "zscored"),
        default="change",
        help="change (default, the shipped recipe): MSE of the change from the measurement, every channel "
        "normalised alike; zscored: the same with channel weights that make it the z-scored MSE (the metric)",
    )
    p.add_argument("--val-fraction", type=float, default=0.2)
    p.add_argument("--seed", type=int, default=0, help="torch/numpy/split seed")
    p.add_argument("--width", type=int, default=None)
    p.add_argument("--layers", type=int, default=None)
    p.add_argument("--modes", type=int, default=None)
    p.add_argument("--grid", type=int, default=None, help="FNO grid points (divides N; default N)")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: all cores)")
    p.add_argument(
        "--compile",
        action="store_true",
        help="train through torch.compile (about 1.5x the pairs per second on one CPU thread; "
        "the first steps compile for about half a minute, inside the time budget)",
    )
    p.add_argument("--resume", action="store_true", help="continue from <out>/<name>.ckpt")
    p.add_argument("--no-export", action="store_true")
    p.add_argument("--quiet", action="store_true")
    return p


FAMILIES = ("fno", "deeponet")
# A recipe's sizes belong to its family: another family keeps its own defaults.
ARCHITECTURE_KEYS = ("width", "layers", "modes", "grid")

# The options a model card's recipe sets (not where the data or output went).
RECIPE_KEYS = (
    "n",
    "data_seed",
    "test_n",
    "test_seed",
    "epochs",
    "max_minutes",
    "batch_size",
    "lr",
    "warmup",
    "patience",
    "weight_decay",
    "loss",
    "val_fraction",
    "seed",
    "width",
    "layers",
    "modes",
    "grid",
    "threads",
    "compile",
)


def shipped_recipe(case: int) -> dict:
    """The training options recorded in the shipped model card of `case`."""
    from nop.export import bundled_model

    recipe = nop.ModelCard.load(bundled_model(case)).to_dict()["training"]["recipe"]
    return {k: recipe[k] for k in RECIPE_KEYS if k in recipe}


def parse(argv: list[str] | None = None, case: int | None = None) -> argparse.Namespace:
    """Options for one case: the command line over the chosen recipe's defaults."""
    p = parser()
    args = p.parse_args(argv)
    if case is not None and args.recipe == "shipped":
        recipe = shipped_recipe(case)
        if args.family != "fno":
            recipe = {k: v for k, v in recipe.items() if k not in ARCHITECTURE_KEYS}
        p.set_defaults(**recipe)
        args = p.parse_args(argv)
    return args


def tensors(ds: nop.Dataset, case: int) -> tuple[list[torch.Tensor], torch.Tensor]:
    f = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
    inputs = [f(ds.measurement), f(ds.input_history)]
    if getattr(ds, "delay", None) is not None:
        if case != 2:
            raise SystemExit("train_fno.py: a varying delay's dataset trains case 2 (P̂) only (its Case 1 labels are not the loop's)")
        inputs.append(f(ds.delay[:, None]))
    if case == 1:
        inputs.append(f(ds.reference))
        return inputs, f(ds.horizon)
    return inputs, f(ds.prediction)


@torch.no_grad()
def evaluate(model, inputs, target, label_std, batch: int, device, reduce=None) -> dict[str, float]:
    """MSE on labels z-scored with the training labels' statistics (the paper's figure),
    relative L2 error, max abs error in physical units; and the loss the optimiser sees.
    `reduce(sums, worst)` combines the partial figures of every rank (DDP)."""
    model.eval()
    se = 0.0
    worst = 0.0
    l2_err = l2_ref = 0.0
    count = 0
    for start in range(0, target.shape[0], batch):
        xs = [t[start : start + batch].to(device) for t in inputs]
        y = target[start : start + batch].to(device)
        pred = model(*xs)
        err = pred - y
        se += float(((err / label_std) ** 2).sum())
        worst = max(worst, float(err.abs().max()))
        l2_err += float((err**2).sum())
        l2_ref += float((y**2).sum())
        count += err.numel()
    if reduce is not None:
        (se, l2_err, l2_ref, count), worst = reduce([se, l2_err, l2_ref, float(count)], worst)
    return {"zscored_mse": se / count, "relative_l2": math.sqrt(l2_err / l2_ref), "max_abs_error": worst}


def loss_fn(model, xs, y, case: int) -> torch.Tensor:
    """MSE of the network's normalised output against the normalised change from the
    measurement, each channel weighted by `model.loss_weights` when set (`--loss zscored`)."""
    out = (getattr(model, "compiled_forward", None) or model.forward_normalized)(*xs)
    base = xs[0] if case == 2 else xs[0][:, None, :]
    return torch.mean(weighted(model, (out - model.norm_out.encode(y - base)) ** 2))


def weighted(model, sq: torch.Tensor) -> torch.Tensor:
    """Squared errors times the channel weights of `--loss zscored` (unchanged without them)."""
    weights = getattr(model, "loss_weights", None)
    return sq if weights is None else sq * weights


def set_loss_weights(model, label_std: torch.Tensor, kind: str) -> None:
    """`--loss zscored`: weight channel c by (σ_change,c / σ_label,c)², scaled to mean 1, so
    that the loss is the z-scored MSE (the metric) up to a constant. The weights are a plain
    attribute, not a buffer: the exported graph does not change."""
    if kind == "change":
        model.loss_weights = None
        return
    w = (model.norm_out.std.detach().cpu().double() / label_std.detach().cpu().double()) ** 2
    model.loss_weights = (w / w.mean()).float()


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    first = parse(argv)
    cases = (2, 1) if first.case == "both" else (int(first.case),)
    plans = [parse(argv, case) for case in cases]
    for case, args in zip(cases, plans):
        args.case = case
    say = speaker(first)
    cache: dict = {}
    robot = resolve_robot(first, cache)
    system = recorded_system(first, cache)
    for args in plans:
        args.robot_name = system.name if system is not None else model_stem(robot)
        if system is not None and args.case != 2:
            raise SystemExit(f"train_fno.py: the {system.name} dataset trains case 2 (P̂) only")
    say(plan_text(plans))
    for args in plans:
        refuse_overwrite(args)
    if first.dry_run:
        return 0
    try:
        for args in plans:
            ds, data_source, data_seconds = load_data(args, cache, robot)
            code = train(args, ds, data_source, data_seconds, robot)
            if code:
                return code
    finally:
        if world().size > 1 and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
    return 0


def model_name(args: argparse.Namespace) -> str:
    family = "" if getattr(args, "family", "fno") == "fno" else f"_{args.family}"
    return args.name or f"{getattr(args, 'robot_name', 'xarm6')}_case{args.case}{family}"


def recorded_system(args: argparse.Namespace, cache: dict) -> nop.Unicycle | None:
    """The system (not a robot) the --data dataset records, if any (`nop.rollouts(system=...)`)."""
    if not args.data:
        return None
    ds, _, _ = load_data(args, cache, None)
    metadata = ds.ds.metadata if isinstance(ds, Part) else ds.metadata
    return nop.dataset.system_for(metadata) if "system" in metadata else None


def resolve_robot(args: argparse.Namespace, cache: dict) -> nop.Robot | None:
    """--urdf, or the robot the --data dataset records, or the bundled xArm6; with both
    --urdf and --data, the URDF must have the dataset's dynamics. None for a system's dataset."""
    if args.urdf and args.robot:
        raise SystemExit("train_fno.py: give --urdf or --robot, not both")
    robot = nop.Robot.from_urdf(args.urdf, locked_joints=nop.cli.locks(args)) if args.urdf else None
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


def plan_text(plans: list[argparse.Namespace]) -> str:
    lines = []
    for args in plans:
        sizes = ", ".join(f"{k} {getattr(args, k)}" for k in ("grid", "width", "layers", "modes") if getattr(args, k) is not None)
        budget = f"up to {args.epochs} epochs" + (f" or {args.max_minutes:g} min, whichever ends first" if args.max_minutes else "")
        data = args.data or f"{args.n} generated pairs (nop.rollouts, seed {args.data_seed}; about {args.n / 2000:.0f} s)"
        lines.append(
            f"case {args.case} ({'M̂' if args.case == 1 else 'P̂'}), {args.recipe} recipe: {sizes or 'paper sizes'}, lr {args.lr:g}, "
            f"{args.threads or 'all'} thread(s), {budget}; data: {data}; writes {Path(args.out) / model_name(args)}.onnx and .json"
        )
    total = sum(a.max_minutes or 0 for a in plans)
    if total:
        lines.append(f"time budget: about {total:g} min of training in all (--max-minutes), plus data and evaluation")
    return "\n".join(lines)


def refuse_overwrite(args: argparse.Namespace) -> None:
    """Never replace an existing model (the shipped ones above all) unless --overwrite."""
    target = Path(args.out) / f"{model_name(args)}.onnx"
    if target.exists() and not args.overwrite and not args.no_export:
        raise SystemExit(f"train_fno.py: {target} exists; pass --overwrite to replace it, or choose another --out")


def load_data(args: argparse.Namespace, cache: dict, robot: nop.Robot | None) -> tuple[nop.Dataset, dict, float]:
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


def lr_at(args: argparse.Namespace, epoch: float, seconds: float) -> float:
    """Linear warm-up, then cosine to zero over the epochs or the time budget, whichever ends
    first. `epoch` counts fractions (the rate is set at every optimiser step), so that a large
    dataset run for few epochs gets the same schedule shape as a small one run for many."""
    if epoch < args.warmup:
        return args.lr * (epoch + 1) / (args.warmup + 1) if args.warmup >= 1 else args.lr * max(epoch, 1e-3) / args.warmup
    progress = (epoch - args.warmup) / max(1, args.epochs - args.warmup)
    if args.max_minutes:
        progress = max(progress, seconds / (args.max_minutes * 60))
    return args.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def step_rate(args: argparse.Namespace, epoch: int, fraction: float, seconds_before: float, per_epoch: float) -> float | None:
    """The rate of the step `fraction` of the way through `epoch`, which began after
    `seconds_before` of training and takes about `per_epoch` seconds; None once the time
    budget is spent (the first step of an epoch always runs)."""
    seconds = seconds_before + fraction * per_epoch
    if args.max_minutes and fraction > 0 and seconds >= args.max_minutes * 60:
        return None
    return lr_at(args, epoch + fraction, seconds)


def speaker(args: argparse.Namespace):
    """print, or nothing with --quiet and on every torchrun rank but 0."""
    return (lambda *a: None) if args.quiet or world().rank != 0 else (lambda *a: print(*a, flush=True))


class World(NamedTuple):
    """The torchrun process group of this run: size 1 and rank 0 without torchrun."""

    size: int
    rank: int
    local_rank: int


def world() -> World:
    """torchrun's WORLD_SIZE, RANK and LOCAL_RANK (1, 0, 0 when not launched by it)."""
    env = os.environ
    return World(int(env.get("WORLD_SIZE", "1")), int(env.get("RANK", "0")), int(env.get("LOCAL_RANK", "0")))


def init_distributed(device: torch.device) -> tuple[World, torch.device]:
    """Join torchrun's process group (NCCL on a GPU, gloo on CPU); each rank on its own GPU."""
    w = world()
    if w.size == 1:
        return w, device
    import torch.distributed as dist

    if device.type == "cuda":
        device = torch.device("cuda", w.local_rank)
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return w, device


class Part(NamedTuple):
    """A rank's pairs: a Dataset of them and their indices in the whole run (for the global split)."""

    ds: nop.Dataset
    index: np.ndarray
    total: int


def rank_part(data, w: World):
    """The pairs rank `w.rank` trains on: all of them for one process (the dataset itself,
    loaded eagerly when sharded); else a `Part`: shards rank, rank + K, ... of a sharded
    dataset, every K-th pair of an in-memory one."""
    if isinstance(data, nop.Dataset):
        if w.size == 1:
            return data
        index = np.arange(w.rank, len(data), w.size)
        part = nop.Dataset(**{a: getattr(data, a)[index] for a in nop.dataset.ARRAYS}, metadata=data.metadata)
        return Part(part, index, len(data))
    if w.size == 1:
        return data.load()
    mine = list(range(w.rank, len(data.shards), w.size))
    if not mine:
        raise SystemExit(f"train_fno.py: {len(data.shards)} shards for {w.size} ranks; write the data with more shards")
    parts = [data.shard(i) for i in mine]
    index = np.concatenate(
        [np.arange(int(data.shards[i]["first_pair"]), int(data.shards[i]["first_pair"]) + len(p)) for i, p in zip(mine, parts)]
    )
    return Part(nop.dataset.concatenate(parts, data.metadata), index, len(data))


def all_sum(values: list[float]) -> list[float]:
    """Element-wise sum over the ranks (float64)."""
    import torch.distributed as dist

    t = torch.tensor(values, dtype=torch.float64)
    dist.all_reduce(t)
    return t.tolist()


def all_max(value: float) -> float:
    import torch.distributed as dist

    t = torch.tensor([value], dtype=torch.float64)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return float(t[0])


def setup(args: argparse.Namespace) -> torch.device:
    """Seeds, threads and the device of one run."""
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(args.device)


class Split(NamedTuple):
    """The training and validation pairs, and the generator that shuffles the epochs."""

    train_in: list[torch.Tensor]
    train_y: torch.Tensor
    val_in: list[torch.Tensor]
    val_y: torch.Tensor
    generator: torch.Generator


def split(ds: nop.Dataset, args: argparse.Namespace) -> Split:
    """A seeded random split of the pairs into training and validation (--val-fraction)."""
    inputs, target = tensors(ds, args.case)
    gen = torch.Generator().manual_seed(args.seed)
    perm = torch.randperm(target.shape[0], generator=gen)
    n_val = max(1, int(round(args.val_fraction * target.shape[0])))
    val_idx, train_idx = perm[:n_val], perm[n_val:]
    return Split([t[train_idx] for t in inputs], target[train_idx], [t[val_idx] for t in inputs], target[val_idx], gen)


def split_part(part: Part, args: argparse.Namespace, w: World) -> Split:
    """`split` of the whole run, restricted to this rank's pairs: the same seeded
    permutation picks the validation pairs on every rank."""
    inputs, target = tensors(part.ds, args.case)
    gen = torch.Generator().manual_seed(args.seed)
    perm = torch.randperm(part.total, generator=gen)
    n_val = max(1, int(round(args.val_fraction * part.total)))
    is_val = torch.zeros(part.total, dtype=torch.bool)
    is_val[perm[:n_val]] = True
    local_val = is_val[torch.as_tensor(part.index)]
    val_idx, train_idx = torch.nonzero(local_val).flatten(), torch.nonzero(~local_val).flatten()
    # Each rank shuffles its own pairs, from its own stream.
    shuffle = torch.Generator().manual_seed(args.seed * 1_000_003 + w.rank + 1)
    return Split([t[train_idx] for t in inputs], target[train_idx], [t[val_idx] for t in inputs], target[val_idx], shuffle)


def fit_normalization_global(model, data: Split, case: int) -> None:
    """`fit_normalization` with the moments of the training pairs of every rank (float64)."""
    m, h = data.train_in[0], data.train_in[1]
    base = m if case == 2 else m[:, None, :]
    fits = [(model.norm_x, m), (model.norm_u, h)] + ([(model.norm_r, data.train_in[2])] if case == 1 else [])
    if getattr(model.cfg, "delay_input", False):
        fits.append((model.norm_d, data.train_in[2]))
    fits.append((model.norm_out, data.train_y - base))
    for norm, x in fits:
        flat = x.reshape(-1, x.shape[-1]).double()
        tot = all_sum([float(flat.shape[0]), *flat.sum(0).tolist()])
        count, mean = tot[0], torch.tensor(tot[1:], dtype=torch.float64) / tot[0]
        sq = torch.tensor(all_sum(((flat - mean) ** 2).sum(0).tolist()), dtype=torch.float64)
        norm.mean.copy_(mean.float())
        norm.std.copy_((sq / max(count - 1, 1)).sqrt().clamp_min(1e-8).float())


def build_model(args: argparse.Namespace, ds: nop.Dataset, data: Split) -> tuple[torch.nn.Module, fno.OperatorConfig]:
    """The operator with the paper's sizes under the command line's, normalisation fitted on the training split."""
    overrides = {k: getattr(args, k) for k in ARCHITECTURE_KEYS if getattr(args, k) is not None}
    history = ds.input_history.shape[1]
    # A system's states need not be [q, q̇]: state_dim from the data (0 keeps a robot's 2nv).
    states = 0 if "system" not in ds.metadata else int(ds.measurement.shape[1])
    delay_input = getattr(ds, "delay", None) is not None
    if getattr(args, "family", "fno") == "deeponet":
        if args.case != 2 or "modes" in overrides or states or delay_input:
            raise SystemExit(
                "train_fno.py: --family deeponet is a Case 2 operator of a robot (--case 2) under a constant delay and has no --modes"
            )
        dcfg = deeponet.DeepONetConfig(nv=ds.nv, history=history, horizon_points=ds.horizon.shape[1], **overrides)
        model = deeponet.build(dcfg)
        model.fit_normalization(*data.train_in, data.train_y)
        return model, dcfg
    ocfg = fno.paper_config(args.case, nv=ds.nv, state_dim=states, history=history, horizon_points=ds.horizon.shape[1], **overrides)
    if delay_input:
        ocfg.delay_input, ocfg.dt = True, float(ds.config.dt)
    if "grid" not in overrides:
        ocfg.grid = history
    model = fno.build(ocfg)
    model.fit_normalization(*data.train_in, data.train_y)
    return model, ocfg


class Progress:
    """Where training stands: what a checkpoint holds besides the model and the optimiser.
    (A plain class: tests load this script without registering it as a module, which dataclasses need.)"""

    def __init__(
        self,
        start_epoch: int = 0,
        best: float = float("inf"),
        best_state: dict | None = None,
        history: list[dict] | None = None,
        train_seconds: float = 0.0,
        resumes: list[dict] | None = None,
    ) -> None:
        self.start_epoch, self.best, self.best_state = start_epoch, best, best_state
        self.history = [] if history is None else history
        self.train_seconds = train_seconds
        # One entry per --resume: the epoch it continued from and the checkpoint it read (the card's training.resumes).
        self.resumes = [] if resumes is None else resumes
        self.stop_reason = "epochs"


# The options a resumed run must repeat: they decide the weights of every step (not --epochs,
# --max-minutes or --patience, which decide when training stops, nor where the output goes).
RESUME_KEYS = (
    "case",
    "family",
    "data",
    "n",
    "data_seed",
    "seed",
    "batch_size",
    "lr",
    "warmup",
    "weight_decay",
    "loss",
    "val_fraction",
    "width",
    "layers",
    "modes",
    "grid",
)


def checkpoint_digest(ck: dict) -> str:
    """sha256 over everything a checkpoint holds but its ``digest`` (tensors by dtype, shape and
    bytes): a bit flipped inside a tensor, which torch.load reads without a word, is refused."""
    import hashlib

    h = hashlib.sha256()

    def walk(x) -> None:
        if isinstance(x, torch.Tensor):
            t = x.detach().cpu().contiguous()
            h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
        elif isinstance(x, dict):
            h.update(b"{")
            for k in sorted(x, key=repr):
                h.update(repr(k).encode())
                walk(x[k])
            h.update(b"}")
        elif isinstance(x, (list, tuple)):
            h.update(b"[")
            for v in x:
                walk(v)
            h.update(b"]")
        else:
            h.update(repr(x).encode())

    walk({k: v for k, v in ck.items() if k != "digest"})
    return h.hexdigest()


def read_checkpoint(path: Path, device="cpu") -> dict:
    """A checkpoint's contents, checked: a missing, truncated or corrupt file is a
    `nop.NopIOError` naming it (never a model with a wrong number in it)."""
    from nop.errors import io_error

    try:
        data = path.read_bytes()
    except FileNotFoundError as e:
        raise io_error(path, "no checkpoint here (--resume continues one that a run with the same --out and --name wrote)") from e
    except OSError as e:
        raise io_error(path, f"cannot be read: {e}") from e
    try:
        ck = torch.load(io.BytesIO(data), map_location=device, weights_only=False)
    except Exception as e:  # torch and pickle raise many kinds on damaged bytes
        raise io_error(path, f"not a readable checkpoint (truncated or corrupt): {type(e).__name__}: {str(e)[:200]}") from e
    needed = ("model", "optimizer", "epoch", "best", "best_state", "history", "train_seconds", "torch_rng")
    if not isinstance(ck, dict) or any(k not in ck for k in needed):
        raise io_error(path, f"not a train_fno.py checkpoint (lacks {[k for k in needed if not isinstance(ck, dict) or k not in ck]})")
    if "digest" in ck and ck["digest"] != checkpoint_digest(ck):
        raise io_error(path, "its digest differs from its contents: corrupt (a bit flipped on disk or in transit)")
    return ck


def load_checkpoint(
    path: Path, model, opt, device, shuffle: torch.Generator | None = None, args: argparse.Namespace | None = None, w: World | None = None
) -> Progress:
    """Model, optimiser, progress, torch's RNG and the epochs' shuffle (this rank's, of `w`) from a
    checkpoint (--resume). A checkpoint of other options (`RESUME_KEYS`, the world size) is a
    `nop.ConfigError` naming the first that differs."""
    import hashlib

    from nop.errors import config_error, io_error

    ck = read_checkpoint(path, device)
    if args is not None:
        recorded = ck.get("args") or {}
        for key in RESUME_KEYS:
            if key in recorded and recorded[key] != getattr(args, key, None):
                raise config_error(
                    key,
                    getattr(args, key, None),
                    f"{recorded[key]!r}, the value of the run that wrote {path} (--resume continues that run)",
                )
    try:
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
    except (RuntimeError, ValueError, KeyError) as e:
        raise io_error(path, f"does not fit this model: {str(e)[:200]}") from e
    torch.set_rng_state(ck["torch_rng"])
    if shuffle is not None and "shuffle_rng" in ck:
        rank, size = (0, 1) if w is None else (w.rank, w.size)
        if len(ck["shuffle_rng"]) != size:
            raise config_error("world_size", size, f"{len(ck['shuffle_rng'])}, the ranks of the run that wrote {path}")
        shuffle.set_state(ck["shuffle_rng"][rank])
    resumes = [*ck.get("resumes", []), {"from_epoch": ck["epoch"] + 1, "checkpoint_sha256": hashlib.sha256(path.read_bytes()).hexdigest()}]
    return Progress(ck["epoch"] + 1, ck["best"], ck["best_state"], ck["history"], ck["train_seconds"], resumes)


def remove_stale_temporaries(path: Path) -> int:
    """Remove the temporary files a writer of `path` killed mid-write left beside it (nop's atomic
    writer names them ``.<name>.<pid>.<n>.tmp``), of processes that are gone; returns how many."""
    removed = 0
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        try:
            pid = int(tmp.name[len(path.name) + 2 :].split(".")[0])
            os.kill(pid, 0)
        except ProcessLookupError:
            tmp.unlink(missing_ok=True)
            removed += 1
        except (ValueError, PermissionError, OSError):
            pass  # not ours, or a live process's
    return removed


def save_checkpoint(
    path: Path,
    model,
    opt,
    epoch: int,
    progress: Progress,
    args: argparse.Namespace,
    ocfg: fno.OperatorConfig,
    shuffles: list[torch.Tensor] | None = None,
) -> None:
    """Everything --resume needs, written atomically (a kill meanwhile leaves the previous checkpoint);
    `shuffles`: every rank's shuffle generator state."""
    ck = {
        "model": model.state_dict(),
        "optimizer": opt.state_dict(),
        "epoch": epoch,
        "best": progress.best,
        "best_state": progress.best_state,
        "history": progress.history,
        "train_seconds": progress.train_seconds,
        "torch_rng": torch.get_rng_state(),
        "args": vars(args),
        "operator": ocfg.to_dict(),
        "resumes": progress.resumes,
    }
    if shuffles is not None:
        ck["shuffle_rng"] = list(shuffles)  # the epochs' shuffle: a resumed run draws the uninterrupted run's batches
    ck["digest"] = checkpoint_digest(ck)
    buf = io.BytesIO()
    torch.save(ck, buf)
    atomic_write_bytes(path, buf.getvalue())


def train_epoch(model, opt, data: Split, batch: int, case: int, device, set_lr=None) -> float:
    """One pass over the shuffled training split; the mean training loss. `set_lr(fraction)`
    sets the learning rate before each step, from the fraction of the epoch done."""
    model.train()
    order = torch.randperm(data.train_y.shape[0], generator=data.generator)
    total = 0.0
    steps = math.ceil(data.train_y.shape[0] / batch)
    done = 0
    for i in range(steps):
        if set_lr is not None and not set_lr(i / steps):
            break
        idx = order[i * batch : (i + 1) * batch]
        xs = [t[idx].to(device) for t in data.train_in]
        loss = loss_fn(model, xs, data.train_y[idx].to(device), case)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        total += float(loss.detach()) * idx.numel()
        done += idx.numel()
    return total / max(done, 1)


@torch.no_grad()
def validation_loss(model, data: Split, case: int, device, batch: int = 1024) -> float:
    """The training loss on the validation split (early stopping's figure)."""
    model.eval()
    y = data.val_y
    total = 0.0
    for s in range(0, y.shape[0], batch):
        xs = [t[s : s + batch].to(device) for t in data.val_in]
        total += float(loss_fn(model, xs, y[s : s + batch].to(device), case)) * y[s : s + batch].shape[0]
    return total / y.shape[0]


class Normalized(torch.nn.Module):
    """The operator's normalised output as `forward`: what DistributedDataParallel wraps
    (it synchronises the gradients of what runs through its own forward)."""

    def __init__(self, model) -> None:
        super().__init__()
        self.model = model

    def forward(self, *xs):
        return self.model.forward_normalized(*xs)


class Ddp(NamedTuple):
    """One rank's share of a DDP run: the wrapped model and every rank's training pairs."""

    module: torch.nn.Module
    counts: list[int]
    world: World


def make_ddp(model, data: Split, w: World, device) -> Ddp:
    import torch.distributed as dist
    from torch.nn.parallel import DistributedDataParallel

    counts: list = [None] * w.size
    dist.all_gather_object(counts, int(data.train_y.shape[0]))
    ids = [device.index] if device.type == "cuda" else None
    # The normalisation buffers are fixed and equal on every rank: no syncing at each forward.
    params = inspect.signature(DistributedDataParallel.__init__).parameters
    quiet = {"forward_sync_buffers": False} if "forward_sync_buffers" in params else {"broadcast_buffers": False}
    return Ddp(DistributedDataParallel(Normalized(model), device_ids=ids, **quiet), [int(c) for c in counts], w)


def train_epoch_ddp(model, opt, data: Split, batch: int, case: int, device, ddp: Ddp, set_lr=None) -> float:
    """`train_epoch` across the ranks: ⌈pairs / batch⌉ steps on every rank, each step's global
    batch of about `batch` pairs cut into the ranks' shares; each rank's loss is its sum of
    squares over the step's global pair count (times K, which DDP's gradient mean divides out),
    so the gradient is that of the global batch's mean loss. The global mean training loss."""
    model.train()
    counts, k = ddp.counts, ddp.world.size
    steps = math.ceil(sum(counts) / batch)
    sizes = [math.ceil(c / steps) for c in counts]
    mine = sizes[ddp.world.rank]
    order = torch.randperm(data.train_y.shape[0], generator=data.generator)
    per_pair = data.train_y[0].numel()
    total = 0.0
    done = 0
    for i in range(steps):
        if set_lr is not None and not set_lr(i / steps):
            break
        idx = order[i * mine : (i + 1) * mine]
        step_pairs = sum(max(0, min(sz, c - i * sz)) for sz, c in zip(sizes, counts))
        if step_pairs == 0:
            break  # every rank's share used up (the per-rank sizes round up): the same on every rank
        xs = [t[idx].to(device) for t in data.train_in]
        y = data.train_y[idx].to(device)
        base = xs[0] if case == 2 else xs[0][:, None, :]
        sse = weighted(model, (ddp.module(*xs) - model.norm_out.encode(y - base)) ** 2).sum()
        loss = sse * (k / (step_pairs * per_pair))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        total += float(sse.detach())
        done += idx.numel()
    sse_all, n_all = all_sum([total, float(done)])
    return sse_all / (max(n_all, 1.0) * per_pair)


@torch.no_grad()
def validation_loss_ddp(model, data: Split, case: int, device, batch: int = 1024) -> float:
    """`validation_loss` over every rank's validation pairs."""
    model.eval()
    y = data.val_y
    sse = 0.0
    for s in range(0, y.shape[0], batch):
        xs = [t[s : s + batch].to(device) for t in data.val_in]
        yb = y[s : s + batch].to(device)
        base = xs[0] if case == 2 else xs[0][:, None, :]
        sse += float(weighted(model, (model.forward_normalized(*xs) - model.norm_out.encode(yb - base)) ** 2).sum())
    sse_all, n_all = all_sum([sse, float(y.shape[0])])
    return sse_all / (n_all * y[0].numel())


def train_loop(
    args: argparse.Namespace, model, opt, data: Split, progress: Progress, batch: int, device, checkpoint, ddp: Ddp | None = None
) -> Progress:
    """Epochs from `progress.start_epoch` until --epochs, early stopping or the time budget;
    a checkpoint after each (`checkpoint(epoch, progress)`). Leaves the best weights in `model`.
    With `ddp`, the epochs run across the ranks and every rank counts the slowest rank's time,
    so that all take the same decisions."""
    say = speaker(args)
    since_best = 0 if not progress.history else len(progress.history) - 1 - int(np.argmin([h["val"] for h in progress.history]))
    for epoch in range(progress.start_epoch, args.epochs):
        e0 = time.perf_counter()
        lr = lr_at(args, epoch, progress.train_seconds)

        # Within an epoch the time is extrapolated from the epochs done (not read from the
        # clock), so that every DDP rank sets the same rate at every step.
        per_epoch = progress.train_seconds / epoch if epoch else 0.0

        def set_lr(fraction: float, epoch=epoch, per_epoch=per_epoch) -> bool:
            """Set the rate of the next step; False once the time budget is spent (the epoch ends there)."""
            rate = step_rate(args, epoch, fraction, progress.train_seconds, per_epoch)
            if rate is None:
                return False
            for group in opt.param_groups:
                group["lr"] = rate
            return True

        if ddp is None:
            train = train_epoch(model, opt, data, batch, args.case, device, set_lr)
            val = validation_loss(model, data, args.case, device)
            progress.train_seconds += time.perf_counter() - e0
        else:
            train = train_epoch_ddp(model, opt, data, batch, args.case, device, ddp, set_lr)
            val = validation_loss_ddp(model, data, args.case, device)
            progress.train_seconds += all_max(time.perf_counter() - e0)
        progress.history.append({"epoch": epoch, "train": train, "val": val, "lr": lr, "seconds": progress.train_seconds})
        if val < progress.best:
            progress.best, since_best = val, 0
            progress.best_state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
        else:
            since_best += 1
        say(epoch_line(args, epoch, train, val, lr, progress))
        checkpoint(epoch, progress)
        if since_best >= args.patience:
            progress.stop_reason = f"early stopping: no validation improvement in {args.patience} epochs"
            break
        if args.max_minutes and progress.train_seconds >= args.max_minutes * 60:
            progress.stop_reason = f"time budget of {args.max_minutes} min reached"
            break
    say(f"stopped: {progress.stop_reason}")
    model.load_state_dict(progress.best_state)
    model.eval()
    return progress


def epoch_line(args: argparse.Namespace, epoch: int, train: float, val: float, lr: float, progress: Progress) -> str:
    """The progress line of one epoch, with the time left (epochs or budget, whichever ends first)."""
    seconds = progress.train_seconds
    per_epoch = seconds / (epoch + 1)
    remaining = args.epochs - epoch - 1
    if args.max_minutes:
        remaining = min(remaining, max(0, int((args.max_minutes * 60 - seconds) / max(per_epoch, 1e-9))))
    return (
        f"epoch {epoch + 1:4d}/{args.epochs}  train {train:.3e}  val {val:.3e}  best {progress.best:.3e}  lr {lr:.2e}  "
        f"{seconds / 60:5.1f} min  ETA {remaining * per_epoch / 60:5.1f} min"
    )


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


def evaluate_all(
    args: argparse.Namespace,
    model,
    data: Split,
    cfg_sim: nop.Config,
    device,
    robot: nop.Robot | None,
    w: World | None = None,
    system: nop.Unicycle | None = None,
    data_options: dict | None = None,
) -> dict[str, dict]:
    """Metrics on the validation split and (--test-n) on fresh pairs of `robot` from --test-seed, with
    labels z-scored by the training split's statistics. Across ranks (DDP): the validation
    figures over every rank's pairs; the test set on rank 0 only."""
    label_std = label_std_of(data, w).to(device)
    reduce = None if w is None or w.size == 1 else lambda sums, worst: (all_sum(sums), all_max(worst))  # noqa: E731
    metrics = {"validation": evaluate(model, data.val_in, data.val_y, label_std, 1024, device, reduce)}
    if args.test_n > 0 and (w is None or w.rank == 0):
        # Fresh pairs of the training data's own distribution (its reference ranges, phases,
        # horizon and schedule), from at least 20 references when the reference varies.
        test = nop.dataset.fresh_pairs(cfg_sim, data_options or {}, args.test_n, args.test_seed, robot, system=system)
        te_in, te_y = tensors(test, args.case)
        metrics["test"] = {
            **evaluate(model, te_in, te_y, label_std, 1024, device),
            "n": args.test_n,
            "seed": args.test_seed,
            "stride": test.metadata["options"]["stride"],
            "rollouts": len(np.unique(test.rollout)),
        }
    return metrics


def weights_sha256(model) -> str:
    """sha256 of the model's parameters and buffers (the ranks' agreement check)."""
    import hashlib

    h = hashlib.sha256()
    for k, v in sorted(model.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def envelope_of(options: dict) -> dict:
    """The card's operating envelope (read by nop-core's ModelCard: the guard and `nop envelope`):
    the reference amplitudes and frequencies the training rollouts drew from."""
    return {"amplitude": list(options["amplitude_range"]), "frequency": list(options["frequency_range"])}


def model_card(
    args: argparse.Namespace,
    model,
    ocfg: fno.OperatorConfig,
    ds: nop.Dataset,
    data_source: dict,
    data_seconds: float,
    progress: Progress,
    metrics: dict,
    batch: int,
    device,
    distributed: dict | None = None,
) -> dict:
    """Everything about how the model was made, for the card beside the .onnx."""
    cfg_sim, history, points = ds.config, ds.input_history.shape[1], ds.horizon.shape[1]
    return {
        "name": model_name(args),
        "case": args.case,
        "operator": "M̂ (trajectory over the horizon)" if args.case == 1 else "P̂ (predictor P(0))",
        **({"system": ds.metadata["system"]} if "system" in ds.metadata else {"robot": ds.metadata["robot"]}),
        "dt": cfg_sim.dt,
        "delay": cfg_sim.delay,
        "delay_steps": history,
        "horizon": (points - 1) * cfg_sim.dt,
        "horizon_points": points,
        "architecture": {"class": type(model).__name__, **ocfg.to_dict(), "parameters": sum(p.numel() for p in model.parameters())},
        # A delay-input P̂: its history's N_max rows and the delay variation of its data (nop-core adds the padding).
        **(
            {"delay_input": {"max_delay_steps": history, "variation": cfg_sim.delay_variation}}
            if getattr(ocfg, "delay_input", False)
            else {}
        ),
        "envelope": envelope_of(ds.metadata["options"]),
        "dataset": {
            "source": data_source,
            "n": (distributed or {}).get("pairs", len(ds)),
            "config": ds.metadata["config"],
            "options": ds.metadata["options"],
            "seed": ds.metadata["seed"],
            "nop_version": ds.metadata.get("nop_version"),
            "git_commit": ds.metadata.get("git_commit"),
        },
        "training": {
            "recipe": {k: v for k, v in vars(args).items() if k not in ("quiet", "dry_run", "overwrite", "robot_name")},
            "batch_size": batch,
            "optimizer": "Adam",
            "schedule": f"linear warm-up {args.warmup:g} epochs, cosine to 0 over {args.epochs} epochs or {args.max_minutes} min, "
            "whichever ends first",
            "loss": "MSE of the normalised change from the measurement"
            + ("" if args.loss == "change" else ", channel-weighted to the z-scored MSE (--loss zscored)"),
            "epochs_run": len(progress.history),
            "stop_reason": progress.stop_reason,
            "best_validation_loss": progress.best,
            "train_seconds": progress.train_seconds,
            "data_seconds": data_seconds,
            "device": str(device),
            "torch": torch.__version__,
            "threads": torch.get_num_threads(),
            "world_size": 1,
            "resumes": progress.resumes,
            **(distributed or {}).get("training", {}),
        },
        "metrics": metrics,
        "metric_note": "zscored_mse: mean over samples and channels of ((prediction − label) / σ_label)², σ_label per channel "
        "on the training split (the paper's 'validation error'); relative_l2: ‖prediction − label‖ / ‖label‖; "
        "max_abs_error in rad or rad/s.",
        "hardware": {
            "cpu": provenance()["cpu"],
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "gpu": torch.cuda.get_device_name(0) if device.type == "cuda" else None,
        },
        "provenance": provenance(),
        "history": progress.history,
    }


def train(args: argparse.Namespace, ds, data_source: dict, data_seconds: float, robot: nop.Robot | None) -> int:
    """Train, evaluate and export one operator for `robot`, or the system the data record
    (across the ranks under torchrun)."""
    say = speaker(args)
    device = setup(args)
    w, device = init_distributed(device)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    total = len(ds.ds) if isinstance(ds, Part) else len(ds)
    if w.size == 1:
        say(f"data: {ds!r} ({data_seconds:.1f} s)")
        data = split(ds, args)
        model, ocfg = build_model(args, ds, data)
    else:
        part = ds if isinstance(ds, Part) else rank_part(ds, w)
        ds, total = part.ds, part.total
        say(f"data: {total} pairs, {len(ds)} on rank 0 of {w.size} ({data_seconds:.1f} s)")
        data = split_part(part, args, w)
        model, ocfg = build_model(args, ds, data)
        fit_normalization_global(model, data, args.case)
    set_loss_weights(model, label_std_of(data, w), args.loss)
    model.to(device)
    if model.loss_weights is not None:
        model.loss_weights = model.loss_weights.to(device)
    batch = args.batch_size or (256 if args.case == 2 else 128)
    opt = torch.optim.Adam(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    ckpt_path = out / f"{model_name(args)}.ckpt"
    if w.rank == 0:
        remove_stale_temporaries(ckpt_path)
    progress = Progress()
    if args.resume:
        progress = load_checkpoint(ckpt_path, model, opt, device, data.generator, args, w)
        say(f"resumed from {ckpt_path} at epoch {progress.start_epoch}")
    ddp = make_ddp(model, data, w, device) if w.size > 1 else None
    if args.compile:
        if ddp is not None:
            raise SystemExit("--compile: single-process training only (not under torchrun)")
        # A plain attribute, not a submodule: the checkpoint, the export and the card do not change.
        model.compiled_forward = torch.compile(model.forward_normalized)
    n_params = sum(p.numel() for p in model.parameters())
    say(f"case {args.case}: {type(model).__name__} {ocfg.to_dict()} — {n_params:,} parameters, batch {batch}, device {device}")
    if ddp is not None:
        say(f"DDP: {w.size} ranks, training pairs per rank {ddp.counts}")

    def checkpoint(epoch: int, progress: Progress) -> None:
        shuffles = [data.generator.get_state()]
        if w.size > 1:
            import torch.distributed as dist

            shuffles = [None] * w.size  # type: ignore[list-item]
            dist.all_gather_object(shuffles, data.generator.get_state())
        if w.rank == 0:
            save_checkpoint(ckpt_path, model, opt, epoch, progress, args, ocfg, shuffles)

    progress = train_loop(args, model, opt, data, progress, batch, device, checkpoint, ddp)
    system = nop.dataset.system_for(ds.metadata) if "system" in ds.metadata else None
    metrics = evaluate_all(args, model, data, ds.config, device, robot, w, system, ds.metadata.get("options"))
    digests = [weights_sha256(model)]
    if w.size > 1:
        import torch.distributed as dist

        digests = [None] * w.size  # type: ignore[list-item]
        dist.all_gather_object(digests, weights_sha256(model))
    say(json.dumps(metrics, indent=2))
    distributed = {"pairs": total, "training": {"world_size": w.size, "rank_weights_sha256": digests}}
    if w.size > 1:
        distributed["training"]["backend"] = "nccl" if device.type == "cuda" else "gloo"
        say(f"final weights on the {w.size} ranks: {'identical' if len(set(digests)) == 1 else 'DIFFERENT'} ({digests[0][:12]}…)")
    code = 0 if len(set(digests)) == 1 else 1
    if not args.no_export and w.rank == 0:
        model.cpu()
        onnx_path = export_onnx(model, out / f"{model_name(args)}.onnx")
        card = model_card(args, model, ocfg, ds, data_source, data_seconds, progress, metrics, batch, device, distributed)
        write_card(onnx_path, card)
        say(f"wrote {onnx_path} and {onnx_path.with_suffix('.json')}")
    if w.size > 1:
        import torch.distributed as dist

        dist.barrier()
    return code


def cli(argv: list[str] | None = None) -> int:
    """`main`, with a nop error (a damaged checkpoint, a full disk, ...) as one line and exit code 2."""
    try:
        return main(argv)
    except nop.NopError as e:
        print(f"train_fno.py: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(cli())
