"""Sharded datasets: runs too large for one in-memory array (`nop.Dataset.open`).

This module is the one definition of the format. A sharded dataset is a folder:

``shard-00000.npz``, ``shard-00001.npz``, ...
    Each a complete `nop.Dataset` file (`nop.dataset`'s ``nop-dataset/1``
    format: the same arrays, its own metadata with a ``"shard"`` entry), holding
    the pairs of a contiguous range of rollouts ``[start, end)`` of the run.
    Concatenated in order they are the run's arrays, bit for bit what
    `nop.rollouts` returns in memory for the same seed and n.

``manifest.json``
    Written last, atomically (temporary file, then rename), and only once
    every shard is on disk; a new run into the folder removes the old one
    first. A folder without it is an incomplete run and is refused. JSON:

    - ``format``: ``"nop-shards/1"``
    - ``n``: pairs in all; ``dtype``: ``"float64"`` or ``"float32"``
    - ``metadata``: the run's `Dataset.metadata` (configuration, options,
      seed, robot, backend, wall time, ...)
    - ``shards``: one entry per shard, in order: ``file``, ``rollouts``
      (``[start, end)``), ``first_pair``, ``pairs``, ``bytes``, ``sha256``
      (of the file's bytes).

`Dataset.open(folder)` reads the manifest and checks that every shard exists
with its size; each shard's sha256 is checked when it is read, so an edited or
missing shard is a `NopIOError` naming it, never silently wrong data.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from nop.config import Config, atomic_write_bytes
from nop.errors import config_error, io_error

FORMAT = "nop-shards/1"
MANIFEST = "manifest.json"
_SHARD = re.compile(r"^shard-\d{5,}\.npz$")


def shard_name(index: int) -> str:
    return f"shard-{index:05d}.npz"


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class ShardWriter:
    """Writes the shards of one run into `folder` in any order, then the manifest.

    Opening takes the folder's writer lock (`LOCK`, holding this process's pid:
    a second writer, in this process or another, fails at once with a
    ``NopIOError`` naming the folder and the writer; a lock whose process has
    died is stale and taken over), then removes an old manifest (so a killed
    run leaves a folder without one, which `Dataset.open` refuses) and the old
    shards; a folder holding anything else is refused. `finish` releases the lock."""

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise io_error(self.folder, "exists and is not a folder (a sharded dataset is a folder)")
        self.folder.mkdir(parents=True, exist_ok=True)
        self._lock = _take_lock(self.folder)
        entries = [p for p in self.folder.iterdir() if p.name != LOCK]
        foreign = [p.name for p in entries if p.name != MANIFEST and not _SHARD.match(p.name)]
        if foreign:
            self.release()
            raise io_error(self.folder, f"holds files that are not a nop sharded dataset's ({sorted(foreign)[:3]}); choose an empty folder")
        manifest = self.folder / MANIFEST
        if manifest.exists():
            manifest.unlink()
        for p in entries:
            if p.name != MANIFEST:
                p.unlink()
        self.entries: dict[int, dict[str, Any]] = {}

    def write(self, index: int, ds: Any, rollouts: tuple[int, int], first_pair: int) -> dict[str, Any]:
        """Write shard `index` (a `Dataset`) atomically; returns its manifest entry."""
        from nop.dataset import npz_bytes

        data = npz_bytes(ds)
        name = shard_name(index)
        atomic_write_bytes(self.folder / name, data)
        entry = {
            "file": name,
            "rollouts": [int(rollouts[0]), int(rollouts[1])],
            "first_pair": int(first_pair),
            "pairs": len(ds),
            "bytes": len(data),
            "sha256": sha256_bytes(data),
        }
        self.entries[index] = entry
        return entry

    def finish(self, metadata: dict[str, Any], count: int, dtype: str) -> Path:
        """The manifest, last and atomically; `count` shards must have been written."""
        if sorted(self.entries) != list(range(count)):
            missing = sorted(set(range(count)) - set(self.entries))
            raise io_error(self.folder, f"shards {missing[:5]} were not written; no manifest")
        shards = [self.entries[i] for i in range(count)]
        manifest = {"format": FORMAT, "n": sum(s["pairs"] for s in shards), "dtype": dtype, "metadata": metadata, "shards": shards}
        path = self.folder / MANIFEST
        atomic_write_bytes(path, json.dumps(manifest, indent=1).encode())
        self.release()
        return path

    def release(self) -> None:
        """Give the folder's writer lock back (idempotent)."""
        if self._lock is not None:
            self._lock.unlink(missing_ok=True)
            self._lock = None


