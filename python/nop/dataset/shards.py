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

    - ``digest``: sha256 of the manifest's other fields (canonical JSON: sorted
      keys, no spaces), so that an edited or bit-flipped manifest is refused
      rather than read with a wrong number. Manifests without it (written
      before it existed) are read unchecked.

    The metadata's ``run`` is the run's identity (`run identity`, below).

While a run is under way (no manifest yet) the folder also holds:

``run.json``
    Written atomically before the first shard: ``format``
    (``"nop-shards-run/1"``), the run's ``identity`` (seed, ``n``, ``dtype``,
    ``shard_rollouts``, the robot's and plant's dynamics hashes, every
    ``config.*`` and ``options.*`` field, ``nop_version``), ``shards`` (the
    count) and ``resumes`` (one entry per resumed start).

``shard-00000.json``, ...
    One per completed shard, written atomically after the shard itself: its
    manifest entry. The record is the shard's commit point: a shard without
    one (killed between the two writes) is made again.

`finish` writes the manifest, then removes ``run.json`` and the records: a
finished folder is the shards and the manifest. A run started again with
``resume=True`` (`nop rollouts ... --resume`) checks that its identity equals
``run.json``'s (else a `ConfigError` naming the first field that differs), keeps
every shard whose size and sha256 equal its record, and makes the others again
(the shards' bytes depend only on the identity: they hold no time, thread count
or machine; those are in the manifest). Without ``resume`` a folder holding an
interrupted run is a `NopIOError` that says so; a finished one is replaced.

A ``manifest.json`` or ``run.json`` is nop's only when it is a JSON object with nop's
``format`` (``"nop-shards/1"``, ``"nop-shards-run/1"``): anything else (another tool's
file, or one that is not JSON) is a `NopIOError` naming it before anything in the folder
is removed or replaced, as any other file not a sharded dataset's is.

`Dataset.open(folder)` reads the manifest and checks that every shard exists
with its size; each shard's sha256 is checked when it is read, so an edited or
missing shard is a `NopIOError` naming it, never silently wrong data.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from nop import _core
from nop.config import Config, atomic_write_bytes
from nop.errors import NopError, config_error, io_error

if TYPE_CHECKING:
    from nop.dataset.format import RolloutOptions

FORMAT = "nop-shards/1"
MANIFEST = "manifest.json"
_SHARD = re.compile(r"^shard-\d{5,}\.npz$")


def shard_name(index: int) -> str:
    return f"shard-{index:05d}.npz"


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


RUN = "run.json"
"""The record of a run under way: its identity, written before the first shard."""
RUN_FORMAT = "nop-shards-run/1"
_RECORD = re.compile(r"^shard-(\d{5,})\.json$")
# The core's atomic writer's temporary files (`nop_core::io::write_atomic`): ".<name>.<pid>.<n>.tmp".
_TEMPORARY = re.compile(r"^\.(.+)\.\d+\.\d+\.tmp$")
# Metadata of one invocation, not of the data: in the manifest only, so that a shard's bytes
# depend on the run's identity alone (a resumed run's shards equal an uninterrupted run's).
VOLATILE = ("created", "wall_seconds", "threads", "git_commit", "python", "platform", "cpu", "cpu_count", "backend", "ray", "shards")


def record_name(index: int) -> str:
    return f"shard-{index:05d}.json"


def shard_metadata(base: dict[str, Any], index: int, rollouts: tuple[int, int], first_pair: int) -> dict[str, Any]:
    """A shard's own metadata: the run's, without what varies between invocations (`VOLATILE`)."""
    kept = {k: v for k, v in base.items() if k not in VOLATILE}
    return {**kept, "shard": {"index": int(index), "rollouts": [int(rollouts[0]), int(rollouts[1])], "first_pair": int(first_pair)}}


def manifest_digest(manifest: dict[str, Any]) -> str:
    """sha256 of the manifest's fields other than ``digest``, as canonical JSON."""
    rest = {k: v for k, v in manifest.items() if k != "digest"}
    return sha256_bytes(json.dumps(rest, sort_keys=True, separators=(",", ":")).encode())


