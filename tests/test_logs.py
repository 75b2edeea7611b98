"""Bags in and out (nop.logs), without ROS: the bags are written with rosbags' own writer
as a robot's would be (joints in another order, a gripper joint the model lacks, dropped
messages, jittered stamps), identified as the .npz of the same run is, and nop's own bags
read back bit for bit; the bags nop cannot read are typed errors naming the topic or file."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

import nop
import nop.identify as ni

pytest.importorskip("rosbags")

from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

import nop.logs as logs  # noqa: E402

STORE = get_typestore(Stores.ROS2_HUMBLE)
T = STORE.types
NS = 1_000_000_000
T0 = 1_700_000_000 * NS  # tick 0 of the robot's bags, ns since the epoch
GRIPPER = "gripper_finger_joint"


def _joint_state(stamp: int, names, q, v):
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=stamp // NS, nanosec=stamp % NS), frame_id="")
    pos, vel = np.asarray(q, dtype=np.float64), np.asarray(v, dtype=np.float64)
    return T["sensor_msgs/msg/JointState"](header=header, name=list(names), position=pos, velocity=vel, effort=np.zeros(0))


def _array(values):
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    return T["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.asarray(values, dtype=np.float64))


def robot_bag(run, path: Path, *, seed: int = 0, storage=StoragePlugin.MCAP, drop: float = 0.1, jitter_s: float = 2e-4):
    """`run` as a robot's bag: /joint_states with the joints shuffled and a gripper joint
    added, header stamps jittered by ±`jitter_s` around the sample ticks; the effort
    controller's Float64MultiArray commands in another order (with the gripper), received up
    to `jitter_s` after their ticks; a fraction `drop` of each topic's messages dropped.
    Returns the command joints' order."""
    rng = np.random.default_rng(seed)
    joints = list(run.joint_names)
    nv, dt_ns = len(joints), int(round(run.config.dt * NS))
    state_order = [GRIPPER, *rng.permutation(joints).tolist()]
    command_order = rng.permutation([*joints, GRIPPER]).tolist()
    sidx = [joints.index(n) if n != GRIPPER else -1 for n in state_order]
    cidx = [joints.index(n) if n != GRIPPER else -1 for n in command_order]
    ticks = np.rint(run.sample_times / run.config.dt).astype(np.int64)
    with Writer(path, version=9, storage_plugin=storage) as w:
        js = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=STORE)
        cmd = w.add_connection("/effort_controller/commands", "std_msgs/msg/Float64MultiArray", typestore=STORE)
        samples = {int(k) for k in ticks if rng.random() >= drop}
        for k in range(run.u_cmd.shape[0]):
            if k in samples:
                stamp = T0 + k * dt_ns + int(rng.uniform(-jitter_s, jitter_s) * NS)
                x = run.x_meas[k]
                q = [x[i] if i >= 0 else 0.01 for i in sidx]
                v = [x[nv + i] if i >= 0 else 0.0 for i in sidx]
                w.write(js, stamp + 150_000, STORE.serialize_cdr(_joint_state(stamp, state_order, q, v), "sensor_msgs/msg/JointState"))
            if k == 0 or rng.random() >= drop:
                u = [run.u_cmd[k, i] if i >= 0 else -1.0 for i in cidx]
                received = T0 + k * dt_ns + (0 if k == 0 else int(rng.uniform(0.0, jitter_s) * NS))
                w.write(cmd, received, STORE.serialize_cdr(_array(u), "std_msgs/msg/Float64MultiArray"))
    return command_order


@pytest.fixture(scope="module")
def delayed_run():
    """test_delay_estimate's log: 1 kg on the end effector, the plant's delay 0.23 s never told."""
    nominal = nop.Robot.xarm6()
    plant = nominal.with_payload(1.0)
    run = nop.simulate(
        robot=plant, model_robot=nominal, config=nop.Config(delay=0.2, duration=20), delay_range=(0.05, 0.5), plant_delay=0.23
    )
    return nominal, run


