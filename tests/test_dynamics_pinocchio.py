"""Cross-checks of nop's rigid-body dynamics against Pinocchio (the `pin` package).

Compared: rnea, aba, crba, nonlinear_effects, gravity, single and batched, on
* the bundled xArm6 description (python/nop/data/xarm6.urdf),
* the original UFactory xArm6 URDF in the shared folder (../shared/robots/xarm6.urdf; required),
* random URDF trees from tests/urdf_gen.py (revolute, continuous, prismatic and
  fixed joints, branching, shuffled element order),
* every robot of the `example-robot-data` package (PyPI; a test dependency)
  that Pinocchio loads with a fixed base, used from the installed package.

nop numbers its coordinates as Pinocchio does (depth-first, the child joints
of each link by name); every test checks that the orders are equal. Values are
still converted by joint name because Pinocchio stores a continuous joint as
(cos q, sin q) with one velocity coordinate.
"""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio", reason="Pinocchio (pip package `pin`) is needed for these cross-checks")

import nop  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import shared_file  # noqa: E402
from urdf_gen import random_urdf, write_urdf  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[1]
BUNDLED_XARM6 = REPO_ROOT / "python" / "nop" / "data" / "xarm6.urdf"
# The vendor's file is not in the repository (NOP_SHARED_DIR, or shared/ beside the repository root).
SHARED_XARM6, SHARED_XARM6_ABSENT = shared_file("robots/xarm6.urdf")

RTOL = 1e-9
ATOL = 1e-9
XARM6_JOINTS = [f"joint{i}" for i in range(1, 7)]
FUNCTIONS = ("rnea", "aba", "crba", "nonlinear_effects", "gravity")


def assert_close(actual, desired, what=""):
    np.testing.assert_allclose(actual, desired, rtol=RTOL, atol=ATOL, err_msg=what)


def random_states(rng: np.random.Generator, nv: int, n: int):
    """q uniform in [-pi, pi], v and a ~ N(0, 2), tau ~ N(0, 10); each (n, nv)."""
    q = rng.uniform(-math.pi, math.pi, size=(n, nv))
    v = rng.normal(0.0, 2.0, size=(n, nv))
    a = rng.normal(0.0, 2.0, size=(n, nv))
    tau = rng.normal(0.0, 10.0, size=(n, nv))
    return q, v, a, tau


class PinRef:
    """Pinocchio model of a URDF, evaluated in nop's coordinate order."""

    def __init__(self, urdf: Path | str, joint_names: list[str]):
        self.model = pin.buildModelFromUrdf(str(urdf))
        self.data = self.model.createData()
        m = self.model
        np.testing.assert_allclose(m.gravity.linear, [0.0, 0.0, -9.81], err_msg="pin gravity")
        self.names = [m.names[i] for i in range(1, m.njoints)]  # Pinocchio's order
        assert sorted(joint_names) == sorted(self.names), "nop and Pinocchio see different movable joints"
        assert len(joint_names) == m.nv
        self.idx_q, self.nq_j, self.idx_v = [], [], []
        for name in joint_names:
            jid = m.getJointId(name)
            assert 0 < jid < m.njoints, name
            jm = m.joints[jid]
            assert jm.nv == 1 and jm.nq in (1, 2), (name, jm.shortname())
            self.idx_q.append(jm.idx_q)
            self.nq_j.append(jm.nq)
            self.idx_v.append(jm.idx_v)
        self.idx_v = np.array(self.idx_v, dtype=int)

    # --- coordinate conversion ---
    def q(self, q_nop: np.ndarray) -> np.ndarray:
        out = np.zeros(self.model.nq)
        for k, (iq, nq) in enumerate(zip(self.idx_q, self.nq_j)):
            if nq == 2:  # continuous joint: (cos, sin)
                out[iq] = math.cos(q_nop[k])
                out[iq + 1] = math.sin(q_nop[k])
            else:
                out[iq] = q_nop[k]
        return out

    def v(self, x_nop: np.ndarray) -> np.ndarray:
        out = np.zeros(self.model.nv)
        out[self.idx_v] = x_nop
        return out

    def back(self, y_pin: np.ndarray) -> np.ndarray:
        return np.asarray(y_pin)[self.idx_v]

    # --- dynamics in nop order ---
    def rnea(self, q, v, a):
        return self.back(pin.rnea(self.model, self.data, self.q(q), self.v(v), self.v(a)))

    def aba(self, q, v, tau):
        return self.back(pin.aba(self.model, self.data, self.q(q), self.v(v), self.v(tau)))

    def crba(self, q):
        m = np.array(pin.crba(self.model, self.data, self.q(q)))
        m = np.triu(m) + np.triu(m, 1).T
        return m[np.ix_(self.idx_v, self.idx_v)]

    def nonlinear_effects(self, q, v):
        return self.back(pin.nonLinearEffects(self.model, self.data, self.q(q), self.v(v)))

    def gravity(self, q):
        return self.back(pin.computeGeneralizedGravity(self.model, self.data, self.q(q)))

    # --- limits in nop order ---
    def effort_limits(self):
        return np.array(self.model.effortLimit)[self.idx_v]

    def velocity_limits(self):
        return np.array(self.model.velocityLimit)[self.idx_v]

    def position_limits(self):
        lo, hi = np.array(self.model.lowerPositionLimit), np.array(self.model.upperPositionLimit)
        out = np.empty((len(self.idx_q), 2))
        for k, (iq, nq) in enumerate(zip(self.idx_q, self.nq_j)):
            # Pinocchio stores +-1.01 on (cos, sin) for continuous joints; nop says +-inf.
            out[k] = (lo[iq], hi[iq]) if nq == 1 else (-math.inf, math.inf)
        return out