class ShardWriter:
    """Writes the shards of one run into `folder` in any order, then the manifest.

    Opening takes the folder's writer lock (`LOCK`, holding this process's pid:
    a second writer, in this process or another, fails at once with a
    ``NopIOError`` naming the folder and the writer; a lock whose process has
    died is stale and taken over) and removes the temporary files a killed
    writer left. A folder holding anything but a sharded dataset's files is
    refused.

    `identity` (a flat dict of JSON values: what makes the run's bytes) is
    recorded in ``run.json`` before the first shard and in the manifest. A
    folder holding an interrupted run (shards or their records, no manifest)
    is refused unless `resume`; with `resume` the recorded identity must equal
    `identity` (a ``ConfigError`` naming the first field that differs), every
    shard whose record, size and sha256 agree is kept (`entries`) and the
    others are removed, to be made again (`todo`). A finished folder is
    replaced (its manifest removed first), or with `resume` kept as it is when
    every shard verifies (`complete`). `finish` releases the lock."""

    def __init__(
        self,
        folder: str | os.PathLike[str],
        identity: dict[str, Any] | None = None,
        resume: bool = False,
        layout: list[tuple[int, int, int, int]] | None = None,
    ) -> None:
        self.folder = Path(folder)
        # Each shard's (first rollout, end rollout, first pair, pairs): what a kept shard's entry must say.
        self.layout = None if layout is None else [tuple(int(x) for x in row) for row in layout]
        if self.folder.exists() and not self.folder.is_dir():
            raise io_error(self.folder, "exists and is not a folder (a sharded dataset is a folder)")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise io_error(self.folder, f"cannot be created: {e}") from e
        self._lock: Path | None = _take_lock(self.folder)
        self.identity = None if identity is None else json.loads(json.dumps(identity))
        self.entries: dict[int, dict[str, Any]] = {}
        self.kept = self.damaged = 0
        self.complete = False
        self._resumes: list[dict[str, Any]] = []
        try:
            self._open(bool(resume))
        except BaseException:
            self.release()
            raise

    def _open(self, resume: bool) -> None:
        for p in self.folder.iterdir():
            m = _TEMPORARY.match(p.name)
            if m and (m.group(1) in (MANIFEST, RUN) or _SHARD.match(m.group(1)) or _RECORD.match(m.group(1))):
                p.unlink(missing_ok=True)  # a killed writer's: we hold the lock, so no writer is alive
        entries = [p for p in self.folder.iterdir() if p.name != LOCK]
        names = {p.name for p in entries}
        foreign = [n for n in names if n not in (MANIFEST, RUN) and not _SHARD.match(n) and not _RECORD.match(n)]
        if foreign:
            raise io_error(self.folder, f"holds files that are not a nop sharded dataset's ({sorted(foreign)[:3]}); choose an empty folder")
        # Before anything is removed or replaced: a manifest.json or run.json is nop's only with nop's marker.
        for name, marker in ((MANIFEST, FORMAT), (RUN, RUN_FORMAT)):
            if name in names:
                _check_own(self.folder / name, marker)
        finished = MANIFEST in names
        # An interrupted run: shards or records without a manifest (a run.json alone holds no work to lose).
        interrupted = not finished and any(_SHARD.match(n) or _RECORD.match(n) for n in names)
        if interrupted and not resume:
            done = sum(1 for n in names if _RECORD.match(n))
            raise io_error(
                self.folder,
                f"holds an interrupted run ({done} shards complete, no {MANIFEST}): finish it with resume=True "
                "(nop rollouts ... --resume), or remove the folder to start over",
            )
        if resume and (finished or interrupted) and self.identity is not None:
            self._resume(finished)
            if self.complete:
                return
        else:
            if finished:
                (self.folder / MANIFEST).unlink()  # first: a killed run leaves no manifest that lies
            for p in entries:
                if p.name != MANIFEST:
                    p.unlink(missing_ok=True)
        if self.identity is not None:
            self._write_run(None if self.layout is None else len(self.layout))

    def _resume(self, finished: bool) -> None:  # noqa: C901 — one check per recorded field, each its own ConfigError
        """Check the recorded identity; keep the shards that verify, remove the others."""
        if finished:
            path = self.folder / MANIFEST
            manifest = _read_json(path, "manifest")
            meta = manifest.get("metadata") if isinstance(manifest, dict) else None
            recorded = meta.get("run") if isinstance(meta, dict) else None
            if not isinstance(recorded, dict):
                raise io_error(path, "records no run identity (metadata.run): cannot check that it is the same run; remove the folder")
            shards = manifest.get("shards")
            listed = dict(enumerate(shards)) if isinstance(shards, list) else {}
            count: int | None = len(listed)
            # A manifest edited since (its digest): its verified shards are kept, it is written again.
            manifest_damaged = manifest.get("digest") != manifest_digest(manifest)
        else:
            path = self.folder / RUN
            if not path.exists():
                raise io_error(self.folder, f"holds shards but no {RUN} (the run's identity): cannot resume it; remove the folder")
            run = _read_json(path, "run record")
            if not isinstance(run, dict) or run.get("format") != RUN_FORMAT or not isinstance(run.get("identity"), dict):
                raise io_error(path, f"not a run record of format {RUN_FORMAT!r}")
            recorded, count = run["identity"], run.get("shards")
            self._resumes = list(run["resumes"]) if isinstance(run.get("resumes"), list) else []
            manifest_damaged = False
            listed = {}
            for p in self.folder.iterdir():
                m = _RECORD.match(p.name)
                if m:
                    try:
                        listed[int(m.group(1))] = _read_json(p, "shard record")
                    except NopError:
                        self.damaged += 1  # a record is written atomically: damaged on disk since; made again
        _compare(self.identity, recorded, self.folder)
        for i, entry in sorted(listed.items()):
            if self._verified(i, entry):
                self.entries[i] = entry
            else:
                self.damaged += 1
        if self.layout is not None:
            count = len(self.layout)
        if finished and not manifest_damaged and self.damaged == 0 and len(self.entries) == count:
            self.complete = True
            return
        kept_pairs = sum(int(e["pairs"]) for e in self.entries.values())
        self._resumes.append(
            {"kept_shards": len(self.entries), "kept_pairs": kept_pairs, "damaged_shards": self.damaged, "at": time.time()}
        )
        if finished:
            self._write_run(count)
            for i, entry in self.entries.items():
                atomic_write_bytes(self.folder / record_name(i), json.dumps(entry).encode())
            (self.folder / MANIFEST).unlink()
        kept = {self.entries[i]["file"] for i in self.entries} | {record_name(i) for i in self.entries} | {RUN}
        for p in self.folder.iterdir():
            if p.name not in kept and p.name != LOCK:
                p.unlink(missing_ok=True)
        self.kept = len(self.entries)

    def _verified(self, index: int, entry: Any) -> bool:
        """Whether shard `index` is on disk as its record says (name, size, sha256)."""
        try:
            if not isinstance(entry, dict) or entry.get("file") != shard_name(index):
                return False
            if self.layout is not None:
                if index >= len(self.layout):
                    return False
                a, b, first, pairs = self.layout[index]
                if (entry["rollouts"], entry["first_pair"], entry["pairs"]) != ([a, b], first, pairs):
                    return False
            path = self.folder / entry["file"]
            return path.is_file() and path.stat().st_size == int(entry["bytes"]) and sha256_bytes(path.read_bytes()) == entry["sha256"]
        except (OSError, KeyError, TypeError, ValueError):
            return False

    def _write_run(self, count: int | None = None) -> None:
        record = {"format": RUN_FORMAT, "identity": self.identity, "shards": count, "resumes": self._resumes}
        atomic_write_bytes(self.folder / RUN, json.dumps(record, indent=1).encode())

    def todo(self, count: int) -> list[int]:
        """The shards of a run of `count` still to be written."""
        return [i for i in range(count) if i not in self.entries]

    def write(self, index: int, ds: Any, rollouts: tuple[int, int], first_pair: int) -> dict[str, Any]:
        """Write shard `index` (a `Dataset`) atomically, then its record; returns its manifest entry."""
        from nop.dataset.format import npz_bytes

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
        if self.identity is not None:
            atomic_write_bytes(self.folder / record_name(index), json.dumps(entry).encode())
        self.entries[index] = entry
        return entry

    def finish(self, metadata: dict[str, Any], count: int, dtype: str) -> Path:
        """The manifest, last and atomically; `count` shards must have been written. Then
        the run record and the shard records are removed."""
        if sorted(self.entries) != list(range(count)):
            missing = sorted(set(range(count)) - set(self.entries))
            raise io_error(self.folder, f"shards {missing[:5]} were not written; no manifest")
        shards = [self.entries[i] for i in range(count)]
        if self.identity is not None:
            metadata = {**metadata, "run": self.identity}
            if self._resumes:
                metadata["resumed"] = self._resumes
        manifest = {"format": FORMAT, "n": sum(s["pairs"] for s in shards), "dtype": dtype, "metadata": metadata, "shards": shards}
        manifest["digest"] = manifest_digest(manifest)
        path = self.folder / MANIFEST
        atomic_write_bytes(path, json.dumps(manifest, indent=1).encode())
        for i in range(count):
            (self.folder / record_name(i)).unlink(missing_ok=True)
        (self.folder / RUN).unlink(missing_ok=True)
        self.release()
        return path

    def release(self) -> None:
        """Give the folder's writer lock back (idempotent)."""
        if self._lock is not None:
            self._lock.unlink(missing_ok=True)
            self._lock = None


