"""MuJoCo as the plant (nop.adapters.mujoco_plant): its dynamics are nop's on the same URDF, the
closed loop with MuJoCo as the plant is nop.simulate's, the xArm6 is refused unless its
inertias may be balanced (then it is a mismatched plant), and bad input is a clear error."""

from __future__ import annotations

import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import nop

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is not installed (pip install mujoco; make test installs it)")

from nop.adapters.mujoco_plant import CommandRing, MujocoPlant, draw_schedule, nop_initial_state, simulate_mujoco  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from urdf_gen import random_urdf, write_urdf  # noqa: E402


def _ur5() -> Path | None:
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    found = [Path(str(dist.locate_file(f))) for f in dist.files or [] if str(f).endswith("ur_description/urdf/ur5_robot.urdf")]
    return found[0] if found else None


UR5 = _ur5()
needs_ur5 = pytest.mark.skipif(UR5 is None, reason="the example-robot-data package (test extra) is not installed")
XARM6_URDF = Path(nop.__file__).parent / "data" / "xarm6.urdf"
SHORT = nop.Config(duration=3.0)


@pytest.fixture(scope="module")
def ur5() -> MujocoPlant:
    assert UR5 is not None
    return MujocoPlant(UR5)


@pytest.fixture(scope="module")
def xarm6_balanced() -> MujocoPlant:
    return MujocoPlant(robot=nop.Robot.xarm6(), balance_inertia=True)


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


@needs_ur5
def test_forward_dynamics_agree_with_aba_on_the_ur5(ur5: MujocoPlant) -> None:
    rng = np.random.default_rng(0)
    robot = ur5.robot
    assert ur5.joint_names == robot.joint_names
    worst = 0.0
    for _ in range(50):
        q, v, tau = rng.uniform(-np.pi, np.pi, 6), rng.uniform(-3, 3, 6), rng.uniform(-50, 50, 6)
        worst = max(worst, _relative(ur5.forward_dynamics(q, v, tau), robot.aba(q, v, tau)))
    assert worst <= 1e-10, worst  # measured 8e-15


@needs_ur5
def test_mujoco_rk4_steps_are_nops_plant_steps(ur5: MujocoPlant) -> None:
    """MuJoCo's RK4 at dt is the RK4 step nop's plant takes (same scheme, same held torque)."""
    rng = np.random.default_rng(1)
    robot, plant = ur5.robot, MujocoPlant(UR5)
    x = np.concatenate([rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6)])
    y = plant.reset(x)
    for _ in range(200):
        tau = robot.gravity(x[:6]) + rng.uniform(-5, 5, 6)
        x, y = robot.rk4_step(x, tau, 0.001), plant.step(tau)
    assert _relative(y, x) <= 1e-12, _relative(y, x)
    assert plant.step_count == 200 and plant.time == pytest.approx(0.2)


def test_joints_are_matched_by_name_not_position(tmp_path: Path) -> None:
    """Branching trees written in shuffled order: MuJoCo numbers the joints otherwise than nop."""
    for seed in range(3):
        path = write_urdf(tmp_path, random_urdf(np.random.default_rng(seed)), name=f"tree{seed}.urdf")
        plant = MujocoPlant(path)
        m = plant.model
        order = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
        assert sorted(order) == sorted(plant.joint_names) and order != plant.joint_names
        rng = np.random.default_rng(seed)
        n = plant.nv
        for _ in range(10):
            q, v, tau = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-5, 5, n)
            assert _relative(plant.forward_dynamics(q, v, tau), plant.robot.aba(q, v, tau)) <= 1e-10