LOCK = ".nop-writer.lock"
"""The writer lock of a sharded folder: JSON with the writer's pid, host and start time."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _take_lock(folder: Path) -> Path:
    """Create `folder/LOCK` exclusively; refuse a live writer's, take over a dead one's."""
    import socket
    import time

    path = folder / LOCK
    record = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "started": time.time()}).encode()
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                other = json.loads(path.read_text())
                pid, host = int(other["pid"]), str(other.get("host", ""))
            except (OSError, ValueError, KeyError, TypeError):
                pid, host = -1, ""  # being written this instant, or garbage: look again
                time.sleep(0.05)
                if path.exists() and time.time() - path.stat().st_mtime < 5.0:
                    continue
            same_host = host in ("", socket.gethostname())
            if pid > 0 and (not same_host or _alive(pid)):
                where = f"pid {pid}" + ("" if same_host else f" on {host}")
                raise io_error(
                    folder, f"another writer ({where}, lock {LOCK}) is writing this sharded dataset; wait for it or choose another folder"
                ) from None
            path.unlink(missing_ok=True)  # a dead writer's lock: stale
            continue
        with os.fdopen(fd, "wb") as f:
            f.write(record)
        return path
    raise io_error(folder, f"could not take the writer lock {LOCK}")


class ShardedDataset:
    """A sharded dataset read lazily: the manifest now, each shard when it is used.

    ``len(ds)``, ``ds.shard(i)`` (a `Dataset`), ``for part in ds`` (shard by
    shard), ``ds[a:b]`` (a `Dataset` of those pairs, reading only the shards
    they lie in), ``ds.load()`` (everything, eager), ``ds.to_torch(case)`` (a
    streaming ``IterableDataset``), ``ds.verify()`` (every sha256)."""

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        path = self.folder / MANIFEST
        if not self.folder.is_dir():
            raise io_error(self.folder, "no such folder (a sharded dataset is a folder with manifest.json)")
        if not path.exists():
            raise io_error(path, "missing: an incomplete run (the manifest is written last) or not a nop sharded dataset")
        try:
            manifest = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise io_error(path, f"not a readable manifest: {e}") from e
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            got = manifest.get("format") if isinstance(manifest, dict) else None
            raise io_error(path, f"format {got!r}; this nop reads {FORMAT!r}")
        try:
            shards = list(manifest["shards"])
            n = int(manifest["n"])
            if not shards:
                raise ValueError("no shards: a dataset holds at least one pair")
            metadata = dict(manifest["metadata"])
            if not isinstance(metadata.get("config"), dict):
                raise ValueError("metadata has no 'config' (the closed loop that made the data)")
            kind = "system" if "system" in metadata else "robot"
            if not isinstance(metadata.get(kind), dict) or not ("nv" in metadata[kind] or "state_dim" in metadata[kind]):
                raise ValueError(f"metadata has no {kind!r} record with its sizes")
            first = 0
            for s in shards:
                if not (isinstance(s, dict) and _SHARD.match(str(s["file"])) and int(s["first_pair"]) == first and int(s["pairs"]) > 0):
                    raise ValueError(f"shard entry {s!r} out of order or malformed")
                first += int(s["pairs"])
                str(s["sha256"]), int(s["bytes"])
            if first != n:
                raise ValueError(f"shards hold {first} pairs, the manifest says n = {n}")
        except (KeyError, TypeError, ValueError) as e:
            raise io_error(path, f"malformed manifest: {e}") from e
        for s in shards:
            f = self.folder / s["file"]
            if not f.is_file():
                raise io_error(f, "missing shard listed in the manifest")
            if f.stat().st_size != int(s["bytes"]):
                raise io_error(f, f"{f.stat().st_size} bytes, the manifest says {s['bytes']}: edited or truncated")
        self.manifest = manifest
        self.shards: list[dict[str, Any]] = shards
        self.metadata: dict[str, Any] = metadata
        self._n = n
        self._starts = np.array([int(s["first_pair"]) for s in shards] + [n], dtype=np.int64)

    def __len__(self) -> int:
        return self._n

    def __repr__(self) -> str:
        return f"ShardedDataset({str(self.folder)!r}, n={len(self)}, shards={len(self.shards)}, dtype={self.manifest.get('dtype')})"

    @property
    def config(self) -> Config:
        return Config.from_dict(self.metadata["config"])

    @property
    def nv(self) -> int:
        return int(self.metadata["robot"]["nv"])

    def shard(self, i: int) -> Any:
        """Shard `i` as a `Dataset`, after checking its sha256 against the manifest."""
        from nop.dataset import Dataset

        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < len(self.shards):
            raise config_error("i", i, f"a shard index in [0, {len(self.shards)})")
        s = self.shards[i]
        path = self.folder / s["file"]
        try:
            data = path.read_bytes()
        except FileNotFoundError as e:
            raise io_error(path, "missing shard listed in the manifest") from e
        except OSError as e:
            raise io_error(path, f"cannot be read: {e}") from e
        digest = sha256_bytes(data)
        if digest != s["sha256"]:
            raise io_error(path, f"sha256 {digest[:12]}… differs from the manifest's {str(s['sha256'])[:12]}…: edited or corrupt")
        ds = Dataset.from_npz_bytes(data, path)
        if len(ds) != int(s["pairs"]):
            raise io_error(path, f"{len(ds)} pairs, the manifest says {s['pairs']}")
        return ds

    def __iter__(self) -> Iterator[Any]:
        for i in range(len(self.shards)):
            yield self.shard(i)

    def __getitem__(self, key: slice) -> Any:
        """Pairs `key` (a slice with step 1) as a `Dataset`, reading only the shards they lie in."""
        from nop.dataset import concatenate

        if not isinstance(key, slice) or key.step not in (None, 1):
            raise config_error("key", key, "a slice with step 1 (ds[a:b]); iterate for shards")
        a, b, _ = key.indices(len(self))
        b = max(a, b)
        first = max(0, int(np.searchsorted(self._starts, a, side="right")) - 1)
        parts = []
        for i in range(first, len(self.shards)):
            lo, hi = int(self._starts[i]), int(self._starts[i + 1])
            if lo >= b:
                break
            parts.append(self.shard(i).slice(max(a, lo) - lo, min(b, hi) - lo))
        if not parts:
            return self.shard(0).slice(0, 0)
        return concatenate(parts, self.metadata)

    def load(self) -> Any:
        """Every shard in one in-memory `Dataset` (what the run would have returned)."""
        from nop.dataset import concatenate

        return concatenate(list(self), self.metadata)

    def verify(self) -> int:
        """Check every shard's sha256 (reading them all); returns the shard count."""
        for i in range(len(self.shards)):
            self.shard(i)
        return len(self.shards)

    def to_torch(self, case: int, dtype: Any = None, shuffle: bool = False, seed: int = 0, rank: int = 0, world_size: int = 1):
        """A streaming ``torch.utils.data.IterableDataset`` of the same samples as
        `Dataset.to_torch`, one shard in memory at a time. `shuffle` permutes the
        shards and the pairs within each (seeded by `seed` and the epoch,
        `set_epoch`); `rank` of `world_size` (DDP) and DataLoader workers read
        disjoint sets of shards. Imports torch only here."""
        from nop.torch_data import ShardStream

        return ShardStream(self, case, dtype, shuffle, seed, rank, world_size)
