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
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

import nop
import nop.arguments
from nop.export import export_onnx, model_stem, write_card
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
from nop.train.model import ARCHITECTURE_KEYS, FAMILIES, build_model, fit_normalization_global, set_loss_weights
from nop.train.model import loss_fn as loss_fn
from nop.train.model import weighted as weighted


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
        type=nop.arguments.lock_argument,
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
        args.robot_name = system.name if system is not None else model_stem(robot or nop.Robot.xarm6())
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


def setup(args: argparse.Namespace) -> torch.device:
    """Seeds, threads and the device of one run."""
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(args.device)


def train(args: argparse.Namespace, ds, data_source: dict, data_seconds: float, robot: nop.Robot | None) -> int:  # noqa: PLR0915 — one operator's run in order: data, model, resume, loop, evaluation, export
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