def _mass(fit) -> float:
    return dict(zip(fit["names"], fit["estimate"]))["link6.payload.m"]


def test_a_robots_bag_gives_the_delay_and_payload_its_npz_gives(delayed_run, tmp_path) -> None:
    nominal, run = delayed_run
    npz = ni.identify_file(ni.save_log(run, tmp_path / "log.npz"), nominal, delay_range=(0.05, 0.5))
    order = robot_bag(run, tmp_path / "robot.mcap")
    log = logs.read(tmp_path / "robot.mcap", robot=nominal, command_joints=order)
    report = log["metadata"]["bag"]
    assert report["skipped_joints"] == [GRIPPER] and report["skipped_command_joints"] == [GRIPPER]
    assert report["dt"] == 0.001 and report["dt_from"] == "the commands' spacing" and report["ticks"] == 20000
    m, c = report["measurements"], report["commands_held"]
    assert 0.8 * run.sample_times.size < m["kept"] == m["messages"] < run.sample_times.size and m["max_stamp_offset_s"] <= 5e-4
    assert 0.05 * 20000 < c["held_ticks"] < 0.2 * 20000, c  # the dropped commands (and the jittered ones) held
    bag = ni.identify_file(log, nominal, delay_range=(0.05, 0.5))
    for fit in (npz, bag):
        (delay,), (se,) = fit["delay"]["delays"], fit["delay"]["standard_errors"]
        # test_delay_estimate's tolerances: the delay within 4 ms, the payload within 2 %.
        assert abs(delay - 0.23) < 0.004 and 0 < se < 0.003, (delay, se)
        assert abs(_mass(fit) - 1.0) < 0.02, _mass(fit)
    # The joints in the bag's order reach the model's columns: without the command order they do not.
    with pytest.raises(nop.NopIOError, match="command_joints"):
        logs.read(tmp_path / "robot.mcap", robot=nominal)


def test_a_bag_from_the_shell(delayed_run, tmp_path, capsys) -> None:
    from nop.cli import main

    nominal, run = delayed_run
    order = robot_bag(run, tmp_path / "robot", storage=StoragePlugin.SQLITE3, drop=0.0)
    argv = ["identify", str(tmp_path / "robot"), "--command-joints", ",".join(order), "--delay-range", "0.05", "0.5"]
    assert main([*argv, "--out", str(tmp_path / "fit.json")]) == 0
    out = capsys.readouterr().out
    assert "joints skipped: gripper_finger_joint" in out and "input delay from" in out and "| link6.payload.m |" in out
    # One line and status 2: a topic the bag lacks, a bag flag with a .npz.
    assert main([*argv, "--commands", "/arm_controller/commands"]) == 2
    err = capsys.readouterr().err
    assert "/arm_controller/commands: no such topic" in err and str(tmp_path / "robot") in err and len(err.splitlines()) == 1
    ni.save_log(run, tmp_path / "log.npz")
    assert main(["identify", str(tmp_path / "log.npz"), "--joint-states", "/joint_states"]) == 2
    assert "joint_states" in capsys.readouterr().err


@pytest.fixture(scope="module")
def short_run():
    run = nop.simulate(config=nop.Config(duration=1.0), seed=3)
    return nop.Robot.xarm6(), run