@needs_ur5
def test_the_closed_loop_with_mujoco_is_nop_simulate_on_the_ur5(ur5: MujocoPlant) -> None:
    """The same loop (nop-core's episode) with MuJoCo's step as the plant: the same initial state,
    schedule and noise realisation; noise-free or noisy, the two runs agree to round-off."""
    quiet = SHORT.replace(noise_std_q=0.0, noise_std_v=0.0)
    r, ref = simulate_mujoco(ur5, config=quiet, seed=0), nop.simulate(ur5.robot, quiet, seed=0)
    np.testing.assert_array_equal(r.x[0], ref.x[0])
    np.testing.assert_array_equal(r.sample_times, ref.sample_times)
    assert np.abs(r.x - ref.x).max() <= 1e-9  # measured 2e-14
    assert np.abs(r.u_cmd - ref.u_cmd).max() <= 1e-8
    m, m_ref = r.metrics(skip=1.0), ref.metrics(skip=1.0)
    assert m["rms_tracking_error"] == pytest.approx(m_ref["rms_tracking_error"], rel=1e-9)
    assert m["max_position_prediction_error"] <= 1e-9  # the numerical predictor is exact on MuJoCo too

    noisy = SHORT.replace(torque_noise_std=0.5)
    own, ref = simulate_mujoco(ur5, config=noisy, seed=0), nop.simulate(ur5.robot, noisy, seed=0)
    # The noise is nop's own realisation: each measurement's noise is the same to round-off.
    assert np.abs((own.x_meas - own.x) - (ref.x_meas - ref.x)).max() <= 1e-9
    assert np.abs(own.x - ref.x).max() <= 1e-9
    assert own.metrics(skip=1.0)["rms_tracking_error"] == pytest.approx(ref.metrics(skip=1.0)["rms_tracking_error"], rel=1e-9)
    assert own.metadata["plant"]["engine"] == "mujoco" and own.metadata["initial_state"] == "nop"
    with pytest.warns(DeprecationWarning, match="measurement_noise"):
        simulate_mujoco(ur5, config=nop.Config(duration=0.1), measurement_noise=np.zeros((2, 12)))


def test_a_plant_step_that_raises_or_returns_the_wrong_shape_stops_the_loop_by_name() -> None:
    """nop.simulate's loop with a plant stepped in Python: its exception comes back as it is, a
    wrong state shape is a ShapeError, a non-finite state the loop's DivergenceError."""
    robot, config = nop.Robot.xarm6(), nop.Config(duration=0.05)

    def boom(applied: np.ndarray, k: int) -> np.ndarray:
        raise KeyError(f"tick {k}")

    with pytest.raises(KeyError, match="tick 0"):
        nop._core.simulate(robot, config, "numerical", plant_step=boom)
    with pytest.raises(nop.ShapeError, match="plant step"):
        nop._core.simulate(robot, config, "numerical", plant_step=lambda u, k: np.zeros(3))
    with pytest.raises(nop.DivergenceError):
        nop._core.simulate(robot, config, "numerical", plant_step=lambda u, k: np.full(12, np.nan))
    with pytest.raises(nop.ConfigError, match="x0"):
        nop._core.simulate(robot, config, "numerical", x0=np.zeros(12))
    # nop's RK4 stepped from Python is nop's loop, bit for bit.
    dyn = nop.simulate(robot, config, seed=4)
    x = {"state": dyn.x[0].copy()}

    def rk4(applied: np.ndarray, k: int) -> np.ndarray:
        x["state"] = robot.rk4_step(x["state"], applied, config.dt)
        return x["state"]

    same = nop._core.simulate(robot, config, "numerical", seed=4, plant_step=rk4, x0=dyn.x[0])
    np.testing.assert_array_equal(same["x"], dyn.x)
    np.testing.assert_array_equal(same["u_cmd"], dyn.u_cmd)


