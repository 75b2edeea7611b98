#!/usr/bin/env python
"""Train the Case 1 (M̂) and/or Case 2 (P̂) Fourier Neural Operators and export them to ONNX.

    python training/train_fno.py                                  # both, the shipped recipe, into out/train/
    python training/train_fno.py --dry-run                        # what that would do, and how long it takes
    python training/train_fno.py --case 2 --out my_models/        # one operator; data from nop.rollouts
    python training/train_fno.py --case 1 --data data/xarm6.npz --out my_models/
    python training/train_fno.py --case 2 --data data.npz --out models/  # a dataset of your robot: its URDF from the data
    python training/train_fno.py --case 2 --urdf my_arm.urdf --out models/  # generate the data for your robot

With no arguments it trains both operators with the recipe of the shipped
models (read from their model cards: sizes, learning rate, time budget,
threads) on the paper's data (20 000 pairs, generated once), and writes to
out/train/. It never replaces an existing model: writing over one (such as
the shipped models in models/) needs --overwrite. `--recipe paper` starts
from the paper's hyperparameters instead.

Seeded (torch, numpy, split); per-channel normalisation fitted on the training
split and baked into the export; Adam with a warm-up + cosine schedule;
early stopping on validation; a progress line per epoch; checkpoints every
epoch that `--resume` continues from; CPU by default, a GPU when present.

Reports on the held-out split and on a fresh test set from another seed:
MSE on z-scored labels (the paper's figure), relative L2 error and max error in
physical units; writes `<name>.onnx` and its model card `<name>.json`.
"""

from __future__ import annotations

import argparse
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
from nop import fno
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
    p.add_argument("--dry-run", action="store_true", help="print the plan (cases, recipe, data, output, time budget) and stop")
    p.add_argument("--overwrite", action="store_true", help="allow replacing existing models in --out")
    p.add_argument("--data", default=None, help="a nop dataset (.npz); default: generate --n pairs with nop.rollouts")
    p.add_argument(
        "--urdf",
        default=None,
        help="the robot's URDF (default: the one the --data dataset records, else the bundled xArm6); "
        "with --data it must have the dataset's dynamics",
    )
    p.add_argument("--robot", choices=("xarm6",), default=None, help="the bundled robot (the default without --urdf)")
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
    p.add_argument("--warmup", type=int, default=5, help="warm-up epochs")
    p.add_argument("--patience", type=int, default=60, help="early stopping: epochs without validation improvement")
    p.add_argument("--weight-decay", type=float, default=0.0)
    p.add_argument("--val-fraction", type=float, default=0.2)
    p.add_argument("--seed", type=int, default=0, help="torch/numpy/split seed")
    p.add_argument("--width", type=int, default=None)
    p.add_argument("--layers", type=int, default=None)
    p.add_argument("--modes", type=int, default=None)
    p.add_argument("--grid", type=int, default=None, help="FNO grid points (divides N; default N)")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: all cores)")
    p.add_argument("--resume", action="store_true", help="continue from <out>/<name>.ckpt")
    p.add_argument("--no-export", action="store_true")
    p.add_argument("--quiet", action="store_true")
    return p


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
    "val_fraction",
    "seed",
    "width",
    "layers",
    "modes",
    "grid",
    "threads",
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
        p.set_defaults(**shipped_recipe(case))
        args = p.parse_args(argv)
    return args


def tensors(ds: nop.Dataset, case: int) -> tuple[list[torch.Tensor], torch.Tensor]:
    f = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
    inputs = [f(ds.measurement), f(ds.input_history)]
    if case == 1:
        inputs.append(f(ds.reference))
        return inputs, f(ds.horizon)
    return inputs, f(ds.prediction)


@torch.no_grad()
def evaluate(model, inputs, target, label_std, batch: int, device) -> dict[str, float]:
    """MSE on labels z-scored with the training labels' statistics (the paper's figure),
    relative L2 error, max abs error in physical units; and the loss the optimiser sees."""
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
    return {"zscored_mse": se / count, "relative_l2": math.sqrt(l2_err / l2_ref), "max_abs_error": worst}


def loss_fn(model, xs, y, case: int) -> torch.Tensor:
    """MSE of the network's normalised output against the normalised change from the measurement."""
    out = model.forward_normalized(*xs)
    base = xs[0] if case == 2 else xs[0][:, None, :]
    return torch.mean((out - model.norm_out.encode(y - base)) ** 2)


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
    for args in plans:
        args.robot_name = model_stem(robot)
    say(plan_text(plans))
    for args in plans:
        refuse_overwrite(args)
    if first.dry_run:
        return 0
    for args in plans:
        ds, data_source, data_seconds = load_data(args, cache, robot)
        code = train(args, ds, data_source, data_seconds, robot)
        if code:
            return code
    return 0