def _check_own(path: Path, marker: str) -> None:
    """A `NopIOError` unless `path` is a JSON object whose ``format`` is `marker`: a file nop
    wrote, and so may replace or remove. Another tool's ``manifest.json`` or ``run.json`` (or
    one nop cannot read) is left as it is."""
    try:
        record = json.loads(path.read_bytes())
        fmt = record.get("format") if isinstance(record, dict) else None
    except (OSError, UnicodeDecodeError, ValueError):
        fmt = "unreadable"
    if fmt != marker:
        shown = "unreadable JSON" if fmt == "unreadable" else f"format {fmt!r}"
        raise io_error(
            path,
            f"was not written by nop ({shown}, not {marker!r}): nop replaces or removes only its own files; "
            "choose another folder, or move the file away",
        )


def _read_json(path: Path, what: str) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise io_error(path, f"not a readable {what}: {e}") from e


def _compare(mine: dict[str, Any] | None, recorded: dict[str, Any], folder: Path) -> None:
    """A `ConfigError` naming the first field of the run's identity that differs from the recorded one."""
    mine = mine or {}
    for key in list(mine) + [k for k in recorded if k not in mine]:
        if mine.get(key) != recorded.get(key):
            raise config_error(
                key,
                mine.get(key),
                f"{recorded.get(key)!r}, the value the run in {folder} was started with (resume=True finishes that same run; "
                "a different run needs another folder)",
            )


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
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(record)
        except OSError as e:  # a full disk: no empty lock left behind
            path.unlink(missing_ok=True)
            raise io_error(path, f"cannot write the writer lock: {e}") from e
        return path
    raise io_error(folder, f"could not take the writer lock {LOCK}")