@pytest.mark.parametrize("storage", logs.FORMATS)
def test_a_bag_nop_wrote_reads_back_bit_for_bit(short_run, tmp_path, storage) -> None:
    robot, run = short_run
    path = logs.write(run, tmp_path / "run.bag2", storage, start=1.7e9)
    log = logs.read(path, robot=robot, applied=logs.TOPICS["applied"])
    npz = ni.load_log(ni.save_log(run, tmp_path / "run.npz"))
    for name in ("sample_times", "measurements", "applied", "commanded"):
        assert log[name].dtype == npz[name].dtype and np.array_equal(log[name], npz[name]), name
    assert log["dt"] == npz["dt"] and log["metadata"]["config"] == npz["metadata"]["config"]
    assert (
        log["metadata"]["robot"]["joint_names"] == list(robot.joint_names) and log["metadata"]["bag"]["dt_from"] == "the bag's nop metadata"
    )
    # The other topics hold Ẑ, the reference and the true state at every tick, stamped on the grid.
    for role, name, values in (("prediction", "z", run.z), ("reference", "x_des", run.x_des[:, :12]), ("state", "x", run.x)):
        got = logs.read(path, robot=robot, joint_states=logs.TOPICS[role], measurement_stamps="header")
        assert np.array_equal(got["measurements"], values), name
        assert np.array_equal(got["sample_times"], np.arange(run.t.size) * run.config.dt), name
    # The same run identified from the bag and from its .npz: the same estimate.
    np.testing.assert_array_equal(ni.identify_file(log, robot)["estimate"], ni.identify_file(tmp_path / "run.npz", robot)["estimate"])


def test_writes_are_atomic_and_replace_only_nops_bags(short_run, tmp_path, monkeypatch) -> None:
    robot, run = short_run
    path = logs.write(run, tmp_path / "out.mcap")
    first = sorted(p.name for p in path.iterdir())
    assert first == ["metadata.yaml", "out.mcap.mcap"] and sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap"]
    logs.write(run, path, "sqlite3")  # a bag nop wrote: replaced
    assert sorted(p.name for p in path.iterdir()) == ["metadata.yaml", "out.mcap.db3"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap"]
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(nop.NopIOError, match="not a bag nop wrote"):
        logs.write(run, other)
    assert (other / "keep.txt").read_text() == "mine" and sorted(p.name for p in other.iterdir()) == ["keep.txt"]
    with pytest.raises(nop.ConfigError) as e:
        logs.write(run, tmp_path / "x", "zip")
    assert e.value.field == "format"

    # A failure midway (the bag written, not yet renamed) leaves no bag and no temporary folder.
    def interrupted(new, path):
        assert (new / "metadata.yaml").is_file()
        raise KeyboardInterrupt

    monkeypatch.setattr(logs, "_replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        logs.write(run, tmp_path / "half")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes", "out.mcap"]


def test_a_sigterm_during_a_bag_write_takes_effect_after_it(tmp_path) -> None:
    import signal
    import subprocess
    import sys

    child = f"""
import os, signal, threading, nop, nop.logs
run = nop.simulate(config=nop.Config(duration=3.0), seed=0)
threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGTERM)).start()
nop.logs.write(run, {str(tmp_path / "run.mcap")!r})
print("not reached")
"""
    r = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=120)
    assert r.returncode == -signal.SIGTERM and "not reached" not in r.stdout, (r.returncode, r.stderr)
    # The bag was finished, then the process ended: a whole bag, no temporary folder.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]
    assert logs.read(tmp_path / "run.mcap", robot=nop.Robot.xarm6())["commanded"].shape == (3000, 6)
    # A folder that cannot be written: a NopIOError naming the bag.
    (tmp_path / "file").write_text("")
    with pytest.raises(nop.NopIOError, match="cannot write the bag"):
        logs.write(nop.simulate(config=nop.Config(duration=0.1), seed=0), tmp_path / "file" / "run.mcap")


