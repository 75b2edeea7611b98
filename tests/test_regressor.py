"""The joint-torque regressor and the inertial parameters against Pinocchio's
(`computeJointTorqueRegressor`, `Inertia.toDynamicParameters`) on the bundled and the
vendor's xArm6 and every fixed-base arm of example-robot-data that nop loads; and
Y θ = rnea from Python."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio", reason="Pinocchio (pip package `pin`) is needed for these cross-checks")

import nop  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_dynamics_pinocchio import (  # noqa: E402
    BUNDLED_XARM6,
    EXAMPLE_MIMIC,
    EXAMPLE_REFUSED,
    EXAMPLE_URDFS,
    SHARED_XARM6,
    SHARED_XARM6_ABSENT,
    PinRef,
    _pin_fixed_base,
)


def _compare(path: Path, rng: np.random.Generator) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robot = nop.Robot.from_urdf(path)
    ref = PinRef(path, list(robot.joint_names))
    m = ref.model
    # Column block of nop's body k is Pinocchio's joint of the same name.
    blocks = [m.getJointId(name) - 1 for name in robot.joint_names]
    cols = np.concatenate([np.arange(10 * b, 10 * b + 10) for b in blocks])
    theta_pin = np.concatenate([m.inertias[j].toDynamicParameters() for j in range(1, m.njoints)])
    theta = robot.inertial_parameters()
    scale = max(1.0, float(np.abs(theta_pin).max()))
    np.testing.assert_allclose(theta, theta_pin[cols], rtol=1e-9, atol=1e-12 * scale, err_msg=f"{path.name}: θ")
    for _ in range(4):
        q, v, a = rng.uniform(-np.pi, np.pi, robot.nv), rng.normal(0, 2, robot.nv), rng.normal(0, 2, robot.nv)
        y_pin = pin.computeJointTorqueRegressor(m, ref.data, ref.q(q), ref.v(v), ref.v(a))
        y_pin = np.asarray(y_pin)[ref.idx_v][:, cols]
        y = robot.joint_torque_regressor(q, v, a)
        np.testing.assert_allclose(y, y_pin, rtol=1e-9, atol=1e-9 * max(1.0, float(np.abs(y_pin).max())), err_msg=path.name)
        np.testing.assert_allclose(y @ theta, robot.rnea(q, v, a), rtol=1e-9, atol=1e-9)
    return robot.nv


def test_the_bundled_and_the_vendors_xarm6() -> None:
    rng = np.random.default_rng(0)
    assert _compare(BUNDLED_XARM6, rng) == 6
    if SHARED_XARM6 is None:
        pytest.skip(SHARED_XARM6_ABSENT)
    assert _compare(SHARED_XARM6, rng) == 6


@pytest.mark.skipif(not EXAMPLE_URDFS, reason="the example-robot-data package (test extra) is not installed")
def test_every_example_robot_data_arm_nop_loads() -> None:
    rng = np.random.default_rng(1)
    compared = []
    for path in EXAMPLE_URDFS:
        model = _pin_fixed_base(path)
        # Mimic robots against Pinocchio's mimic model: test_mimic_joints.py (Y θ = τ there too).
        if model is None or path.stem in {*EXAMPLE_REFUSED, *EXAMPLE_MIMIC} or not 0 < model.nv <= 40:
            continue
        if any(model.joints[j].nv != 1 for j in range(1, model.njoints)):
            continue  # a joint nop does not have (spherical, planar, ...)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                nop.Robot.from_urdf(path)
        except nop.NopError:
            continue
        _compare(path, rng)
        compared.append(path.stem)
    assert len(compared) >= 10, compared
    assert {"ur5_robot", "z1"} <= set(compared), compared


def test_batched_regressor_and_an_identified_payload() -> None:
    """A payload is 10 parameters of the last body: least squares on Y recovers them."""
    robot = nop.Robot.xarm6()
    plant = robot.with_payload(1.0, [0.0, 0.0, 0.05])
    rng = np.random.default_rng(2)
    q, v, a = rng.uniform(-2, 2, (40, 6)), rng.normal(0, 1, (40, 6)), rng.normal(0, 2, (40, 6))
    y = robot.joint_torque_regressor(q, v, a)
    assert y.shape == (40, 6, 60)
    np.testing.assert_array_equal(y[3], robot.joint_torque_regressor(q[3], v[3], a[3]))
    # Torques measured on the plant, the nominal model's prediction removed: Y_6 Δπ_6 = Δτ.
    dtau = (plant.rnea(q, v, a) - robot.rnea(q, v, a)).reshape(-1)
    delta, *_ = np.linalg.lstsq(y[:, :, 50:60].reshape(-1, 10), dtau, rcond=None)
    expected = plant.inertial_parameters()[50:] - robot.inertial_parameters()[50:]
    np.testing.assert_allclose(delta, expected, atol=1e-9)
    identified = robot.with_inertial_parameters(
        np.concatenate([robot.inertial_parameters()[:50], robot.inertial_parameters()[50:] + delta]), require_physical=False
    )
    np.testing.assert_allclose(identified.rnea(q, v, a), plant.rnea(q, v, a), rtol=1e-9, atol=1e-9)
    with pytest.raises(nop.ConfigError) as e:
        robot.with_inertial_parameters(robot.inertial_parameters())  # link2 and link3 are not physical bodies
    assert e.value.field == "theta[10..20]"
    with pytest.raises(nop.ShapeError):
        robot.with_inertial_parameters(np.zeros(59))
