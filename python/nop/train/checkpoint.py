"""Checkpoints: where training stands (`Progress`), written atomically with a digest,
read back verified, and resumed only with the options that decide the weights."""

from __future__ import annotations

import io
import os
from pathlib import Path

import torch

from nop.config import atomic_write_bytes
from nop.operators import fno
from nop.train.distributed import World
from nop.train.options import FnoTrainOptions


class Progress:
    """Where training stands: what a checkpoint holds besides the model and the optimiser.
    A checkpoint stores its fields, not the object."""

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
    # Every checkpoint is written with its digest: one without (its key damaged too) is refused as well.
    if "digest" not in ck:
        raise io_error(path, "it has no digest: corrupt or not written by nop (every checkpoint carries the sha256 of its contents)")
    if ck["digest"] != checkpoint_digest(ck):
        raise io_error(path, "its digest differs from its contents: corrupt (a bit flipped on disk or in transit)")
    return ck


def load_checkpoint(
    path: Path, model, opt, device, shuffle: torch.Generator | None = None, args: FnoTrainOptions | None = None, w: World | None = None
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
    args: FnoTrainOptions,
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