def _args(fn, q, v, a, tau):
    return {
        "rnea": (q, v, a),
        "aba": (q, v, tau),
        "crba": (q,),
        "nonlinear_effects": (q, v),
        "gravity": (q,),
    }[fn]


def check_single(robot, ref: PinRef, states, label="", functions=FUNCTIONS):
    """Every function, one state per call, against Pinocchio."""
    nv = robot.nv
    q, v, a, tau = states
    for i in range(len(q)):
        for fn in functions:
            args = _args(fn, q[i], v[i], a[i], tau[i])
            got = getattr(robot, fn)(*args)
            want = getattr(ref, fn)(*args)
            assert isinstance(got, np.ndarray) and got.dtype == np.float64, (fn, type(got))
            assert got.shape == ((nv, nv) if fn == "crba" else (nv,)), (fn, got.shape)
            assert_close(got, want, f"{label} {fn} state {i}")


def check_batch(robot, ref: PinRef, states, label="", functions=FUNCTIONS):
    """Every function, all states in one batched call, against Pinocchio."""
    nv = robot.nv
    q, v, a, tau = states
    n = len(q)
    for fn in functions:
        got = getattr(robot, fn)(*_args(fn, q, v, a, tau))
        assert isinstance(got, np.ndarray) and got.dtype == np.float64, (fn, type(got))
        assert got.shape == ((n, nv, nv) if fn == "crba" else (n, nv)), (fn, got.shape)
        want = np.stack([getattr(ref, fn)(*_args(fn, q[i], v[i], a[i], tau[i])) for i in range(n)])
        assert_close(got, want, f"{label} batched {fn}")


def check_limits(robot, ref: PinRef):
    assert_close(np.asarray(robot.effort_limits), ref.effort_limits(), "effort_limits")
    assert_close(np.asarray(robot.velocity_limits), ref.velocity_limits(), "velocity_limits")
    pl = np.asarray(robot.position_limits)
    assert pl.shape == (robot.nv, 2)
    assert_close(pl, ref.position_limits(), "position_limits")


# ----------------------------------------------------------------------------
# bundled xArm6
# ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def xarm6():
    return nop.Robot.xarm6()


@pytest.fixture(scope="module")
def xarm6_ref(xarm6):
    assert BUNDLED_XARM6.is_file(), BUNDLED_XARM6
    return PinRef(BUNDLED_XARM6, list(xarm6.joint_names))


def test_xarm6_structure_and_limits(xarm6, xarm6_ref):
    assert xarm6.nq == 6 and xarm6.nv == 6
    assert list(xarm6.joint_names) == XARM6_JOINTS  # a chain: depth-first order is unique
    check_limits(xarm6, xarm6_ref)
    # Independent of Pinocchio: the published limits.
    assert_close(np.asarray(xarm6.effort_limits), [50.0, 50.0, 32.0, 32.0, 32.0, 20.0])
    assert_close(np.asarray(xarm6.velocity_limits), np.full(6, 3.14))
    assert_close(np.asarray(xarm6.position_limits)[:, 0], [-6.28318530718, -2.059, -3.927, -6.28318530718, -1.69297, -6.28318530718])
    assert_close(np.asarray(xarm6.position_limits)[:, 1], [6.28318530718, 2.0944, 0.19198, 6.28318530718, 3.14159265359, 6.28318530718])