def test_a_ros1_bag_and_joint_trajectories(short_run, tmp_path) -> None:
    """A ROS 1 bag of the same messages, and JointTrajectory commands (their first point's
    efforts, in their own joint names), read as the rosbag2 of the run."""
    robot, run = short_run
    joints, dt_ns = list(robot.joint_names), int(round(run.config.dt * NS))
    ros1 = get_typestore(Stores.ROS1_NOETIC)
    ticks = np.rint(run.sample_times / run.config.dt).astype(np.int64)
    reversed_joints = joints[::-1]
    traj, point = ros1.types["trajectory_msgs/msg/JointTrajectory"], ros1.types["trajectory_msgs/msg/JointTrajectoryPoint"]
    header, time, duration = (
        ros1.types["std_msgs/msg/Header"],
        ros1.types["builtin_interfaces/msg/Time"],
        ros1.types["builtin_interfaces/msg/Duration"],
    )
    with Writer1(tmp_path / "run.bag") as w:
        js = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ros1)
        cmd = w.add_connection("/arm/command", "trajectory_msgs/msg/JointTrajectory", typestore=ros1)
        for k in range(run.t.size):
            stamp = T0 + k * dt_ns
            h = header(seq=k, stamp=time(sec=stamp // NS, nanosec=stamp % NS), frame_id="")
            if k in set(ticks.tolist()):
                msg = ros1.types["sensor_msgs/msg/JointState"](
                    header=h, name=joints, position=run.x_meas[k, :6].copy(), velocity=run.x_meas[k, 6:].copy(), effort=np.zeros(0)
                )
                w.write(js, stamp, ros1.serialize_ros1(msg, "sensor_msgs/msg/JointState"))
            p = point(
                positions=np.zeros(0),
                velocities=np.zeros(0),
                accelerations=np.zeros(0),
                effort=run.u_cmd[k, ::-1].copy(),
                time_from_start=duration(sec=0, nanosec=0),
            )
            w.write(
                cmd,
                stamp,
                ros1.serialize_ros1(traj(header=h, joint_names=reversed_joints, points=[p]), "trajectory_msgs/msg/JointTrajectory"),
            )
    log = logs.read(tmp_path / "run.bag", robot=robot, commands="/arm/command", dt=run.config.dt)
    npz = ni.load_log(ni.save_log(run, tmp_path / "run.npz"))
    for name in ("sample_times", "measurements", "commanded"):
        assert np.array_equal(log[name], npz[name]), name
    assert log["metadata"]["bag"]["command_type"] == logs.JOINT_TRAJECTORY
    # Header stamps for the commands give the same here (they equal the receive times).
    assert np.array_equal(
        logs.read(tmp_path / "run.bag", robot=robot, commands="/arm/command", command_stamps="header")["commanded"], npz["commanded"]
    )


def _small_bag(path: Path, states, storage=StoragePlugin.MCAP, state_type="sensor_msgs/msg/JointState", header=None) -> None:
    """A bag of the given JointStates (or Strings) on /joint_states and ten zero commands;
    `header`: the JointStates' header stamp (ns) instead of their receive time."""
    with Writer(path, version=9, storage_plugin=storage) as w:
        js = w.add_connection("/joint_states", state_type, typestore=STORE)
        cmd = w.add_connection("/effort_controller/commands", "std_msgs/msg/Float64MultiArray", typestore=STORE)
        for k in range(10):
            stamp = T0 + k * 1_000_000
            w.write(cmd, stamp, STORE.serialize_cdr(_array(np.zeros(6)), "std_msgs/msg/Float64MultiArray"))
            if state_type == "std_msgs/msg/String":
                w.write(js, stamp, STORE.serialize_cdr(T[state_type](data="hello"), state_type))
            else:
                names, q, v = states(k)
                msg = _joint_state(stamp if header is None else header, names, q, v)
                w.write(js, stamp, STORE.serialize_cdr(msg, state_type))


def test_bags_nop_cannot_read_are_typed_errors_naming_the_topic_or_file(short_run, tmp_path) -> None:
    robot, run = short_run
    joints = list(robot.joint_names)
    good = tmp_path / "good.mcap"
    _small_bag(good, lambda k: (joints, np.zeros(6), np.zeros(6)))
    assert logs.read(good, robot=robot)["measurements"].shape == (10, 12)
    # A topic the bag lacks: named, with the topics it has.
    with pytest.raises(nop.NopIOError) as e:
        logs.read(good, robot=robot, joint_states="/robot/joint_states")
    assert "/robot/joint_states: no such topic" in str(e.value) and "/joint_states (sensor_msgs/msg/JointState)" in str(e.value)
    assert str(good) in str(e.value)
    # A message type nop does not read on the topic.
    text = tmp_path / "text.mcap"
    _small_bag(text, None, state_type="std_msgs/msg/String")
    with pytest.raises(nop.NopIOError, match="/joint_states: message type std_msgs/msg/String is not one nop reads"):
        logs.read(text, robot=robot)
    # A robot joint missing from the messages: named.
    lacking = tmp_path / "lacking.mcap"
    _small_bag(lacking, lambda k: ([j for j in joints if j != "joint3"], np.zeros(5), np.zeros(5)))
    with pytest.raises(nop.NopIOError, match=r"/joint_states message 0: lacks the robot's joints \['joint3'\]"):
        logs.read(lacking, robot=robot)
    # Values that do not match the names, no velocities, NaN: named by message.
    for states, match in (
        (lambda k: (joints, np.zeros(5), np.zeros(6)), "message 0: position has 5 values for 6 joint names"),
        (lambda k: (joints, np.zeros(6), np.zeros(0)), "message 0: no velocity"),
        (lambda k: (joints, np.full(6, np.nan if k == 4 else 0.0), np.zeros(6)), "message 4: position holds non-finite values"),
        (lambda k: ([*joints[:5], joints[0]], np.zeros(6), np.zeros(6)), r"joint names \['joint1'\] repeated"),
    ):
        shutil.rmtree(tmp_path / "odd.mcap", ignore_errors=True)
        _small_bag(tmp_path / "odd.mcap", states)
        with pytest.raises(nop.NopIOError, match=match):
            logs.read(tmp_path / "odd.mcap", robot=robot)
    # Joint states outside the commands' ticks (header stamps never set: 0): named, with both spans.
    unset = tmp_path / "unset.mcap"
    _small_bag(unset, lambda k: (joints, np.zeros(6), np.zeros(6)), header=0)
    with pytest.raises(nop.NopIOError, match="none of its 10 joint states falls within the commands' ticks"):
        logs.read(unset, robot=robot)
    assert logs.read(unset, robot=robot, measurement_stamps="receive")["measurements"].shape == (10, 12)
    # Truncated bags, in a folder or bare, MCAP and sqlite3: the file named.
    nop_bag = logs.write(run, tmp_path / "run.mcap", start=1.7e9)
    sqlite = logs.write(run, tmp_path / "run.db", "sqlite3", start=1.7e9)
    for bag, inner in ((nop_bag, "run.mcap.mcap"), (sqlite, "run.db.db3")):
        data = (bag / inner).read_bytes()
        (bag / inner).write_bytes(data[: len(data) // 2])
        bare = tmp_path / f"bare{Path(inner).suffix}"
        bare.write_bytes(data[: len(data) // 3])
        for target in (bag, bare):
            with pytest.raises(nop.NopIOError, match="truncated or damaged") as e:
                logs.read(target, robot=robot)
            assert str(target) in str(e.value)
    with pytest.raises(nop.NopIOError, match="no such bag"):
        logs.read(tmp_path / "absent.mcap", robot=robot)
    # Bad arguments: named.
    with pytest.raises(nop.ConfigError) as e:
        logs.read(good, robot=robot, command_stamps="header")
    assert e.value.field == "command_stamps"
    with pytest.raises(nop.ConfigError) as e:
        logs.read(good, robot=robot, dt=-1.0)
    assert e.value.field == "dt"


def test_nop_demo_writes_its_case2_run_as_a_bag(tmp_path, capsys) -> None:
    from nop.cli import main

    bag = tmp_path / "demo.mcap"
    assert main(["demo", "--duration", "1", "--out", str(tmp_path / "demo"), "--bag", str(bag)]) == 0
    assert f"wrote {bag}: the Case 2 run as a rosbag2" in capsys.readouterr().out
    robot = nop.Robot.xarm6()
    log = logs.read(bag, robot=robot, applied=logs.TOPICS["applied"])
    run = nop.simulate(robot=robot, config=nop.Config(duration=1.0), seed=0, predictor="case2")
    assert np.array_equal(log["commanded"], run.u_cmd) and np.array_equal(log["applied"], run.u_applied)
    assert np.array_equal(log["sample_times"], run.sample_times)
