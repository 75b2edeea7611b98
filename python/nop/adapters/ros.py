"""A ROS-agnostic, message-level adapter between ROS 2 joint messages and ``nop.Compensator``.

ROS numbers joints by name: a ``sensor_msgs/JointState`` lists ``name``, ``position``,
``velocity`` in whatever order its publisher chose (``joint_state_broadcaster`` may
reorder them, and often adds joints the model does not have: a gripper, a mimic joint),
and an effort controller takes its commands in the order of its own ``joints``
parameter. nop's coordinates are ``robot.joint_names`` (Pinocchio's order).
``JointStateAdapter`` maps one to the other by name and nothing else; it imports no ROS
package (rclpy is not needed, and nothing here was tested against it)::

    import nop
    from nop.adapters.ros import JointStateAdapter

    comp = nop.Compensator(robot=nop.Robot.from_urdf("ur5.urdf"), config=nop.Config(delay=0.05))
    ros = JointStateAdapter(comp, t0=start_stamp)  # stamps are seconds on the ROS clock
    ros.on_joint_state(msg.name, msg.position, msg.velocity, stamp_seconds(msg.header.stamp))
    effort = ros.effort(now_seconds, controller_joints)  # in the controller's joint order

A joint the model has but the message lacks, a joint the message has but the model lacks
(unless listed in ``ignore``), a repeated name, or arrays of the wrong length are a
``nop.ConfigError`` / ``nop.ShapeError`` naming the joints; nothing reaches the compensator.
Velocities are required: nop's predictor starts from [q, q̇] (a JointState with an empty
``velocity`` is refused rather than differentiated here).

**Time.** The compensator's times are seconds from the first tick on the control grid
(``config.dt``). ``t = stamp − t0`` for the measurements and ``t = now − t0`` for the
commands, with ``t0`` the ROS time of the first control tick: one clock (the node's, a
``steady`` or ``ros`` clock, the same one that stamps ``joint_states``). A JointState
stamped before ``t0`` (taken before tick 0, as when a node starts while the robot already
publishes) is stale: ``on_joint_state`` returns False and counts it in
``stats["before_t0"]``. A stamp that is not one (a string, NaN, ``nanosec`` outside
[0, 10⁹)) is a ``nop.InputError`` naming the field; a ``t0`` that is not one a
``nop.ConfigError`` on ``t0``.

Example node (rclpy + ros2_control's ``effort_controllers/JointGroupEffortController``;
**not tested here**: rclpy is not installable in nop's environment)::

    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    import nop
    from nop.adapters.ros import JointStateAdapter, stamp_seconds

    class NopEffortNode(Node):
        def __init__(self):
            super().__init__("nop_effort")
            self.joints = list(self.declare_parameter("joints", [""]).value)  # the controller's order
            urdf = self.declare_parameter("urdf", "").value
            delay = self.declare_parameter("delay", 0.05).value  # the measured input delay, s
            robot = nop.Robot.from_urdf(urdf)
            config = nop.Config(delay=delay).for_robot(robot)  # clip at the URDF effort limits
            self.dt = config.dt
            self.comp = nop.Compensator(robot=robot, config=config, predictor="numerical")
            self.t0 = stamp_seconds(self.get_clock().now().to_msg())
            self.ros = JointStateAdapter(self.comp, t0=self.t0, ignore=("finger_joint",))
            self.last_tick = -1
            self.pub = self.create_publisher(Float64MultiArray, "/effort_controller/commands", 10)
            self.create_subscription(JointState, "/joint_states", self.on_state, 10)
            self.create_timer(self.dt, self.on_tick)

        def on_state(self, msg):
            self.ros.on_joint_state(msg.name, msg.position, msg.velocity, stamp_seconds(msg.header.stamp))

        def on_tick(self):
            now = stamp_seconds(self.get_clock().now().to_msg())
            tick = round((now - self.t0) / self.dt)
            if tick <= self.last_tick or not self.ros.measured:
                return  # one command per tick (timer jitter), and none before the first measurement
            self.last_tick = tick
            self.pub.publish(Float64MultiArray(data=self.ros.effort(now, self.joints).tolist()))

    rclpy.init()
    rclpy.spin(NopEffortNode())

The delay the compensator predicts over (``config.delay``) must be the one between
``on_tick`` and the torque reaching the joints; a missed tick holds the last input on the
compensator's side, and should on the driver's too.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from nop import _core
from nop.errors import InputError, config_error, shape_error

NANOSECONDS = 1_000_000_000


def _input_error(what: str, detail: str) -> InputError:
    error = InputError(f"input error: {what}: {detail}")
    error.what, error.detail = what, detail  # type: ignore[attr-defined]
    return error


def _integer(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _seconds(stamp: Any, what: str) -> float | tuple[str, Any, str]:
    """`stamp` in seconds, or what is wrong with it: (the field, its value, what it should be)."""
    if hasattr(stamp, "sec"):
        sec, nanosec = stamp.sec, getattr(stamp, "nanosec", 0)
        if not _integer(sec):
            return f"{what}.sec", sec, "an integer (builtin_interfaces/Time's int32)"
        if not _integer(nanosec) or not 0 <= nanosec < NANOSECONDS:
            return f"{what}.nanosec", nanosec, "an integer in [0, 10**9) (builtin_interfaces/Time's uint32, below one second)"
        return float(sec) + 1e-9 * float(nanosec)
    if isinstance(stamp, (bool, np.bool_)) or not isinstance(stamp, (int, float, np.integer, np.floating)):
        return what, stamp, "seconds as a number, or a stamp with sec and nanosec"
    seconds = float(stamp)
    if not math.isfinite(seconds):
        return what, stamp, "a finite number of seconds"
    return seconds


def stamp_seconds(stamp: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time``-shaped stamp (``sec``, an integer;
    ``nanosec``, an integer in [0, 10⁹)), or of a finite number. Anything else (a string,
    ``nanosec`` of 2·10⁹ or −1, NaN) is a ``nop.InputError`` naming the field."""
    seconds = _seconds(stamp, "stamp")
    if isinstance(seconds, tuple):
        what, value, expected = seconds
        raise _input_error(what, f"{expected}, got {value!r}")
    return seconds