class ShardedDataset:
    """A sharded dataset read lazily: the manifest now, each shard when it is used.

    ``len(ds)``, ``ds.shard(i)`` (a `Dataset`), ``for part in ds`` (shard by
    shard), ``ds[a:b]`` (a `Dataset` of those pairs, reading only the shards
    they lie in), ``ds.load()`` (everything, eager), ``ds.to_torch(case)`` (a
    streaming ``IterableDataset``), ``ds.verify()`` (every sha256)."""

    def __init__(self, folder: str | os.PathLike[str]) -> None:  # noqa: C901 — the manifest's every field checked where it is read, each its own error
        self.folder = Path(folder)
        path = self.folder / MANIFEST
        if not self.folder.is_dir():
            raise io_error(self.folder, "no such folder (a sharded dataset is a folder with manifest.json)")
        if not path.exists():
            if (self.folder / RUN).exists():
                raise io_error(path, "missing: an incomplete run, interrupted (finish it with resume=True, nop rollouts ... --resume)")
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
        # nop writes every manifest with its digest: one without (its key damaged too) is refused as well.
        if "digest" not in manifest:
            raise io_error(path, "it has no digest: edited or corrupt (nop writes every manifest with the sha256 of its content)")
        if manifest["digest"] != manifest_digest(manifest):
            raise io_error(path, "its digest differs from its content: edited or corrupt (a run's manifest is written once, by nop)")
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
        from nop.dataset.format import Dataset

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
        from nop.dataset.format import concatenate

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
        from nop.dataset.format import concatenate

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


def shard_ranges(options: RolloutOptions, config: Config, shard_rollouts: int | None = None) -> list[tuple[int, int]]:
    """The run's rollouts cut into consecutive ranges of `shard_rollouts` (default: about 2 000 pairs each)."""
    count, per = options.rollout_count(config), options.pairs_per_rollout(config)
    if shard_rollouts is None:
        shard_rollouts = max(1, round(2000 / per))
    if isinstance(shard_rollouts, bool) or not isinstance(shard_rollouts, (int, np.integer)) or shard_rollouts < 1:
        raise config_error("shard_rollouts", shard_rollouts, "a positive number of rollouts per shard")
    return [(a, min(a + int(shard_rollouts), count)) for a in range(0, count, int(shard_rollouts))]


def run_identity(
    config: Config, options: RolloutOptions, seed: int, nominal: _core.Robot, plant: _core.Robot | None, float32: bool, ranges: list
) -> dict[str, Any]:
    """What makes a sharded run's bytes, flat (the fields a resumed run must repeat, `nop.dataset.shards`)."""
    identity: dict[str, Any] = {
        "seed": int(seed),
        "n": int(options.n_pairs),
        "dtype": "float32" if float32 else "float64",
        "shard_rollouts": int(ranges[0][1] - ranges[0][0]),
        "robot.name": nominal.name,
        "robot.dynamics_hash": nominal.dynamics_hash,
        "plant.dynamics_hash": None if plant is None else plant.dynamics_hash,
    }
    identity.update({f"config.{k}": v for k, v in config.to_dict().items()})
    identity.update({f"options.{k}": v for k, v in options.to_dict().items() if k != "n_pairs"})
    identity["nop_version"] = _core.__version__
    return identity


def shard_layout(options: RolloutOptions, config: Config, ranges: list[tuple[int, int]]) -> list[tuple[int, int, int, int]]:
    """Each shard's (first rollout, end rollout, first pair, pairs)."""
    rows, first = [], 0
    for a, b in ranges:
        pairs = options.range_pairs(config, a, b)
        rows.append((a, b, first, pairs))
        first += pairs
    return rows
