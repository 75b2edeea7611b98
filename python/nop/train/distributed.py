"""torchrun's process group for training: this process's place in it (`World`), the
collectives the global recipe needs (sums and maxima over ranks), and the rank's part of
the pairs. Without torchrun the world is one process and nothing here communicates."""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np
import torch

import nop
from nop.train.options import FnoTrainOptions


class World(NamedTuple):
    """The torchrun process group of this run: size 1 and rank 0 without torchrun."""

    size: int
    rank: int
    local_rank: int


def world() -> World:
    """torchrun's WORLD_SIZE, RANK and LOCAL_RANK (1, 0, 0 when not launched by it)."""
    env = os.environ
    return World(int(env.get("WORLD_SIZE", "1")), int(env.get("RANK", "0")), int(env.get("LOCAL_RANK", "0")))


def speaker(args: FnoTrainOptions):
    """print, or nothing with --quiet and on every torchrun rank but 0."""
    return (lambda *a: None) if args.quiet or world().rank != 0 else (lambda *a: print(*a, flush=True))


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
    indices: np.ndarray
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
