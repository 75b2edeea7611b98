"""Locked joints (`Robot.from_urdf(path, locked_joints={name: value})`) against
Pinocchio's `buildReducedModel`: RNEA, ABA and CRBA of the reduced model on the
bundled xArm6, the vendor's xArm6 (shared folder, when present) and every
fixed-base robot of example-robot-data (when installed), including those with
mimic joints, whose mimic joints are locked; the typed errors; the record in
datasets and model cards (a model trained on a locked robot is refused on the
unlocked one)."""

from __future__ import annotations

import importlib
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_file

import nop

pin = pytest.importorskip("pinocchio", reason="Pinocchio (pip package `pin`) is needed for these cross-checks")

REPO_ROOT = Path(__file__).resolve().parents[1]
BUNDLED_XARM6 = REPO_ROOT / "python" / "nop" / "data" / "xarm6.urdf"
SHARED_XARM6, SHARED_XARM6_ABSENT = shared_file("robots/xarm6.urdf")
TOL = 1e-9


def _example_robot_data() -> list[Path]:
    import importlib.metadata

    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return []
    return sorted(Path(str(dist.locate_file(f))) for f in dist.files or [] if str(f).endswith(".urdf"))


EXAMPLE_URDFS = _example_robot_data()
# Refused by nop for other reasons than mimic joints (see test_dynamics_pinocchio.py).
NOT_LOADED = {"romeo_laas_small"}


def _joints(path: Path) -> tuple[list[ET.Element], set[str]]:
    """The movable joints of a description, and the names of its mimic joints."""
    root = ET.parse(path).getroot()
    movable = [j for j in root.iter("joint") if j.get("type") in ("revolute", "continuous", "prismatic")]
    return movable, {j.get("name") for j in movable if j.find("mimic") is not None}


def _value(joint: ET.Element, rng: np.random.Generator) -> float:
    limit = joint.find("limit")
    if joint.get("type") == "continuous" or limit is None:
        return float(rng.uniform(-math.pi, math.pi))
    lo, hi = float(limit.get("lower", 0.0)), float(limit.get("upper", 0.0))
    return float(rng.uniform(max(lo, -math.pi), min(hi, math.pi)))


class ReducedRef:
    """Pinocchio's `buildReducedModel` of a URDF with `locked` joints, in nop's coordinate order."""

    def __init__(self, path: Path, locked: dict[str, float], joint_names: list[str]):
        full = pin.buildModelFromUrdf(str(path))
        q0 = pin.neutral(full)
        ids = []
        for name, value in locked.items():
            jid = full.getJointId(name)
            j = full.joints[jid]
            if j.nq == 2:
                q0[j.idx_q], q0[j.idx_q + 1] = math.cos(value), math.sin(value)
            else:
                q0[j.idx_q] = value
            ids.append(jid)
        self.model = pin.buildReducedModel(full, ids, q0)
        self.data = self.model.createData()
        m = self.model
        assert sorted(m.names[i] for i in range(1, m.njoints)) == sorted(joint_names)
        self.idx_q, self.nq_j, self.idx_v = [], [], []
        for name in joint_names:
            j = m.joints[m.getJointId(name)]
            self.idx_q.append(j.idx_q)
            self.nq_j.append(j.nq)
            self.idx_v.append(j.idx_v)
        self.idx_v = np.array(self.idx_v, dtype=int)

    def q(self, q_nop):
        out = np.zeros(self.model.nq)
        for k, (iq, nq) in enumerate(zip(self.idx_q, self.nq_j)):
            if nq == 2:
                out[iq], out[iq + 1] = math.cos(q_nop[k]), math.sin(q_nop[k])
            else:
                out[iq] = q_nop[k]
        return out

    def v(self, x):
        out = np.zeros(self.model.nv)
        out[self.idx_v] = x
        return out

    def rnea(self, q, v, a):
        return np.asarray(pin.rnea(self.model, self.data, self.q(q), self.v(v), self.v(a)))[self.idx_v]

    def aba(self, q, v, tau):
        return np.asarray(pin.aba(self.model, self.data, self.q(q), self.v(v), self.v(tau)))[self.idx_v]

    def crba(self, q):
        m = np.array(pin.crba(self.model, self.data, self.q(q)))
        m = np.triu(m) + np.triu(m, 1).T
        return m[np.ix_(self.idx_v, self.idx_v)]