class JointStateAdapter:
    """``nop.Compensator`` behind JointState-shaped data: joints mapped by name.

    Args:
        compensator: the ``nop.Compensator`` (its ``joint_names`` are the model's).
        t0: the ROS time (s, or a ``sec``/``nanosec`` stamp) of control tick 0; stamps and
            command times are taken relative to it. A non-finite or non-numeric `t0` is a
            ``nop.ConfigError`` on ``t0``.
        ignore: message joints the model does not have and that may be dropped (a gripper,
            a passive joint); any other unknown joint is an error.
    """

    def __init__(self, compensator: _core.Compensator, t0: Any = 0.0, ignore: Iterable[str] = ()) -> None:
        if not isinstance(compensator, _core.Compensator):
            raise config_error("compensator", repr(compensator), "a nop.Compensator")
        self.compensator = compensator
        seconds = _seconds(t0, "t0")
        if isinstance(seconds, tuple):
            raise config_error(*seconds)
        self.t0 = seconds
        self.stats = {"before_t0": 0}
        """Messages the adapter dropped itself: ``before_t0``, those stamped before `t0` (stale:
        taken before control tick 0, as at a node's start; ``on_joint_state`` returns False)."""
        self.joint_names: list[str] = list(compensator.joint_names)
        self.ignore = frozenset(ignore)
        both = sorted(self.ignore & set(self.joint_names))
        if both:
            raise config_error("ignore", both, "joints the model does not have (these are the model's own)")
        self._nv = len(self.joint_names)
        self._index = {name: j for j, name in enumerate(self.joint_names)}
        self._reads: dict[tuple[str, ...], tuple[np.ndarray, np.ndarray]] = {}
        self._writes: dict[tuple[str, ...], np.ndarray] = {}
        self.measured = False
        """Whether a measurement has reached the compensator (``effort`` needs one)."""
        self.last_command: np.ndarray | None = None
        """The last command, in the model's order."""

    def _names(self, names: Sequence[str], what: str) -> tuple[str, ...]:
        key = tuple(str(n) for n in names)
        if len(set(key)) != len(key):
            repeated = sorted({n for n in key if key.count(n) > 1})
            raise config_error(what, repeated, "each joint once")
        return key

    def _read_map(self, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """(message indices of the model's joints in model order, the ignored message indices)."""
        key = self._names(names, "JointState.name")
        cached = self._reads.get(key)
        if cached is not None:
            return cached
        missing = [n for n in self.joint_names if n not in key]
        extra = [n for n in key if n not in self._index and n not in self.ignore]
        if missing or extra:
            detail = []
            if missing:
                detail.append(f"the message lacks the model's joints {missing}")
            if extra:
                detail.append(f"has joints the model does not {extra} (pass ignore= to drop them)")
            raise config_error("JointState.name", list(key), "the model's joints " + f"{self.joint_names}: " + ", ".join(detail))
        where = {n: i for i, n in enumerate(key)}
        found = (np.array([where[n] for n in self.joint_names]), np.array([i for i, n in enumerate(key) if n in self.ignore], dtype=int))
        self._reads[key] = found
        return found

    def state(self, names: Sequence[str], positions: Sequence[float], velocities: Sequence[float]) -> np.ndarray:
        """[q, q̇] (2nv, the model's order) of a JointState's fields."""
        order, _ = self._read_map(names)
        k = len(names)
        q = np.asarray(positions, dtype=np.float64).reshape(-1)
        v = np.asarray(velocities, dtype=np.float64).reshape(-1)
        if q.size != k:
            raise shape_error("JointState.position", f"({k},): one per name", f"({q.size},)")
        if v.size != k:
            expected = f"({k},): one per name (nop needs q̇; an empty velocity is refused)"
            raise shape_error("JointState.velocity", expected, f"({v.size},)")
        return np.concatenate([q[order], v[order]])

    def on_joint_state(self, names: Sequence[str], positions: Sequence[float], velocities: Sequence[float], stamp: Any) -> bool:
        """A JointState arrived (stamp: seconds on the ROS clock, or a ``sec``/``nanosec`` stamp):
        ``compensator.measure(stamp − t0, [q, q̇])``. False when it was stale: stamped before
        `t0` (counted in ``stats["before_t0"]``; it never reaches the compensator), or ignored by
        the compensator (older than its newest, or too old). Bad names, lengths or stamps
        (`stamp_seconds`) raise before anything changes."""
        x = self.state(names, positions, velocities)
        t = stamp_seconds(stamp) - self.t0
        if t < 0:
            self.stats["before_t0"] += 1
            return False
        used = bool(self.compensator.measure(t, x))
        self.measured = self.measured or used
        return used

    def _write_map(self, names: Sequence[str]) -> np.ndarray:
        key = self._names(names, "joint order")
        cached = self._writes.get(key)
        if cached is not None:
            return cached
        missing = [n for n in self.joint_names if n not in key]
        extra = [n for n in key if n not in self._index]
        if missing or extra:
            raise config_error("joint order", list(key), f"the model's joints {self.joint_names}: lacks {missing}, has extra {extra}")
        order = np.array([self._index[n] for n in key])
        self._writes[key] = order
        return order

    def effort(self, t: Any, names: Sequence[str] | None = None) -> np.ndarray:
        """The effort to send at ROS time ``t`` (``compensator.command(t − t0)``), once per tick, in
        the order of ``names`` (the command message's joints; default the model's order)."""
        order = None if names is None else self._write_map(names)
        u = self.compensator.command(stamp_seconds(t) - self.t0)
        self.last_command = u
        return u.copy() if order is None else u[order]

    def __repr__(self) -> str:
        return f"JointStateAdapter(joints={self.joint_names}, t0={self.t0}, ignore={sorted(self.ignore)})"


__all__ = ["JointStateAdapter", "stamp_seconds"]
