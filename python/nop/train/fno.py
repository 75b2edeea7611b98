"""Train the Case 1 (M̂) and/or Case 2 (P̂) Fourier Neural Operators and export them to ONNX.
`--family deeponet` trains a Case 2 DeepONet (`nop.operators.deeponet`) instead, with the same data,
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
import json
import sys
from collections.abc import Sequence
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

import nop
import nop.arguments
from nop.operators.export import export_onnx, model_stem, write_card
from nop.train.card import envelope_of as envelope_of
from nop.train.card import model_card, model_name, weights_sha256
from nop.train.checkpoint import RESUME_KEYS as RESUME_KEYS
from nop.train.checkpoint import Progress, load_checkpoint, remove_stale_temporaries, save_checkpoint
from nop.train.checkpoint import checkpoint_digest as checkpoint_digest
from nop.train.checkpoint import read_checkpoint as read_checkpoint
from nop.train.data import Split as Split
from nop.train.data import label_std_of, load_data, recorded_system, resolve_robot, split, split_part
from nop.train.data import tensors as tensors
from nop.train.distributed import Part, init_distributed, rank_part, speaker, world
from nop.train.distributed import World as World
from nop.train.distributed import all_max as all_max
from nop.train.distributed import all_sum as all_sum
from nop.train.loop import Ddp as Ddp
from nop.train.loop import Normalized as Normalized
from nop.train.loop import epoch_line as epoch_line
from nop.train.loop import evaluate as evaluate
from nop.train.loop import evaluate_all, make_ddp, train_loop
from nop.train.loop import lr_at as lr_at
from nop.train.loop import step_rate as step_rate
from nop.train.loop import train_epoch as train_epoch
from nop.train.loop import train_epoch_ddp as train_epoch_ddp
from nop.train.loop import validation_loss as validation_loss
from nop.train.loop import validation_loss_ddp as validation_loss_ddp
from nop.train.model import build_model, fit_normalization_global, set_loss_weights
from nop.train.model import loss_fn as loss_fn
from nop.train.model import weighted as weighted
from nop.train.options import ARCHITECTURE_KEYS as ARCHITECTURE_KEYS
from nop.train.options import FAMILIES, FnoTrainOptions, TrainResult, shipped_recipe
from nop.train.options import RECIPE_KEYS as RECIPE_KEYS


def parser() -> argparse.ArgumentParser:
    """The flags of `FnoTrainOptions`, their defaults read from it; ``--case both``, ``--recipe``
    (the command line starts from the shipped recipe) and ``--dry-run`` are the command line's."""
    d = FnoTrainOptions()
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
        default=d.family,
        help="fno (default) or deeponet (Case 2 only; its own sizes: --width 256, --layers 3, --grid 20 history bins, "
        "unless given; the shipped recipe's other options apply)",
    )
    p.add_argument("--dry-run", action="store_true", help="print the plan (cases, recipe, data, output, time budget) and stop")
    p.add_argument("--overwrite", action="store_true", default=d.overwrite, help="allow replacing existing models in --out")
    p.add_argument(
        "--data", default=d.data, help="a nop dataset (.npz, or a sharded folder); default: generate --n pairs with nop.rollouts"
    )
    p.add_argument(
        "--urdf",
        default=d.urdf,
        help="the robot's URDF (default: the one the --data dataset records, else the bundled xArm6); "
        "with --data it must have the dataset's dynamics",
    )
    p.add_argument("--robot", choices=("xarm6",), default=d.robot, help="the bundled robot (the default without --urdf)")
    p.add_argument(
        "--lock",
        action="append",
        default=d.lock,
        type=nop.arguments.lock_argument,
        metavar="NAME[=VALUE]",
        help="hold joint NAME of --urdf fixed at VALUE (default 0), as `nop rollouts --lock`; repeatable "
        "(with --data the dataset's record says which joints are locked)",
    )
    p.add_argument("--n", type=int, default=d.n, help=f"pairs to generate when --data is not given (default {d.n})")
    p.add_argument("--data-seed", type=int, default=d.data_seed, help="seed of the generated training data")
    p.add_argument("--test-n", type=int, default=d.test_n, help="pairs in the fresh test set (another seed); 0 to skip")
    p.add_argument("--test-seed", type=int, default=d.test_seed)
    p.add_argument("--out", default=d.out, help="output folder (default out/train; the shipped models live in models/)")
    p.add_argument("--name", default=d.name, help="file stem (default <robot name>_case<case>, what nop demo --models looks for)")
    p.add_argument("--epochs", type=int, default=d.epochs)
    p.add_argument("--max-minutes", type=float, default=d.max_minutes, help="stop after this much training time")
    p.add_argument("--batch-size", type=int, default=d.batch_size, help="default 256 (case 2) / 128 (case 1), as the paper")
    p.add_argument("--lr", type=float, default=d.lr, help="peak learning rate (the paper: 5e-4)")
    p.add_argument("--warmup", type=float, default=d.warmup, help="warm-up epochs (fractions allowed: the rate is set at every step)")
    p.add_argument("--patience", type=int, default=d.patience, help="early stopping: epochs without validation improvement")
    p.add_argument("--weight-decay", type=float, default=d.weight_decay)
    p.add_argument(
        "--loss",
        choices=("change", "zscored"),
        default=d.loss,
        help="change (default, the shipped recipe): MSE of the change from the measurement, every channel "
        "normalised alike; zscored: the same with channel weights that make it the z-scored MSE (the metric)",
    )
    p.add_argument("--val-fraction", type=float, default=d.val_fraction)
    p.add_argument("--seed", type=int, default=d.seed, help="torch/numpy/split seed")
    for size in ("width", "layers", "modes"):
        p.add_argument(f"--{size}", type=int, default=getattr(d, size))
    p.add_argument("--grid", type=int, default=d.grid, help="FNO grid points (divides N; default N)")
    p.add_argument("--device", default=d.device, help="auto, cpu or cuda")
    p.add_argument("--threads", type=int, default=d.threads, help="torch CPU threads (default: all cores)")
    p.add_argument(
        "--compile",
        action="store_true",
        default=d.compile,
        help="train through torch.compile (about 1.5x the pairs per second on one CPU thread; "
        "the first steps compile for about half a minute, inside the time budget)",
    )
    p.add_argument("--resume", action="store_true", default=d.resume, help="continue from <out>/<name>.ckpt")
    p.add_argument("--no-export", action="store_true", default=d.no_export)
    p.add_argument("--quiet", action="store_true", default=d.quiet)
    return p


