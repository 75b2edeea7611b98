"""The training loop: the learning-rate schedule, epochs single-process and under DDP,
early stopping and the time budget, and the evaluation with `nop.metrics`."""

from __future__ import annotations

import inspect
import math
import time
from typing import NamedTuple

import numpy as np
import torch

import nop
from nop.metrics import SIGMA_TRAINING_UNBIASED, ErrorSums
from nop.train.checkpoint import Progress
from nop.train.data import Split, label_std_of, tensors
from nop.train.distributed import World, all_max, all_sum, speaker
from nop.train.model import loss_fn, weighted
from nop.train.options import FnoTrainOptions


def lr_at(args: FnoTrainOptions, epoch: float, seconds: float) -> float:
    """Linear warm-up, then cosine to zero over the epochs or the time budget, whichever ends
    first. `epoch` counts fractions (the rate is set at every optimiser step), so that a large
    dataset run for few epochs gets the same schedule shape as a small one run for many."""
    if epoch < args.warmup:
        return args.lr * (epoch + 1) / (args.warmup + 1) if args.warmup >= 1 else args.lr * max(epoch, 1e-3) / args.warmup
    progress = (epoch - args.warmup) / max(1, args.epochs - args.warmup)
    if args.max_minutes:
        progress = max(progress, seconds / (args.max_minutes * 60))
    return args.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def step_rate(args: FnoTrainOptions, epoch: int, fraction: float, seconds_before: float, per_epoch: float) -> float | None:
    """The rate of the step `fraction` of the way through `epoch`, which began after
    `seconds_before` of training and takes about `per_epoch` seconds; None once the time
    budget is spent (the first step of an epoch always runs)."""
    seconds = seconds_before + fraction * per_epoch
    if args.max_minutes and fraction > 0 and seconds >= args.max_minutes * 60:
        return None
    return lr_at(args, epoch + fraction, seconds)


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


def train_loop(  # noqa: PLR0913 — the run's model, optimiser, data and state, and its checkpoint hook
    args: FnoTrainOptions, model, opt, data: Split, progress: Progress, batch: int, device, checkpoint, ddp: Ddp | None = None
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


def epoch_line(args: FnoTrainOptions, epoch: int, train: float, val: float, lr: float, progress: Progress) -> str:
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


@torch.no_grad()
def evaluate(model, inputs, target, label_std, batch: int, device, reduce=None) -> dict[str, float]:
    """`nop.metrics`' figures on labels z-scored with `label_std` (the training labels' σ, the
    paper's figure): z-scored MSE, relative L2 error, max abs error in physical units.
    `reduce(sums, worst)` combines the partial figures of every rank (DDP)."""
    model.eval()
    sums = ErrorSums()
    for start in range(0, target.shape[0], batch):
        xs = [t[start : start + batch].to(device) for t in inputs]
        sums.add(model(*xs), target[start : start + batch].to(device), label_std)
    return sums.result(reduce)


def evaluate_all(  # noqa: PLR0913 — the run's model and data, and the test set's source (robot or system, its options)
    args: FnoTrainOptions,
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
    metrics: dict = {
        "sigma": SIGMA_TRAINING_UNBIASED,
        "validation": evaluate(model, data.val_in, data.val_y, label_std, 1024, device, reduce),
    }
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
