"""`nop.Config` (the closed-loop parameters) and atomic writes.

`Config` is nop-core's `SimConfig`: its fields, units, defaults, checks and
its TOML/YAML/JSON forms are defined once, in Rust. ``Config.describe()``
lists them; ``Config(delay=0.1)`` and ``config.replace(...)`` make new ones
(unknown or ill-typed fields raise ``ConfigError`` naming the field).

`atomic_write_bytes` writes through the core's atomic writer and defers a
SIGTERM that arrives meanwhile until the file is complete.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from nop import _core

Config = _core.Config


def override(config: Config, noise_std: float | Sequence[float] | None = None, **fields: Any) -> Config:
    """`config` with the keyword arguments of the high-level API applied:
    fields given as None are left alone; `noise_std` is σ for q and q̇ alike,
    or a pair (σ_q, σ_q̇)."""
    changes = {k: v for k, v in fields.items() if v is not None}
    if noise_std is not None:
        sq, sv = (noise_std, noise_std) if not isinstance(noise_std, (tuple, list)) else tuple(noise_std)
        changes.update(noise_std_q=sq, noise_std_v=sv)
    return config.replace(**changes) if changes else config


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """`atomic_write_bytes` of UTF-8 text."""
    atomic_write_bytes(path, text.encode())


class _Terminated(BaseException):
    """SIGTERM arrived during an atomic write: terminate once it is done."""


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write through a temporary file in the same folder, then rename (the
    core's writer): readers see the old file or the new one. A folder that
    cannot be written is a `NopIOError` naming it. A SIGTERM meanwhile takes
    effect after the write, so it never leaves a temporary file behind."""
    with sigterm_deferred():
        _core.write_atomic(Path(path), bytes(data))


@contextlib.contextmanager
def sigterm_deferred() -> Iterator[None]:
    """A SIGTERM during the block takes effect after it (in the main thread; elsewhere it is
    left alone): the writes of nop's files and bags (`nop.logs.write`) finish, or clean up,
    before the process ends."""
    terminated: list[bool] = []
    previous = _defer_sigterm(terminated)
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous[0])
        if terminated:
            os.kill(os.getpid(), signal.SIGTERM)


def _defer_sigterm(flag: list[bool]):
    """Record SIGTERM instead of dying, for the duration of a write (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    try:
        return (signal.signal(signal.SIGTERM, lambda signum, frame: flag.append(True)),)
    except (ValueError, OSError):
        return None