def parse(argv: list[str] | None = None, case: int | None = None) -> FnoTrainOptions:
    """Options for one case (default: the first --case names): the command line over the chosen
    recipe's defaults (``--recipe shipped``: `shipped_recipe`; ``paper``: `FnoTrainOptions`')."""
    p = parser()
    args = p.parse_args(argv)
    if case is None:
        case = 2 if args.case == "both" else int(args.case)
    if args.recipe == "shipped":
        p.set_defaults(**shipped_recipe(case, args.family))
        args = p.parse_args(argv)
    given = {f.name: getattr(args, f.name) for f in fields(FnoTrainOptions) if hasattr(args, f.name)}
    return FnoTrainOptions(**{**given, "case": case})


def main(argv: list[str] | None = None) -> int:
    """``train_fno.py``: flags → `FnoTrainOptions` (one per case), `fit_cases`; the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    first = parser().parse_args(argv)
    cases = (2, 1) if first.case == "both" else (int(first.case),)
    results = fit_cases([parse(argv, case) for case in cases], dry_run=first.dry_run)
    return next((r.exit_code for r in results if r.exit_code), 0)


def fit(options: FnoTrainOptions) -> TrainResult:
    """Train, evaluate and export one operator (`nop.train.fit_fno`)."""
    return fit_cases([options])[0]


def fit_cases(plans: Sequence[FnoTrainOptions], dry_run: bool = False) -> list[TrainResult]:
    """Train the operators `plans` one after the other on the same data (generated once when
    none is given): the plan printed, every output checked against ``overwrite`` before any
    training; with `dry_run` nothing more. Stops after a run whose ranks' weights differ."""
    first = plans[0]
    say = speaker(first)
    cache: dict = {}
    robot = resolve_robot(first, cache)
    system = recorded_system(first, cache)
    robot_name = system.name if system is not None else model_stem(robot or nop.Robot.xarm6())
    plans = [replace(o, robot_name=o.robot_name or robot_name) for o in plans]
    for options in plans:
        if system is not None and options.case != 2:
            raise SystemExit(f"train_fno.py: the {system.name} dataset trains case 2 (P̂) only")
    say(plan_text(plans))
    for options in plans:
        refuse_overwrite(options)
    if dry_run:
        return []
    results: list[TrainResult] = []
    try:
        for options in plans:
            ds, data_source, data_seconds = load_data(options, cache, robot)
            results.append(train(options, ds, data_source, data_seconds, robot))
            if results[-1].exit_code:
                break
    finally:
        if world().size > 1 and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
    return results


def plan_text(plans: Sequence[FnoTrainOptions]) -> str:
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


def refuse_overwrite(args: FnoTrainOptions) -> None:
    """Never replace an existing model (the shipped ones above all) unless --overwrite."""
    target = Path(args.out) / f"{model_name(args)}.onnx"
    if target.exists() and not args.overwrite and not args.no_export:
        raise SystemExit(f"train_fno.py: {target} exists; pass --overwrite to replace it, or choose another --out")


def setup(args: FnoTrainOptions) -> torch.device:
    """Seeds, threads and the device of one run."""
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(args.device)


def train(args: FnoTrainOptions, ds, data_source: dict, data_seconds: float, robot: nop.Robot | None) -> TrainResult:  # noqa: PLR0915 — one operator's run in order: data, model, resume, loop, evaluation, export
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

            shuffles = [None] * w.size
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
    distributed: dict[str, Any] = {"pairs": total, "training": {"world_size": w.size, "rank_weights_sha256": digests}}
    if w.size > 1:
        distributed["training"]["backend"] = "nccl" if device.type == "cuda" else "gloo"
        say(f"final weights on the {w.size} ranks: {'identical' if len(set(digests)) == 1 else 'DIFFERENT'} ({digests[0][:12]}…)")
    onnx_path: Path | None = None
    card: dict[str, Any] | None = None
    if not args.no_export and w.rank == 0:
        model.cpu()
        onnx_path = export_onnx(model, out / f"{model_name(args)}.onnx")
        card = model_card(args, model, ocfg, ds, data_source, data_seconds, progress, metrics, batch, device, distributed)
        write_card(onnx_path, card)
        say(f"wrote {onnx_path} and {onnx_path.with_suffix('.json')}")
    if w.size > 1:
        import torch.distributed as dist

        dist.barrier()
    return TrainResult(
        name=model_name(args),
        model=onnx_path,
        card=card,
        metrics=metrics,
        epochs_run=len(progress.history),
        stop_reason=progress.stop_reason,
        train_seconds=progress.train_seconds,
        weights_agree=len(set(digests)) == 1,
    )


def cli(argv: list[str] | None = None) -> int:
    """`main`, with a nop error (a damaged checkpoint, a full disk, ...) as one line and exit code 2."""
    try:
        return main(argv)
    except nop.NopError as e:
        print(f"train_fno.py: error: {e}", file=sys.stderr)
        return 2