def model_name(args: argparse.Namespace) -> str:
    return args.name or f"{getattr(args, 'robot_name', 'xarm6')}_case{args.case}"


def resolve_robot(args: argparse.Namespace, cache: dict) -> nop.Robot:
    """--urdf, or the robot the --data dataset records, or the bundled xArm6; with both
    --urdf and --data, the URDF must have the dataset's dynamics."""
    if args.urdf and args.robot:
        raise SystemExit("train_fno.py: give --urdf or --robot, not both")
    robot = nop.Robot.from_urdf(args.urdf) if args.urdf else None
    if args.data:
        ds, _, _ = load_data(args, cache, robot)
        recorded = ds.metadata["robot"].get("dynamics_hash")
        if robot is None:
            robot = ds.robot()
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
        if args.data:
            ds = nop.Dataset.load(args.data)
            source = {"path": str(args.data)}
        else:
            robot = robot or nop.Robot.xarm6()
            config = nop.Config.paper_data().for_robot(robot)
            ds = nop.rollouts(n=args.n, seed=args.data_seed, robot=robot, config=config, progress=not args.quiet)
            source = {"generated": True, "n": args.n, "seed": args.data_seed}
        cache[key] = (ds, source, time.perf_counter() - t0)
    return cache[key]


def lr_at(args: argparse.Namespace, epoch: int, seconds: float) -> float:
    """Linear warm-up, then cosine to zero over the epochs or the time budget, whichever ends first."""
    if epoch < args.warmup:
        return args.lr * (epoch + 1) / (args.warmup + 1)
    progress = (epoch - args.warmup) / max(1, args.epochs - args.warmup)
    if args.max_minutes:
        progress = max(progress, seconds / (args.max_minutes * 60))
    return args.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def speaker(args: argparse.Namespace):
    return (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))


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


def build_model(args: argparse.Namespace, ds: nop.Dataset, data: Split) -> tuple[torch.nn.Module, fno.OperatorConfig]:
    """The operator with the paper's sizes under the command line's, normalisation fitted on the training split."""
    overrides = {k: getattr(args, k) for k in ("width", "layers", "modes", "grid") if getattr(args, k) is not None}
    history = ds.input_history.shape[1]
    ocfg = fno.paper_config(args.case, nv=ds.nv, history=history, horizon_points=ds.horizon.shape[1], **overrides)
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
    ) -> None:
        self.start_epoch, self.best, self.best_state = start_epoch, best, best_state
        self.history = [] if history is None else history
        self.train_seconds = train_seconds
        self.stop_reason = "epochs"


def load_checkpoint(path: Path, model, opt, device) -> Progress:
    """Model, optimiser, progress and torch's RNG from a checkpoint (--resume)."""
    if not path.exists():
        raise SystemExit(f"--resume: no checkpoint at {path}")
    ck = torch.load(path, map_location=device, weights_only=False)
    model.load_state_dict(ck["model"])
    opt.load_state_dict(ck["optimizer"])
    torch.set_rng_state(ck["torch_rng"])
    return Progress(ck["epoch"] + 1, ck["best"], ck["best_state"], ck["history"], ck["train_seconds"])


def save_checkpoint(path: Path, model, opt, epoch: int, progress: Progress, args: argparse.Namespace, ocfg: fno.OperatorConfig) -> None:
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
    }
    buf = io.BytesIO()
    torch.save(ck, buf)
    atomic_write_bytes(path, buf.getvalue())


def train_epoch(model, opt, data: Split, batch: int, case: int, device) -> float:
    """One pass over the shuffled training split; the mean training loss."""
    model.train()
    order = torch.randperm(data.train_y.shape[0], generator=data.generator)
    total = 0.0
    for i in range(math.ceil(data.train_y.shape[0] / batch)):
        idx = order[i * batch : (i + 1) * batch]
        xs = [t[idx].to(device) for t in data.train_in]
        loss = loss_fn(model, xs, data.train_y[idx].to(device), case)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        total += float(loss.detach()) * idx.numel()
    return total / data.train_y.shape[0]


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