def compare(path: Path, locked: dict[str, float], seed: int, n: int = 3) -> dict[str, float]:
    """Largest relative errors of nop's locked robot against Pinocchio's reduced model."""
    robot = nop.Robot.from_urdf(path, locked_joints=locked)
    assert robot.locked_joints == dict(sorted(locked.items()))
    assert not set(locked) & set(robot.joint_names)
    ref = ReducedRef(path, locked, list(robot.joint_names))
    assert list(robot.joint_names) == [ref.model.names[i] for i in range(1, ref.model.njoints)], "coordinate order"
    return dynamics_errors(robot, ref, seed, n)


def dynamics_errors(robot: nop.Robot, ref, seed: int, n: int = 3) -> dict[str, float]:
    """Largest relative errors of nop's RNEA, CRBA and ABA against a reference with the same
    three methods, at `n` random states within the joint limits (also test_mimic_joints')."""
    rng = np.random.default_rng(seed)
    limits = np.clip(np.asarray(robot.position_limits), -math.pi, math.pi)
    errors = {"rnea": 0.0, "aba": 0.0, "crba": 0.0}
    for _ in range(n):
        q = rng.uniform(limits[:, 0], limits[:, 1])
        v, a, tau = rng.normal(size=robot.nv), rng.normal(size=robot.nv), rng.normal(0.0, 10.0, size=robot.nv)
        m = ref.crba(q)
        for name, got, want in (("rnea", robot.rnea(q, v, a), ref.rnea(q, v, a)), ("crba", robot.crba(q), m)):
            errors[name] = max(errors[name], float(np.abs(got - want).max() / (1.0 + np.abs(want).max())))
        # Forward dynamics by its backward error, robust to ill-conditioned M (near-massless links).
        got, want = robot.aba(q, v, tau), ref.aba(q, v, tau)
        scale = np.abs(m).sum(axis=1).max() * np.abs(want).max() + np.abs(tau).max()
        errors["aba"] = max(errors["aba"], float(np.abs(m @ (got - want)).max() / scale))
    return errors


def _assert_small(errors: dict[str, float], label: str) -> None:
    assert all(e < TOL for e in errors.values()), f"{label}: {errors}"


@pytest.mark.parametrize("urdf", [BUNDLED_XARM6, SHARED_XARM6], ids=["bundled", "vendor"])
def test_xarm6_locked_vs_pinocchio(urdf):
    if urdf is None:
        pytest.skip(SHARED_XARM6_ABSENT)
    for seed, locked in enumerate([{"joint1": 0.3}, {"joint6": -1.0, "joint3": -0.5}, {"joint2": 0.0, "joint4": 2.0, "joint5": -0.7}]):
        robot = nop.Robot.from_urdf(urdf, locked_joints=locked)
        assert robot.nv == 6 - len(locked)
        _assert_small(compare(urdf, locked, seed), f"{urdf.name} {locked}")


def test_locked_model_invariants():
    """ABA∘RNEA is the identity on the reduced model; CRBA's columns are RNEA's at unit accelerations less the bias."""
    robot = nop.Robot.from_urdf(BUNDLED_XARM6, locked_joints={"joint2": 0.4, "joint5": -0.2})
    rng = np.random.default_rng(3)
    q, v, a = rng.normal(size=(3, robot.nv))
    np.testing.assert_allclose(robot.aba(q, v, robot.rnea(q, v, a)), a, atol=1e-9)
    bias = robot.rnea(q, v, np.zeros(robot.nv))
    columns = np.stack([robot.rnea(q, v, e) - bias for e in np.eye(robot.nv)], axis=1)
    np.testing.assert_allclose(robot.crba(q), columns, atol=1e-9)


