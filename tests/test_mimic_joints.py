"""Mimic joints (URDF ``<mimic>``) against Pinocchio: nop reads them as
``pinocchio.buildModelFromUrdf(path, mimic=True)`` does, a mimic joint being no
coordinate (its position multiplier · q_master + offset). RNEA, ABA and CRBA on
every robot of example-robot-data with movable mimic joints, against two
references: Pinocchio's mimic model where Pinocchio builds one (its ABA refuses
mimic joints, so forward dynamics is M_r⁻¹ (τ − h_r) from its CRBA and RNEA),
and on every such robot Pinocchio's model of the tree with the constraint
q = G q_r + o applied (τ_r = Gᵀ τ, M_r = Gᵀ M G); the two references agree
where both exist. Then the typed errors, the records (hash, datasets) and the
published Panda from the shell with its fingers as mimic joints."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import nop

pin = pytest.importorskip("pinocchio", reason="Pinocchio (pip package `pin`) is needed for these cross-checks")

from test_locked_joints import EXAMPLE_URDFS, _train_module  # noqa: E402
from test_locked_joints import dynamics_errors as compare  # noqa: E402
from urdf_gen import gripper_urdf as _gripper  # noqa: E402

TOL = 1e-9
# Robots of example-robot-data whose movable mimic joints nop reads (alex_psyonic_hands and
# romeo are refused, see test_dynamics_pinocchio.py), and those Pinocchio builds a mimic
# model of (for talos_full_v2 it fails: "The parent joint of the mimic joint is not in the
# kinematic tree", its masters come after their mimic joints in its depth-first order).
MIMIC_ROBOTS = {"baxter", "panda", "panda_collision", "pr2", "talos_full_v2", "talos_full_v2_box", "tiago_pro"}
PIN_MIMIC_ROBOTS = {"baxter", "panda", "panda_collision", "pr2", "tiago_pro"}


def _pin_q(model, joint_names: list[str], angles: dict[str, float]) -> np.ndarray:
    """Pinocchio's q for the joints' positions `angles` (cos, sin for a continuous joint)."""
    q = pin.neutral(model)
    for name in joint_names:
        j = model.joints[model.getJointId(name)]
        if j.nq == 2:
            q[j.idx_q], q[j.idx_q + 1] = math.cos(angles[name]), math.sin(angles[name])
        else:
            q[j.idx_q] = angles[name]
    return q


def _symmetric(m) -> np.ndarray:
    m = np.array(m)
    return np.triu(m) + np.triu(m, 1).T


class TreeRef:
    """Pinocchio's model of the whole tree (mimic=False: every joint a coordinate) with
    q = G q_r + o applied: τ_r = Gᵀ τ, M_r = Gᵀ M G, q̈_r = M_r⁻¹ (τ_r − Gᵀ h)."""

    def __init__(self, path: Path, robot: nop.Robot):
        self.model = pin.buildModelFromUrdf(str(path))
        self.data = self.model.createData()
        self.names = list(robot.joint_names)
        self.mimic = robot.mimic_joints
        self.all = self.names + list(self.mimic)
        self.g = np.zeros((self.model.nv, robot.nv))
        for k, name in enumerate(self.names):
            self.g[self.model.joints[self.model.getJointId(name)].idx_v, k] = 1.0
        for name, rel in self.mimic.items():
            self.g[self.model.joints[self.model.getJointId(name)].idx_v, self.names.index(rel["joint"])] = rel["multiplier"]

    def q(self, q_r):
        angles = dict(zip(self.names, q_r))
        for name, rel in self.mimic.items():
            angles[name] = rel["multiplier"] * angles[rel["joint"]] + rel["offset"]
        return _pin_q(self.model, self.all, angles)

    def rnea(self, q, v, a):
        return self.g.T @ pin.rnea(self.model, self.data, self.q(q), self.g @ v, self.g @ a)

    def crba(self, q):
        return self.g.T @ _symmetric(pin.crba(self.model, self.data, self.q(q))) @ self.g

    def aba(self, q, v, tau):
        return np.linalg.solve(self.crba(q), tau - self.rnea(q, v, np.zeros_like(v)))


class MimicRef:
    """Pinocchio's own mimic model (buildModelFromUrdf(path, mimic=True)), in nop's coordinate
    order; forward dynamics from its CRBA and RNEA (pin.aba refuses mimic joints)."""

    def __init__(self, path: Path, robot: nop.Robot):
        self.model = pin.buildModelFromUrdf(str(path), mimic=True)
        self.data = self.model.createData()
        m = self.model
        independent = [m.names[i] for i in range(1, m.njoints) if m.joints[i].shortname() != "JointModelMimic"]
        assert independent == list(robot.joint_names), "nop's coordinate order is not Pinocchio's"
        assert m.nv == robot.nv
        self.names = independent
        self.idx_v = np.array([m.joints[m.getJointId(n)].idx_v for n in independent], dtype=int)

    def _v(self, x):
        out = np.zeros(self.model.nv)
        out[self.idx_v] = x
        return out

    def rnea(self, q, v, a):
        q_pin = _pin_q(self.model, self.names, dict(zip(self.names, q)))
        return np.asarray(pin.rnea(self.model, self.data, q_pin, self._v(v), self._v(a)))[self.idx_v]

    def crba(self, q):
        q_pin = _pin_q(self.model, self.names, dict(zip(self.names, q)))
        return _symmetric(pin.crba(self.model, self.data, q_pin))[np.ix_(self.idx_v, self.idx_v)]

    def aba(self, q, v, tau):
        return np.linalg.solve(self.crba(q), tau - self.rnea(q, v, np.zeros_like(v)))


def _movable_mimic(path: Path) -> bool:
    root = ET.parse(path).getroot()
    return any(j.find("mimic") is not None and j.get("type") != "fixed" for j in root.findall("joint"))


MIMIC_URDFS = [p for p in EXAMPLE_URDFS if _movable_mimic(p)]


@pytest.mark.skipif(not EXAMPLE_URDFS, reason="the example-robot-data package (test extra) is not installed")
@pytest.mark.filterwarnings("ignore::UserWarning")
def test_example_robot_data_mimic_vs_pinocchio():
    """Every example-robot-data robot with movable mimic joints that nop reads, against the tree
    with the constraint applied and, where Pinocchio builds one, its mimic model; the largest
    errors are printed (pytest -s)."""
    compared, with_pin_mimic, worst = [], [], {}
    for k, path in enumerate(MIMIC_URDFS):
        try:
            robot = nop.Robot.from_urdf(path)
        except nop.UrdfError:
            continue  # alex_psyonic_hands, romeo: test_dynamics_pinocchio.py checks why
        assert robot.mimic_joints and not set(robot.mimic_joints) & set(robot.joint_names)
        assert len(robot.link_names) == robot.nv + len(robot.mimic_joints)
        tree = TreeRef(path, robot)
        errors = compare(robot, tree, k)
        assert all(e < TOL for e in errors.values()), f"{path.stem} vs the tree with the constraint: {errors}"
        for name, e in errors.items():
            if e >= worst.get(name, (0.0, ""))[0]:
                worst[name] = (e, path.stem)
        compared.append(path.stem)
        try:
            pin.buildModelFromUrdf(str(path), mimic=True)
        except ValueError:
            continue
        own = compare(robot, MimicRef(path, robot), k)
        assert all(e < TOL for e in own.values()), f"{path.stem} vs Pinocchio's mimic model: {own}"
        # The two references are one: the tree's reduction is Pinocchio's mimic model.
        mimic_ref, q = MimicRef(path, robot), np.clip(np.linspace(-0.5, 0.5, robot.nv), *np.asarray(robot.position_limits).T)
        np.testing.assert_allclose(tree.crba(q), mimic_ref.crba(q), atol=1e-10)
        with_pin_mimic.append(path.stem)
    assert set(compared) == MIMIC_ROBOTS, compared
    assert set(with_pin_mimic) == PIN_MIMIC_ROBOTS, with_pin_mimic
    print(f"\nmimic joints vs Pinocchio on {len(compared)} robots ({len(with_pin_mimic)} with its mimic model); worst: {worst}")


def test_mimic_model_invariants():
    """ABA∘RNEA is the identity on the reduced coordinates; CRBA's columns are RNEA's at unit
    accelerations less the bias; ½ q̇ᵀ M q̇ is the kinetic energy; Y θ = τ."""
    robot = nop.Robot.from_urdf_string(_gripper('<mimic joint="finger1" multiplier="-0.7" offset="0.01"/>'))
    assert robot.nv == 2 and len(robot.link_names) == 3
    rng = np.random.default_rng(3)
    q, v, a = rng.normal(size=(3, robot.nv)) * 0.3
    np.testing.assert_allclose(robot.aba(q, v, robot.rnea(q, v, a)), a, atol=1e-9)
    bias = robot.rnea(q, v, np.zeros(robot.nv))
    columns = np.stack([robot.rnea(q, v, e) - bias for e in np.eye(robot.nv)], axis=1)
    np.testing.assert_allclose(robot.crba(q), columns, atol=1e-9)
    y = robot.joint_torque_regressor(q, v, a)
    assert y.shape == (2, 30)
    np.testing.assert_allclose(y @ robot.inertial_parameters(), robot.rnea(q, v, a), atol=1e-9)


@pytest.mark.parametrize(
    "extra, finger1, match",
    [
        ('<mimic joint="thumb"/>', "prismatic", "joint 'finger2' mimics joint 'thumb', which does not exist"),
        ('<mimic joint="finger1"/>', "fixed", "joint 'finger2' mimics joint 'finger1', which is fixed"),
        ('<mimic joint="finger1" multiplier="0"/>', "prismatic", "joint 'finger2' mimics joint 'finger1' with multiplier 0"),
        ('<mimic joint="finger1" multiplier="nan"/>', "prismatic", "'finger2'.*multiplier NaN"),
        ('<mimic joint="finger2"/>', "prismatic", "'finger2'.*cannot mimic itself"),
    ],
)
def test_bad_mimic_joints_are_urdf_errors(extra, finger1, match):
    with pytest.raises(nop.UrdfError, match=match):
        nop.Robot.from_urdf_string(_gripper(extra, finger1))


def test_a_mimic_chain_is_refused():
    chain = _gripper('<mimic joint="finger1"/>').replace(
        '<axis xyz="0 1 0"/><limit lower="-0.05"', '<axis xyz="0 1 0"/><mimic joint="wrist"/><limit lower="-0.05"', 1
    )
    assert chain.count("<mimic") == 2
    with pytest.raises(nop.UrdfError, match="itself mimics joint 'wrist': mimic chains are not supported"):
        nop.Robot.from_urdf_string(chain)


def test_the_mimic_relation_is_recorded():
    robot = nop.Robot.from_urdf_string(_gripper('<mimic joint="finger1" multiplier="-1"/>'))
    assert robot.mimic_joints == {"finger2": {"joint": "finger1", "multiplier": -1.0, "offset": 0.0}}
    assert robot.joint_names == ["wrist", "finger1"]
    other = nop.Robot.from_urdf_string(_gripper('<mimic joint="finger1" multiplier="-0.5"/>'))
    assert robot.dynamics_hash != other.dynamics_hash
    assert nop.Robot.from_urdf_string(_gripper("")).mimic_joints == {}
    from nop.simulation import describe_robot

    assert describe_robot(robot)["mimic_joints"] == robot.mimic_joints
    assert "mimic_joints" not in describe_robot(nop.Robot.xarm6())
    # A mimic robot travels (to a Ray worker) as its exact description, its relations included.
    import pickle

    back = pickle.loads(pickle.dumps(robot))
    assert back.dynamics_hash == robot.dynamics_hash and back.mimic_joints == robot.mimic_joints
    q = np.linspace(-0.3, 0.4, robot.nv)
    assert np.array_equal(back.crba(q), robot.crba(q))


# --- the published Panda from the shell, its fingers as mimic joints -----------------------------

PANDA = next((p for p in EXAMPLE_URDFS if p.as_posix().endswith("panda_description/urdf/panda.urdf")), None)
PANDA_MIMIC = {"panda_finger_joint2": {"joint": "panda_finger_joint1", "multiplier": 1.0, "offset": 0.0}}


@pytest.mark.skipif(PANDA is None, reason="the example-robot-data package (test extra) is not installed")
def test_published_panda_with_mimic_fingers_from_the_shell(tmp_path, capsys):
    """nop rollouts → train_fno.py → nop demo → nop pareto on example-robot-data's panda.urdf as
    published, no --lock: 8 coordinates, the second finger following the first (tiny training:
    the plumbing, not the accuracy)."""
    pytest.importorskip("onnxscript")
    from nop.cli import main

    assert main(["info", "--urdf", str(PANDA)]) == 0
    assert "nv=8" in capsys.readouterr().out
    data, models = tmp_path / "panda.npz", tmp_path / "models"
    assert main(["rollouts", "--urdf", str(PANDA), "--n", "300", "--out", str(data), "--no-progress", "--threads", "1"]) == 0
    ds = nop.Dataset.load(data)
    assert ds.nv == 8 and "panda_finger_joint2" not in ds.joint_names
    assert ds.metadata["robot"]["mimic_joints"] == PANDA_MIMIC
    assert ds.robot().dynamics_hash == nop.Robot.from_urdf(PANDA).dynamics_hash
    tiny = ["--width", "8", "--layers", "1", "--modes", "4", "--grid", "20", "--test-n", "40", "--quiet", "--threads", "1"]
    assert _train_module().main(["--case", "2", "--data", str(data), "--out", str(models), "--epochs", "1", *tiny]) == 0
    card = nop.ModelCard.load(models / "panda_case2.onnx")
    assert card.to_dict()["robot"]["mimic_joints"] == PANDA_MIMIC
    card.check(nop.Robot.from_urdf(PANDA), ds.config, 2)
    # A model of the mimic Panda is refused on the Panda with its fingers locked (another robot).
    locked = nop.Robot.from_urdf(PANDA, locked_joints={"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0})
    with pytest.raises(nop.ConfigError):
        card.check(locked, ds.config, 2)
    demo = tmp_path / "demo"
    assert main(["demo", "--urdf", str(PANDA), "--models", str(models), "--duration", "1", "--out", str(demo)]) == 0
    result = json.loads((demo / "results.json").read_text())
    assert result["robot"]["mimic_joints"] == PANDA_MIMIC and result["robot"]["nv"] == 8
    assert {"Numerical", "Case 2"} <= {row["method"] for row in result["rows"]}
    pareto = tmp_path / "pareto"
    assert main(["pareto", "--urdf", str(PANDA), "--models", str(models), "--quick", "--out", str(pareto)]) == 0
    rows = json.loads((pareto / "pareto-D200ms.json").read_text())
    assert rows["robot"]["nv"] == 8 and rows["robot"]["mimic_joints"] == PANDA_MIMIC
    assert any(row["predictor"] == "case2" for row in rows["rows"])