def test_xarm6_single_vs_pinocchio(xarm6, xarm6_ref):
    rng = np.random.default_rng(20240601)
    check_single(xarm6, xarm6_ref, random_states(rng, 6, 120), "xarm6")


def test_xarm6_batch_vs_pinocchio(xarm6, xarm6_ref):
    rng = np.random.default_rng(20240602)
    check_batch(xarm6, xarm6_ref, random_states(rng, 6, 256), "xarm6")


def test_xarm6_batch_equals_single(xarm6):
    rng = np.random.default_rng(20240603)
    q, v, a, tau = random_states(rng, 6, 16)
    for fn in FUNCTIONS:
        batched = getattr(xarm6, fn)(*_args(fn, q, v, a, tau))
        single = np.stack([getattr(xarm6, fn)(*_args(fn, q[i], v[i], a[i], tau[i])) for i in range(16)])
        np.testing.assert_allclose(batched, single, rtol=1e-13, atol=1e-13, err_msg=fn)


def test_xarm6_gravity_is_nonzero_and_matters(xarm6, xarm6_ref):
    """Guards against a comparison that passes because both sides are trivially zero."""
    q = np.array([0.3, -0.5, -1.0, 0.7, 0.4, -0.2])
    g = xarm6.gravity(q)
    assert np.linalg.norm(g) > 1.0
    assert_close(g, xarm6_ref.gravity(q))


# ----------------------------------------------------------------------------
# the original UFactory xArm6 URDF (shared, outside the repository)
# ----------------------------------------------------------------------------


def test_original_xarm6_vs_pinocchio_and_bundled(xarm6):
    # This test compares against the vendor's file: without it there is nothing to compare.
    if SHARED_XARM6 is None:
        pytest.skip(SHARED_XARM6_ABSENT)
    from_path = nop.Robot.from_urdf(SHARED_XARM6)
    from_str = nop.Robot.from_urdf(str(SHARED_XARM6))
    for robot in (from_path, from_str):
        assert robot.nq == 6 and robot.nv == 6
        assert list(robot.joint_names) == XARM6_JOINTS
    ref = PinRef(SHARED_XARM6, list(from_path.joint_names))
    check_limits(from_path, ref)
    rng = np.random.default_rng(20240604)
    states = random_states(rng, 6, 64)
    check_single(from_path, ref, tuple(s[:20] for s in states), "original xarm6")
    check_batch(from_path, ref, states, "original xarm6")

    # The bundled description must give the same model as the original.
    for prop in ("effort_limits", "velocity_limits", "position_limits"):
        np.testing.assert_array_equal(getattr(from_path, prop), getattr(xarm6, prop), err_msg=prop)
    q, v, a, tau = states
    for fn in FUNCTIONS:
        args = _args(fn, q, v, a, tau)
        np.testing.assert_allclose(getattr(xarm6, fn)(*args), getattr(from_path, fn)(*args), rtol=1e-12, atol=1e-12, err_msg=fn)
        np.testing.assert_allclose(getattr(xarm6, fn)(*args), getattr(from_str, fn)(*args), rtol=1e-12, atol=1e-12, err_msg=fn)


# ----------------------------------------------------------------------------
# random URDF trees
# ----------------------------------------------------------------------------

# (seed, generator keyword arguments). Seeds 0-19 use the defaults (7 movable,
# 3 fixed joints); the rest vary the size, down to a single joint, and drop the
# <inertial> of some links (massless links, as URDFs often have).
TREE_CASES = [(seed, {}) for seed in range(20)] + [
    (100, dict(n_movable=1, n_fixed=0)),
    (101, dict(n_movable=1, n_fixed=2)),
    (102, dict(n_movable=2, n_fixed=1)),
    (103, dict(n_movable=3, n_fixed=4, massless_prob=0.5)),
    (104, dict(n_movable=10, n_fixed=2, massless_prob=0.3)),
    (105, dict(n_movable=12, n_fixed=5, massless_prob=0.3)),
    (106, dict(n_movable=6, n_fixed=0, joint_types=("continuous",))),
    (107, dict(n_movable=6, n_fixed=3, joint_types=("prismatic",))),
]