def train_loop(args: argparse.Namespace, model, opt, data: Split, progress: Progress, batch: int, device, checkpoint) -> Progress:
    """Epochs from `progress.start_epoch` until --epochs, early stopping or the time budget;
    a checkpoint after each (`checkpoint(epoch, progress)`). Leaves the best weights in `model`."""
    say = speaker(args)
    since_best = 0 if not progress.history else len(progress.history) - 1 - int(np.argmin([h["val"] for h in progress.history]))
    for epoch in range(progress.start_epoch, args.epochs):
        e0 = time.perf_counter()
        lr = lr_at(args, epoch, progress.train_seconds)
        for group in opt.param_groups:
            group["lr"] = lr
        train = train_epoch(model, opt, data, batch, args.case, device)
        val = validation_loss(model, data, args.case, device)
        progress.train_seconds += time.perf_counter() - e0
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


def evaluate_all(args: argparse.Namespace, model, data: Split, cfg_sim: nop.Config, device, robot: nop.Robot) -> dict[str, dict]:
    """Metrics on the validation split and (--test-n) on fresh pairs of `robot` from --test-seed,
    with labels z-scored by the training split's statistics."""
    label_std = data.train_y.reshape(-1, data.train_y.shape[-1]).std(0).clamp_min(1e-8).to(device)
    metrics = {"validation": evaluate(model, data.val_in, data.val_y, label_std, 1024, device)}
    if args.test_n > 0:
        test = nop.rollouts(n=args.test_n, seed=args.test_seed, config=cfg_sim, robot=robot, progress=False)
        te_in, te_y = tensors(test, args.case)
        metrics["test"] = {**evaluate(model, te_in, te_y, label_std, 1024, device), "n": args.test_n, "seed": args.test_seed}
    return metrics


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
) -> dict:
    """Everything about how the model was made, for the card beside the .onnx."""
    cfg_sim, history, points = ds.config, ds.input_history.shape[1], ds.horizon.shape[1]
    return {
        "name": model_name(args),
        "case": args.case,
        "operator": "M̂ (trajectory over the horizon)" if args.case == 1 else "P̂ (predictor P(0))",
        "robot": ds.metadata["robot"],
        "dt": cfg_sim.dt,
        "delay": cfg_sim.delay,
        "delay_steps": history,
        "horizon": (points - 1) * cfg_sim.dt,
        "horizon_points": points,
        "architecture": {"class": type(model).__name__, **ocfg.to_dict(), "parameters": sum(p.numel() for p in model.parameters())},
        "dataset": {
            "source": data_source,
            "n": len(ds),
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
            "schedule": f"linear warm-up {args.warmup} epochs, cosine to 0 over {args.epochs} epochs or {args.max_minutes} min, "
            "whichever ends first",
            "loss": "MSE of the normalised change from the measurement",
            "epochs_run": len(progress.history),
            "stop_reason": progress.stop_reason,
            "best_validation_loss": progress.best,
            "train_seconds": progress.train_seconds,
            "data_seconds": data_seconds,
            "device": str(device),
            "torch": torch.__version__,
            "threads": torch.get_num_threads(),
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


def train(args: argparse.Namespace, ds: nop.Dataset, data_source: dict, data_seconds: float, robot: nop.Robot) -> int:
    """Train, evaluate and export one operator."""
    say = speaker(args)
    device = setup(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    say(f"data: {ds!r} ({data_seconds:.1f} s)")
    data = split(ds, args)
    model, ocfg = build_model(args, ds, data)
    model.to(device)
    batch = args.batch_size or (256 if args.case == 2 else 128)
    opt = torch.optim.Adam(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    ckpt_path = out / f"{model_name(args)}.ckpt"
    progress = Progress()
    if args.resume:
        progress = load_checkpoint(ckpt_path, model, opt, device)
        say(f"resumed from {ckpt_path} at epoch {progress.start_epoch}")
    n_params = sum(p.numel() for p in model.parameters())
    say(f"case {args.case}: {type(model).__name__} {ocfg.to_dict()} — {n_params:,} parameters, batch {batch}, device {device}")

    def checkpoint(epoch: int, progress: Progress) -> None:
        save_checkpoint(ckpt_path, model, opt, epoch, progress, args, ocfg)

    progress = train_loop(args, model, opt, data, progress, batch, device, checkpoint)
    metrics = evaluate_all(args, model, data, ds.config, device, robot)
    say(json.dumps(metrics, indent=2))
    if args.no_export:
        return 0
    model.cpu()
    onnx_path = export_onnx(model, out / f"{model_name(args)}.onnx")
    write_card(onnx_path, model_card(args, model, ocfg, ds, data_source, data_seconds, progress, metrics, batch, device))
    say(f"wrote {onnx_path} and {onnx_path.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
