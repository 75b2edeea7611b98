"""A plant that differs from its model (issue 13): payloads, scaled inertias and
joint friction against Pinocchio; the nominal path bit-identical; the mismatch
recorded; data from the plant."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import nop

pin = pytest.importorskip("pinocchio")
from test_dynamics_pinocchio import BUNDLED_XARM6, XARM6_JOINTS, PinRef, random_states  # noqa: E402

ROBOT = nop.Robot.xarm6()


def _with_payload_urdf(mass: float, com, inertia) -> str:
    """The bundled xArm6 with a payload body welded to link6 by a fixed joint."""
    text = BUNDLED_XARM6.read_text()
    (ixx, ixy, ixz), (_, iyy, iyz), (_, _, izz) = inertia
    extra = f"""
  <link name="payload"><inertial><origin xyz="{com[0]} {com[1]} {com[2]}" rpy="0 0 0"/><mass value="{mass}"/>
    <inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/></inertial></link>
  <joint name="payload_mount" type="fixed"><parent link="link6"/><child link="payload"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
</robot>"""
    return re.sub(r"</robot>\s*$", extra, text)


def test_payload_matches_pinocchio_with_the_payload_body_added(tmp_path):
    inertia = [[0.01, 0.001, 0.0], [0.001, 0.02, 0.002], [0.0, 0.002, 0.015]]
    plant = ROBOT.with_payload(2.5, com=[0.01, -0.02, 0.06], inertia=inertia)
    urdf = tmp_path / "payload.urdf"
    urdf.write_text(_with_payload_urdf(2.5, [0.01, -0.02, 0.06], inertia))
    ref = PinRef(urdf, XARM6_JOINTS)
    q, v, a, tau = random_states(np.random.default_rng(3), 6, 20)
    for k in range(20):
        np.testing.assert_allclose(plant.rnea(q[k], v[k], a[k]), ref.rnea(q[k], v[k], a[k]), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(plant.aba(q[k], v[k], tau[k]), ref.aba(q[k], v[k], tau[k]), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(plant.crba(q[k]), ref.crba(q[k]), rtol=1e-9, atol=1e-9)
    # The payload changes the dynamics, and is recorded.
    assert np.abs(plant.gravity(q[0]) - ROBOT.gravity(q[0])).max() > 1.0
    mods = [json.loads(m) for m in plant.modifications]
    assert mods == [{"payload": {"link": "link6", "mass": 2.5, "com": [0.01, -0.02, 0.06], "inertia": inertia}}]


def test_scaled_inertias_match_pinocchio_with_scaled_parameters():
    scale = [1.2, 0.8, 1.1, 0.9, 1.2, 0.8]
    plant = ROBOT.with_scaled_inertias(scale)
    ref = PinRef(BUNDLED_XARM6, XARM6_JOINTS)
    model = ref.model
    for k, name in enumerate(XARM6_JOINTS):
        jid = model.getJointId(name)
        inertia = model.inertias[jid]
        model.inertias[jid] = pin.Inertia(inertia.mass * scale[k], inertia.lever, inertia.inertia * scale[k])
    ref.data = model.createData()
    q, v, a, tau = random_states(np.random.default_rng(4), 6, 20)
    for k in range(20):
        np.testing.assert_allclose(plant.rnea(q[k], v[k], a[k]), ref.rnea(q[k], v[k], a[k]), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(plant.aba(q[k], v[k], tau[k]), ref.aba(q[k], v[k], tau[k]), rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(ROBOT.with_scaled_inertias(1.0).aba(q, v, tau), ROBOT.aba(q, v, tau))


def test_joint_friction_is_aba_of_the_input_less_the_friction_torque():
    damping, friction, vs = np.array([2.0, 1.5, 1.0, 0.5, 0.3, 0.1]), np.array([0.5, 0.4, 0.3, 0.2, 0.1, 0.05]), 0.1
    plant = ROBOT.with_joint_friction(damping=damping, friction=friction, velocity=vs)
    ref = PinRef(BUNDLED_XARM6, XARM6_JOINTS)
    q, v, _, tau = random_states(np.random.default_rng(5), 6, 20)
    for k in range(20):
        tau_f = damping * v[k] + friction * np.tanh(v[k] / vs)
        np.testing.assert_allclose(plant.forward_dynamics(q[k], v[k], tau[k]), ref.aba(q[k], v[k], tau[k] - tau_f), rtol=1e-9, atol=1e-9)
    # aba itself stays Pinocchio's (friction ignored); forward_dynamics of a plain robot is aba.
    np.testing.assert_array_equal(plant.aba(q, v, tau), ROBOT.aba(q, v, tau))
    np.testing.assert_array_equal(ROBOT.forward_dynamics(q, v, tau), ROBOT.aba(q, v, tau))
    # M (q̈_free − q̈_plant) is the friction torque, and it dissipates: q̇ · τ_f > 0.
    for k in range(5):
        tau_f = damping * v[k] + friction * np.tanh(v[k] / vs)
        dq = ROBOT.aba(q[k], v[k], tau[k]) - plant.forward_dynamics(q[k], v[k], tau[k])
        np.testing.assert_allclose(ROBOT.crba(q[k]) @ dq, tau_f, rtol=1e-9, atol=1e-9)
        assert v[k] @ tau_f > 0


def test_friction_from_the_urdf_and_bad_parameters():
    urdf = BUNDLED_XARM6.read_text().replace('<dynamics damping="1.0" friction="1.0"/>', '<dynamics damping="0.7" friction="0.2"/>', 1)
    robot = nop.Robot.from_urdf_string(urdf)
    assert robot.damping[:2] == [0.7, 1.0] and robot.friction[:2] == [0.2, 1.0]
    plant = robot.with_joint_friction()
    assert json.loads(plant.modifications[0])["joint_friction"]["damping"][0] == 0.7
    for bad in (dict(damping=-1.0), dict(friction=float("nan")), dict(velocity=0.0), dict(damping=[1.0, 2.0])):
        with pytest.raises((nop.ConfigError, nop.ShapeError)):
            ROBOT.with_joint_friction(**bad)
    for bad in (
        dict(mass=-1.0),
        dict(mass=1.0, com=[0, 0, float("inf")]),
        dict(mass=1.0, inertia=[[1, 2, 0], [2, 1, 0], [0, 0, 1]]),
        dict(mass=1.0, link="nope"),
    ):
        with pytest.raises(nop.ConfigError):
            ROBOT.with_payload(**bad)


def test_the_nominal_path_is_bit_identical():
    a = nop.simulate(duration=2.0, seed=4)
    b = nop.simulate(duration=2.0, seed=4, model_robot=ROBOT)
    c = nop.simulate(robot=ROBOT.with_scaled_inertias(1.0), duration=2.0, seed=4, model_robot=ROBOT)
    for r in (b, c):
        np.testing.assert_array_equal(a.x, r.x)
        np.testing.assert_array_equal(a.z, r.z)
    d1, d2 = nop.rollouts(n=300, duration=1.0, progress=False), nop.rollouts(n=300, duration=1.0, progress=False)
    np.testing.assert_array_equal(d1.prediction, d2.prediction)


def test_mismatch_degrades_the_nominal_predictor_and_is_recorded():
    plant = ROBOT.with_payload(3.0, com=[0, 0, 0.05])
    exact = nop.simulate(duration=3.0, seed=1, noise_std=0.0)
    mismatched = nop.simulate(robot=plant, model_robot=ROBOT, duration=3.0, seed=1, noise_std=0.0)
    assert exact.position_prediction_error.max() < 1e-9
    assert mismatched.position_prediction_error.max() > 1e-3
    assert mismatched.metadata["plant"]["modifications"][0]["payload"]["mass"] == 3.0
    assert mismatched.metadata["model_robot"]["modifications"] == []


def test_plant_data_labels_are_the_plants_true_future():
    plant = ROBOT.with_joint_friction(damping=1.0, friction=0.0)
    # The light wrist (8e-5 kg·m²) makes damping 1 N·m·s/rad stiff: sub-steps keep RK4 stable.
    substeps = plant.stable_substeps(0.001)
    assert substeps >= 5 and ROBOT.stable_substeps(0.001) == 1
    config = nop.dataset.default_data_config().replace(plant_substeps=substeps)
    ds = nop.rollouts(n=60, duration=1.0, stride=10, progress=False, robot=plant, model_robot=ROBOT, noise_std=0.0, config=config)
    assert ds.metadata["labels"] == "the plant's true future states"
    assert ds.metadata["plant"]["modifications"][0]["joint_friction"]["damping"] == [1.0] * 6
    # Noise-free: the label is the plant's state D later in the same rollout; the nominal exact predictor misses it.
    t = ds.time
    later = {round(tt, 6): i for i, tt in enumerate(t)}
    checked = 0
    for i, ti in enumerate(t):
        j = later.get(round(ti + 0.2, 6))
        if j is not None and ds.rollout[j] == ds.rollout[i]:
            np.testing.assert_allclose(ds.prediction[i], ds.measurement[j], atol=1e-9)
            checked += 1
    assert checked > 10
    nominal = nop.rollouts(n=60, duration=1.0, stride=10, progress=False, robot=ROBOT, noise_std=0.0, config=config)
    assert np.abs(nominal.prediction - ds.prediction).max() > 1e-3
    with pytest.raises(nop.ConfigError, match="labels"):
        ds.validate(3)