def test_locking_at_zero_is_the_fixed_joint():
    """Locking a joint at 0 is the description with that joint made fixed: the same dynamics."""
    text = BUNDLED_XARM6.read_text()
    fixed = ET.fromstring(text)
    next(j for j in fixed.iter("joint") if j.get("name") == "joint4").set("type", "fixed")
    ours = nop.Robot.from_urdf(BUNDLED_XARM6, locked_joints={"joint4": 0.0})
    theirs = nop.Robot.from_urdf_string(ET.tostring(fixed, encoding="unicode"))
    q = np.linspace(-1.0, 1.0, 5)
    np.testing.assert_allclose(ours.crba(q), theirs.crba(q), atol=1e-12)
    np.testing.assert_allclose(ours.gravity(q), theirs.gravity(q), atol=1e-12)
    assert ours.dynamics_hash != theirs.dynamics_hash, "the lock is part of the dynamics_hash"
    assert nop.Robot.from_urdf(BUNDLED_XARM6).dynamics_hash == nop.Robot.xarm6().dynamics_hash


@pytest.mark.skipif(not EXAMPLE_URDFS, reason="the example-robot-data package (test extra) is not installed")
@pytest.mark.filterwarnings("ignore::UserWarning")
def test_example_robot_data_locked_vs_pinocchio():
    """Every fixed-base robot of example-robot-data that Pinocchio loads, with its mimic joints and one
    other joint locked, against buildReducedModel; the largest errors are printed (pytest -s)."""
    worst: dict[str, tuple[float, str]] = {}
    compared: list[str] = []
    no_reference: list[str] = []
    massless: list[str] = []
    for k, path in enumerate(EXAMPLE_URDFS):
        if path.stem in NOT_LOADED:
            continue
        try:
            pin.buildModelFromUrdf(str(path))
        except Exception:  # noqa: BLE001 - not a robot Pinocchio loads
            continue
        movable, mimic = _joints(path)
        rng = np.random.default_rng(k)
        free = [j for j in movable if j.get("name") not in mimic]
        chosen = [j for j in movable if j.get("name") in mimic] + ([free[len(free) // 2]] if len(free) > 1 else [])
        if not chosen:
            continue
        locked = {j.get("name"): _value(j, rng) for j in chosen}
        try:
            pin.buildReducedModel(pin.buildModelFromUrdf(str(path)), [1], pin.neutral(pin.buildModelFromUrdf(str(path))))
        except ValueError:  # pin's own limitation (a link and a joint of one name): no reference
            no_reference.append(path.stem)
            continue
        try:
            errors = compare(path, locked, k, n=2)
        except nop.UrdfError as e:  # a joint left moving no mass (romeo's RHand once its fingers are locked)
            assert "no mass in its subtree" in str(e), e
            massless.append(path.stem)
            continue
        _assert_small(errors, f"{path.stem} {locked}")
        compared.append(path.stem)
        for name, e in errors.items():
            if e >= worst.get(name, (0.0, ""))[0]:
                worst[name] = (e, path.stem)
    assert {"panda", "ur5_robot", "baxter"} <= set(compared), compared
    print(f"\nlocked joints vs buildReducedModel on {len(compared)} robots; worst relative errors: {worst}")
    print(f"buildReducedModel refuses (frames of one name): {no_reference}; nop refuses (a massless subtree): {massless}")


def test_lock_errors_name_the_joint():
    with pytest.raises(nop.ConfigError, match="no joint 'elbow'") as e:
        nop.Robot.from_urdf(BUNDLED_XARM6, locked_joints={"elbow": 0.0})
    assert e.value.field == "locked_joints['elbow']"
    with pytest.raises(nop.ConfigError, match=r"joint 'joint2' within its limits \[-2.059, 2.0944\]"):
        nop.Robot.from_urdf(BUNDLED_XARM6, locked_joints={"joint2": 3.0})
    with pytest.raises(nop.ConfigError, match="finite"):
        nop.Robot.from_urdf(BUNDLED_XARM6, locked_joints={"joint2": math.nan})
    root = ET.fromstring(BUNDLED_XARM6.read_text())
    next(j for j in root.iter("joint") if j.get("name") == "joint6").set("type", "fixed")
    with pytest.raises(nop.ConfigError, match="joint 'joint6' is fixed"):
        nop.Robot.from_urdf_string(ET.tostring(root, encoding="unicode"), locked_joints={"joint6": 0.0})


# --- the record in datasets and model cards, and the shell ---------------------------------------


def _train_module():
    """`nop.train.fno`, what training/train_fno.py runs."""
    return importlib.import_module("nop.train.fno")


def test_locked_robot_from_the_shell_to_its_card(tmp_path, capsys):
    """`nop rollouts --urdf --lock` records the locks; train_fno.py's card copies them; the card is
    refused on the unlocked robot (and on other locks) with an error naming robot.locked_joints."""
    pytest.importorskip("onnxscript")
    from nop.cli import main

    data = tmp_path / "locked.npz"
    argv = ["rollouts", "--urdf", str(BUNDLED_XARM6), "--lock", "joint6=0.5", "--lock", "joint5", "--n", "200", "--out", str(data)]
    assert main([*argv, "--no-progress", "--threads", "1"]) == 0
    ds = nop.Dataset.load(data)
    assert ds.metadata["robot"]["locked_joints"] == {"joint5": 0.0, "joint6": 0.5}
    assert ds.metadata["robot"]["nv"] == 4 and ds.joint_names == ["joint1", "joint2", "joint3", "joint4"]
    locked = nop.Robot.from_urdf(BUNDLED_XARM6, locked_joints={"joint5": 0.0, "joint6": 0.5})
    assert ds.robot().dynamics_hash == locked.dynamics_hash
    tiny = ["--width", "8", "--layers", "1", "--modes", "4", "--grid", "20", "--test-n", "40", "--quiet", "--threads", "1"]
    assert _train_module().main(["--case", "2", "--data", str(data), "--out", str(tmp_path), "--epochs", "1", *tiny]) == 0
    card = nop.ModelCard.load(tmp_path / "xarm6_case2.onnx")
    assert card.to_dict()["robot"]["locked_joints"] == {"joint5": 0.0, "joint6": 0.5}
    config = nop.Config(delay=ds.metadata["delay"], dt=ds.metadata["dt"])
    card.check(locked, config, 2)
    with pytest.raises(nop.ConfigError, match="locked joints") as e:
        card.check(nop.Robot.xarm6(), config, 2)
    assert e.value.field == "model.robot.locked_joints"
    with pytest.raises(nop.ConfigError) as e:
        card.check(nop.Robot.from_urdf(BUNDLED_XARM6, locked_joints={"joint5": 0.1, "joint6": 0.5}), config, 2)
    assert e.value.field == "model.robot.locked_joints"
    # The bundled xArm6 models are refused on the locked robot, naming the field.
    from nop.operators.export import bundled_model

    with pytest.raises(nop.ConfigError) as e:
        nop.ModelCard.load(bundled_model(2)).check(locked, nop.Config(), 2)
    assert e.value.field == "model.robot.locked_joints"


def test_cli_lock_errors(capsys):
    from nop.cli import main

    assert main(["info", "--urdf", str(BUNDLED_XARM6), "--lock", "joint6=0.5"]) == 0
    assert "nv=5" in capsys.readouterr().out
    assert main(["info", "--lock", "joint6"]) == 2
    assert "--lock with --urdf" in capsys.readouterr().err
    assert main(["info", "--urdf", str(BUNDLED_XARM6), "--lock", "wrist"]) == 2
    assert "no joint 'wrist'" in capsys.readouterr().err
    assert main(["info", "--urdf", str(BUNDLED_XARM6), "--lock", "joint2", "--lock", "joint2=0.1"]) == 2
    assert "twice" in capsys.readouterr().err
    assert main(["info", "--urdf", str(BUNDLED_XARM6), "--lock", "joint2=up"]) == 2  # a usage error: one line
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "argument --lock: 'joint2=up': VALUE must be a number" in err


# --- the published Panda from the shell, its fingers locked ---------------------------------------

PANDA = next((p for p in EXAMPLE_URDFS if p.as_posix().endswith("panda_description/urdf/panda.urdf")), None)
FINGERS = ["--lock", "panda_finger_joint1", "--lock", "panda_finger_joint2"]


@pytest.mark.skipif(PANDA is None, reason="the example-robot-data package (test extra) is not installed")
def test_locked_panda_is_the_fixed_fingers_file():
    """Locking the fingers at 0 is scripts/panda_fixed_fingers.py's hand edit: the same dynamics."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("panda_fixed_fingers", REPO_ROOT / "scripts" / "panda_fixed_fingers.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    edited = nop.Robot.from_urdf_string(script.fixed_fingers(PANDA.read_text()))
    locked = nop.Robot.from_urdf(PANDA, locked_joints={"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0})
    assert locked.joint_names == edited.joint_names and locked.nv == 7
    rng = np.random.default_rng(0)
    for _ in range(3):
        q, v = rng.normal(size=(2, 7))
        np.testing.assert_allclose(locked.crba(q), edited.crba(q), atol=1e-12)
        np.testing.assert_allclose(locked.nonlinear_effects(q, v), edited.nonlinear_effects(q, v), atol=1e-12)
    # The master finger locked alone would leave its mimic finger following nothing.
    with pytest.raises(nop.ConfigError, match="joint 'panda_finger_joint2' locked too") as e:
        nop.Robot.from_urdf(PANDA, locked_joints={"panda_finger_joint1": 0.0})
    assert e.value.field == "locked_joints['panda_finger_joint1']"


@pytest.mark.skipif(PANDA is None, reason="the example-robot-data package (test extra) is not installed")
def test_published_panda_from_the_shell(tmp_path, capsys):
    """nop rollouts → train_fno.py → nop demo → nop pareto on example-robot-data's panda.urdf as
    published, its fingers locked with --lock (tiny training: the plumbing, not the accuracy)."""
    pytest.importorskip("onnxscript")
    import json

    from nop.cli import main

    data, models = tmp_path / "panda.npz", tmp_path / "models"
    assert main(["rollouts", "--urdf", str(PANDA), *FINGERS, "--n", "300", "--out", str(data), "--no-progress", "--threads", "1"]) == 0
    ds = nop.Dataset.load(data)
    assert ds.nv == 7 and ds.metadata["robot"]["locked_joints"] == {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
    tiny = ["--width", "8", "--layers", "1", "--modes", "4", "--grid", "20", "--test-n", "40", "--quiet", "--threads", "1"]
    assert _train_module().main(["--case", "2", "--data", str(data), "--out", str(models), "--epochs", "1", *tiny]) == 0
    card = nop.ModelCard.load(models / "panda_case2.onnx")
    assert card.to_dict()["robot"]["locked_joints"] == {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
    other = nop.Robot.from_urdf(PANDA, locked_joints={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02})
    with pytest.raises(nop.ConfigError) as e:
        card.check(other, ds.config, 2)
    assert e.value.field == "model.robot.locked_joints"
    demo = tmp_path / "demo"
    assert main(["demo", "--urdf", str(PANDA), *FINGERS, "--models", str(models), "--duration", "1", "--out", str(demo)]) == 0
    result = json.loads((demo / "results.json").read_text())
    assert result["robot"]["locked_joints"] == {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
    assert {"Numerical", "Case 2"} <= {row["method"] for row in result["rows"]}
    pareto = tmp_path / "pareto"
    assert main(["pareto", "--urdf", str(PANDA), *FINGERS, "--models", str(models), "--quick", "--out", str(pareto)]) == 0
    rows = json.loads((pareto / "pareto-D200ms.json").read_text())
    assert rows["robot"]["nv"] == 7 and any(row["predictor"] == "case2" for row in rows["rows"])
