"""PyTorch bridge for `nop.Dataset` (the only module of nop.dataset that imports torch)."""

from __future__ import annotations

from typing import Any

FLOAT_DTYPES = ("float32", "float64", "float16", "bfloat16")


def torch_dtype(dtype: Any) -> Any:
    """`dtype` as a torch floating dtype: None (float32), a torch dtype, one of
    `FLOAT_DTYPES` by name, or the NumPy float type of the same name; anything else is a
    ``ConfigError`` naming ``dtype``."""
    import torch

    from nop.errors import config_error

    if dtype is None:
        return torch.float32
    if isinstance(dtype, torch.dtype):
        if not dtype.is_floating_point:
            raise config_error("dtype", dtype, f"a floating dtype: one of {FLOAT_DTYPES}")
        return dtype
    try:
        import numpy as np

        name = np.dtype(dtype).name if not isinstance(dtype, str) else dtype
    except (TypeError, ValueError):
        name = None
    if name not in FLOAT_DTYPES:
        raise config_error("dtype", dtype, f"None, a torch floating dtype, or one of {FLOAT_DTYPES} (by name or NumPy type)")
    return getattr(torch, name)


def to_tensor_dataset(ds: Any, case: int, dtype: Any = None):
    """Case 2: (measurement, input_history) → prediction; Case 1: (measurement,
    input_history, reference) → horizon. Tensors share memory with the arrays
    when the dtype allows."""
    try:
        import torch
    except ImportError as e:  # pragma: no cover - exercised only without torch
        raise ImportError("Dataset.to_torch needs PyTorch: pip install torch") from e
    from torch.utils.data import TensorDataset

    dtype = torch_dtype(dtype)
    t = lambda a: torch.as_tensor(a).to(dtype)  # noqa: E731
    if case == 2:
        if getattr(ds, "delay", None) is not None:
            return TensorDataset(t(ds.measurement), t(ds.input_history), t(ds.delay[:, None]), t(ds.prediction))
        return TensorDataset(t(ds.measurement), t(ds.input_history), t(ds.prediction))
    if case == 1:
        return TensorDataset(t(ds.measurement), t(ds.input_history), t(ds.reference), t(ds.horizon))
    from nop.errors import config_error

    raise config_error("case", case, "1 (trajectory operator M̂) or 2 (predictor operator P̂)")


def _tensors(ds: Any, case: int, dtype: Any) -> tuple:
    import torch

    t = lambda a: torch.as_tensor(a).to(dtype)  # noqa: E731
    if case == 2:
        if getattr(ds, "delay", None) is not None:
            return t(ds.measurement), t(ds.input_history), t(ds.delay[:, None]), t(ds.prediction)
        return t(ds.measurement), t(ds.input_history), t(ds.prediction)
    return t(ds.measurement), t(ds.input_history), t(ds.reference), t(ds.horizon)


def shard_stream_class():
    """`ShardStream`, defined on first use (torch is imported only here)."""
    global _SHARD_STREAM
    if _SHARD_STREAM is not None:
        return _SHARD_STREAM
    import numpy as np
    from torch.utils.data import IterableDataset, get_worker_info

    class ShardStream(IterableDataset):
        """The samples of `Dataset.to_torch` from a `ShardedDataset`, one shard in
        memory at a time. Rank `rank` of `world_size` reads shards rank, rank +
        world_size, ...; DataLoader workers split those further. With `shuffle`,
        the shard order and the pairs within each shard are permuted, seeded by
        (seed, epoch); `set_epoch(e)` before each epoch, as with DistributedSampler."""

        def __init__(self, sharded: Any, case: int, dtype: Any, shuffle: bool, seed: int, rank: int, world_size: int) -> None:
            from nop.errors import config_error

            if case not in (1, 2):
                raise config_error("case", case, "1 (trajectory operator M̂) or 2 (predictor operator P̂)")
            if not (isinstance(world_size, int) and world_size >= 1 and isinstance(rank, int) and 0 <= rank < world_size):
                raise config_error("rank", rank, f"an integer in [0, world_size) with world_size ≥ 1 (got world_size {world_size})")
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise config_error("seed", seed, "an integer ≥ 0")
            self.sharded, self.case, self.dtype = sharded, case, torch_dtype(dtype)
            self.shuffle, self.seed, self.rank, self.world_size, self.epoch = shuffle, seed, rank, world_size, 0

        def set_epoch(self, epoch: int) -> None:
            self.epoch = int(epoch)

        def shards(self) -> list[int]:
            """The shards this rank (and DataLoader worker) reads, in reading order."""
            count = len(self.sharded.shards)
            order = np.arange(count)
            if self.shuffle:
                order = np.random.default_rng([self.seed, self.epoch]).permutation(count)
            mine = order[self.rank :: self.world_size]
            info = get_worker_info()
            if info is not None:
                mine = mine[info.id :: info.num_workers]
            return [int(i) for i in mine]

        def __iter__(self):
            for i in self.shards():
                tensors = _tensors(self.sharded.shard(i), self.case, self.dtype)
                n = tensors[0].shape[0]
                idx = np.random.default_rng([self.seed, self.epoch, i]).permutation(n) if self.shuffle else range(n)
                for j in idx:
                    yield tuple(t[j] for t in tensors)

        def __len__(self) -> int:
            return sum(int(self.sharded.shards[i]["pairs"]) for i in self.shards())

    _SHARD_STREAM = ShardStream
    return ShardStream


_SHARD_STREAM: Any = None


def ShardStream(sharded: Any, case: int, dtype: Any, shuffle: bool, seed: int, rank: int, world_size: int) -> Any:  # noqa: N802
    """A `ShardStream` (see `shard_stream_class`)."""
    return shard_stream_class()(sharded, case, dtype, shuffle, seed, rank, world_size)
