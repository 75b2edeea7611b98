"""nop.adapters.ros.JointStateAdapter: JointState-shaped messages in any joint order, with extra
joints to ignore, drive the compensator exactly as [q, q̇] in nop's order would; efforts
come back in the order asked for; missing, extra or repeated joints and bad lengths are
clear errors that reach nothing."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import nop
from nop.adapters.ros import JointStateAdapter, stamp_seconds

CONFIG = nop.Config(duration=0.5, noise_std_q=0.0, noise_std_v=0.0)
T0 = 1_700_000_000.25  # a ROS time, s: the stamp of control tick 0


@pytest.fixture(scope="module")
def run() -> nop.SimResult:
    return nop.simulate(nop.Robot.xarm6(), CONFIG, sampling=nop.Sampling.uniform(0.05), seed=2)


def _message(x: np.ndarray, names: list[str], order: list[str]) -> tuple[list[str], list[float], list[float]]:
    """A JointState of the state x (nop's order `names`) with its joints in `order`; unknown
    joints (a gripper) get made-up values."""
    n = len(names)
    pos = {name: x[j] for j, name in enumerate(names)}
    vel = {name: x[n + j] for j, name in enumerate(names)}
    return order, [pos.get(j, 0.7) for j in order], [vel.get(j, -0.1) for j in order]


def test_shuffled_messages_drive_the_compensator_as_nops_order_does(run: nop.SimResult) -> None:
    names = list(run.joint_names)
    rng = np.random.default_rng(0)
    direct = nop.Compensator(nop.Robot.xarm6(), CONFIG)
    adapted = JointStateAdapter(nop.Compensator(nop.Robot.xarm6(), CONFIG), t0=T0, ignore=["gripper_joint"])
    assert adapted.joint_names == names
    samples = set(np.rint(run.sample_times / CONFIG.dt).astype(int))
    command_order = list(rng.permutation(names))
    for k in range(CONFIG.steps):
        t = k * CONFIG.dt
        if k in samples:
            order = list(rng.permutation([*names, "gripper_joint"]))
            assert direct.measure(t, run.x[k])
            msg = _message(run.x[k], names, order)
            stamp = SimpleNamespace(sec=int(T0 + t), nanosec=round((T0 + t - int(T0 + t)) * 1e9)) if k % 2 else T0 + t
            assert adapted.on_joint_state(*msg, stamp=stamp)
        u = direct.command(t)
        effort = adapted.effort(T0 + t, command_order)
        np.testing.assert_array_equal(effort, u[[names.index(j) for j in command_order]])
        np.testing.assert_array_equal(u, run.u_cmd[k])  # and nop.simulate's own loop
    np.testing.assert_array_equal(adapted.last_command, run.u_cmd[-1])
    assert adapted.compensator.stats["measurements"] == len(samples)
    np.testing.assert_array_equal(adapted.effort(T0 + CONFIG.duration), adapted.last_command)  # default: the model's order


def test_missing_extra_and_repeated_joints_are_named_and_change_nothing(run: nop.SimResult) -> None:
    names = list(run.joint_names)
    adapter = JointStateAdapter(nop.Compensator(nop.Robot.xarm6(), CONFIG), t0=T0)
    x = run.x[0]
    with pytest.raises(nop.ConfigError, match=r"lacks the model's joints \['joint3'\]"):
        adapter.on_joint_state(*_message(x, names, [j for j in names if j != "joint3"]), stamp=T0)
    with pytest.raises(nop.ConfigError, match=r"does not \['gripper_joint'\].*ignore="):
        adapter.on_joint_state(*_message(x, names, [*names, "gripper_joint"]), stamp=T0)
    with pytest.raises(nop.ConfigError, match="joint2"):
        adapter.on_joint_state(*_message(x, names, [*names, "joint2"]), stamp=T0)
    order, q, v = _message(x, names, names)
    with pytest.raises(nop.ShapeError, match="position"):
        adapter.on_joint_state(order, q[:5], v, stamp=T0)
    with pytest.raises(nop.ShapeError, match="velocity"):
        adapter.on_joint_state(order, q, [], stamp=T0)  # JointState allows it; nop needs q̇
    assert adapter.compensator.stats["measurements"] == 0 and not adapter.measured
    with pytest.raises(nop.InputError):
        adapter.effort(T0, names)  # nothing measured yet
    assert adapter.on_joint_state(order, q, v, stamp=T0) and adapter.measured
    with pytest.raises(nop.ConfigError, match=r"lacks \['joint6'\], has extra \['wrist'\]"):
        adapter.effort(T0, [*names[:5], "wrist"])
    assert adapter.compensator.stats["commands"] == 0
    with pytest.raises(nop.ConfigError) as e:
        JointStateAdapter(adapter.compensator, ignore=["joint1"])
    assert e.value.field == "ignore"


def test_stamps_are_seconds_relative_to_t0() -> None:
    assert stamp_seconds(SimpleNamespace(sec=12, nanosec=500_000_000)) == 12.5
    assert stamp_seconds(3) == 3.0
    comp = nop.Compensator(nop.Robot.xarm6(), CONFIG)
    adapter = JointStateAdapter(comp, t0=100.0)
    x = nop.simulate(nop.Robot.xarm6(), CONFIG.replace(duration=0.01)).x[0]
    adapter.on_joint_state(comp.joint_names, x[:6], x[6:], stamp=100.02)  # taken 20 ms after tick 0
    assert comp.predicted_time == pytest.approx(0.02)


def test_a_joint_state_stamped_before_t0_is_stale_counted_and_reaches_nothing() -> None:
    """Issue 40: a message taken before tick 0 (99.999 with t0 = 100, as at a node's start) is
    stale, not an InputError that would kill the node's callback."""
    comp = nop.Compensator(nop.Robot.xarm6(), CONFIG)
    adapter = JointStateAdapter(comp, t0=100.0)
    x = np.zeros(2 * len(comp.joint_names))
    names = comp.joint_names
    assert adapter.on_joint_state(names, x[:6], x[6:], stamp=99.999) is False
    assert adapter.on_joint_state(names, x[:6], x[6:], stamp=SimpleNamespace(sec=99, nanosec=999_000_000)) is False
    assert adapter.stats["before_t0"] == 2 and not adapter.measured
    assert comp.stats["measurements"] == 0  # nothing reached the compensator
    assert adapter.on_joint_state(names, x[:6], x[6:], stamp=100.0) is True
    assert adapter.stats["before_t0"] == 2 and adapter.measured and comp.stats["measurements"] == 1


@pytest.mark.parametrize(
    ("stamp", "field"),
    [
        (SimpleNamespace(sec=12, nanosec=2_000_000_000), "stamp.nanosec"),  # was read as +2 s
        (SimpleNamespace(sec=12, nanosec=1_000_000_000), "stamp.nanosec"),
        (SimpleNamespace(sec=12, nanosec=-1), "stamp.nanosec"),
        (SimpleNamespace(sec=12, nanosec=0.5), "stamp.nanosec"),
        (SimpleNamespace(sec=12.5, nanosec=0), "stamp.sec"),
        (SimpleNamespace(sec="12", nanosec=0), "stamp.sec"),
        ("12.5", "stamp"),
        (b"12", "stamp"),
        (None, "stamp"),
        (True, "stamp"),
        (float("nan"), "stamp"),
        (float("inf"), "stamp"),
        (np.float64("-inf"), "stamp"),
    ],
)
def test_invalid_stamps_are_input_errors_naming_the_field(stamp, field) -> None:
    comp = nop.Compensator(nop.Robot.xarm6(), CONFIG)
    adapter = JointStateAdapter(comp, t0=0.0)
    x = np.zeros(2 * len(comp.joint_names))
    with pytest.raises(nop.InputError) as e:
        stamp_seconds(stamp)
    assert e.value.what == field and str(e.value).startswith(f"input error: {field}: ")
    with pytest.raises(nop.InputError, match=f"^input error: {field}: "):
        adapter.on_joint_state(comp.joint_names, x[:6], x[6:], stamp=stamp)
    assert comp.stats["measurements"] == 0 and adapter.stats["before_t0"] == 0 and not adapter.measured
    assert adapter.on_joint_state(comp.joint_names, x[:6], x[6:], stamp=0.0)
    with pytest.raises(nop.InputError, match=f"^input error: {field}: "):
        adapter.effort(stamp)
    assert comp.stats["commands"] == 0


@pytest.mark.parametrize(
    ("t0", "field"),
    [
        (float("nan"), "t0"),
        (float("inf"), "t0"),
        (-float("inf"), "t0"),
        ("100", "t0"),
        (None, "t0"),
        (SimpleNamespace(sec=100, nanosec=-1), "t0.nanosec"),
        (SimpleNamespace(sec=100, nanosec=10**9), "t0.nanosec"),
    ],
)
def test_an_invalid_t0_is_a_config_error_naming_it(t0, field) -> None:
    with pytest.raises(nop.ConfigError) as e:
        JointStateAdapter(nop.Compensator(nop.Robot.xarm6(), CONFIG), t0=t0)
    assert e.value.field == field


def test_t0_may_be_a_stamp() -> None:
    adapter = JointStateAdapter(nop.Compensator(nop.Robot.xarm6(), CONFIG), t0=SimpleNamespace(sec=100, nanosec=250_000_000))
    assert adapter.t0 == 100.25
    assert stamp_seconds(SimpleNamespace(sec=-3, nanosec=0)) == -3.0  # int32 seconds may be negative
    assert stamp_seconds(np.int64(7)) == 7.0 and stamp_seconds(SimpleNamespace(sec=np.int32(1), nanosec=np.uint32(5))) == 1.000000005
