"""Your robot's own logs: rosbag2 (sqlite3 or MCAP) and ROS 1 bags in, rosbag2 out.

``read`` turns a bag of joint states and effort commands into the log of `nop.identify`
(the format of `nop.identify.load_log`, checked by `nop.identify.check_log`: there is no
second log format), so a bag can be identified as a ``.npz`` is (``nop identify BAG``)::

    log = nop.logs.read("run.mcap", robot=robot, joint_states="/joint_states",
                        commands="/effort_controller/commands")
    fit = nop.identify.identify_file(log, robot, delay_range=(0.05, 0.5))

``write`` turns a run of the loop (`nop.simulate`'s `nop.SimResult`) into a rosbag2 that
PlotJuggler, Foxglove and ``ros2 bag play`` show (``nop demo --bag out.mcap``). Both go
through the PyPI ``rosbags`` library (``pip install nop[ros]``); no ROS install is needed.

**Reading.** Measurements are ``sensor_msgs/JointState`` (position and velocity, both
required), matched to the robot's joints **by name**: joints the robot lacks (a gripper)
are skipped and listed in the log's report, a robot joint missing from a message is an
error naming it. Commands are ``std_msgs/Float64MultiArray`` (their order is
`command_joints`, default the robot's) or ``trajectory_msgs/JointTrajectory`` (the first
point's ``effort``, in the message's ``joint_names``). The times: ``header.stamp`` for the
measurements and the bag's receive time for the commands, unless `measurement_stamps` /
`command_stamps` say otherwise ("header" or "receive"; a Float64MultiArray has no header).

**The tick grid.** Tick 0 is the first command's time and the ticks are `dt` apart (`dt`:
given, else the nop config the bag records, else the commands' spacing: each interval
counted in whole median intervals, the step the least-squares slope of their times against
those counts, rounded to a
whole microsecond). The commands are resampled onto it by a zero-order hold,
as a controller applies them: tick k holds the latest command received at or before it
(a command received after its tick, by jitter, acts from the next tick; a dropped one
leaves the previous one held; two within one tick leave the later one). The log ends at
the tick of the last command. Each measurement goes to its nearest tick (its stamp moved
by at most dt/2; the largest move is reported); measurements before tick 0 or after the
last one are left out, and of two on one tick the first is kept. Every such choice is
counted in the report, ``log["metadata"]["bag"]``.

**Writing.** The topics (stamps: tick k of the run at ``start`` + k·dt; each message's
receive time is its stamp):

========================  ==============================  =========================================
topic                     type                            what
========================  ==============================  =========================================
``/joint_states``         ``sensor_msgs/JointState``      the measurements [q, q̇] at their sample
                                                          times (noisy, sparse: what the controller
                                                          got), effort the input applied then
``/effort_controller/     ``std_msgs/Float64MultiArray``  the command at every tick (robot's joint
commands``                                                order, ros2_control's effort controller's)
``/nop/applied``          ``std_msgs/Float64MultiArray``  the input the plant received at every tick
``/nop/prediction``       ``sensor_msgs/JointState``      Ẑ(t_k): nop's prediction of X(t_k + D),
                                                          stamped t_k
``/nop/reference``        ``sensor_msgs/JointState``      the desired [q_d, q̇_d] at t_k
``/nop/state``            ``sensor_msgs/JointState``      the plant's true [q, q̇] at t_k
========================  ==============================  =========================================

JointStates carry the robot's joint names. The bag's ``metadata.yaml`` holds the run's
config and robot as nop's log metadata (``custom_data["nop.metadata"]``), which ``read``
takes back: ``read(bag, robot=robot, applied="/nop/applied")`` gives the arrays
`nop.identify.save_log` writes for the same run, bit for bit. The bag is written under a
temporary name beside `path` and renamed into place (a rosbag2 is a folder); an existing
`path` is replaced only if it is a bag nop wrote.

**Errors.** A bag that is missing, truncated or damaged, a topic it lacks (the topics it has
are listed), a message type nop does not read, a robot joint missing from the messages,
arrays of the wrong length or non-finite values are a `NopIOError` naming the file, the
topic and the message; bad arguments a `ConfigError` naming the argument.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nop import _core
from nop.errors import NopError, config_error, io_error

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64_ARRAY = "std_msgs/msg/Float64MultiArray"
JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
#: The message types `read` takes, by role.
MEASUREMENT_TYPES = (JOINT_STATE,)
COMMAND_TYPES = (FLOAT64_ARRAY, JOINT_TRAJECTORY)
#: The storage formats `write` writes.
FORMATS = ("mcap", "sqlite3")
#: `write`'s topics, by what they hold (the module doc's table).
TOPICS = {
    "joint_states": "/joint_states",
    "commands": "/effort_controller/commands",
    "applied": "/nop/applied",
    "prediction": "/nop/prediction",
    "reference": "/nop/reference",
    "state": "/nop/state",
}
#: The key of nop's log metadata in a rosbag2's ``custom_data``.
METADATA_KEY = "nop.metadata"
STAMPS = ("header", "receive")
NS = 1_000_000_000


def _rosbags() -> Any:
    try:
        import rosbags.highlevel  # noqa: F401
        import rosbags.rosbag2  # noqa: F401
        import rosbags.typesys  # noqa: F401
    except ImportError as e:  # pragma: no cover - the ros extra is in the test extra
        raise _core.RuntimeLibraryError("nop.logs needs the rosbags package: pip install nop[ros] (or pip install rosbags)") from e
    import rosbags

    return rosbags


def _plain_type(msgtype: str) -> str:
    """ROS 1's ``pkg/Type`` as ROS 2's ``pkg/msg/Type``."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


