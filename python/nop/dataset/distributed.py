"""Rollouts on a Ray cluster (`nop.rollouts(..., backend="ray")`, `nop rollouts --ray`).

Ray is an optional extra (``pip install nop[distributed]``), imported only
here and only when this backend runs. The run is cut into tasks of whole
rollouts (`nop.dataset.shard_ranges`); each task generates its range with the
core's ``rollout_range`` (rollout i seeded from (seed, i)), so the result is the
local backend's bit for bit whatever the cluster. Tasks that fail or whose
worker dies are retried by Ray (``max_retries``); at most two tasks per CPU
are in flight, so the driver and the object store hold a few shards at a time.
With `out` the driver writes each shard as it arrives and the manifest last
(`nop.dataset.shards`); without, it returns one in-memory `Dataset`.

Faults: a task whose worker process dies (killed, out of memory, its node
gone) is run again on another worker, up to `RETRIES` times; as a task is a
pure function of (config, options, seed, rollout range), the retried shard has
the same bytes. A driver that dies takes the run with it, but every shard it
wrote is kept: the same command with ``resume=True`` (``--resume``) makes only
the others (`nop.dataset.shards`).
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from nop import _core
from nop.config import Config
from nop.errors import config_error

RETRIES = 3

RAY_CONNECT_TIMEOUT = 30.0
"""Seconds a cluster address (``host:port``, ``ray://host:port``) has to answer before
``ray.init`` is called: to accept a connection and to answer as a gRPC server does (Ray's
head and its client server are gRPC). An address that does not is a ConfigError on
``ray_address`` naming it (Ray itself would retry for minutes). ``None``, ``"auto"`` and
``"local"`` are Ray's to resolve."""

# The HTTP/2 client preface and an empty SETTINGS frame: a gRPC server answers with its SETTINGS.
_HTTP2_HELLO = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
_HTTP2_SETTINGS = 4


def check_reachable(address: str | None, timeout: float = RAY_CONNECT_TIMEOUT) -> None:
    """A TCP connection to the cluster's head at `address` that answers as a gRPC server
    (an HTTP/2 SETTINGS frame) within `timeout` s, else a ConfigError on ``ray_address``
    naming it; a malformed address is one too."""
    if address is None or address in ("", "auto", "local"):
        return
    target = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = target.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise config_error(
            "ray_address", address, "host:port of a Ray cluster's head (e.g. 10.0.0.1:6379), ray://host:port, 'auto' or None"
        )
    deadline = time.monotonic() + timeout
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout) as conn:
            conn.settimeout(max(deadline - time.monotonic(), 0.001))
            conn.sendall(_HTTP2_HELLO)
            answer = _read_at_most(conn, 9, deadline)
    except OSError as e:
        reason = "no answer" if isinstance(e, TimeoutError) else (e.strerror or str(e))
        raise config_error(
            "ray_address", address, f"a reachable Ray cluster: {host}:{port} did not accept a connection within {timeout:g} s ({reason})"
        ) from None
    if len(answer) < 9 or answer[3] != _HTTP2_SETTINGS:
        heard = "nothing" if not answer else repr(answer[:16])
        raise config_error(
            "ray_address",
            address,
            f"a Ray cluster's head: {host}:{port} accepted a connection but did not answer as Ray's gRPC server does "
            f"within {timeout:g} s (it sent {heard}); is this the head's GCS port (6379 by default)?",
        )


def _read_at_most(conn: socket.socket, n: int, deadline: float) -> bytes:
    """Up to `n` bytes from `conn` before `deadline` (fewer when it closes or falls silent)."""
    data = b""
    while len(data) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        conn.settimeout(left)
        try:
            chunk = conn.recv(n - len(data))
        except TimeoutError:
            break
        if not chunk:
            break
        data += chunk
    return data


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as e:
        raise ImportError("backend='ray' needs Ray: pip install 'nop[distributed]' (or pip install ray)") from e
    return ray


def generate_range(
    nominal: _core.Robot,
    plant: _core.Robot | None,
    config: Config,
    options: Any,
    seed: int,
    rollout_range: tuple[int, int],
    float32: bool,
    threads: int | None,
) -> dict:
    """One task: the arrays of rollouts `rollout_range` of a robot's run. The robots
    arrive pickled as their exact description (`Robot.to_wire`: URDF-built, locked,
    with payloads or any modification) and are rebuilt here, their dynamics_hash checked."""
    start, end = rollout_range
    return _core.rollouts(nominal, config, options, seed, threads, float32, None, plant=plant, rollout_range=(start, end))