@needs_ur5
def test_the_result_has_nop_simulates_fields(ur5: MujocoPlant) -> None:
    config = nop.Config(duration=0.5)
    r, ref = simulate_mujoco(ur5, config=config, seed=3), nop.simulate(ur5.robot, config, seed=3)
    for name in ("t", "x", "x_meas", "z", "x_des", "u_cmd", "u_applied", "sample_times", "dropped_times", "predictor_seconds"):
        assert getattr(r, name).shape == getattr(ref, name).shape, name
    for name in ("tracking_error", "position_prediction_error", "state_prediction_error"):
        assert getattr(r, name).shape == getattr(ref, name).shape, name
    np.testing.assert_allclose(r.x_des, ref.x_des, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(r.u_applied[: config.delay_steps], np.tile(ref.u_applied[0], (config.delay_steps, 1)))
    np.testing.assert_array_equal(r.u_applied[config.delay_steps :], r.u_cmd[: -config.delay_steps])
    assert r.predictor == "numerical" and r.joint_names == ref.joint_names and r.delay_steps == ref.delay_steps
    assert set(r.metrics()) == set(ref.metrics()) and "rms_tracking_error" in repr(r)
    np.testing.assert_array_equal(nop_initial_state(ur5.robot, config, 3), ref.x[0])
    samples, dropped = draw_schedule(nop.Sampling.dropout(nop.Sampling.paper(), 0.3), config.dt, config.steps, 3)
    lossy = nop.simulate(ur5.robot, config, sampling=nop.Sampling.dropout(nop.Sampling.paper(), 0.3), seed=3)
    np.testing.assert_array_equal(samples * config.dt, lossy.sample_times)
    np.testing.assert_array_equal(dropped * config.dt, lossy.dropped_times)


def test_the_xarm6_is_refused_unless_its_inertias_may_be_balanced(xarm6_balanced: MujocoPlant) -> None:
    for kwargs in ({"robot": nop.Robot.xarm6()}, {"urdf": XARM6_URDF}):
        with pytest.raises(nop.UrdfError) as e:
            MujocoPlant(**kwargs)
        text = str(e.value)
        assert "balance_inertia=True" in text and "'link2', 'link3'" in text
        assert ("bundled:xarm6" if "robot" in kwargs else str(XARM6_URDF)) in text
    assert xarm6_balanced.balanced_links == ["link2", "link3"]
    # Balancing changes the body: MuJoCo's q̈ is no longer nop's model's.
    rng = np.random.default_rng(0)
    robot = xarm6_balanced.robot
    rel = [
        _relative(xarm6_balanced.forward_dynamics(q, v, tau), robot.aba(q, v, tau))
        for q, v, tau in (rng.uniform(-3, 3, (3, 6)) for _ in range(50))
    ]
    assert np.median(rel) > 1e-6  # measured: median 1e-4, max 8e-2 over 200 states


def test_the_balanced_xarm6_runs_as_a_mismatched_plant(xarm6_balanced: MujocoPlant) -> None:
    quiet = nop.Config(duration=3.0, noise_std_q=0.0, noise_std_v=0.0)
    r, ref = simulate_mujoco(xarm6_balanced, config=quiet, seed=0), nop.simulate(nop.Robot.xarm6(), quiet, seed=0)
    m, m_ref = r.metrics(skip=1.0), ref.metrics(skip=1.0)
    # measured: tracking 0.0290 against nop's 0.0259; the exact predictor is off by 8.8e-4 rad
    assert m["rms_tracking_error"] == pytest.approx(m_ref["rms_tracking_error"], rel=0.3)
    assert m["rms_tracking_error"] != pytest.approx(m_ref["rms_tracking_error"], rel=1e-3)
    assert 1e-5 < m["rms_position_prediction_error"] < 1e-2 and m_ref["rms_position_prediction_error"] < 1e-9
    assert r.metadata["plant"]["balanced_links"] == ["link2", "link3"]


def test_neural_predictors_run_through_the_compensator(xarm6_balanced: MujocoPlant) -> None:
    config = nop.Config(duration=2.0)
    guarded = simulate_mujoco(xarm6_balanced, config=config, predictor="case2", seed=0)
    assert guarded.predictor == "case2+guard"
    assert guarded.predictor_stats["guard_samples"] == guarded.sample_times.size
    bare = simulate_mujoco(xarm6_balanced, config=config, predictor="case2", guard=False, seed=0)
    ref = nop.simulate(nop.Robot.xarm6(), config, predictor="case2", seed=0)
    assert bare.predictor == "case2" and bare.predictor_seconds.size == bare.sample_times.size
    assert bare.metrics(skip=1.0)["rms_tracking_error"] == pytest.approx(ref.metrics(skip=1.0)["rms_tracking_error"], rel=0.3)
    case1 = simulate_mujoco(xarm6_balanced, config=config.replace(duration=1.0), predictor="case1", guard=False, seed=0)
    np.testing.assert_allclose(np.diff(case1.sample_times), 0.05)  # the card's horizon h, as nop.simulate


@needs_ur5
def test_bad_input_is_a_clear_error(ur5: MujocoPlant, tmp_path: Path) -> None:
    with pytest.raises(nop.ConfigError) as e:
        MujocoPlant(UR5, robot=nop.Robot.xarm6())
    assert e.value.field == "joint_names" and "shoulder_pan_joint" in str(e.value) and "joint1" in str(e.value)
    with pytest.raises(nop.ConfigError, match="the plant lacks"):
        simulate_mujoco(ur5, robot=nop.Robot.xarm6(), config=SHORT)
    with pytest.raises(nop.UrdfError, match="missing.urdf"):
        MujocoPlant(tmp_path / "missing.urdf")
    # nop accepts a link with mass and no rotational inertia; MuJoCo refuses it.
    text = UR5.read_text()
    start = text.index('<link name="wrist_3_link">')
    end = text.index("</link>", start)
    link = re.sub(r"<inertia [^>]*/>", '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>', text[start:end])
    pointlike = tmp_path / "pointlike.urdf"
    pointlike.write_text(text[:start] + link + text[end:])
    assert nop.Robot.from_urdf(pointlike).nv == 6
    with pytest.raises(nop.UrdfError, match=r"pointlike\.urdf: MuJoCo refuses it: .*wrist_3_link"):
        MujocoPlant(pointlike)
    with pytest.raises(nop.UrdfError, match="cannot parse"):
        (tmp_path / "cut.urdf").write_text(text[: len(text) // 2])
        MujocoPlant(tmp_path / "cut.urdf", robot=ur5.robot)
    with pytest.raises(nop.ConfigError, match="payload"):
        MujocoPlant(robot=ur5.robot.with_payload(1.0))
    # Locked joints are named as such (not "the file has changed since").
    locked = nop.Robot.from_urdf(UR5, locked_joints={"wrist_3_joint": 0.0})
    with pytest.raises(nop.ConfigError, match=r"locked joints \['wrist_3_joint'\]"):
        MujocoPlant(robot=locked)
    # robot= beside a MujocoPlant of another robot is refused, not ignored; its own robot is accepted.
    with pytest.raises(nop.ConfigError, match="the plant's own robot") as e:
        nop.simulate(robot=nop.Robot.xarm6(), plant=ur5, config=SHORT)
    assert e.value.field == "robot"
    assert nop.simulate(robot=ur5.robot, plant=ur5, config=nop.Config(duration=0.1)).x.shape[1] == 12
    with pytest.raises(nop.ShapeError):
        ur5.step(np.zeros(5))
    with pytest.raises(nop.InputError, match="index 2"):
        ur5.step(np.where(np.arange(6) == 2, np.nan, 0.0))
    varying = SHORT.replace(delay_variation={"kind": "sinusoid", "amplitude": 0.05, "frequency": 1.0})
    with pytest.raises(nop.ConfigError) as e:
        simulate_mujoco(ur5, config=varying)
    assert e.value.field == "delay_variation"


@needs_ur5
def test_divergence_is_an_error_with_its_time() -> None:
    plant = MujocoPlant(UR5, config=nop.Config(max_velocity=5.0))
    plant.reset(np.zeros(12))
    with pytest.raises(nop.DivergenceError) as e:
        for _ in range(1000):
            plant.step(np.full(6, 150.0))
    assert e.value.step == plant.step_count and e.value.time == pytest.approx(plant.step_count * 0.001)
    assert "max_velocity" in str(e.value) and "joint" in str(e.value)


def test_the_command_ring_applies_each_command_d_ticks_later() -> None:
    ring, hold = CommandRing(3, [9.0, 9.0]), np.array([9.0, 9.0])
    out = [ring.send([k, -k]) for k in range(6)]
    np.testing.assert_array_equal(out, [hold, hold, hold, [0, 0], [1, -1], [2, -2]])
    ring.reset()
    np.testing.assert_array_equal(ring.send([5, 5]), hold)
    np.testing.assert_array_equal(CommandRing(0, hold).send([1, 2]), [1, 2])


def test_import_nop_needs_no_mujoco() -> None:
    code = "import sys, nop, nop.adapters.mujoco_plant, nop.adapters.ros; assert 'mujoco' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_nop_simulate_takes_the_plant_by_name() -> None:
    """nop.simulate(plant="mujoco-balanced") is simulate_mujoco on the same URDF; bad plants are ConfigErrors."""
    config = nop.Config(duration=0.5)
    a = nop.simulate(config=config, plant="mujoco-balanced", seed=2)
    b = simulate_mujoco(MujocoPlant(balance_inertia=True), config=config, seed=2, guard=False)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u_cmd, b.u_cmd)
    with pytest.raises(nop.UrdfError, match="balance_inertia=True"):
        nop.simulate(config=config, plant="mujoco")
    with pytest.raises(nop.ConfigError) as e:
        nop.simulate(config=config, plant="gazebo")
    assert e.value.field == "plant"
    with pytest.raises(nop.ConfigError):
        nop.simulate(config=config, plant="mujoco", system=nop.Unicycle())


@needs_ur5
def test_an_unknown_mujoco_actuator_delay_is_estimated(ur5: MujocoPlant) -> None:
    """MuJoCo delays the input 0.25 s (its own actuator delay); the compensator, told 0.2 s and a
    range, finds it (measured: 0.2510 after 6 s, seed 0) and tracks."""
    r = nop.simulate(ur5.robot, nop.Config(duration=6.0), plant=ur5, delay_range=(0.05, 0.5), plant_delay=0.25, seed=0)
    trace = r.delay_estimate
    assert trace is not None and r.metadata["plant"]["delay"]["mujoco_actuator_delay_s"] == [0.25] * 6
    samples = r.sample_times.size
    assert trace["estimates"].shape == trace["standard_errors"].shape == trace["truth"].shape == (samples, 1)
    np.testing.assert_array_equal(trace["t"], r.sample_times)
    np.testing.assert_array_equal(trace["truth"], 0.25)
    assert abs(trace["estimates"][-1, 0] - 0.25) <= 0.003
    assert np.all(np.isfinite(r.x)) and r.metrics(skip=3.0)["rms_tracking_error"] < 0.1  # measured 0.030
    per_input = simulate_mujoco(
        ur5, config=nop.Config(duration=1.0), delay_range=(0.05, 0.5), per_input=True, plant_delay=[0.15, 0.2, 0.25, 0.2, 0.2, 0.2]
    )
    assert per_input.delay_estimate is not None and per_input.delay_estimate["estimates"].shape[1] == 6
    np.testing.assert_array_equal(per_input.delay_estimate["truth"][0], [0.15, 0.2, 0.25, 0.2, 0.2, 0.2])


@needs_ur5
def test_the_mujoco_actuator_delay_really_delays(ur5: MujocoPlant) -> None:
    """Told exactly, the loop whose delay is MuJoCo's actuator delay is the loop whose delay is the
    ring's, up to MuJoCo's RK4: its last stage (at t + dt) reads the command one tick younger, so a
    delay D acts as D − dt/6 (nop's plant at D − dt/6 is within 7e-4 of it). One tick off is 5× the
    state difference."""
    quiet = SHORT.replace(noise_std_q=0.0, noise_std_v=0.0)
    ring = simulate_mujoco(ur5, config=quiet, seed=0)
    delayed = simulate_mujoco(ur5, config=quiet, seed=0, plant_delay=0.2)
    d = quiet.delay_steps
    np.testing.assert_array_equal(delayed.u_applied[d:], delayed.u_cmd[:-d])  # read from MuJoCo's buffer
    np.testing.assert_array_equal(delayed.u_applied[:d], ring.u_applied[:d])  # the holding torque first
    dq, dv = (np.abs(ring.x[:, s] - delayed.x[:, s]).max() for s in (slice(0, 6), slice(6, 12)))
    assert dq <= 2e-3 and dv <= 1.5e-2, (dq, dv)  # measured 7.0e-4, 5.2e-3 (at the transient, t = 0.57 s)
    rms, rms_ring = delayed.metrics(skip=1.0)["rms_tracking_error"], ring.metrics(skip=1.0)["rms_tracking_error"]
    assert rms == pytest.approx(rms_ring, rel=1e-3)  # measured 1.2e-4
    early = nop.simulate(ur5.robot, quiet, seed=0, plant_delay=0.2 - quiet.dt / 6)
    assert np.abs(early.x - delayed.x).max() <= 2e-3  # measured 6.4e-4
    tick_off = simulate_mujoco(ur5, config=quiet, seed=0, plant_delay=0.201)
    assert np.abs(ring.x[:, 6:] - tick_off.x[:, 6:]).max() >= 2e-2  # measured 2.6e-2


@needs_ur5
def test_bad_plant_delays_name_plant_delay(ur5: MujocoPlant) -> None:
    config = nop.Config(duration=0.1)
    for bad in (-0.1, float("nan"), float("inf"), 0.0004, [0.2, 0.2], [[0.0, 0.2], [1.0, 0.25]], "soon", 2000.0):
        with pytest.raises(nop.ConfigError) as e:
            simulate_mujoco(ur5, config=config, plant_delay=bad)
        assert e.value.field == "plant_delay", bad
        with pytest.raises(nop.ConfigError) as e:
            nop.simulate(ur5.robot, config, plant=ur5, plant_delay=bad)
        assert e.value.field == "plant_delay", bad
    with pytest.raises(nop.ConfigError) as e:
        nop.simulate(config=config, plant="mujoco", system=nop.Unicycle(), plant_delay=0.2)
    assert e.value.field == "plant_delay"
    assert ur5.actuator_delay is None  # the plant given is left as it was


@needs_ur5
def test_the_motors_history_is_sized_for_the_timestep(ur5: MujocoPlant) -> None:
    plant = ur5.with_actuator_delay(0.2, nop.Config(plant_substeps=2))
    assert list(plant.model.actuator_history[:, 0]) == [400] * 6 and plant.model.opt.timestep == 0.0005
    plant.configure(nop.Config())  # nsample is compiled in: a new timestep compiles again
    assert list(plant.model.actuator_history[:, 0]) == [200] * 6 and plant.model.opt.timestep == 0.001
    x = plant.reset(np.zeros(12), hold=np.full(6, 3.0))
    np.testing.assert_array_equal(plant.arriving(), 3.0)
    for k in range(201):
        np.testing.assert_array_equal(plant.arriving(), 3.0 if k < 200 else 0.0)
        x = plant.step(np.zeros(6))
    assert np.all(np.isfinite(x))