def _movable_ancestors(text: str) -> dict[str, list[str]]:
    """For each movable joint, the movable joints on its path to the root."""
    root = ET.fromstring(text)
    by_child = {}  # child link -> (joint name, type, parent link)
    for j in root.findall("joint"):
        by_child[j.find("child").get("link")] = (j.get("name"), j.get("type"), j.find("parent").get("link"))
    out = {}
    for _child, (name, kind, parent) in by_child.items():
        if kind == "fixed":
            continue
        chain, link = [], parent
        while link in by_child:
            pname, pkind, link = by_child[link]
            if pkind != "fixed":
                chain.append(pname)
        out[name] = chain
    return out


def _assert_depth_first(names: list[str], ancestors: dict[str, list[str]]):
    """Preorder: ancestors come first and every subtree is a contiguous block."""
    pos = {n: i for i, n in enumerate(names)}
    for n, anc in ancestors.items():
        for p in anc:
            assert pos[p] < pos[n], f"{p} (ancestor) after {n} in {names}"
    for n in names:
        block = sorted(pos[m] for m, anc in ancestors.items() if n in anc)
        assert block == list(range(pos[n] + 1, pos[n] + 1 + len(block))), f"subtree of {n} not contiguous in {names}"


@pytest.mark.parametrize("seed,kwargs", TREE_CASES, ids=[f"seed{s}" for s, _ in TREE_CASES])
def test_random_tree_vs_pinocchio(tmp_path, seed, kwargs):
    rng = np.random.default_rng(seed)
    text, specs = random_urdf(rng, return_joints=True, **kwargs)
    path = write_urdf(tmp_path, text)
    robot = nop.Robot.from_urdf(path)

    n = len(specs)
    assert robot.nq == n and robot.nv == n
    names = list(robot.joint_names)
    assert sorted(names) == sorted(s.name for s in specs)
    _assert_depth_first(names, _movable_ancestors(text))

    ref = PinRef(path, names)
    assert ref.model.nv == n
    assert names == ref.names, "nop's coordinate order is not Pinocchio's"
    check_limits(robot, ref)
    # Limits against what the generator wrote (independent of Pinocchio; +-inf for continuous).
    spec = {s.name: s for s in specs}
    assert_close(np.asarray(robot.effort_limits), [spec[k].effort for k in names], "effort vs urdf")
    assert_close(np.asarray(robot.velocity_limits), [spec[k].velocity for k in names], "velocity vs urdf")
    assert_close(np.asarray(robot.position_limits), [[spec[k].lower, spec[k].upper] for k in names], "position vs urdf")

    states = random_states(np.random.default_rng(10_000 + seed), n, 20)
    check_single(robot, ref, states, f"tree seed {seed}")
    check_batch(robot, ref, states, f"tree seed {seed}")


# ----------------------------------------------------------------------------
# every robot of example-robot-data that Pinocchio loads with a fixed base
# ----------------------------------------------------------------------------


def _example_robot_data() -> list[Path]:
    """The URDF files of the installed `example-robot-data` package (none if it is absent)."""
    import importlib.metadata

    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return []
    return sorted(Path(str(dist.locate_file(f))) for f in dist.files or [] if str(f).endswith(".urdf"))


EXAMPLE_URDFS = _example_robot_data()
# What nop refuses by design, with the reason its error must give.
EXAMPLE_REFUSED = {
    # Its mimic joints name joints without the 'Left_'/'Right_' prefix of the description's.
    "alex_psyonic_hands": "mimics joint 'index_q1', which does not exist",
    # Its hands' master joints and all their mimic fingers move no mass.
    "romeo": "'LHand' has no mass in its subtree",
    # Its empty <texture/> is ignored now, but link 'LHipPitch_link' has an inertia with an
    # eigenvalue of -2.7e-3 kg·m² (of 0.04): not a physical body, refused where it moves.
    "romeo_laas_small": "positive definite",
}
# Descriptions with a malformed appearance element (an empty <texture/>), which
# nop ignores with a warning naming it.
EXAMPLE_MALFORMED_APPEARANCE = {"icub", "icub_reduced"}
# Descriptions with mimic joints: nop reads them as Pinocchio's mimic=True does (no coordinate),
# compared with Pinocchio in test_mimic_joints.py; Pinocchio's default here makes each a coordinate.
EXAMPLE_MIMIC = {"baxter", "panda", "panda_collision", "pr2", "talos_full_v2", "talos_full_v2_box", "tiago_pro"}
# Descriptions whose only mimic joints are fixed joints (nothing to mimic: ignored with a warning,
# as Pinocchio ignores them).
EXAMPLE_FIXED_MIMIC = {"talos_left_arm", "talos_reduced", "talos_reduced_box", "talos_reduced_corrected"}
# Beyond this condition number of M(q), forward dynamics is compared in torque space.
ABA_CONDITION = 1e6