def generate_system_range(
    system: _core.Unicycle, config: Config, options: Any, seed: int, rollout_range: tuple[int, int], float32: bool, threads: int | None
) -> dict:
    """One task: the arrays of rollouts `rollout_range` of a system's run (`nop.rollouts(system=...)`)."""
    start, end = rollout_range
    arrays = _core.rollouts_system(system, config, options, seed, threads, float32, None, rollout_range=(start, end))
    arrays.pop("system")
    return arrays


@dataclass(frozen=True)
class RayRun:
    """What a Ray run generates: the task (`generate_range` or `generate_system_range`),
    the leading arguments it gets (the robots, or the system), the metadata every part
    carries and, for a run written to a folder, its identity (`nop.dataset.shards`)."""

    task: Callable[..., dict]
    subject: tuple[Any, ...]
    metadata: dict[str, Any]
    identity: dict[str, Any] | None


def ray_rollouts(  # noqa: PLR0913, PLR0915 — the run and its Ray options; the driver loop (submit, collect, write in order) in one place
    run: RayRun,
    config: Config,
    options: Any,
    seed: int,
    ranges: list[tuple[int, int]],
    float32: bool,
    threads: int | None,
    out: str | os.PathLike[str] | None,
    address: str | None,
    progress: bool,
    resume: bool = False,
) -> Any:
    """Run `ranges` as Ray tasks; a `ShardedDataset` in `out` (with `resume`, only the
    shards the folder lacks: `nop.dataset.shards`), or one `Dataset`."""
    from nop.dataset.format import Dataset, concatenate
    from nop.dataset.progress import Progress
    from nop.dataset.shards import shard_layout

    ray = _import_ray()
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise config_error("threads", threads, "a positive number of threads per Ray task")
    if out is not None and run.identity is None:
        raise config_error("out", out, "None for this run (a system's pairs are generated in memory)")
    started_here = not ray.is_initialized()
    if started_here:
        check_reachable(address)
        ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
    writer = None
    try:
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        per_task = threads or 1
        task = ray.remote(num_cpus=per_task, max_retries=RETRIES)(run.task)
        # Each robot (or system) goes to the object store once, not once per task.
        subject = [ray.put(s) for s in run.subject]
        layout = shard_layout(options, config, ranges)
        todo = list(range(len(ranges)))
        if out is not None:
            from nop.dataset.shards import ShardedDataset, ShardWriter, shard_metadata

            assert run.identity is not None  # checked above
            writer = ShardWriter(out, run.identity, resume, layout)
            if writer.complete:
                return ShardedDataset(out)
            todo = writer.todo(len(ranges))
        bar = Progress("rollouts (ray)", progress)
        start = time.perf_counter()
        base = run.metadata
        total = layout[-1][2] + layout[-1][3]
        firsts = [row[2] for row in layout] + [total]
        pending: dict[Any, int] = {}
        results: dict[int, dict] = {}
        nxt, done = 0, total - sum(layout[i][3] for i in todo)
        limit = 2 * max(1, cpus // per_task)
        while nxt < len(todo) or pending:
            while nxt < len(todo) and len(pending) < limit:
                pending[task.remote(*subject, config, options, seed, ranges[todo[nxt]], float32, per_task)] = todo[nxt]
                nxt += 1
            ready, _ = ray.wait(list(pending), num_returns=1)
            i = pending.pop(ready[0])
            arrays = ray.get(ready[0])
            del ready
            a, b = ranges[i]
            if writer is not None:
                part = Dataset(**arrays, metadata=shard_metadata(base, i, (a, b), firsts[i]))
                writer.write(i, part, (a, b), firsts[i])
                del part
            else:
                results[i] = arrays
            del arrays
            done += firsts[i + 1] - firsts[i]
            bar(done, options.n_pairs)
        wall = time.perf_counter() - start
        meta = {
            **base,
            "wall_seconds": wall,
            "threads": per_task,
            "backend": "ray",
            "ray": {"cluster_cpus": cpus, "tasks": len(ranges), "address": address, "version": ray.__version__},
            "shards": len(ranges),
        }
        if writer is not None and out is not None:  # a writer exists only with out
            writer.finish(meta, len(ranges), "float32" if float32 else "float64")
            return ShardedDataset(out)
        parts = [Dataset(**results.pop(i), metadata=meta) for i in range(len(ranges))]
        return concatenate(parts, meta)
    finally:
        if writer is not None:
            writer.release()  # a failed or interrupted run leaves no lock of a live process behind
        if started_here:
            ray.shutdown()