@dataclass
class _Topic:
    """One topic's messages, deserialized: (receive time ns, message) in bag order."""

    name: str
    msgtype: str
    messages: list[tuple[int, Any]]


def _open_topics(path: Path, wanted: dict[str, tuple[str, ...]]) -> tuple[dict[str, _Topic], dict[str, Any]]:
    """The messages of the topics `wanted` (name → the types nop reads on it) and the bag's
    ``custom_data``; every failure of the bag itself is a NopIOError naming it."""
    _rosbags()
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not path.exists():
        raise io_error(path, "no such bag (a rosbag2 folder, a .mcap or .db3 file, or a ROS 1 .bag)")
    store = get_typestore(Stores.ROS1_NOETIC if path.suffix == ".bag" else Stores.ROS2_HUMBLE)
    try:
        with AnyReader([path], default_typestore=store) as reader:
            topics = reader.topics
            for name, types in wanted.items():
                if name not in topics:
                    have = ", ".join(f"{t} ({i.msgtype})" for t, i in sorted(topics.items())) or "none"
                    raise io_error(path, f"{name}: no such topic in the bag (its topics: {have})")
                msgtype = _plain_type(topics[name].msgtype or "")
                if msgtype not in types:
                    raise io_error(
                        path, f"{name}: message type {topics[name].msgtype} is not one nop reads there (expected {' or '.join(types)})"
                    )
            found: dict[str, _Topic] = {n: _Topic(n, _plain_type(topics[n].msgtype or ""), []) for n in wanted}
            connections = [c for c in reader.connections if c.topic in wanted]
            for connection, stamp, raw in reader.messages(connections=connections):
                found[connection.topic].messages.append((int(stamp), reader.deserialize(raw, connection.msgtype)))
            custom = _custom_data(reader)
    except NopError:
        raise
    except FileNotFoundError as e:
        raise io_error(path, f"not a bag, or part of it is missing ({e})") from e
    except Exception as e:  # noqa: BLE001 — rosbags' and its storages' errors on a damaged bag have no common base
        raise io_error(path, f"not a readable bag: truncated or damaged ({type(e).__name__}: {e})") from e
    return found, custom


def _custom_data(reader: Any) -> dict[str, Any]:
    """A rosbag2 folder's ``custom_data`` (metadata.yaml); ``{}`` for other bags."""
    if not reader.is2:
        return {}
    storage = getattr(reader.readers[0], "storage", None)
    custom = getattr(getattr(storage, "metadata", None), "custom", None)
    return dict(custom) if isinstance(custom, dict) else {}