def _pin_fixed_base(path: Path):
    try:
        return pin.buildModelFromUrdf(str(path))
    except Exception:  # noqa: BLE001 - not a robot Pinocchio loads: not part of the comparison
        return None


def _states_within_limits(robot, rng: np.random.Generator, n: int):
    """q uniform within the position limits (±π where unlimited or wider), v, a ~ N(0, 1), τ ~ N(0, 10)."""
    limits = np.clip(np.asarray(robot.position_limits), -math.pi, math.pi)
    q = rng.uniform(limits[:, 0], limits[:, 1], size=(n, robot.nv))
    return q, rng.normal(size=(n, robot.nv)), rng.normal(size=(n, robot.nv)), rng.normal(0.0, 10.0, size=(n, robot.nv))


@pytest.mark.skipif(not EXAMPLE_URDFS, reason="the example-robot-data package (test extra) is not installed")
@pytest.mark.parametrize("path", EXAMPLE_URDFS, ids=[p.stem for p in EXAMPLE_URDFS])
def test_example_robot_data_vs_pinocchio(path, recwarn):
    model = _pin_fixed_base(path)
    if model is None:
        pytest.skip(f"Pinocchio does not load {path.name}")
    if path.stem in EXAMPLE_REFUSED:
        with pytest.raises(nop.UrdfError, match=EXAMPLE_REFUSED[path.stem]):
            nop.Robot.from_urdf(path)
        return
    robot = nop.Robot.from_urdf(path)
    assert bool(robot.mimic_joints) == (path.stem in EXAMPLE_MIMIC), robot.mimic_joints
    if robot.mimic_joints:
        assert robot.nv == model.nv - len(robot.mimic_joints)
        return
    appearance = [w for w in robot.warnings if "visuals, collisions and materials" in w]
    if path.stem in EXAMPLE_MALFORMED_APPEARANCE:
        assert appearance and all("link '" in w or "material '" in w for w in appearance), robot.warnings
        assert any("visuals, collisions and materials" in str(w.message) for w in recwarn.list)
    else:
        assert not appearance, appearance
    fixed_mimic = [w for w in robot.warnings if "has a <mimic>" in w]
    assert bool(fixed_mimic) == (path.stem in EXAMPLE_FIXED_MIMIC), robot.warnings
    ref = PinRef(path, list(robot.joint_names))
    assert list(robot.joint_names) == ref.names, "nop's coordinate order is not Pinocchio's"
    np.testing.assert_array_equal(ref.idx_v, np.arange(robot.nv))
    if robot.nv == 0:  # a base without joints (quadrotor_base, iris_simple): nothing moves
        assert np.asarray(robot.rnea(np.zeros(0), np.zeros(0), np.zeros(0))).shape == (0,)
        return
    check_limits(robot, ref)
    states = _states_within_limits(robot, np.random.default_rng(len(path.stem)), 4)
    check_single(robot, ref, tuple(s[:1] for s in states), path.stem, FUNCTIONS_BUT_ABA)
    check_batch(robot, ref, states, path.stem, FUNCTIONS_BUT_ABA)
    check_aba_conditioned(robot, ref, states, path.stem)


FUNCTIONS_BUT_ABA = tuple(f for f in FUNCTIONS if f != "aba")


def check_aba_conditioned(robot, ref: PinRef, states, label: str) -> None:
    """Forward dynamics at 1e-9, and by its backward error where M(q) is worse conditioned
    than ABA_CONDITION: ‖M·(q̈ − q̈_pin)‖ ≤ 1e-9 (‖M‖‖q̈‖ + ‖τ‖). There any two correct
    implementations differ by about cond(M)·ε in q̈ (icub's near-massless links reach cond 1e10)."""
    q, v, _, tau = states
    got = robot.aba(q, v, tau)
    for i in range(len(q)):
        want = ref.aba(q[i], v[i], tau[i])
        m = ref.crba(q[i])
        if np.linalg.cond(m) < ABA_CONDITION:
            assert_close(got[i], want, f"{label} aba state {i}")
        else:
            scale = np.abs(m).sum(axis=1).max() * np.abs(want).max() + np.abs(tau[i]).max()
            residual = np.abs(m @ (got[i] - want)).max()
            assert residual <= RTOL * scale, f"{label} aba state {i}: backward error {residual / scale:.2e} (cond {np.linalg.cond(m):.1e})"