def _stamp_ns(msg: Any) -> int:
    stamp = msg.header.stamp
    return int(stamp.sec) * NS + int(stamp.nanosec)


def _order(names: Any, joints: list[str], path: Path, where: str, skipped: set[str]) -> np.ndarray:
    """Indices into `names` of each of `joints`; the names not among them go to `skipped`."""
    names = [str(n) for n in names]
    index = {n: i for i, n in enumerate(names)}
    if len(index) != len(names):
        repeated = sorted({n for n in names if names.count(n) > 1})
        raise io_error(path, f"{where}: joint names {repeated} repeated")
    missing = [j for j in joints if j not in index]
    if missing:
        raise io_error(path, f"{where}: lacks the robot's joints {missing} (it names {names})")
    skipped.update(n for n in names if n not in set(joints))
    return np.array([index[j] for j in joints], dtype=np.int64)


def _values(values: Any, size: int, path: Path, where: str, field: str) -> np.ndarray:
    a = np.asarray(values, dtype=np.float64)
    if a.shape != (size,):
        raise io_error(path, f"{where}: {field} has {a.size} values for {size} joint names")
    if not np.all(np.isfinite(a)):
        raise io_error(path, f"{where}: {field} holds non-finite values {a.tolist()}")
    return a


def _measurements(topic: _Topic, joints: list[str], stamps: str, path: Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(stamps ns (S,), [q, q̇] (S, 2nv), joints skipped) of a JointState topic, by stamp."""
    nv, skipped = len(joints), set[str]()
    times, rows = np.empty(len(topic.messages), dtype=np.int64), np.empty((len(topic.messages), 2 * nv))
    cache: dict[tuple[str, ...], np.ndarray] = {}
    for i, (received, msg) in enumerate(topic.messages):
        where = f"{topic.name} message {i}"
        names = tuple(msg.name)
        if names not in cache:
            cache[names] = _order(names, joints, path, where, skipped)
        idx = cache[names]
        if len(msg.velocity) == 0:
            raise io_error(path, f"{where}: no velocity (nop needs [q, q̇]; a JointState without velocities is not differentiated here)")
        rows[i, :nv] = _values(msg.position, len(names), path, where, "position")[idx]
        rows[i, nv:] = _values(msg.velocity, len(names), path, where, "velocity")[idx]
        times[i] = _stamp_ns(msg) if stamps == "header" else received
    order = np.argsort(times, kind="stable")
    return times[order], rows[order], sorted(skipped)


def _commands(
    topic: _Topic, joints: list[str], command_joints: list[str] | None, stamps: str, path: Path
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(times ns (C,), efforts (C, nv) in the robot's order, joints skipped) of a command topic."""
    nv, skipped = len(joints), set[str]()
    times, rows = np.empty(len(topic.messages), dtype=np.int64), np.empty((len(topic.messages), nv))
    array = topic.msgtype == FLOAT64_ARRAY
    fixed = _order(command_joints or joints, joints, path, f"{topic.name} (command_joints)", skipped) if array else None
    cache: dict[tuple[str, ...], np.ndarray] = {}
    for i, (received, msg) in enumerate(topic.messages):
        where = f"{topic.name} message {i}"
        if array:
            assert fixed is not None
            names_in_order = command_joints or joints
            if len(msg.data) != len(names_in_order):
                raise io_error(
                    path,
                    f"{where}: data has {len(msg.data)} values for the {len(names_in_order)} command joints {names_in_order} "
                    "(command_joints: the controller's joint order, default the robot's)",
                )
            rows[i] = _values(msg.data, len(names_in_order), path, where, "data")[fixed]
        else:
            names = tuple(msg.joint_names)
            if names not in cache:
                cache[names] = _order(names, joints, path, where, skipped)
            if not msg.points:
                raise io_error(path, f"{where}: a JointTrajectory without points (its first point's effort is the command)")
            rows[i] = _values(msg.points[0].effort, len(names), path, where, "points[0].effort")[cache[names]]
        times[i] = _stamp_ns(msg) if stamps == "header" else received
    order = np.argsort(times, kind="stable")
    return times[order], rows[order], sorted(skipped)


def _hold(times: np.ndarray, values: np.ndarray, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order hold of (times, values) onto `grid` (ns): each tick the latest value at or
    before it; the index of the value each tick holds (−1 before the first)."""
    which = np.searchsorted(times, grid, side="right") - 1
    return values[np.maximum(which, 0)], which


def _place(times: np.ndarray, t0: int, step: int, ticks: int) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Measurements stamped `times` (ns, sorted) to their nearest of the `ticks` ticks from
    `t0`, `step` apart: the mask of those kept (the first on each tick), their ticks, and the
    counts of the report."""
    on = np.floor_divide(times - t0 + step // 2, step)
    inside = (on >= 0) & (on < ticks)
    first = np.zeros(on.size, dtype=bool)
    kept, first_index = np.unique(on[inside], return_index=True)
    first[np.flatnonzero(inside)[first_index]] = True
    offsets = np.abs(times[first] - (t0 + step * on[first])) / NS
    return (
        first,
        kept,
        {
            "messages": int(times.size),
            "kept": int(np.count_nonzero(first)),
            "before_first_command": int(np.count_nonzero(on < 0)),
            "after_last_command": int(np.count_nonzero(on >= ticks)),
            "same_tick": int(np.count_nonzero(inside) - np.count_nonzero(first)),
            "max_stamp_offset_s": float(offsets.max()) if offsets.size else 0.0,
        },
    )


def _held(which: np.ndarray, step: int, messages: int) -> dict[str, Any]:
    """The report on the hold of `messages` commands: `which` (per tick, the index of the
    command it holds); those no tick holds are superseded."""
    runs = np.diff(np.flatnonzero(np.diff(which, prepend=-2) != 0), append=which.size)
    return {
        "messages": messages,
        "superseded": int(messages - np.unique(which).size),
        "held_ticks": int(np.count_nonzero(which[1:] == which[:-1])),
        "longest_hold_s": float(runs.max() * step / NS),
    }


def _dt_ns(dt: float | None, metadata: dict[str, Any], command_times: np.ndarray, path: Path) -> tuple[int, str]:
    if dt is not None:
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not np.isfinite(dt) or dt <= 0:
            raise config_error("dt", dt, "the control step, a finite number of seconds > 0")
        source = "given"
    elif isinstance(metadata.get("config"), dict) and "dt" in metadata["config"]:
        dt, source = float(metadata["config"]["dt"]), "the bag's nop metadata"
    else:
        gaps = np.diff(command_times)
        gaps = gaps[gaps > 0]
        if gaps.size == 0:
            raise io_error(path, "dt: the commands do not show the control step (fewer than two distinct times); give dt")
        # The median interval counts each interval in whole steps; the least-squares slope of
        # the times against those counts is the step (jitter and dropped messages move the
        # median, not the slope).
        estimate = float(np.median(gaps))
        counts = np.concatenate([[0.0], np.cumsum(np.maximum(np.rint(np.diff(command_times) / estimate), 0.0))])
        if counts[-1] > 0:
            estimate = float(np.polyfit(counts, (command_times - command_times[0]).astype(np.float64), 1)[0])
        return max(1000, int(round(estimate / 1000.0)) * 1000), "the commands' spacing"
    step = int(round(dt * NS))
    if step <= 0 or abs(step - dt * NS) > 1e-6 * dt * NS:
        raise config_error("dt", dt, "a control step of whole nanoseconds")
    return step, source


def is_bag(path: str | os.PathLike[str]) -> bool:
    """Whether `path` names a bag: a rosbag2 folder (with its ``metadata.yaml``), or a
    ``.mcap``, ``.db3`` or ``.bag`` file (``nop identify`` reads the others as ``.npz`` logs)."""
    p = Path(path)
    return (p / "metadata.yaml").is_file() or p.suffix in (".mcap", ".db3", ".bag")


def read(  # noqa: PLR0913 — a bag's topics, its joints, its clocks and its step, each a keyword
    path: str | os.PathLike[str],
    *,
    robot: _core.Robot,
    joint_states: str = TOPICS["joint_states"],
    commands: str = TOPICS["commands"],
    command_joints: list[str] | None = None,
    applied: str | None = None,
    dt: float | None = None,
    measurement_stamps: str = "header",
    command_stamps: str = "receive",
) -> dict[str, Any]:
    """The log of `nop.identify` (``sample_times``, ``measurements``, ``commanded``, with
    `applied` also ``applied``, ``dt``, ``metadata``) from the bag at `path`: a rosbag2 folder
    (sqlite3 or MCAP), a bare ``.mcap`` or ``.db3`` file, or a ROS 1 ``.bag``. The module doc
    says how joints are matched, which times are used and how the commands are resampled onto
    the tick grid (a zero-order hold). `applied`: a topic of the inputs the plant received
    (Float64MultiArray in `command_joints` order), as `write` writes ``/nop/applied``.

    ``metadata["bag"]`` reports what was done: the topics, the tick grid (``t0_ns``, ``dt``
    and where it came from), the joints skipped, and the messages kept, moved and left out.
    The result is checked by `nop.identify.check_log`."""
    from nop.identify import LOG_FORMAT, check_log

    path = Path(path)
    for name, value in (("measurement_stamps", measurement_stamps), ("command_stamps", command_stamps)):
        if value not in STAMPS:
            raise config_error(name, value, "'header' (the message's header.stamp) or 'receive' (the bag's receive time)")
    if command_joints is not None and (isinstance(command_joints, str) or not all(isinstance(j, str) for j in command_joints)):
        raise config_error("command_joints", command_joints, "a list of joint names, the order of the commands' values")
    joints = list(robot.joint_names)
    wanted = {joint_states: MEASUREMENT_TYPES, commands: COMMAND_TYPES}
    if applied is not None:
        wanted[applied] = (FLOAT64_ARRAY,)
    topics, custom = _open_topics(path, wanted)
    if command_stamps == "header" and topics[commands].msgtype == FLOAT64_ARRAY:
        raise config_error("command_stamps", "header", f"'receive' for {commands}: a Float64MultiArray has no header")
    metadata = _bag_metadata(path, custom)
    m_times, m_rows, m_skipped = _measurements(topics[joint_states], joints, measurement_stamps, path)
    c_times, c_rows, c_skipped = _commands(topics[commands], joints, command_joints, command_stamps, path)
    if c_times.size == 0:
        raise io_error(path, f"{commands}: no commands (the log's inputs)")
    step, dt_source = _dt_ns(dt, metadata, c_times, path)
    t0 = int(c_times[0])
    ticks = int((c_times[-1] - t0) // step) + 1
    grid = t0 + step * np.arange(ticks, dtype=np.int64)
    commanded, which = _hold(c_times, c_rows, grid)
    first, kept_ticks, placed = _place(m_times, t0, step, ticks)
    if not first.any():
        raise io_error(
            path,
            f"{joint_states}: none of its {m_times.size} joint states falls within the commands' ticks "
            f"({t0} to {t0 + step * (ticks - 1)} ns; its {measurement_stamps} stamps span "
            + (f"{int(m_times.min())} to {int(m_times.max())} ns)" if m_times.size else "nothing)"),
        )
    log: dict[str, Any] = {
        "sample_times": kept_ticks * (step / NS),
        "measurements": m_rows[first],
        "commanded": commanded,
        "dt": step / NS,
    }
    report: dict[str, Any] = {
        "path": str(path),
        "joint_states": joint_states,
        "commands": commands,
        "command_type": topics[commands].msgtype,
        "applied": applied,
        "measurement_stamps": measurement_stamps,
        "command_stamps": command_stamps,
        "t0_ns": t0,
        "dt": step / NS,
        "dt_from": dt_source,
        "ticks": ticks,
        "skipped_joints": m_skipped,
        "skipped_command_joints": c_skipped,
        "measurements": placed,
        "commands_held": _held(which, step, int(c_times.size)),
    }
    if applied is not None:
        a_times, a_rows, _ = _commands(topics[applied], joints, command_joints, "receive", path)
        if a_times.size == 0 or a_times[0] > t0:
            raise io_error(path, f"{applied}: no input applied at the first command's tick (the log's tick 0)")
        log["applied"] = _hold(a_times, a_rows, grid)[0]
    metadata.setdefault("format", LOG_FORMAT)
    metadata["bag"] = report
    log["metadata"] = metadata
    return check_log(log, path)


def _bag_metadata(path: Path, custom: dict[str, Any]) -> dict[str, Any]:
    """nop's log metadata from a bag's ``custom_data`` (a bag `write` wrote), else ``{}``."""
    raw = custom.get(METADATA_KEY)
    if raw is None:
        return {}
    try:
        metadata = json.loads(raw)
    except (TypeError, ValueError) as e:
        raise io_error(path, f"metadata.yaml: custom_data[{METADATA_KEY!r}] is not JSON ({e})") from e
    if not isinstance(metadata, dict):
        raise io_error(path, f"metadata.yaml: custom_data[{METADATA_KEY!r}] is a {type(metadata).__name__}, not a JSON object")
    return metadata


def write(
    run: Any,
    path: str | os.PathLike[str],
    format: str = "mcap",
    *,
    robot: _core.Robot | None = None,
    start: float | None = None,
) -> Path:
    """Write `run` (a `nop.SimResult`, or anything with its ``config``, ``t``, ``x``,
    ``x_meas``, ``z``, ``x_des``, ``u_cmd``, ``u_applied``, ``sample_times`` and
    ``joint_names``) as a rosbag2 folder at `path` in `format` ("mcap" or "sqlite3"): the
    topics of the module doc, tick k stamped `start` + k·dt (`start`: seconds since the epoch
    of tick 0; default now, whole seconds). The robot recorded in the bag's metadata is
    `robot`, else ``run.robot``, else the run's joint names (`nop.identify.log_metadata`).
    Atomic: written beside `path` under a temporary name, then renamed into place (a SIGTERM
    meanwhile takes effect after it, `nop.config.sigterm_deferred`); `path` if it exists must
    be a bag nop wrote (replaced), anything else is a `NopIOError` and is left as it was, as is
    a folder that cannot be written. Returns `path`."""
    import time

    from nop.config import sigterm_deferred
    from nop.identify import log_metadata

    if format not in FORMATS:
        raise config_error("format", format, f"one of {', '.join(map(repr, FORMATS))} (the rosbag2 storage)")
    if start is not None and (isinstance(start, bool) or not isinstance(start, (int, float)) or not np.isfinite(start) or start < 0):
        raise config_error("start", start, "the time of tick 0, seconds ≥ 0 since the epoch")
    arrays = _run_arrays(run)
    dt = float(run.config.dt)
    step = int(round(dt * NS))
    t0 = int(time.time()) * NS if start is None else int(round(float(start) * NS))
    joints = [str(j) for j in (run.joint_names or (robot.joint_names if robot is not None else []))]
    if len(joints) != arrays["u_cmd"].shape[1]:
        raise config_error("run", f"{len(joints)} joint names", f"one per input ({arrays['u_cmd'].shape[1]}): a run of nop.simulate")
    path = Path(path)
    _check_target(path)
    metadata = log_metadata(run, robot)
    tmp = path.parent / f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    with sigterm_deferred():
        try:
            tmp.mkdir(parents=True)
            _write_bag(tmp / path.name, format, arrays, joints, t0, step, metadata)
            _replace(tmp / path.name, path)
        except OSError as e:
            raise io_error(path, f"cannot write the bag ({e})") from e
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return path


def _run_arrays(run: Any) -> dict[str, np.ndarray]:
    names = ("x", "x_meas", "z", "x_des", "u_cmd", "u_applied", "sample_times")
    missing = [n for n in (*names, "config") if getattr(run, n, None) is None]
    if missing:
        raise config_error(missing[0], "missing", "a run of nop.simulate (a SimResult): " + ", ".join(names))
    arrays = {n: np.asarray(getattr(run, n), dtype=np.float64) for n in names}
    k, nv = arrays["u_cmd"].shape
    for n in ("x", "x_meas", "z"):
        if arrays[n].shape != (k, 2 * nv):
            raise config_error(n, str(arrays[n].shape), f"({k}, {2 * nv}): one [q, q̇] per tick")
    if arrays["x_des"].shape[0] != k or arrays["x_des"].shape[1] < 2 * nv or arrays["u_applied"].shape != (k, nv):
        raise config_error("x_des", str(arrays["x_des"].shape), f"({k}, ≥ {2 * nv}) with u_applied ({k}, {nv})")
    return arrays


def _check_target(path: Path) -> None:
    """`path` may be replaced only if it is absent or a bag nop wrote."""
    if not path.exists() and not path.is_symlink():
        return
    meta = path / "metadata.yaml"
    if path.is_dir() and not path.is_symlink() and meta.is_file() and METADATA_KEY in meta.read_text(errors="replace"):
        return
    raise io_error(path, "exists and is not a bag nop wrote (its metadata.yaml without nop's metadata): not replaced; choose another path")


def _replace(new: Path, path: Path) -> None:
    """Rename the finished bag `new` to `path` (a folder: an old bag is renamed aside first)."""
    if not path.exists():
        new.rename(path)
        return
    old = new.parent / "previous"
    path.rename(old)
    try:
        new.rename(path)
    except BaseException:
        old.rename(path)
        raise


def _write_bag(  # noqa: PLR0913 — the bag, the run's arrays, its joints and its clock
    path: Path, format: str, arrays: dict[str, np.ndarray], joints: list[str], t0: int, step: int, metadata: dict[str, Any]
) -> None:
    _rosbags()
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types = store.types
    nv = len(joints)
    Time, Header = types["builtin_interfaces/msg/Time"], types["std_msgs/msg/Header"]
    State, Array = types[JOINT_STATE], types[FLOAT64_ARRAY]
    Layout, Dim = types["std_msgs/msg/MultiArrayLayout"], types["std_msgs/msg/MultiArrayDimension"]
    layout = Layout(dim=[Dim(label="joints", size=nv, stride=nv)], data_offset=0)
    empty = np.zeros(0, dtype=np.float64)

    def state(stamp: int, x: np.ndarray, effort: np.ndarray = empty) -> Any:
        header = Header(stamp=Time(sec=stamp // NS, nanosec=stamp % NS), frame_id="")
        return State(header=header, name=joints, position=x[:nv].copy(), velocity=x[nv : 2 * nv].copy(), effort=effort.copy())

    plugin = StoragePlugin.MCAP if format == "mcap" else StoragePlugin.SQLITE3
    ticks = arrays["u_cmd"].shape[0]
    sample_ticks = np.rint(arrays["sample_times"] / (step / NS)).astype(np.int64)
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        writer.set_custom_data(METADATA_KEY, json.dumps(metadata))
        conns = {
            role: writer.add_connection(
                TOPICS[role],
                JOINT_STATE if role in ("joint_states", "prediction", "reference", "state") else FLOAT64_ARRAY,
                typestore=store,
            )
            for role in TOPICS
        }

        def put(role: str, stamp: int, msg: Any, msgtype: str) -> None:
            writer.write(conns[role], stamp, store.serialize_cdr(msg, msgtype))

        samples = iter(sample_ticks.tolist())
        next_sample = next(samples, None)
        for k in range(ticks):
            stamp = t0 + k * step
            while next_sample is not None and next_sample == k:
                put("joint_states", stamp, state(stamp, arrays["x_meas"][k], arrays["u_applied"][k]), JOINT_STATE)
                next_sample = next(samples, None)
            put("commands", stamp, Array(layout=layout, data=arrays["u_cmd"][k].copy()), FLOAT64_ARRAY)
            put("applied", stamp, Array(layout=layout, data=arrays["u_applied"][k].copy()), FLOAT64_ARRAY)
            put("prediction", stamp, state(stamp, arrays["z"][k]), JOINT_STATE)
            put("reference", stamp, state(stamp, arrays["x_des"][k]), JOINT_STATE)
            put("state", stamp, state(stamp, arrays["x"][k]), JOINT_STATE)


__all__ = ["COMMAND_TYPES", "FORMATS", "MEASUREMENT_TYPES", "METADATA_KEY", "TOPICS", "is_bag", "read", "write"]
